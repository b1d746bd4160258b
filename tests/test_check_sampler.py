"""check's sampler start (issue 12): the Laplace approximation from per-test structure, and the pilot's mass."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from check_databases import MODERATE

from bayes_sideswipe import check as C
from bayes_sideswipe import effects as E
from bayes_sideswipe import inference, synthetic


def test_the_hessian_assembled_from_per_test_probes_is_the_full_hessian():
    """Tests interact only through the population and effect sites, so one probe per per-test site (6) and one
    per shared position (the effect's, the mu/mu0 populations' 3 and, under the default Bernstein e, its 8
    logits) give the whole Hessian; the products by differences of the gradient (inference.gradient_differences)
    agree with forward-over-forward AD."""
    (tire,) = E.load_effects(["tire_impulse"])
    n = C.E_BASIS  # as many tests as the Bernstein logits: a shared site of the per-test shape stays shared
    records, truth = synthetic.generate(n, effects=(tire,), effect_params=(MODERATE["tire_impulse"],), seed=3,
                                        nuisance="off")
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"], chains=1)
    data, _ = C.prepare(records, settings)
    mcmc = C._sampler((tire,), settings, n)
    dim, _, _, potential = inference._laplace_functions(mcmc, data)
    full_hessian = jax.jit(jax.jacfwd(jax.jacfwd(potential)))  # the AD reference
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


@pytest.mark.parametrize("jit_model_args", [True, False], ids=["data as arguments", "data closed over"])
def test_one_compiled_loop_gives_numpyros_draws_for_every_chain_and_phase(jit_model_args):
    """inference.run_sequential_loop (check's chains, and the hierarchical fit's whose sampler closes over its data,
    since issue 12): a pilot warm-up and a run, chain by chain, are numpyro's own loop's (MCMC.warmup with
    collect_warmup, then MCMC.run) bit for bit, thinning and extra fields included, and all of them run one jitted
    loop, traced once. A small model with data, a plate, a constrained site and a deterministic one: the loop is
    the model's business only through numpyro's kernel."""
    import jax
    import numpyro
    import numpyro.distributions as dist
    from numpyro.infer import MCMC, NUTS

    def toy(data):
        with numpyro.plate("tests", 4):
            x = numpyro.sample("x", dist.Normal(0.0, 1.0))
        s = numpyro.sample("s", dist.HalfNormal(1.0))
        numpyro.deterministic("total", x.sum())
        numpyro.sample("obs", dist.Normal(x, s), obs=data["y"])

    data = {"y": jnp.array([0.3, -1.2, 0.8, 2.0])}
    mcmc = MCMC(NUTS(toy, dense_mass=[("x", "s")]), num_warmup=20, num_samples=30, thinning=3, num_chains=2,
                chain_method="sequential", progress_bar=False, jit_model_args=jit_model_args)
    key, pilot_key = jax.random.split(jax.random.PRNGKey(0))

    def draws():
        fields = {k: np.asarray(v) for k, v in mcmc.get_extra_fields(group_by_chain=True).items()}
        return {**{k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}, **fields}

    ours, numpyros = [], []
    for run in (ours, numpyros):
        for warmup in (True, False):
            mcmc.post_warmup_state = None
            if run is ours:
                inference.run_sequential_loop(mcmc, pilot_key if warmup else key, data, warmup=warmup,
                                              extra_fields=("num_steps",), show_progress=False)
            elif warmup:
                mcmc.warmup(pilot_key, data, collect_warmup=True, extra_fields=("num_steps",))
            else:
                mcmc.run(key, data, extra_fields=("num_steps",))
            run.append((draws(), jax.tree.map(np.asarray, mcmc.last_state)))
    (pilot, _), (main, _) = ours
    assert pilot["x"].shape == (2, 20 // 3, 4) and main["total"].shape == (2, 10)
    assert set(pilot) == {"x", "s", "total", "diverging", "num_steps"}
    for (a, a_last), (b, b_last) in zip(ours, numpyros):
        assert set(a) == set(b)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        jax.tree.map(np.testing.assert_array_equal, a_last, b_last)
    assert len(mcmc.sequential_loops) == 1  # one loop (these fields) for both phases and both chains
    ((loop, _),) = mcmc.sequential_loops.values()
    assert loop._cache_size() == 1  # traced once: trip count, start and thinning are arguments


def test_the_compiled_chain_start_is_numpyros_start_traced_once():
    """run_sequential_loop(compiled_start=True), check's chains since session 27 (issue 12): every chain's start is
    numpyro's kernel init (the eager one, MCMC.run's) to rounding, from one traced program for all chains and both
    phases; the sampler's kernel is never initialised eagerly; the same keys give the same draws in a fresh
    sampler (a run's numbers do not depend on the process's history)."""
    import jax
    import numpyro
    import numpyro.distributions as dist
    from numpyro.infer import MCMC, NUTS

    def toy(data):
        with numpyro.plate("tests", 4):
            x = numpyro.sample("x", dist.Normal(0.0, 1.0))
        s = numpyro.sample("s", dist.HalfNormal(1.0))
        numpyro.sample("obs", dist.Normal(x, s), obs=data["y"])

    data = {"y": jnp.array([0.3, -1.2, 0.8, 2.0])}

    def sampler():
        return MCMC(NUTS(toy, dense_mass=[("x", "s")]), num_warmup=20, num_samples=30, num_chains=2,
                    chain_method="sequential", progress_bar=False, jit_model_args=True)

    key, pilot_key = jax.random.split(jax.random.PRNGKey(0))
    runs = []
    for mcmc in (sampler(), sampler()):
        for warmup in (True, False):
            mcmc.post_warmup_state = None
            inference.run_sequential_loop(mcmc, pilot_key if warmup else key, data, warmup=warmup,
                                          show_progress=False, compiled_start=True)
        runs.append({k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()})
        assert mcmc.sampler._init_fn is None  # numpyro's eager init never ran on the sampler's kernel
        (program,) = mcmc.start_programs.values()
        assert program._cache_size() == 1  # one trace: both chains, both phases
    for k in runs[0]:
        np.testing.assert_array_equal(runs[0][k], runs[1][k], err_msg=k)
    for chain_key in jax.random.split(key, 2):  # the keys run_sequential_loop gives its two chains
        eager = sampler().sampler.init(chain_key, 20, None, model_args=(data,), model_kwargs={})
        compiled = inference._compiled_chain_start(mcmc, chain_key, data, None)
        assert jax.tree.structure(compiled) == jax.tree.structure(eager)
        for a, b in zip(jax.tree.leaves(compiled), jax.tree.leaves(eager)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)


def test_checks_sampler_has_no_bar_loop():
    """check's chains run without numpyro's bar in every environment (numpyro drops it where CI or
    PYTEST_XDIST_WORKER is set, so with it the CLI's and the tests' code paths differed)."""
    assert not C._sampler((), C.Settings(chains=1, warmup=10, draws=10), 3).progress_bar
