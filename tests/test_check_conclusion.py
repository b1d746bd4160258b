"""The conclusion rules of ``check`` (issue 11, item 3) on hand-made candidate results: no MCMC."""

from types import SimpleNamespace

import numpy as np
import pytest

from bayes_sideswipe import check as C

ALPHA = 0.01
NULLS = {"tire_impulse": {"tau": 0.0}, "contact_moment": {"lam": 0.0}, "marker_offset": {"dx": 0.0, "dy": 0.0}}
CANDIDATES = [SimpleNamespace(name=e, params=tuple(SimpleNamespace(name=p, null=v) for p, v in ps.items()))
              for e, ps in NULLS.items()]


def ident(separable=True, corr=0.3, undetectable=(), leading=("contact_moment", "tire_impulse"), recommend=None):
    return {"now": {"separable": separable, "max_similarity": corr, "undetectable": list(undetectable)},
            "leading": list(leading), "recommend": recommend}


def rank(*effects_lm):
    """Score ranking rows, best first, with p small for a large LM."""
    return [{"effect": e, "lm": lm, "p": 1e-12 if lm > 20 else 0.5} for e, lm in effects_lm]


def step(effect, diff, se, sizes):
    """A confirming-fit step as run_check writes it; ``sizes``: "effect.param" -> (lo, hi)."""
    return {"effect": effect, "elpd_diff": diff, "elpd_diff_se": se, "accepted": diff > 2 * se,
            "effect_sizes": {k: {"median": 0.5 * (lo + hi), "eti90": [lo, hi]} for k, (lo, hi) in sizes.items()}}


def conclude(ranking, steps, ident_, rival=None):
    return C.decide_conclusion(C.conclusion_inputs(ranking, steps, CANDIDATES), ident_, ALPHA, rival=rival)


def check_common(c):
    """check.json stays backwards compatible, and "distinguishable" is said only of a named effect."""
    assert {"named", "separable", "text"} <= set(c)
    assert ("distinguishable" in c["text"]) == (c["reason"] == "named") == (c["named"] is not None)
    assert (c["separable"] is True) == (c["named"] is not None)
    if c["named"] is not None:
        assert c["named"] in c["kept"] and c["named"] not in c["consistent_with_none"]
        assert c["text"].startswith(f"{c['named']} is the missing effect")


def test_issue_case_an_unkept_confirming_fit_is_never_named():
    # Issue 11: contact moment first by score, clearly separable, but its fit gave 15.8 +- 9.8 (< 2 SE).
    c = conclude(rank(("contact_moment", 250.0), ("tire_impulse", 90.0)),
                 [step("contact_moment", 15.8, 9.8, {"contact_moment.lam": (0.05, 0.09)})], ident())
    check_common(c)
    assert c["named"] is None and c["reason"] == "not_kept" and c["kept"] == []
    assert "missing effect" not in c["text"] and "+15.8 ± 9.8" in c["text"]


def test_unkept_with_similar_signatures_still_names_the_instrument():
    c = conclude(rank(("tire_impulse", 80.0), ("marker_offset", 75.0)),
                 [step("tire_impulse", 3.0, 4.0, {"tire_impulse.tau": (0.1, 0.6)})],
                 ident(separable=False, corr=0.97, leading=("tire_impulse", "marker_offset"),
                       recommend=["accelerometer"]))
    check_common(c)
    assert c["separable"] is False and "cannot be told apart" in c["text"] and "measuring accelerometer" in c["text"]


def test_no_effect_indicated_when_the_best_score_is_not_significant():
    c = conclude(rank(("tire_impulse", 2.0), ("contact_moment", 1.0)),
                 [step("tire_impulse", 0.4, 1.5, {"tire_impulse.tau": (0.01, 0.2)})], ident())
    check_common(c)
    assert c["reason"] == "no_effect_indicated" and c["separable"] is None
    assert "does not improve ELPD-LOO by more than 2 SE (+0.4 ± 1.5)" in c["text"]


def test_kept_separable_and_decisive_is_named_distinguishable():
    c = conclude(rank(("tire_impulse", 300.0), ("contact_moment", 40.0)),
                 [step("tire_impulse", 120.0, 15.0, {"tire_impulse.tau": (0.9, 1.1)})], ident())
    check_common(c)
    assert c["named"] == "tire_impulse" and c["separable"] is True
    # max_effects = 1: the runner-up had no fit of its own, and the report says so.
    assert c["runner_up"] == {"effect": "contact_moment", "fit": None, "kept": None}
    assert "contact_moment had no confirming fit" in c["text"]


