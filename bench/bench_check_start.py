"""How much of a check base fit's warm-up a curvature-informed start saves (a measurement, not yet in check).

    python bench/bench_check_start.py [--seed 100] [--nuisance model]

One chain of the base fit on a 40-test synthetic database, twice: numpyro's own
start (uniform chain start, unit inverse mass), then a start at the mode (one
L-BFGS run on the potential) with the initial inverse mass from each test's
6 x 6 Hessian block. The tests interact only through the population sites, so
all blocks come from one Hessian-vector product per per-test site (that site
probed in every test at once). Prints the setup time and the leapfrog steps of
warm-up and sampling, and the smallest bulk ESS.
"""

import argparse
import functools
import time

import numpy as np
from bench_check import warmup_then_sample  # bench/ is on the path when run as a script


def run(mcmc, data, key, init=None):
    """(warm-up steps, sampling steps, min bulk ESS) of one chain."""
    from numpyro.diagnostics import effective_sample_size

    _, _, warm, sample = warmup_then_sample(mcmc, data, key, init)
    ess = min(float(np.min(effective_sample_size(np.asarray(v)))) for v in mcmc.get_samples(group_by_chain=True).values())
    return int(warm.sum()), int(sample.sum()), ess


def block_hessian_start(mcmc, data, n):
    """Mode (unconstrained sites) and the inverse mass: the diagonal of each test's inverted Hessian block."""
    import jax
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree
    from numpyro.infer.util import potential_energy

    from bayes_sideswipe import inference

    unravel = inference._laplace_functions(mcmc, data)[1]
    z = unravel(jnp.asarray(inference.laplace_mode(mcmc, data, seed=0, starts=1).x))  # one start, not eight
    grad = jax.grad(lambda zz: potential_energy(mcmc.sampler.model, (data,), {}, zz))
    hvp = jax.jit(lambda zz, v: jax.jvp(grad, (zz,), (v,))[1])
    sites = [k for k, v in z.items() if np.shape(v) == (n,)]
    cols = {k: hvp(z, {kk: (jnp.ones(n) if kk == k else jnp.zeros_like(vv)) for kk, vv in z.items()}) for k in sites}
    H = np.stack([np.stack([np.asarray(cols[b][a]) for b in sites], -1) for a in sites], -2)  # (n, sites, sites)
    w, V = np.linalg.eigh(0.5 * (H + np.swapaxes(H, 1, 2)))
    w = np.maximum(w, 1.0 / (2 * inference.INIT_RADIUS) ** 2)  # a flat direction: the starts' span, as laplace_start
    cov = np.einsum("nij,nj,nkj->nik", V, 1.0 / w, V)
    var = {k: jnp.ones_like(v) for k, v in z.items()}  # the population sites keep numpyro's unit start
    var.update({k: jnp.asarray(cov[:, a, a]) for a, k in enumerate(sites)})
    return z, ravel_pytree(var)[0]  # sorted site order, as numpyro ravels the sites of one block


def main():
    import jax

    jax.config.update("jax_enable_x64", True)
    from numpyro.infer import MCMC, NUTS

    from bayes_sideswipe import check as C
    from bayes_sideswipe import synthetic
    from bayes_sideswipe.inference import enable_compilation_cache

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--nuisance", choices=synthetic.NUISANCES, default="model")
    args = ap.parse_args()
    enable_compilation_cache()
    records, truth = synthetic.generate(40, seed=args.seed, nuisance=args.nuisance)
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"])
    data, _ = C.prepare(records, settings)
    model = functools.partial(C.model, effects=(), population=settings.population, mixture=False)

    def sampler():
        return MCMC(NUTS(model, target_accept_prob=settings.target_accept), num_warmup=settings.warmup,
                    num_samples=settings.draws, num_chains=1, progress_bar=False, jit_model_args=True)

    key = jax.random.PRNGKey(0)
    warm, sample, ess = run(sampler(), data, key)
    print(f"numpyro's start:        warm-up {warm:7d} steps, sampling {sample:6d}, min bulk ESS {ess:.0f}")
    mcmc = sampler()
    t0 = time.perf_counter()
    z, inv_mass = block_hessian_start(mcmc, data, data["obs"].shape[0])
    setup = time.perf_counter() - t0
    mcmc.sampler._inverse_mass_matrix = {tuple(sorted(z)): inv_mass}  # read at the run's init, as run_nuts does
    warm, sample, ess = run(mcmc, data, key, init=z)
    print(f"block-Hessian start:    warm-up {warm:7d} steps, sampling {sample:6d}, min bulk ESS {ess:.0f} "
          f"(setup {setup:.1f} s, compiling included)")


if __name__ == "__main__":
    main()
