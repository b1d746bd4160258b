"""The sweep's scoring: the joint 90 % region of an effect's size (``sweep.region_covers``; issue 11)."""

import numpy as np
import pytest

from bayes_sideswipe import sweep


def test_the_region_covers_a_calibrated_posterior_in_90_percent_and_the_marginal_box_less():
    """Posteriors N(truth + L eps, L L') (calibrated by construction), correlated components: the joint region
    covers in about 90 % of replications; both marginal 90 % intervals together in fewer (the box's coverage
    for a correlation of 0.6 is about 0.83)."""
    rng = np.random.default_rng(11)
    L = np.linalg.cholesky(np.array([[0.04**2, 0.6 * 0.04 * 0.05], [0.6 * 0.04 * 0.05, 0.05**2]]))
    truth = {"dx": 0.35, "dy": 0.25}
    t = np.array(list(truth.values()))
    region, box = [], []
    for _ in range(600):
        draws = t + L @ rng.standard_normal(2) + rng.standard_normal((3000, 2)) @ L.T
        samples = {"marker_offset.dx": draws[:, 0].reshape(3, 1000), "marker_offset.dy": draws[:, 1].reshape(3, 1000)}
        region.append(sweep.region_covers(samples, "marker_offset", truth))
        lo, hi = np.quantile(draws, [0.05, 0.95], axis=0)
        box.append(bool(np.all((lo <= t) & (t <= hi))))
    assert np.mean(region) == pytest.approx(0.90, abs=0.04)  # binomial sd 0.012
    assert np.mean(box) < np.mean(region) - 0.03


def test_one_parameter_region_is_the_interval_about_the_mean():
    rng = np.random.default_rng(3)
    draws = rng.normal(1.0, 0.1, 20000)
    samples = {"tire_impulse.tau": draws}
    half = np.quantile(np.abs(draws - draws.mean()), 0.9)
    assert sweep.region_covers(samples, "tire_impulse", {"tau": draws.mean() + 0.98 * half})
    assert not sweep.region_covers(samples, "tire_impulse", {"tau": draws.mean() - 1.02 * half})


def test_a_jobs_check_options_reach_its_settings():
    """Every check option of a sweep job (``--population``, ``--e-prior``, ``--channels``, ``--discrepancy``) is
    the check's setting, and the row says which were used."""
    from bayes_sideswipe import effects

    by = {c.name: c for c in effects.load_effects(list(sweep.BUILT_IN))}
    (job,) = sweep.jobs(["none"], [1.0], 1, n_tests=4, population="fixed", e_prior="weak", channels="student",
                        discrepancy="group")
    _, _, settings, _ = sweep.job_database(job, by)
    assert (settings.population, settings.e_prior, settings.channels, settings.discrepancy) == \
        ("fixed", "weak", "student", "group")
    assert "discrepancy" in sweep.COLUMNS and sweep.COLUMNS.index("discrepancy") < sweep.COLUMNS.index("flagged")


def test_the_truths_pit_is_uniform_for_calibrated_posteriors_and_piles_at_the_ends_for_narrow_ones():
    """sweep.truth_pit / calibration_lines: posteriors N(truth + s eps, s^2) give uniform PITs (about 10 %
    outside [0.05, 0.95]); the same posteriors with half the width pile the PITs at 0 and 1 (about 41 %
    outside, a KS p-value near 0)."""
    rng = np.random.default_rng(5)
    rows = {"calibrated": [], "narrow": []}
    for i in range(300):
        centre = 0.35 + 0.04 * rng.standard_normal()
        for label, width in (("calibrated", 0.04), ("narrow", 0.02)):
            draws = centre + width * rng.standard_normal(4000)
            pit = sweep.truth_pit({"marker_offset.dx": draws}, "marker_offset", {"dx": 0.35})
            rows[label].append({"effect": label, "size": 1.0, "pit": sweep.format_pit(pit)})
    assert sweep.parse_pit(sweep.format_pit({"dx": 0.25, "dy": 0.5})) == {"dx": 0.25, "dy": 0.5}
    assert sweep.parse_pit("") == {}
    outside = {k: np.mean([not 0.05 <= sweep.parse_pit(r["pit"])["dx"] <= 0.95 for r in v]) for k, v in rows.items()}
    assert outside["calibrated"] == pytest.approx(0.10, abs=0.05)  # binomial sd 0.017
    assert outside["narrow"] == pytest.approx(0.41, abs=0.08)
    lines = sweep.calibration_lines(rows["calibrated"] + rows["narrow"] + [{"effect": "none", "size": 1.0, "pit": ""}])
    assert len(lines) == 2  # the control has no kept size: no line
    ks = {line.split()[0]: float(line.rsplit("KS p ", 1)[1]) for line in lines}
    assert ks["calibrated"] > 0.01 and ks["narrow"] < 1e-6