@pytest.mark.parametrize("kw, why", [
    ({"separable": False, "corr": 0.99}, "canonical correlation 0.99"),
    ({"undetectable": ["contact_moment"]}, "would be absorbed"),
])
def test_kept_but_inseparable_signatures_are_not_named(kw, why):
    c = conclude(rank(("tire_impulse", 300.0), ("contact_moment", 40.0)),
                 [step("tire_impulse", 27.0, 10.0, {"tire_impulse.tau": (0.2, 0.5)})],
                 ident(recommend=["accelerometer"], leading=("tire_impulse", "contact_moment"), **kw))
    check_common(c)
    assert c["reason"] == "cannot_tell_apart" and c["kept"] == ["tire_impulse"]
    assert c["text"].startswith("tire_impulse is kept (ELPD-LOO +27.0 ± 10.0), but the leading candidates")
    assert why in c["text"] and "measuring accelerometer would separate them" in c["text"]


def test_kept_with_a_small_score_gap_is_not_named():
    c = conclude(rank(("tire_impulse", 60.0), ("contact_moment", 55.0)),
                 [step("tire_impulse", 30.0, 10.0, {"tire_impulse.tau": (0.2, 0.5)})], ident())
    check_common(c)
    assert c["reason"] == "cannot_tell_apart" and "differ by only 5.0" in c["text"]


def _with_rival(rival_diff, rival_se, rival=None):
    """The runner-up fitted from the same (base) model as the named effect."""
    cands = C.conclusion_inputs(rank(("tire_impulse", 300.0), ("contact_moment", 40.0)),
                                [step("tire_impulse", 120.0, 15.0, {"tire_impulse.tau": (0.9, 1.1)})], CANDIDATES)
    cands[1]["fit"] = {"added_to": [], "elpd_diff": rival_diff, "elpd_diff_se": rival_se,
                       "kept": rival_diff > 2 * rival_se}
    return C.decide_conclusion(cands, ident(), ALPHA, rival=rival)


def test_a_kept_rival_fit_not_beaten_by_two_se_blocks_distinguishable():
    c = _with_rival(100.0, 15.0, {"effect": "contact_moment", "elpd_diff": 20.0, "elpd_diff_se": 12.0})
    check_common(c)
    assert c["reason"] == "elpd_does_not_separate" and c["separable"] is False
    assert "beats contact_moment's only by +20.0 ± 12.0" in c["text"]
    # A kept rival with no comparison cannot confirm either.
    assert _with_rival(100.0, 15.0)["reason"] == "elpd_does_not_separate"


def test_a_kept_rival_fit_beaten_by_more_than_two_se_allows_distinguishable():
    c = _with_rival(100.0, 15.0, {"effect": "contact_moment", "elpd_diff": 20.0, "elpd_diff_se": 8.0})
    check_common(c)
    assert c["named"] == "tire_impulse" and "beats contact_moment's by +20.0 ± 8.0" in c["text"]


def test_an_unkept_rival_fit_allows_distinguishable():
    c = _with_rival(10.0, 8.0)
    check_common(c)
    assert c["named"] == "tire_impulse" and c["runner_up"]["fit"] == "rival"
    assert "contact_moment's own confirming fit is not kept (ELPD-LOO +10.0 ± 8.0)" in c["text"]


def test_kept_but_size_consistent_with_none_is_reported_not_named():
    c = conclude(rank(("marker_offset", 300.0), ("tire_impulse", 40.0)),
                 [step("marker_offset", 30.0, 10.0,
                       {"marker_offset.dx": (-0.05, 0.04), "marker_offset.dy": (-0.1, 0.02)})],
                 ident(leading=("marker_offset", "tire_impulse")))
    check_common(c)
    assert c["reason"] == "consistent_with_none" and c["kept"] == ["marker_offset"]
    assert c["consistent_with_none"] == ["marker_offset"] and c["separable"] is None
    assert "marker_offset is kept (ELPD-LOO +30.0 ± 10.0), but its size is consistent with none" in c["text"]
    assert "dx -0.05 to 0.04 (null 0)" in c["text"]


