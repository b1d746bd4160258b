"""Hierarchical fit of the barrier-test priors (bayes_sideswipe.hierarchical)."""

import argparse
import math
import os

import numpy as np
import pytest

from bayes_sideswipe import hierarchical as H
from bayes_sideswipe.database import load_barrier_tests
from bayes_sideswipe.errors import RecordError
from bayes_sideswipe.priors import load_priors

SMALL = H.Settings(chains=2, warmup=150, draws=150, n_predictive=2000)


V3_CREATED = "2026-12-16"  # the date written into the shipped v3 file


@pytest.fixture(scope="module")
def fitted():
    return H.fit(settings=H.V3_SETTINGS)  # v3: 4 chains x (500 + 1000), censored e, robust, Beta NS mu_frac, 41 tests


@pytest.fixture(scope="module")
def fitted_v2():
    return H.fit(settings=H.V2_SETTINGS)  # Beta e population, 4 chains x (1000 + 2000)


def test_three_sigma_rule_flags_cf11006_only():
    df = load_barrier_tests()
    assert H.three_sigma_outliers(df) == ["CF11006"]
    rows, excluded = H.select_tests(df, "3sigma")
    assert excluded == ["CF11006"] and len(rows) == 40 and "CF11006" not in set(rows["test_id"])
    rows, excluded = H.select_tests(df, "none")
    assert excluded == [] and len(rows) == 41
    with pytest.raises(RecordError, match="outlier_rule"):
        H.select_tests(df, "2sigma")


def test_post_velocity_agrees_with_barrier_response():
    from bayes_sideswipe.identify import barrier_response

    row = load_barrier_tests().set_index("test_id").loc["CF11002"]
    args = (row.v0, row.d, row.phi, row.gamma, row.e, row.mu_frac, 1.4)
    vx, vy, om = (float(v) for v in H.post_velocity(*args))
    dv, yaw = (float(v) for v in barrier_response(*args))
    assert math.hypot(vx - row.v0, vy) == pytest.approx(dv, rel=1e-12)
    assert om == pytest.approx(yaw, rel=1e-12)


def test_missing_measurement_is_named():
    df = load_barrier_tests()
    df.loc[3, "omega_post"] = np.nan
    with pytest.raises(RecordError, match="omega_post.*CF10023"):
        H.model_data(df)


@pytest.mark.slow
def test_diagnostics_pass(fitted):
    d = fitted["diagnostics"]
    assert d["max_r_hat"] < 1.01, d
    assert d["divergences"] == 0
    for site, stats in d["population"].items():
        assert max(stats["r_hat"]) < 1.01, site
        assert min(stats["ess"]) > 400, site


@pytest.mark.slow
def test_sideswipe_predictive_covers_paper_ranges(fitted):
    rows = fitted["rows"]
    ss = rows[rows["group"] == "sideswipe"]
    ss = ss[~ss["outlier"].astype(bool)]
    pred = fitted["predictive"]["sideswipe"]
    lo, hi = np.quantile(pred["mu_frac"], [0.025, 0.975])
    # the paper's range 72-96 %: the central 95 % covers nearly all of it and most tests
    assert lo <= 0.74 and hi >= 0.95
    assert np.mean((ss["mu_frac"] >= lo) & (ss["mu_frac"] <= hi)) >= 0.9
    lo, hi = np.quantile(pred["e"], [0.025, 0.975])
    assert lo <= 0.01 and hi >= 0.3  # e within 0-0.3 in the paper
    assert np.mean(pred["e"]) == pytest.approx(0.137, abs=0.03)  # paper: 0.137 without CF11006


@pytest.mark.slow
def test_censored_e_reproduces_the_share_of_tests_at_zero(fitted):
    """A posterior-predictive check of the point mass: P(e = 0) for a new test against the share of
    Appendix 2 Part 1 tests printed at e = 0 (8 of 25 sideswipe, 5 of 16 non-sideswipe)."""
    rows = fitted["rows"]
    for group in H.GROUP_NAMES:
        printed = np.asarray(rows[rows["group"] == group]["e"], dtype=float)
        share, n = np.mean(printed == 0.0), len(printed)
        p0 = np.mean(fitted["predictive"][group]["e"] == 0.0)
        assert abs(p0 - share) < 2 * math.sqrt(share * (1 - share) / n), (group, p0, share)
        assert np.mean(fitted["predictive"][group]["e"]) == pytest.approx(np.mean(printed), abs=0.03), group


@pytest.mark.slow
def test_non_sideswipe_mu_frac_concentrated_near_one(fitted):
    mu = fitted["predictive"]["non_sideswipe"]["mu_frac"]
    assert np.median(mu) >= 0.99
    assert np.mean(mu) >= 0.97
    assert np.mean(mu >= 0.97) >= 0.75
    ss = fitted["predictive"]["sideswipe"]["mu_frac"]
    assert np.mean(mu) - np.mean(ss) > 0.08


