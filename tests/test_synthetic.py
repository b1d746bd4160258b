"""The synthetic generator's out-of-model mode (issue 11): nuisance deliberately unlike the fitting model's."""

import numpy as np
import pytest

from bayes_sideswipe import synthetic
from bayes_sideswipe.errors import InputError


@pytest.fixture(scope="module")
def off():
    return synthetic.generate(40, level="full", seed=3, nuisance="off")


def test_off_model_nuisance_differs_from_the_fitting_model(off):
    records, truth = off
    t = truth["tests"]
    ns = t[t.group == "non_sideswipe"]
    # Non-sideswipe mu/mu0 below 1 (the model used to force exactly 1), inside the 97 % rule's range.
    assert len(ns) >= 5 and (ns.mu_frac < 1.0).all() and (ns.mu_frac >= 0.975).all()
    # The recorded d is off the true one by centimetres, not exactly it.
    off_by = records.set_index("test_id").loc[t.test_id, "d"].to_numpy() - t.d.to_numpy()
    assert 0.01 < np.std(off_by) < 0.06
    # Stated sigmas are wrong by a factor the fit is not told, and one test is an outlier.
    assert all(0.8 <= f <= 1.2 for f in truth["sigma_scale"].values())
    assert any(abs(f - 1.0) > 0.02 for f in truth["sigma_scale"].values())
    assert t.outlier.sum() == 1 and truth["nuisance"] == "off"
    # e and mu/mu0 spread flat, not from the priors' Betas: sideswipe mu/mu0 reaches down to 0.6.
    ss = t[t.group == "sideswipe"]
    assert ss.mu_frac.min() < 0.7 and ss.mu_frac.max() <= 0.97


def test_model_mode_keeps_its_assumptions_and_is_reproducible():
    a, ta = synthetic.generate(10, level="video", seed=1)
    b, _ = synthetic.generate(10, level="video", seed=1)
    assert a.equals(b)
    ns = ta["tests"][ta["tests"].group == "non_sideswipe"].mu_frac
    assert len(ns) and ((ns >= 0.97) & (ns <= 1.0)).all()  # the fitting model's near-one latent
    assert ta["nuisance"] == "model" and set(ta["sigma_scale"].values()) == {1.0}
    with pytest.raises(InputError, match="nuisance 'other'"):
        synthetic.generate(5, nuisance="other")


def test_mixed_level_is_the_full_database_seen_by_fewer_instruments(off):
    """Issue 11's independent databases: video and a measured phi on every test, 3 % load cells on most."""
    full, truth = off
    mixed, mixed_truth = synthetic.generate(40, level="mixed", seed=3, nuisance="off")
    # The same tests and noise draws as "full" with the same seed: only the instruments differ.
    assert mixed_truth["tests"].equals(truth["tests"])
    for col in ("vx_post", "vy_post", "omega_post", "phi", "sigma_phi", "mass", "d", "gamma"):
        assert np.array_equal(mixed[col].to_numpy(), full[col].to_numpy()), col
    for c in ("gyro_omega", "accel_dvx"):  # no yaw-rate sensor, no accelerometer
        assert c not in mixed or mixed[c].isna().all(), c
    cells = mixed.impulse_x.notna().to_numpy()
    assert 24 <= cells.sum() <= 38 and not cells.all()  # most, not all (80 % expected)
    # Three times the full level's load-cell sigma, about the same impulse.
    ratio = mixed.sigma_impulse[cells].to_numpy() / full.sigma_impulse[cells].to_numpy()
    assert np.allclose(ratio, 3.0)
    assert mixed_truth["phi_prior_sd"] == 0.0  # phi is measured
