"""What the model-criticism tests share (tests/test_check_*.py; fixtures in conftest.py).

Synthetic databases of 40 barrier tests whose truth includes an effect the
check is not told about (bayes_sideswipe.synthetic). Fixed seed 100: the
first seed of bench/hidden_effect_sweep.py, which prints power and coverage
over many seeds.
"""

from pathlib import Path

import numpy as np

USER_EFFECT = str(Path(__file__).resolve().parents[1] / "examples" / "effects" / "gyro_bias.py")
SEED = 100
MODERATE = {"tire_impulse": {"tau": 1.0}, "contact_moment": {"lam": 0.1}, "marker_offset": {"dx": 0.35, "dy": 0.25}}


def prior_draws(data, sites, n_draws=60):
    """The check model's ``sites`` under its prior (learned populations), as (2 chains, draws, ...) samples:
    draws that stand in for a posterior where a test needs no sampling."""
    import jax
    from numpyro.infer import Predictive

    from bayes_sideswipe import check as C

    draws = Predictive(C.model, num_samples=n_draws, return_sites=sites)(jax.random.PRNGKey(0), data, (), "learned")
    return {k: np.asarray(draws[k]).reshape((2, n_draws // 2) + np.shape(draws[k])[1:]) for k in sites}
