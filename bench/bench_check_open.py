"""A ``check`` base fit at full length (4 x (500 + 750)) on a database whose first 12 tests give no group.

    python bench/bench_check_open.py [--e-prior bernstein|weak]

The database of tests/test_check_records.py (40 off-model tests, seed of tests/check_databases.py, the group
of the first 12 withheld). Prints the wall time (compiling included, persistent cache as it is), whether the
fit passes check's diagnostics gate, the largest R-hat and smallest bulk ESS per site, the divergences, and
each open test's P(sideswipe) beside its true group and mu/mu0 (issue 11: the open-group mixture's mixing).
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--e-prior", default="bernstein")
    args = ap.parse_args()

    from test_check_records import _open_database

    from bayes_sideswipe import check as C

    records, truth = _open_database()
    settings = C.Settings(e_prior=args.e_prior)
    data, meta = C.prepare(records, settings)
    t0 = time.perf_counter()
    f = C.fit(data, (), settings)
    print(f"e prior {args.e_prior}: {time.perf_counter() - t0:.0f} s; "
          f"gate: {'; '.join(C.diagnostics_problems(f)) or 'passed'}; divergences {f.diagnostics['divergences']}")
    for site, r in f.diagnostics["max_r_hat"].items():
        print(f"  {site:<16} max R-hat {r:.3f}  min bulk ESS {f.diagnostics['min_ess'][site]:6.0f}")
    p = C.p_sideswipe(f, data, meta["arrays"]["test_id"])
    for (test, q), group, mu in zip(p.items(), truth.group, truth.mu_frac):
        print(f"  {test}: P(sideswipe) {q:.3f}  (truth {group}, mu/mu0 {mu:.3f})")


if __name__ == "__main__":
    main()
