"""Where a ``check`` fit spends its time: the Laplace start, the sampler, and the leapfrog steps of sampling.

    python bench/bench_check.py [--effect tire_impulse] [--seed 100] [--nuisance model]

One 40-test synthetic database with a hidden effect (tests/check_databases.py's
seed; the sweep's moderate sizes); the base fit and the confirming fit with the
hidden effect, run as ``check`` runs them (``check.run_nuts``: Laplace start,
for the confirming fit a pilot warm-up, then 4 chains x (500 + 750)). Prints,
per fit: wall time of the start and of the rest (compiling included, persistent
cache as it is), the leapfrog steps per chain of sampling (machine-independent:
each costs about the same), the smallest bulk ESS and the largest R-hat.
"""

import argparse
import time

import numpy as np


def one_fit(data, effects, settings):
    """(start s, rest s, sampling steps per chain, min bulk ESS, max R-hat) of one check fit."""
    from numpyro.diagnostics import effective_sample_size, split_gelman_rubin

    from bayes_sideswipe import check as C
    from bayes_sideswipe import inference

    inference.enable_compilation_cache()
    n = data["obs"].shape[0]
    mcmc = C._sampler(effects, settings, n, False)
    mcmc.progress_bar = False
    t0 = time.perf_counter()
    inference.laplace_start_items(mcmc, data, settings.seed, n, C._dense_blocks(effects))  # timed alone (run_nuts repeats it)
    t1 = time.perf_counter()
    C.run_nuts(mcmc, data, effects, settings, extra_fields=("num_steps",))
    t2 = time.perf_counter()
    steps = np.asarray(mcmc.get_extra_fields(group_by_chain=True)["num_steps"]).sum(1)
    draws = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    ess = min(float(np.min(effective_sample_size(v))) for v in draws.values())
    rhat = max(float(np.max(split_gelman_rubin(v))) for v in draws.values())
    return t1 - t0, t2 - t1 - (t1 - t0), steps, ess, rhat


def main():
    import jax

    jax.config.update("jax_enable_x64", True)
    from bayes_sideswipe import check as C
    from bayes_sideswipe import effects as E
    from bayes_sideswipe import synthetic
    from bayes_sideswipe.sweep import BUILT_IN, MODERATE

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--effect", choices=BUILT_IN, default="tire_impulse")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--nuisance", choices=synthetic.NUISANCES, default="model")
    args = ap.parse_args()
    (effect,) = E.load_effects([args.effect])
    records, truth = synthetic.generate(40, effects=(effect,), effect_params=(MODERATE[args.effect],), seed=args.seed,
                                        nuisance=args.nuisance)
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"])
    data, _ = C.prepare(records, settings)
    print(f"{args.effect}, seed {args.seed}, nuisance {args.nuisance}; {settings.chains} chains x "
          f"({settings.warmup} warm-up + {settings.draws} draws)")
    for label, effects in (("base", ()), (f"base + {args.effect}", (effect,))):
        t_start, t_rest, steps, ess, rhat = one_fit(data, effects, settings)
        print(f"{label:28s} start {t_start:5.1f} s, pilot + warm-up + sampling {t_rest:6.1f} s; sampling leapfrog "
              f"steps per chain {steps.tolist()}; min bulk ESS {ess:.0f}, max R-hat {rhat:.3f}")


if __name__ == "__main__":
    main()
