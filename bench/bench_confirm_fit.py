"""One sweep database's confirming (or base) fit alone, with its diagnostics by site (issue 11: why a fit fails
the gate, or why its size misses).

    python bench/bench_confirm_fit.py --seed 2 --thinning 3
    python bench/bench_confirm_fit.py --effect marker_offset --base --level mixed --nuisance model \
        --e-prior learned --seed 0
    python bench/bench_confirm_fit.py --effect examples/effects/video_scale.py --level mixed --seed 4 \
        --drop-outlier          # or --true-d, --population fixed

The database and settings are the sweep's (``sweep.job_database`` of the job
``sweep --sizes 1`` runs for that seed, effect, level, nuisance and priors); the fit is
``check.fit`` with the hidden effect (``--base``: without it, the base model's fit),
``check.CONFIRM_THINNING`` set to ``--thinning``. ``--drop-outlier`` removes the off-model
database's outlier test, ``--true-d`` gives the check each test's true d instead of the
recorded one. Prints the time, the gate's problems, the size (and its truth) and every
site's max R-hat and min bulk ESS.
"""

import argparse
import time

from bayes_sideswipe import check as C
from bayes_sideswipe import effects as E
from bayes_sideswipe import sweep, synthetic


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--effect", default="contact_moment", help=f"one of {sweep.BUILT_IN} or an effect file")
    p.add_argument("--seed", type=int, default=2)
    p.add_argument("--thinning", type=int, default=C.CONFIRM_THINNING)
    p.add_argument("--base", action="store_true", help="fit the base model (the effect hidden, not fitted)")
    p.add_argument("--level", default="full", choices=synthetic.LEVELS)
    p.add_argument("--nuisance", default="off", choices=synthetic.NUISANCES)
    p.add_argument("--e-prior", default=C.Settings.e_prior, choices=C.E_PRIORS)
    p.add_argument("--population", default="learned", choices=C.POPULATIONS)
    p.add_argument("--channels", default="normal", choices=C.CHANNELS)
    p.add_argument("--drop-outlier", action="store_true")
    p.add_argument("--true-d", action="store_true")
    a = p.parse_args()
    C.CONFIRM_THINNING = a.thinning
    effect = E.load_effects([a.effect])[0]
    job = sweep.Job(effect.name, 1.0, a.seed, user="", nuisance=a.nuisance, level=a.level, e_prior=a.e_prior,
                    population=a.population, channels=a.channels)
    records, truth_params, settings, truth = sweep.job_database(job, {effect.name: effect})
    tests = truth["tests"]
    if a.true_d:
        records = records.assign(d=tests["d"].to_numpy())
    if a.drop_outlier:
        records = records[~tests["outlier"].to_numpy()].reset_index(drop=True)
    data, _ = C.prepare(records, settings)
    fitted = () if a.base else (effect,)
    t = time.perf_counter()
    fit = C.fit(data, fitted, settings)
    what = "base fit" if a.base else f"thinning {a.thinning}"
    print(f"{effect.name} seed {a.seed} {a.level}/{a.nuisance}/e {a.e_prior}/mu {a.population}/{a.channels} {what}"
          f"{', outlier dropped' if a.drop_outlier else ''}{', true d' if a.true_d else ''}: "
          f"{time.perf_counter() - t:.1f} s (compile included)")
    print("gate:", C.diagnostics_problems(fit) or "passes")
    for name, v in fit.effect_summary.items():
        print(f"{name} = {v['median']:.4g}  90 %: {v['eti90'][0]:.4g} to {v['eti90'][1]:.4g}  "
              f"(truth {truth_params[name.split('.')[1]]:.4g})")
    print("max R-hat:", {k: round(v, 4) for k, v in fit.diagnostics["max_r_hat"].items()})
    print("min bulk ESS:", {k: round(v) for k, v in fit.diagnostics["min_ess"].items()})


if __name__ == "__main__":
    main()
