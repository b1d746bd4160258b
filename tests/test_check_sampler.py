"""check's sampler start (issue 12): the Laplace approximation from per-test structure, and the pilot's mass."""

import jax.numpy as jnp
import numpy as np
from check_databases import MODERATE

from bayes_sideswipe import check as C
from bayes_sideswipe import effects as E
from bayes_sideswipe import inference, synthetic


def test_the_hessian_assembled_from_per_test_probes_is_the_full_hessian():
    """Tests interact only through the population and effect sites, so one probe per per-test site (6) and one
    per shared position (the effect's, the mu/mu0 populations' 3 and, under the default Bernstein e, its 8
    logits) give the whole Hessian."""
    (tire,) = E.load_effects(["tire_impulse"])
    n = C.E_BASIS  # as many tests as the Bernstein logits: a shared site of the per-test shape stays shared
    records, truth = synthetic.generate(n, effects=(tire,), effect_params=(MODERATE["tire_impulse"],), seed=3,
                                        nuisance="off")
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"], chains=1)
    data, _ = C.prepare(records, settings)
    mcmc = C._sampler((tire,), settings, n)
    dim, _, _, full_hessian, _ = inference._laplace_functions(mcmc, data)
    x = np.random.default_rng(0).uniform(-1.5, 1.5, dim)  # anywhere, not only at the mode
    hess, index = inference.item_hessian(mcmc, data, x, n)
    full = np.asarray(full_hessian(jnp.asarray(x), data))
    assert sorted(index) == sorted(["d_z", "e", "e_basis_logit", "k", "mu_frac", "mu_ns_log_b", "mu_ns_u", "phi_z",
                                    "pop_log_conc", "pop_logit_mean", "tire_impulse.tau"])
    assert np.any(full[np.ix_(index["e"], index["tire_impulse.tau"])] != 0)  # the coupling is there to assemble
    np.testing.assert_allclose(hess, full, rtol=1e-8, atol=1e-8 * np.abs(full).max())


def test_the_pilot_mass_tends_to_the_draws_covariance_and_keeps_the_blocks():
    rng = np.random.default_rng(1)
    a = np.array([[1.0, 0.6], [0.6, 2.0]])
    draws = rng.multivariate_normal([0.0, 0.0], a, size=(4, 20000))  # (chains, draws, 2)
    z = {"x": draws[..., 0], "y": draws[..., 1], "w": 3.0 * rng.standard_normal((4, 20000, 3))}
    laplace = {("x", "y"): jnp.eye(2), ("w",): jnp.ones(3)}
    mass = C._pilot_mass(z, laplace)
    assert set(mass) == set(laplace)
    np.testing.assert_allclose(mass[("x", "y")], a, rtol=0.05)
    np.testing.assert_allclose(mass[("w",)], 9.0 * np.ones(3), rtol=0.05)
    few = C._pilot_mass({k: v[:, :50] for k, v in z.items()}, laplace)  # 100 kept draws: half way to the Laplace mass
    np.testing.assert_allclose(few[("w",)], 0.5 * (np.asarray(z["w"][:, 25:50]).reshape(-1, 3).var(0, ddof=1) + 1.0))
