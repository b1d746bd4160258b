"""``priors update``, ``show``, ``diff`` and version pinning (bayes_sideswipe.prior_update, issue 4).

The synthetic tests are drawn from a barrier-sideswipe population shifted away
from the shipped prior (mu/mu0 mean 0.70 instead of 0.87), their post-impact
Vx, Vy, Omega computed with the model's own physics
(:func:`bayes_sideswipe.hierarchical.post_velocity`) and noised with the
model's sigma; geometry (v0, d, phi, Gamma) is that of a random Appendix 2
Part 1 sideswipe test.
"""

import argparse
import csv
import dataclasses
import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from bayes_sideswipe import hierarchical as H
from bayes_sideswipe import prior_update as U
from bayes_sideswipe import priors as P
from bayes_sideswipe.errors import RecordError

TRUE_MU = 0.70  # synthetic population: mu/mu0 ~ Beta(mean 0.70, concentration 30)
TRUE_E = 0.13  # e ~ Beta(mean 0.13, concentration 8), close to the prior: only mu/mu0 is shifted
CREATED = "2026-12-13"
# Reduced sampler settings (the update refuses them as unreliable; the tests pass allow_unreliable). One chain:
# the shifted fixture's mu/mu0 predictive means with two chains were 0.8519, 0.7984, 0.7392 (5, 20, 80 tests;
# v3 0.8720, truth 0.70) and with one 0.8534, 0.7987, 0.7390, against steps of 0.02-0.06 that the tests
# compare; its three fits took 143 s with two chains compiling, 53 s with one from cached compilations (issue 12).
QUICK = H.Settings(chains=1, warmup=300, draws=300, n_predictive=8000)
COLUMNS = ["test_id", "vehicle_label", "configuration", "group", "v0", "d", "phi", "gamma",
           "vx_post", "vy_post", "omega_post", "e", "mu_frac", "dv_reported", "omega"]


def synthetic_rows(n, seed, prefix="SYN"):
    """``n`` barrier sideswipe tests (dict rows, SI strings) from the shifted population."""
    return H.simulate_barrier_tests(n, seed, e=(TRUE_E, 8.0), mu_frac=(TRUE_MU, 30.0), prefix=prefix)


# The shifted fixture's updates take the first 5, 20 and all 80 of these; the append test takes the first 5, then
# the next 15. test_priors_safety.py's subprocess updates fit the append test's data with its sampler lengths and so
# find its compilations in the persistent cache (issue 12); the shifted fixture's fits still compile apart: numpyro
# compiles the warm-up schedule and the draw buffer into each sampler, and their lengths differ.
SHIFTED_ROWS = synthetic_rows(80, 180)


def write_csv(path, rows, columns=COLUMNS):
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows(rows)
    return path


def fresh_priors_dir(tmp):
    folder = Path(tmp) / "priors"
    folder.mkdir()
    for name in ("iihs-appendix2-v1.yaml", "iihs-hierarchical-v2.yaml", "iihs-hierarchical-v3.yaml"):
        shutil.copy(P.REPO_PRIORS_DIR / name, folder / name)
    return folder


