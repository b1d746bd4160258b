"""A ``check`` base fit at full length (4 x (500 + 750)) on tests whose group is withheld (issue 11).

    python bench/bench_check_open.py [--e-prior bernstein|weak] [--iihs]

Default: the database of tests/test_check_records.py (40 off-model synthetic tests, the seed of
tests/check_databases.py, the group of the first 12 withheld). ``--iihs``: the 41 shipped IIHS barrier tests
(Appendix 2, Part 1) with every group withheld, each test's P(sideswipe) beside the paper's group (real crash
tests: the mixture's prior share of sideswipes, 24 of 40, is the prior file's, fitted to these tests' groups).
Prints the wall time (compiling included, persistent cache as it is), whether the fit passes check's
diagnostics gate, the largest R-hat and smallest bulk ESS per site, the divergences, each open test's
P(sideswipe) beside its true group (and, synthetic, its mu/mu0), and how many come out on their group's side.
"""

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--e-prior", default="bernstein")
    ap.add_argument("--iihs", action="store_true", help="the 41 IIHS barrier tests, every group withheld")
    args = ap.parse_args()

    from bayes_sideswipe import check as C

    if args.iihs:
        from bayes_sideswipe.database import load_barrier_tests

        records = load_barrier_tests()
        truth = records[["test_id", "group"]].assign(mu_frac=float("nan"))
        records = records.assign(group=None)
    else:
        from test_check_records import _open_database

        records, truth = _open_database()
    settings = C.Settings(e_prior=args.e_prior)
    data, meta = C.prepare(records, settings)
    t0 = time.perf_counter()
    f = C.fit(data, (), settings)
    problems = C.diagnostics_problems(f, meta["arrays"]["test_id"])
    print(f"{'IIHS, every group withheld' if args.iihs else 'synthetic, 12 of 40 groups withheld'}; e prior "
          f"{args.e_prior}: {time.perf_counter() - t0:.0f} s; gate: {'; '.join(problems) or 'passed'}; "
          f"divergences {f.diagnostics['divergences']}")
    for site, r in f.diagnostics["max_r_hat"].items():
        print(f"  {site:<16} max R-hat {r:.3f}  min bulk ESS {f.diagnostics['min_ess'][site]:6.0f}")
    p = C.p_sideswipe(f, data, meta["arrays"]["test_id"])
    right = 0
    for (test, q), group, mu in zip(p.items(), truth.group, truth.mu_frac):
        right += (q > 0.5) == (group == "sideswipe")
        print(f"  {test}: P(sideswipe) {q:.3f}  (truth {group}" + ("" if math.isnan(mu) else f", mu/mu0 {mu:.3f}") + ")")
    print(f"on their group's side (P > 0.5 for a sideswipe, < 0.5 otherwise): {right} of {len(p)}")


if __name__ == "__main__":
    main()
