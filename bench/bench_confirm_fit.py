"""One off-model database's confirming fit alone, with its diagnostics by site (issue 11: why a fit fails the gate).

    python bench/bench_confirm_fit.py --seed 2 --thinning 3

The database and settings are the sweep's (``sweep.job_database`` of the job
``sweep --nuisance off --sizes 1`` runs for that seed); the fit is
``check.fit`` with the hidden effect, ``check.CONFIRM_THINNING`` set to
``--thinning``. Prints the time, the gate's problems, the size and every
site's max R-hat and min bulk ESS.
"""

import argparse
import time

from bayes_sideswipe import check as C
from bayes_sideswipe import effects as E
from bayes_sideswipe import sweep


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--effect", default="contact_moment", choices=sweep.BUILT_IN)
    p.add_argument("--seed", type=int, default=2)
    p.add_argument("--thinning", type=int, default=C.CONFIRM_THINNING)
    a = p.parse_args()
    C.CONFIRM_THINNING = a.thinning
    effect = E.load_effects([a.effect])[0]
    job = sweep.Job(a.effect, 1.0, a.seed, user="", nuisance="off")
    records, _, settings = sweep.job_database(job, {a.effect: effect})
    data, _ = C.prepare(records, settings)
    t = time.perf_counter()
    fit = C.fit(data, (effect,), settings)
    print(f"{a.effect} seed {a.seed} thinning {a.thinning}: {time.perf_counter() - t:.1f} s (compile included)")
    print("gate:", C.diagnostics_problems(fit) or "passes")
    for name, v in fit.effect_summary.items():
        print(f"{name} = {v['mean']:.4g}  90 %: {v['eti90'][0]:.4g} to {v['eti90'][1]:.4g}")
    print("max R-hat:", {k: round(v, 4) for k, v in fit.diagnostics["max_r_hat"].items()})
    print("min bulk ESS:", {k: round(v) for k, v in fit.diagnostics["min_ess"].items()})


if __name__ == "__main__":
    main()
