"""Where the ASSUMED rest positions of ``cases/pickup_crossover_rest.yaml`` come from.

The paper prints no rest positions. This script takes the least-squares
solution of the base case (``cases/pickup_crossover.yaml``, which reproduces
the paper's departure angles), carries both vehicles from separation to rest
with the variant's ``post_impact`` blocks (wheel states, axles) and the
dry-asphalt mid-range drag factor, and prints the rest positions to put in the
variant, rounded to 0.1 m, beside the ones it holds.

Run: ``.venv/bin/python bench/assumed_rest_positions.py [--case cases/pickup_crossover_rest.yaml]``
"""

import argparse

from bayes_sideswipe import inference as I
from bayes_sideswipe.case import load_case
from bayes_sideswipe.surfaces import SURFACES


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", default="cases/pickup_crossover.yaml")
    p.add_argument("--case", default="cases/pickup_crossover_rest.yaml")
    a = p.parse_args()
    base, case = load_case(a.base), load_case(a.case)
    ls = I.least_squares(base)
    v = dict(ls.values)
    print(f"least squares of {a.base}: Q = {ls.q:.2e}; " + ", ".join(f"{k} {x:.4g}" for k, x in v.items()))
    low, high, _ = SURFACES["dry_asphalt"]
    for site in I.drag_sites(case):
        v[site] = 0.5 * (low + high)  # the surface's mid-range drag factor (0.715 on dry asphalt)
    pred, ok = I.predict_evidence(case, I.speeds_from(case, v), v["e"], v["mu_frac"], v["gamma"], values=v)
    assert bool(ok)
    for item, value in zip(case.evidence, pred):
        if item.kind in ("rest_x", "rest_y"):
            print(f"{case.vehicles[item.vehicle].name} {item.kind}: {float(value):.1f} m (in the file {item.value:.1f} m)")

if __name__ == "__main__":
    main()