@pytest.mark.slow
def test_per_test_estimates_track_paper(fitted):
    table = H.per_test_summary(fitted)
    assert np.corrcoef(table.e_paper, table.e_post)[0, 1] > 0.9
    assert np.corrcoef(table.mu_frac_paper, table.mu_frac_post)[0, 1] > 0.95
    assert table.k_post.between(1.0, 1.9).all()


@pytest.mark.slow
def test_prior_file_round_trip_and_deterministic(fitted, tmp_path):
    a = H.write_prior_file(fitted, tmp_path / "a.yaml", version=3)
    b = H.write_prior_file(fitted, tmp_path / "b.yaml", version=3)
    assert a.read_bytes() == b.read_bytes()
    doc = load_priors(a)
    assert doc["name"] == "iihs-hierarchical-v3" and doc["prior_version"] == 3
    assert "censored" in doc["fit_method"]
    g = doc["groups"]["barrier_sideswipe"]
    assert g["n"] == 25 and "CF11006" in g["tests"]
    assert 0.1 < g["e"]["mean"] < 0.17 and 0.84 < g["mu_frac"]["mean"] < 0.9
    assert doc["groups"]["barrier_non_sideswipe"]["mu_frac"]["mean"] > 0.97
    assert "hierarchical" in doc["fit_method"]
    text = a.read_text()
    assert "max R-hat" in text and doc["database_sha256"] in text
    assert list(tmp_path.iterdir()) == [a, b] or sorted(tmp_path.iterdir()) == sorted([a, b])  # no temp files left


@pytest.fixture(scope="module")
def small_fit():
    return H.fit(settings=SMALL)  # the default model (near-one non-sideswipe mu_frac), short chains


def test_near_one_transform_is_the_beta_1_b_quantile():
    """mu_frac = 1 - 0.03 F^-1(v; Beta(1, b)): the inverse CDF the non-centred latent goes through."""
    from scipy import stats

    v = np.linspace(0.001, 0.999, 41)
    for b in (0.3, 1.0, 2.0, 12.0):
        expected = 1.0 - (1.0 - H.MU_NS_LOW) * stats.beta(1.0, b).ppf(v)
        np.testing.assert_allclose(np.asarray(H._near_one(v, b)), expected, rtol=0, atol=1e-12)
        mean, conc = H._near_one_moments(b)
        draws = 1.0 - (1.0 - H.MU_NS_LOW) * stats.beta(1.0, b).rvs(200000, random_state=1)
        assert mean == pytest.approx(draws.mean(), abs=2e-4)
        assert mean * (1 - mean) / (conc + 1) == pytest.approx(draws.var(), rel=0.03)


@pytest.mark.slow
def test_default_model_keeps_non_sideswipe_mu_frac_near_one(small_fit):
    """From v4 every non-sideswipe test, and the group's predictive, lies in [0.97, 1]; sideswipe is untouched."""
    groups = np.asarray(small_fit["groups"])
    mu = small_fit["samples"]["mu_frac"]
    assert mu[..., groups == "non_sideswipe"].min() >= H.MU_NS_LOW and mu.max() <= 1.0
    assert mu[..., groups == "sideswipe"].min() < 0.9  # the sideswipe Beta still spans the paper's 0.77-0.95
    ns = small_fit["predictive"]["non_sideswipe"]["mu_frac"]
    assert ns.min() >= H.MU_NS_LOW and 0.98 < ns.mean() < 1.0
    assert "mu_ns_b" in small_fit["diagnostics"]["population"]
    rows = H.influence(small_fit)["barrier_non_sideswipe"]
    assert rows and all(np.isfinite([r["mu_frac_mean_shift"], r["pareto_k"]]).all() for r in rows)


@pytest.mark.slow
def test_fit_is_bit_for_bit_reproducible(small_fit):
    one, two = small_fit, H.fit(settings=SMALL)
    assert H.draws_digest(one) == H.draws_digest(two)
    for group in H.GROUP_NAMES:
        for q in ("e", "mu_frac"):
            np.testing.assert_array_equal(one["predictive"][group][q], two["predictive"][group][q])
    other = H.fit(settings=H.Settings(**{**SMALL.__dict__, "seed": 1}))
    assert H.draws_digest(other) != H.draws_digest(one)


