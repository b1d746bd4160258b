"""Model criticism on data with a hidden effect (issue: model criticism).

Synthetic databases of 40 barrier tests whose truth includes an effect the
check is not told about (bayes_sideswipe.synthetic). Fixed seeds (100: the
first seed of bench/hidden_effect_sweep.py, which prints power and coverage
over many seeds). The whole module runs in a few minutes: one compiled
sampler per candidate set is reused across databases.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from bayes_sideswipe import check as C
from bayes_sideswipe import check_report as R
from bayes_sideswipe import effects as E
from bayes_sideswipe import synthetic

pytestmark = pytest.mark.slow

USER = str(Path(__file__).resolve().parents[1] / "examples" / "effects" / "gyro_bias.py")
SEED = 100
MODERATE = {"tire_impulse": {"tau": 1.0}, "contact_moment": {"lam": 0.1}, "marker_offset": {"dx": 0.35, "dy": 0.25}}


@pytest.fixture(scope="module")
def candidates():
    return E.load_effects(["tire_impulse", "contact_moment", "marker_offset", USER])


@pytest.fixture(scope="module")
def run(candidates):
    cache = {}
    by = {c.name: c for c in candidates}

    def get(hidden=None, params=None, level="full"):
        key = (hidden, json.dumps(params, sort_keys=True), level)
        if key not in cache:
            effects = (by[hidden],) if hidden else ()
            records, truth = synthetic.generate(40, effects=effects, effect_params=(params,) if hidden else (),
                                                level=level, seed=SEED)
            settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"], max_effects=1)
            cache[key] = C.run_check(records, candidates, settings, source=f"synthetic {key}")
        return cache[key]

    return get


@pytest.mark.parametrize("effect", sorted(MODERATE))
def test_hidden_effect_is_found_named_and_sized(run, effect):
    rep = run(effect, MODERATE[effect])
    assert rep["base"]["fails"], rep["base"]
    step = rep["steps"][0]
    assert step["ranking"][0]["effect"] == effect
    assert step["effect"] == effect and step["accepted"]
    assert step["rmse_after"] <= 0.5 * step["rmse_before"], (step["rmse_before"], step["rmse_after"])
    assert step["elpd_diff"] > 2 * step["elpd_diff_se"]
    for name, s in step["effect_sizes"].items():
        truth = MODERATE[effect][name.split(".")[1]]
        lo, hi = s["eti90"]
        assert lo <= truth <= hi, (name, truth, lo, hi)
    assert rep["conclusion"]["named"] == effect
    assert not rep["base_diagnostics"] and not step["diagnostics"]


def test_video_only_reports_that_candidates_cannot_be_told_apart(run):
    rep = run("tire_impulse", MODERATE["tire_impulse"], level="video")
    assert rep["instruments"]["every_test"] == ["video"]
    c = rep["conclusion"]
    assert c["named"] is None and c["separable"] is False
    assert "cannot be told apart" in c["text"]
    recommend = rep["identifiability"]["recommend"]
    assert recommend and set(recommend) <= {"yaw_rate_sensor", "load_cells", "measured_phi", "accelerometer"}
    assert " and ".join(recommend) in c["text"]


def test_control_flags_nothing_beyond_the_nominal_rate_and_prefers_no_effect(run):
    rep = run()
    assert not rep["base"]["fails"]
    assert rep["base"]["flagged"] <= 3 * rep["base"]["expected"] + 2
    step = rep["steps"][0]
    assert abs(step["elpd_diff"]) <= 2 * step["elpd_diff_se"], (step["elpd_diff"], step["elpd_diff_se"])
    assert not step["accepted"]
    assert rep["conclusion"]["named"] is None


def test_user_effect_from_a_file_is_ranked_first_and_the_error_falls(run):
    rep = run("gyro_bias", {"bias": 0.05})
    step = rep["steps"][0]
    assert step["ranking"][0]["effect"] == "gyro_bias"
    assert step["accepted"] and step["rmse_after"] < step["rmse_before"]
    lo, hi = step["effect_sizes"]["gyro_bias.bias"]["eti90"]
    assert lo <= 0.05 <= hi
    # Its signature is its own: no built-in mimics it.
    sim = rep["identifiability"]["similarity"]
    i = sim["effects"].index("gyro_bias")
    assert max(v for j, v in enumerate(sim["matrix"][i]) if j != i) < C.SIMILAR


def test_error_history_falls_and_outputs_are_written(run, tmp_path):
    rep = run("tire_impulse", MODERATE["tire_impulse"])
    hist = rep["history"]
    assert [h["model"] for h in hist] == ["base (rigid-body PIM)", "base + tire_impulse"]
    assert hist[1]["rmse"] < hist[0]["rmse"] and hist[1]["elpd"] > hist[0]["elpd"]
    files = R.write_outputs(rep, tmp_path / "out", history_file=tmp_path / "history.json")
    R.append_history(tmp_path / "history.json", rep)
    assert len(json.loads((tmp_path / "history.json").read_text())) == 4  # appended, never overwritten
    report = json.loads(Path(files["json"]).read_text())
    assert report["conclusion"]["named"] == "tire_impulse"
    table = R.tests_table(rep, "base")
    assert len(table) == 40 * 9 and table["flagged"].sum() == rep["base"]["flagged"]
    for name in ("calibration", "residuals_vs_covariates", "residuals_by_channel", "error_history"):
        assert Path(files[name]).stat().st_size > 10_000
    text = R.format_check(rep)
    assert "FAILS" in text and "CONCLUSION: tire_impulse" in text
    assert not list((tmp_path / "out").glob(".*"))  # no temporary files left


def test_score_test_is_calibrated_under_the_null(run):
    """Under no hidden effect, the LM p-values of the candidates are not all tiny."""
    rep = run()
    ps = [r["p"] for r in rep["identifiability"]["ranking"]]
    assert min(ps) > 0.001, ps


def test_same_seed_same_numbers(candidates):
    records, truth = synthetic.generate(40, seed=SEED)
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"])
    data, _ = C.prepare(records, settings)
    a = C.fit(data, (), settings)
    b = C.fit(data, (), settings)
    np.testing.assert_array_equal(a.samples["e"], b.samples["e"])
    assert a.elpd == b.elpd


def test_learned_populations_move_toward_the_database():
    """population="learned" (issue 11): on an off-model database (sideswipe mu/mu0 uniform on [0.6, 0.97], not the
    prior's Beta), the learned sideswipe mean moves from the prior's toward the database's; "fixed" keeps the prior."""
    records, truth = synthetic.generate(40, seed=SEED, nuisance="off")
    settings = C.Settings(chains=1, warmup=150, draws=150, population="learned")
    data, _ = C.prepare(records, settings)
    f = C.fit(data, (), settings)
    assert {"pop_logit_mean", "pop_log_conc", "mu_ns_log_b"} <= set(f.samples)
    _, mu_ab, b = C.population_ab(f.samples, data)
    prior = data["mu_ab"][0, 0] / data["mu_ab"][0].sum()
    learned = mu_ab[0, 0] / mu_ab[0].sum()
    tests = truth["tests"]
    true_mean = tests[tests.group == "sideswipe"].mu_frac.mean()
    print("sideswipe mu/mu0 mean: prior", prior, "learned", learned, "database", true_mean, "ns b", b[0])
    assert abs(learned - true_mean) < 0.5 * abs(prior - true_mean)
    fixed = C.population_ab({}, data)
    np.testing.assert_array_equal(fixed[1], data["mu_ab"])


def test_check_command_end_to_end(tmp_path, capsys):
    from bayes_sideswipe.cli import main

    csv = tmp_path / "hidden.csv"
    assert main(["synthetic", "--out", str(csv), "--hidden", "marker_offset:dx=0.35,dy=0.25", "--seed", "7"]) == 0
    out = tmp_path / "out"
    code = main(["check", "--tests", str(csv), "--effects", "tire_impulse,marker_offset", "--out", str(out),
                 "--max-effects", "1", "--no-progress", "--history", str(tmp_path / "h.json")])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "CONCLUSION: marker_offset" in text
    assert {p.name for p in out.iterdir()} >= {"check.json", "tests_base.csv", "tests_final.csv", "calibration.png",
                                               "residuals_vs_covariates.png", "residuals_by_channel.png",
                                               "error_history.png"}
