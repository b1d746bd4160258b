"""Where a ``check`` fit spends its time: warm-up against sampling, in leapfrog steps and seconds.

    python bench/bench_check.py [--effect tire_impulse] [--seed 100] [--nuisance model]

One 40-test synthetic database with a hidden effect (tests/check_databases.py's
seed; the sweep's moderate sizes); the base fit and the confirming fit with the hidden effect, with
``check.Settings``' sampler (4 chains, 500 + 750) run as warm-up then sampling.
Prints, per fit: wall time of each phase (compiling included, persistent cache as
it is) and the leapfrog steps of each phase, per chain. The leapfrog steps are
the machine-independent measure: each costs about the same in both phases.
"""

import argparse
import time

import numpy as np


def warmup_then_sample(mcmc, data, key, init=None):
    """(warm-up s, sampling s, warm-up steps per chain, sampling steps per chain) of ``mcmc`` on ``data``."""
    t0 = time.perf_counter()
    mcmc.warmup(key, data, init_params=init, extra_fields=("num_steps",), collect_warmup=True)
    warm = np.asarray(mcmc.get_extra_fields(group_by_chain=True)["num_steps"]).sum(1)
    t1 = time.perf_counter()
    mcmc.run(mcmc.post_warmup_state.rng_key, data, extra_fields=("num_steps",))
    sample = np.asarray(mcmc.get_extra_fields(group_by_chain=True)["num_steps"]).sum(1)
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, warm, sample


def phases(data, effects, settings):
    """:func:`warmup_then_sample` of one check fit, with check's own sampler."""
    import jax

    from bayes_sideswipe import check as C
    from bayes_sideswipe.inference import enable_compilation_cache

    enable_compilation_cache()
    mcmc = C._sampler(effects, settings, data["obs"].shape[0], False)
    mcmc.progress_bar = False
    return warmup_then_sample(mcmc, data, jax.random.PRNGKey(settings.seed))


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
        tw, ts, warm, sample = phases(data, effects, settings)
        share = warm.sum() / (warm.sum() + sample.sum())
        print(f"{label:28s} warm-up {tw:6.1f} s, sampling {ts:6.1f} s; leapfrog steps per chain: warm-up "
              f"{warm.tolist()}, sampling {sample.tolist()} ({100 * share:.0f} % in warm-up)")


if __name__ == "__main__":
    main()