def test_one_parameter_away_from_its_null_is_a_size():
    sizes = {"dx": {"eti90": [-0.05, 0.04], "null": 0.0}, "dy": {"eti90": [-0.25, -0.1], "null": 0.0}}
    assert not C.consistent_with_none(sizes)
    assert C.consistent_with_none({"dx": sizes["dx"]})
    assert C.consistent_with_none({"lam": {"eti90": [0.0, 0.1], "null": 0.0}})  # closed interval
    assert not C.consistent_with_none({"g": {"eti90": [-1.0, 1.0], "null": None}})  # unknown null: no claim
    assert not C.consistent_with_none({})


def test_two_kept_effects_sizes_from_the_final_model_and_both_reported():
    # Step 1 keeps tire_impulse; step 2 keeps contact_moment on top of it. In the final model the
    # contact moment's interval contains 0, and tire_impulse's size is read from there.
    steps = [step("tire_impulse", 120.0, 15.0, {"tire_impulse.tau": (0.9, 1.1)}),
             step("contact_moment", 25.0, 10.0, {"tire_impulse.tau": (0.8, 1.0), "contact_moment.lam": (-0.01, 0.03)})]
    cands = C.conclusion_inputs(rank(("tire_impulse", 300.0), ("contact_moment", 40.0)), steps, CANDIDATES)
    assert cands[0]["sizes"] == {"tau": {"median": 0.9, "eti90": [0.8, 1.0], "null": 0.0}}
    assert cands[1]["fit"]["added_to"] == ["tire_impulse"]
    c = C.decide_conclusion(cands, ident(leading=("tire_impulse", "contact_moment")), ALPHA)
    check_common(c)
    assert c["named"] == "tire_impulse" and c["kept"] == ["tire_impulse", "contact_moment"]
    assert c["consistent_with_none"] == ["contact_moment"] and c["runner_up"]["fit"] == "added"
    assert "contact_moment added on top of it is kept too" in c["text"]
    assert c["text"].count("contact_moment is kept as well") == 0  # said once, not twice


def test_a_second_kept_effect_that_is_not_the_runner_up_is_listed():
    steps = [step("tire_impulse", 120.0, 15.0, {"tire_impulse.tau": (0.9, 1.1)}),
             step("marker_offset", 25.0, 10.0, {"tire_impulse.tau": (0.8, 1.0),
                                                 "marker_offset.dx": (0.1, 0.3), "marker_offset.dy": (0.1, 0.2)})]
    c = conclude(rank(("tire_impulse", 300.0), ("contact_moment", 40.0), ("marker_offset", 30.0)), steps,
                 ident(leading=("tire_impulse", "contact_moment")))
    check_common(c)
    assert c["named"] == "tire_impulse" and "marker_offset is kept as well (ELPD-LOO +25.0 ± 10.0)" in c["text"]


def test_a_record_without_group_is_a_mixture_not_taken_as_a_sideswipe():
    """Issue 11: the group decides the mu/mu0 law, so a record without one gets both (a per-test mixture;
    tests/test_check_records.py fits it); with the group's e prior it is an error that names the file and tests."""
    from bayes_sideswipe import synthetic
    from bayes_sideswipe.errors import InputError

    records, _ = synthetic.generate(6, seed=1)
    records = records.copy()
    records.loc[[1, 4], "group"] = None
    ids = [str(records.test_id[1]), str(records.test_id[4])]
    data, meta = C.prepare(records, source="mine.csv")
    assert data["open_group"].tolist() == [False, True, False, False, True, False]
    assert [meta["arrays"]["group"][i] for i in (1, 4)] == [C.OPEN_GROUP] * 2
    assert not data["sideswipe"][[1, 4]].any()  # not silently a sideswipe: the mixture decides
    np.testing.assert_allclose(data["logit_p_sideswipe"], np.log(24 / 16))  # v1: 24 sideswipe, 16 not
    with pytest.raises(InputError) as err:
        C.prepare(records, C.Settings(e_prior="group"), source="mine.csv")
    assert f"mine.csv: column 'group' is missing for test(s) {ids}" in str(err.value)
    C.prepare(records.drop(index=[1, 4]), C.Settings(e_prior="group"), source="mine.csv")  # the rest is accepted