def digest_tree(folder):
    """{relative path: sha256} of every file under ``folder`` (temporary files included)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def run(argv):
    parser = U.add_cli_arguments(argparse.ArgumentParser())
    return U.run_cli(parser.parse_args(argv))


# --------------------------------------------------------------------------
# versions and pinning (no sampling)


def test_one_version_sequence_across_families(tmp_path):
    assert P.available_versions()[:2] == [1, 2]
    assert P.load_priors(version=1)["name"] == "iihs-appendix2-v1"
    assert P.load_priors(version=2)["name"] == "iihs-hierarchical-v2"
    assert P.load_priors(version=3)["name"] == "iihs-hierarchical-v3"
    assert P.load_priors()["prior_version"] == max(P.available_versions())
    with pytest.raises(RecordError, match=r"version 9 is not shipped.*v1 \(iihs-appendix2-v1\.yaml\), "
                                          r"v2 \(iihs-hierarchical-v2\.yaml\)"):
        P.load_priors(version=9, priors_dir=fresh_priors_dir(tmp_path))
    clash = tmp_path / "priors" / "iihs-hierarchical-v1.yaml"
    shutil.copy(P.REPO_PRIORS_DIR / "iihs-appendix2-v1.yaml", clash)
    with pytest.raises(RecordError, match="two prior files claim version 1"):
        P.available_versions(tmp_path / "priors")


def test_shipped_cases_pin_their_prior_version():
    from bayes_sideswipe.case import load_case

    for name in ("pickup_crossover.yaml", "cf11002.yaml"):
        case = load_case(P.REPO_PRIORS_DIR.parent / "cases" / name)
        assert case.collision.priors_version == 1, name


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(previous_version=2), r"previous_version: expected an integer in \[1, prior_version\)"),
    (lambda d: d.update(added_tests="CF1"), r"added_tests: expected a list"),
    (lambda d: d["groups"]["barrier_sideswipe"].update(
        influence=[{"test": "NOPE", "e_mean_shift": 0.1, "mu_frac_mean_shift": 0.0, "pareto_k": 0.2}]),
     r"influence\[0\]\.test: expected a test ID of the group"),
    (lambda d: d["groups"]["barrier_sideswipe"].update(influence=[{"test": "CF11002"}]),
     r"influence\[0\]: expected a mapping with exactly the keys"),
])
def test_optional_provenance_keys_are_validated(tmp_path, edit, message):
    document = yaml.safe_load((P.REPO_PRIORS_DIR / "iihs-hierarchical-v2.yaml").read_text())
    edit(document)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(RecordError, match=message):
        P.load_priors(path)


def test_update_says_when_the_model_changes():
    v2, v3 = P.load_priors(version=2), P.load_priors(version=3)
    censored, beta = H.V3_SETTINGS, H.V2_SETTINGS
    assert U.model_change_note(v3, censored) is None and U.model_change_note(v2, beta) is None
    assert "v2 was fitted with the beta e population, this update uses censored" in U.model_change_note(v2, censored)
    assert "--e-population censored keeps it" in U.model_change_note(v3, beta)
    assert U.model_change_note(P.load_priors(version=1), censored) is None  # v1 is not a hierarchical fit
    near_one = U.model_change_note(v3, H.Settings())  # the default from v4
    assert "v3 was fitted with the beta non-sideswipe mu_frac model, this update uses near_one" in near_one
    assert "--ns-mu beta keeps it" in near_one
    both = U.model_change_note(v2, H.Settings())
    assert "beta e population and the beta non-sideswipe mu_frac model" in both
    assert "--e-population beta --ns-mu beta keeps it" in both


def test_show_and_diff_of_shipped_versions(tmp_path, capsys):
    figure = tmp_path / "show.png"
    assert run(["show", "--version", "2", "--figure", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "moved from iihs-appendix2-v1" in out
    # v1 -> v2 barrier sideswipe: CF11006 joins (the robust model keeps it), e mean 0.1366 -> 0.1342
    assert "barrier_sideswipe: 1 test(s) new since iihs-appendix2-v1: CF11006" in out
    v1, v2 = P.load_priors(version=1), P.load_priors(version=2)
    shift = U.summary(v2["groups"]["barrier_sideswipe"]["e"])[0] - U.summary(v1["groups"]["barrier_sideswipe"]["e"])[0]
    assert f"{shift:8.3f}" in out
    from PIL import Image

    with Image.open(figure) as image:
        assert image.size[0] > 600 and image.size[1] > 600
        pixels = np.asarray(image.convert("L"))
    assert pixels.std() > 10  # drawn curves, not a blank canvas
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert run(["diff", "1", "2"]) == 0
    out = capsys.readouterr().out
    assert "barrier_sideswipe: n 24 -> 25; added: CF11006; removed: none" in out
    assert "database_sha256" not in out.split("provenance")[1]  # same database
    assert "fit_method:" in out and "name:" in out
    assert run(["diff", "1", "v7"]) == 2
    assert "v7" not in capsys.readouterr().out


# --------------------------------------------------------------------------
# refusals: nothing written, exit 2, file/row/column named


def _seed_added_database(folder, rows):
    """An earlier addition, written as update would (without a fit)."""
    from bayes_sideswipe.database import added_tests_path

    src = write_csv(folder.parent / "earlier.csv", rows)
    records, sha = U.read_new_tests(src, folder)
    data, _ = U.appended_database(folder, records, f"earlier.csv sha256:{sha} added {CREATED}")
    added_tests_path(folder).parent.mkdir(parents=True, exist_ok=True)
    added_tests_path(folder).write_bytes(data)


BAD_FILES = {
    "duplicate in file": (lambda rows: rows[:2] + [{**rows[0], "vehicle_label": "b"}],
                          [r"data row 3 \(test_id 'SYN5-000'\), column 'test_id'", "also in data row 1"]),
    "already shipped": (lambda rows: rows[:2] + [{**rows[2], "test_id": "CF11002"}],
                        [r"data row 3 \(test_id 'CF11002'\), column 'test_id'", "already in the shipped database"]),
    "already added": (lambda rows: rows[:1] + [{**rows[1], "test_id": "OLD-1"}],
                      [r"data row 2 \(test_id 'OLD-1'\), column 'test_id'", "already in the added tests"]),
    "one bad row": (lambda rows: rows[:1] + [{**rows[1], "vy_post": "fast"}] + rows[2:3],
                    [r"data row 2 \(test_id 'SYN5-001'\), column 'vy_post'"]),
    "e out of range": (lambda rows: rows[:2] + [{**rows[2], "e": "1.7", "mu_frac": "0.8"}],
                       [r"data row 3 \(test_id 'SYN5-002'\), column 'e'"]),
    "no group": (lambda rows: rows[:1] + [{**rows[1], "group": ""}],
                 [r"data row 2 \(test_id 'SYN5-001'\), column 'group'"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_new_tests_write_nothing(tmp_path, capsys, case):
    folder = fresh_priors_dir(tmp_path)
    _seed_added_database(folder, [{**synthetic_rows(1, 9)[0], "test_id": "OLD-1"}])
    make, messages = BAD_FILES[case]
    new = write_csv(tmp_path / "new.csv", make(synthetic_rows(3, 5)))
    before = digest_tree(folder)
    assert run(["update", "--tests", str(new), "--priors-dir", str(folder), "--created", CREATED]) == 2
    err = capsys.readouterr().err
    assert str(new) in err
    for message in messages:
        assert __import__("re").search(message, err), (message, err)
    assert digest_tree(folder) == before


@pytest.mark.parametrize("content", [
    "test_id;v0\nX;1\n",  # wrong delimiter: one unknown column
    "test_id,configuration,v0\nX,barrier\n",  # ragged row
    "",  # empty
])
def test_malformed_file_writes_nothing(tmp_path, capsys, content):
    folder = fresh_priors_dir(tmp_path)
    new = tmp_path / "new.csv"
    new.write_text(content)
    before = digest_tree(folder)
    assert run(["update", "--tests", str(new), "--priors-dir", str(folder)]) == 2
    assert str(new) in capsys.readouterr().err
    assert digest_tree(folder) == before


# --------------------------------------------------------------------------
# updates that fit


@pytest.mark.slow
def test_unreliable_refused_then_appended_twice(tmp_path, capsys):
    folder = fresh_priors_dir(tmp_path)
    first = write_csv(tmp_path / "first.csv", SHIFTED_ROWS[:5])
    before = digest_tree(folder)
    args = ["update", "--tests", str(first), "--priors-dir", str(folder), "--created", CREATED,
            "--chains", "1", "--warmup", "40", "--draws", "40", "--no-retry", "--discrepancy-draws", "1000"]
    assert run(args) == 3  # 1 x (40 + 40): R-hat / ESS fail
    assert "UNRELIABLE FIT, nothing written" in capsys.readouterr().err
    assert digest_tree(folder) == before

    assert run(args + ["--allow-unreliable"]) == 0
    assert "WARNING: UNRELIABLE FIT" in capsys.readouterr().err
    v4 = P.load_priors(version=4, priors_dir=folder)
    assert v4["name"] == "iihs-hierarchical-v4" and v4["previous_version"] == 3
    assert v4["added_tests"] == [f"SYN180-{i:03d}" for i in range(5)]
    assert "unreliable" in v4["diagnostics"] and v4["settings"]["draws"] == 40
    # The model discrepancy is re-estimated with the added tests (issue: validation, item 4).
    disc = v4["discrepancy"]
    assert "46 barrier tests (5 added with measurements" in disc["source"]
    assert disc["fit"]["dv_yaw"]["barrier_sideswipe"]["n"] == 25 + 5
    assert set(disc["groups"]["barrier_sideswipe"]) == {"delta_v_long", "delta_v_lat", "yaw_rate", "departure_angle"}
    database = folder / "database" / "added_tests.csv"
    first_bytes = database.read_bytes()
    sha = hashlib.sha256(first.read_bytes()).hexdigest()
    with open(database, newline="") as f:
        sources = [row["source"] for row in csv.DictReader(f)]
    assert sources == [f"first.csv sha256:{sha} added {CREATED}"] * 5
    from bayes_sideswipe.database import database_hash

    assert v4["database_sha256"] == database_hash(first_bytes) != database_hash()
    assert set(v4["groups"]["barrier_sideswipe"]["tests"]) >= set(v4["added_tests"])
    influence = v4["groups"]["barrier_sideswipe"]["influence"]
    assert influence and {r["test"] for r in influence} <= set(v4["groups"]["barrier_sideswipe"]["tests"])
    shipped_v3_bytes = (folder / "iihs-hierarchical-v3.yaml").read_bytes()
    v4_bytes = (folder / "iihs-hierarchical-v4.yaml").read_bytes()

    again = write_csv(tmp_path / "again.csv", SHIFTED_ROWS[:1])  # SYN180-000 again
    assert run(["update", "--tests", str(again), "--priors-dir", str(folder)]) == 2
    assert "already in the added tests" in capsys.readouterr().err

    second = write_csv(tmp_path / "second.csv", SHIFTED_ROWS[5:20])
    assert run(["update", "--tests", str(second), "--priors-dir", str(folder), "--created", CREATED,
                "--chains", "1", "--warmup", "40", "--draws", "40", "--allow-unreliable",
                "--discrepancy-draws", "0"]) == 0
    capsys.readouterr()
    assert database.read_bytes().startswith(first_bytes)  # append-only: old bytes are a prefix
    assert len(database.read_bytes()) > len(first_bytes)
    assert (folder / "iihs-hierarchical-v3.yaml").read_bytes() == shipped_v3_bytes  # never overwritten
    assert (folder / "iihs-hierarchical-v4.yaml").read_bytes() == v4_bytes
    v5 = P.load_priors(priors_dir=folder)
    assert v5["prior_version"] == 5 and v5["previous_version"] == 4 and len(v5["added_tests"]) == 20
    assert v5["discrepancy"]["groups"] == disc["groups"] and "Carried over unchanged" in v5["discrepancy"]["note"]
    assert run(["diff", "4", "5", "--priors-dir", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "barrier_sideswipe: n 30 -> 45; added: SYN180-005" in out and "database_sha256:" in out


@pytest.fixture(scope="module")
def shifted(tmp_path_factory):
    """Updates with the first 5, 20 and all 80 of SHIFTED_ROWS, each from v3 in its own priors folder."""
    out = {}
    for n in (5, 20, 80):
        tmp = tmp_path_factory.mktemp(f"shift{n}")
        folder = fresh_priors_dir(tmp)
        new = write_csv(tmp / "new.csv", SHIFTED_ROWS[:n])
        out[n] = U.update(new, priors_dir=folder, settings=QUICK, created=CREATED, allow_unreliable=True,
                          discrepancy_draws=0)
    return out


@pytest.mark.slow
def test_prior_moves_toward_truth_monotonically(shifted):
    v3 = P.load_priors(version=3)["groups"]["barrier_sideswipe"]["mu_frac"]["mean"]
    means = {n: r["document"]["groups"]["barrier_sideswipe"]["mu_frac"]["mean"] for n, r in shifted.items()}
    distance = [abs(v3 - TRUE_MU)] + [abs(means[n] - TRUE_MU) for n in (5, 20, 80)]
    print("mu_frac predictive mean: v3", v3, means, "distance to truth", distance)
    assert all(a > b for a, b in zip(distance, distance[1:])), distance
    # 80 of 105 sideswipe tests come from the shifted population: most of the way there
    assert distance[-1] < 0.5 * distance[0], distance
    # the 90 % interval of a new test's mu/mu0 now covers the truth's bulk
    lo, hi = U.summary(shifted[80]["document"]["groups"]["barrier_sideswipe"]["mu_frac"])[2:]
    assert lo < TRUE_MU < hi
    # the non-sideswipe group got no new test; its mu/mu0 stays near 1 (pooling moves it little)
    ns = shifted[80]["document"]["groups"]["barrier_non_sideswipe"]["mu_frac"]["mean"]
    assert ns > 0.95


@pytest.mark.slow
def test_reconstruction_moves_exactly_as_the_prior(shifted):
    """CF11002 pinned to v3 and to the updated v4: the posterior under v4 is the v3 posterior
    reweighted by p_v4(θ) / p_v3(θ) (same likelihood); checked within Monte Carlo error.

    The evidence sigmas are inflated x5 (weak evidence), so that the prior's move of mu/mu0
    (0.87 -> about 0.74) shows in the posterior well beyond Monte Carlo error."""
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    from bayes_sideswipe import inference
    from bayes_sideswipe.case import load_case

    base = load_case(P.REPO_PRIORS_DIR.parent / "cases" / "cf11002.yaml")
    sampler = dataclasses.replace(base.sampler, chains=2, warmup=300, draws=700, seed=3)
    base = dataclasses.replace(base, evidence=tuple(dataclasses.replace(item, sigma=5 * item.sigma)
                                                    for item in base.evidence))
    folder = shifted[80]["path"].parent
    runs = {}
    for version in (3, 4):
        collision = dataclasses.replace(base.collision, priors_file=str(P.version_path(version, folder)),
                                        priors_version=version)
        case = dataclasses.replace(base, sampler=sampler, collision=collision)
        priors = P.load_priors(case.collision.priors_file, case.collision.priors_version)  # as reconstruct() does
        components = inference.prior_components(priors, case.collision)
        assert components[0].mu_frac == (priors["groups"]["barrier_sideswipe"]["mu_frac"]["a"],
                                         priors["groups"]["barrier_sideswipe"]["mu_frac"]["b"])
        mcmc = inference.run_nuts(case, components, progress=False)
        samples = {k: np.asarray(v) for k, v in mcmc.get_samples().items()}
        runs[version] = (case, components, samples)
    (case, comp2, s2), (_, comp3, s3) = runs[3], runs[4]  # old prior: comp2, s2; updated: comp3, s3
    log_ratio = np.asarray(logsumexp(inference.component_log_densities(comp3, jnp.asarray(s2["e"]),
                                                                       jnp.asarray(s2["mu_frac"]),
                                                                       jnp.asarray(s2["gamma"])), axis=-1)
                           - logsumexp(inference.component_log_densities(comp2, jnp.asarray(s2["e"]),
                                                                         jnp.asarray(s2["mu_frac"]),
                                                                         jnp.asarray(s2["gamma"])), axis=-1))
    w = np.exp(log_ratio - log_ratio.max())
    w /= w.sum()
    n = len(w)
    ess_w = 1.0 / np.sum(w**2)
    assert ess_w > 0.1 * n, ess_w  # the reweighting is informative
    speed = inference.unknown_sites(case, comp2)[0]
    for site in ("mu_frac", speed):
        direct = s3[site].mean()
        reweighted = np.sum(w * s2[site])
        # MC error: i.i.d. approximation inflated x3 for autocorrelation, both estimates
        se = 3 * np.hypot(s3[site].std() / np.sqrt(n), s2[site].std() / np.sqrt(ess_w))
        moved = abs(direct - s2[site].mean())
        print(site, "v3", s2[site].mean(), "v4", direct, "v3 reweighted", reweighted, "se", se)
        assert abs(direct - reweighted) < 3 * se, (site, direct, reweighted, se)
        if site == "mu_frac":
            assert moved > 3 * se and direct < s2[site].mean()  # the prior moved mu/mu0 down, the posterior too


# --------------------------------------------------------------------------
# how added rows enter the model (no sampling)


def _records(tmp_path, rows, columns=COLUMNS):
    from bayes_sideswipe.records import read_test_records

    return read_test_records(write_csv(tmp_path / "rows.csv", rows, columns))


FITTED_ROWS = [
    # a barrier test known only by its fitted values (the schema still wants a measurement set)
    {"test_id": "FIT-1", "vehicle_label": "a", "configuration": "barrier", "group": "non_sideswipe", "v0": "17.9",
     "e": "0.1", "mu_frac": "0.97", "dv_reported": "16", "omega": "3"},
    {"test_id": "VV-1", "vehicle_label": "a", "configuration": "vehicle", "group": "sideswipe", "v0": "15",
     "e": "0.05", "mu_frac": "0.88", "dv_reported": "9", "omega": "1"},
    {"test_id": "VV-1", "vehicle_label": "b", "configuration": "vehicle", "group": "sideswipe", "v0": "14",
     "e": "0.05", "mu_frac": "0.88", "dv_reported": "8", "omega": "1.5"},
]


def test_rows_enter_by_measurements_or_fitted_values(tmp_path):
    records = _records(tmp_path, synthetic_rows(2, 3) + FITTED_ROWS)
    measured, fitted = H.split_added_tests(records, "rows.csv")
    assert list(measured["test_id"]) == ["SYN3-000", "SYN3-001"]
    assert list(fitted["test_id"]) == ["FIT-1", "VV-1"]  # one value per vehicle-to-vehicle test
    assert list(fitted["fit_group"]) == [H.FIT_GROUPS.index("non_sideswipe"), H.FIT_GROUPS.index("vehicle_sideswipe")]
    rows, fitted_all, excluded, n_groups = H.prepare_tests(added=records)
    assert n_groups == 4 and len(rows) == 43 and excluded == []
    assert len(fitted_all) == 9 + 2  # the 9 Part 2 tests join through their printed e, mu/mu0
    data = H.model_data(rows, fitted_all, n_groups=4)
    assert data["fit_obs"].shape == (11, 2) and data["n_groups"] == 4


def test_model_log_density_with_fitted_rows_is_finite(tmp_path):
    """At a draw from the prior, the draw and the log density each jitted (one compile each; traced eagerly,
    the draw dispatched the model op by op); initialize_model would compile the whole model twice, about 1 min."""
    import jax
    import numpyro
    from numpyro import handlers
    from numpyro.infer.util import log_density

    numpyro.enable_x64()
    rows, fitted, _, n_groups = H.prepare_tests(added=_records(tmp_path, synthetic_rows(2, 3) + FITTED_ROWS))
    data = H.model_data(rows, fitted, n_groups=n_groups)
    for kwargs, shapes in (({}, {"e_zf": (11,), "e_zg": (4,)}), ({"e_population": "beta"}, {"e_fitted": (11,)})):
        def draw(key, kw=kwargs):
            trace = handlers.trace(handlers.seed(H.model, key)).get_trace(data, **kw)
            return {k: v["value"] for k, v in trace.items() if v["type"] == "sample" and not v["is_observed"]}

        params = jax.jit(draw)(jax.random.PRNGKey(0))
        assert {k: params[k].shape for k in shapes} == shapes
        lp = jax.jit(lambda p, kw=kwargs: log_density(H.model, (data,), kw, p)[0])(params)
        assert np.isfinite(float(lp))


def test_vehicle_rows_must_agree_and_rows_must_be_usable(tmp_path):
    bad = [FITTED_ROWS[1], {**FITTED_ROWS[2], "mu_frac": "0.8"},
           {"test_id": "B-1", "vehicle_label": "a", "configuration": "barrier", "group": "sideswipe", "v0": "17",
            "dv_reported": "16", "omega": "3"}]
    with pytest.raises(RecordError) as error:
        H.split_added_tests(_records(tmp_path, bad), "rows.csv")
    text = str(error.value)
    assert "rows.csv, data row 2 (test_id 'VV-1'), column 'mu_frac': 0.8 differs from vehicle 'a'" in text
    assert "rows.csv, data row 3 (test_id 'B-1'), column 'd': missing d, phi, gamma" in text


# --------------------------------------------------------------------------
# issue 15: hand-written tests, crash safety, one update at a time, provenance in show