def test_cli_refuses_existing_output(tmp_path, capsys):
    out = tmp_path / "p.yaml"
    out.write_text("keep\n")
    parser = H.add_cli_arguments(argparse.ArgumentParser())
    assert H.run_cli(parser.parse_args(["fit", "--output", str(out)])) == 2
    assert out.read_text() == "keep\n"
    assert "exists" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_fit_writes_a_valid_file(tmp_path, small_fit, monkeypatch):
    """``priors fit`` fits what its flags say and writes a loadable file.

    Run with SMALL's sampler settings, the CLI's fit must be small_fit's, draw for draw; that also reuses its
    compilations (a fit with other data or model compiled for about 90 s in CI; issue 12). The outlier and
    robustness flags are checked where they act: the Settings the CLI builds and the tests the 3 sigma rule keeps.
    """
    fits, fit = [], H.fit

    def recording_fit(settings=H.Settings()):
        fits.append(fit(settings=settings))
        return fits[-1]

    monkeypatch.setattr(H, "fit", recording_fit)
    out = tmp_path / "p.yaml"
    parser = H.add_cli_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["fit", "--output", str(out), "--chains", "2", "--warmup", "150", "--draws", "150"])
    assert H.run_cli(args) == 0
    assert H.draws_digest(fits[0]) == H.draws_digest(small_fit)
    doc = load_priors(out)
    assert doc["excluded_tests"] == [] and doc["groups"]["barrier_sideswipe"]["n"] == 25

    class Stop(Exception):
        pass

    def settings_only(settings=H.Settings()):
        fits.append(settings)
        raise Stop

    monkeypatch.setattr(H, "fit", settings_only)
    args = parser.parse_args(["fit", "--output", str(tmp_path / "q.yaml"), "--outlier-rule", "3sigma", "--no-robust"])
    with pytest.raises(Stop):
        H.run_cli(args)
    assert fits[-1].outlier_rule == "3sigma" and fits[-1].robust is False
    rows, _, excluded, _ = H.prepare_tests(outlier_rule="3sigma")
    assert excluded == ["CF11006"] and int((rows["group"] == "sideswipe").sum()) == 24


def _assert_shipped(result, tmp_path, version, **kwargs):
    from bayes_sideswipe.priors import REPO_PRIORS_DIR, package_priors_dir

    name = f"iihs-hierarchical-v{version}.yaml"
    fresh = H.write_prior_file(result, tmp_path / name, version=version, **kwargs).read_bytes()
    package = package_priors_dir() / name
    assert package.read_bytes() == fresh
    repo = REPO_PRIORS_DIR / name
    if repo.parent.joinpath("..", "pyproject.toml").exists():
        assert repo.read_bytes() == fresh
    doc = load_priors(package)
    assert doc["groups"]["barrier_sideswipe"]["n"] == 25
    return doc


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("BAYES_SIDESWIPE_REGEN_V2") != "1", reason=(
    "v2's fit (4 x (1000 + 2000), Beta e) takes about 8 min on 2 cores; set BAYES_SIDESWIPE_REGEN_V2=1 to "
    "regenerate it (last run 2026-12-16: identical bytes, 469 s)"))
def test_shipped_v2_file_is_this_fit(fitted_v2, tmp_path):
    """priors/iihs-hierarchical-v2.yaml (and its package copy) is exactly the v2 fit, regenerated."""
    d = fitted_v2["diagnostics"]
    assert d["max_r_hat"] < 1.01 and d["divergences"] == 0 and d["min_ess"] > 400, d
    doc = _assert_shipped(fitted_v2, tmp_path, 2)
    assert "censored" not in doc["fit_method"]


@pytest.mark.slow
def test_shipped_v3_file_is_this_fit(fitted, tmp_path):
    """priors/iihs-hierarchical-v3.yaml (and its package copy) is exactly the default fit, regenerated."""
    doc = _assert_shipped(fitted, tmp_path, 3, created=V3_CREATED)
    assert "censored" in doc["fit_method"]


@pytest.mark.xfail(strict=True, reason=(
    "issue 4 asks the barrier-sideswipe Gamma prior's central 95 % to cover the paper's test values 70.7-77.6 deg; "
    "Gamma is not latent in the hierarchical model, its prior is Normal(74.40, 1.62 deg) of the printed values, "
    "and its central 95 % [71.24, 77.57] covers 22 of the 25 tests (CF11006 included): the two at 70.7 deg and "
    "the one at 77.6 deg lie outside (2.3 and 2.0 sd from the mean). 22 of 25 is what a calibrated 95 % "
    "interval gives (binomial P(<= 22) = 0.13); covering all would need a wider prior than the data support."))
def test_gamma_prior_covers_every_sideswipe_test():
    doc = load_priors(version=3)
    gamma = doc["groups"]["barrier_sideswipe"]["gamma"]
    lo, hi = (gamma["mean_deg"] + s * 1.959964 * gamma["sd_deg"] for s in (-1, 1))
    rows = load_barrier_tests()
    printed = np.degrees(np.asarray(rows[rows["group"] == "sideswipe"]["gamma"], dtype=float))
    assert np.all((printed >= lo - 1e-9) & (printed <= hi + 1e-9)), (lo, hi, np.sort(printed))
