"""Benchmark: wall time of ``priors fit`` and of ``priors update`` with 10 new tests, with ESS and R-hat.

    PYTHONPATH=src python bench/bench_priors_fit.py [--chains 4 --warmup 500 --draws 1000]
        [--e-population censored|beta] [--ns-mu near_one|beta] [--target-accept 0.8]
        [--chain-method sequential|parallel|vectorized] [--skip-fit] [--skip-update] [--tests FILE]

Each timed call runs twice: the first may compile (cold persistent cache), the
second runs with a warm compilation cache (inference.enable_compilation_cache)
and is the number to report. ``fit``: hierarchical fit of the 41 Appendix 2
Part 1 tests plus writing the prior file. ``update``: 10 synthetic barrier
sideswipe tests (hierarchical.simulate_barrier_tests, seed 0) added to a copy
of the priors folder in a temporary directory (validation, refit on 51 tests,
PSIS influence, atomic writes). ``--chain-method parallel`` runs the chains on
``--devices`` host devices (set before JAX starts). Set
BAYES_SIDESWIPE_CACHE_DIR to an empty folder for a cold first run.
"""

import argparse
import os
import platform
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "src"))


ATTEMPTS = ("run 1 (may compile)", "run 2 (warm cache)", "run 3", "run 4")


def _report(label, seconds, result):
    d = result["diagnostics"]
    print(f"{label}: {seconds:.1f} s; divergences {d['divergences']}, max R-hat (all sites) {d['max_r_hat']:.4f}, "
          f"min ESS {d['min_ess']:.0f}")
    print(f"  {'parameter':<12} {'R-hat':>22} {'ESS':>16}")
    for site, stats in d["population"].items():
        rh = ", ".join(f"{v:.4f}" for v in stats["r_hat"])
        es = ", ".join(f"{v:.0f}" for v in stats["ess"])
        print(f"  {site:<12} {rh:>22} {es:>16}")


def main(argv=None):
    from bayes_sideswipe import hierarchical as H  # no JAX at import: the device count below can still be set

    d = H.Settings()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chains", type=int, default=d.chains)
    parser.add_argument("--warmup", type=int, default=d.warmup)
    parser.add_argument("--draws", type=int, default=d.draws)
    parser.add_argument("--e-population", default=d.e_population, choices=H.E_POPULATIONS,
                        help="censored (default, v3) or beta (v2: --warmup 1000 --draws 2000 --target-accept 0.9)")
    parser.add_argument("--ns-mu", default=d.ns_mu, choices=H.NS_MU_MODELS,
                        help="non-sideswipe mu/mu0: near_one (default, from v4) or beta (v2, v3)")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--chain-method", default="sequential", choices=("sequential", "parallel", "vectorized"))
    parser.add_argument("--devices", type=int, default=None,
                        help="host devices for 'parallel' (default: one per chain; fewer makes numpyro run sequentially)")
    parser.add_argument("--target-accept", type=float, default=d.target_accept)
    parser.add_argument("--runs", type=int, default=2, help="runs per command: the first may compile (default 2)")
    parser.add_argument("--skip-fit", action="store_true")
    parser.add_argument("--skip-update", action="store_true")
    parser.add_argument("--tests", default=None,
                        help="test-record CSV to add in the update (e.g. tests/data/handwritten_barrier_tests.csv; "
                             "default: 10 synthetic tests); the update runs as the CLI does, retry included")
    args = parser.parse_args(argv)
    if args.chain_method == "parallel":
        import numpyro

        numpyro.set_host_device_count(args.devices or args.chains)  # must precede every JAX computation

    import csv
    import shutil
    from pathlib import Path

    from bayes_sideswipe import prior_update as U
    from bayes_sideswipe.priors import REPO_PRIORS_DIR

    settings = H.Settings(seed=args.seed, chains=args.chains, warmup=args.warmup, draws=args.draws,
                          chain_method=args.chain_method, target_accept=args.target_accept,
                          e_population=args.e_population, ns_mu=args.ns_mu)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus; settings: {settings}")
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        if not args.skip_fit:
            for attempt in ATTEMPTS[: args.runs]:
                t0 = time.perf_counter()
                result = H.fit(settings=settings)
                H.write_prior_file(result, scratch / "fit.yaml")
                _report(f"priors fit, {attempt}", time.perf_counter() - t0, result)
        if not args.skip_update:
            new = scratch / "new.csv"
            if args.tests:
                shutil.copy(args.tests, new)
            else:
                rows = H.simulate_barrier_tests(10, 0, prefix="BENCH")
                with open(new, "w", newline="") as f:
                    writer = csv.DictWriter(f, list(rows[0]))
                    writer.writeheader()
                    writer.writerows(rows)
            label = f"+ {Path(args.tests).name}" if args.tests else "+10 tests"
            for i, attempt in enumerate(ATTEMPTS[: args.runs]):
                folder = scratch / f"update{i}"
                folder.mkdir()
                for path in sorted(REPO_PRIORS_DIR.glob("iihs-*-v*.yaml")):  # the shipped versions: v1, v2, v3
                    shutil.copy(path, folder / path.name)
                t0 = time.perf_counter()
                # With --tests: as the CLI (gate, one retry with longer adaptation); else allow_unreliable as before.
                notes = []
                try:
                    out = U.update(new, priors_dir=folder, settings=settings, created="2026-12-13",
                                   allow_unreliable=not args.tests, log=notes.append)
                except U.UnreliableFit as error:
                    print(f"priors update {label}, {attempt}: {time.perf_counter() - t0:.1f} s; REFUSED: {error}")
                    continue
                _report(f"priors update {label}, {attempt}", time.perf_counter() - t0, out["result"])
                for text in notes:
                    print(f"  NOTE: {text}")
                if out["problems"]:
                    print("  UNRELIABLE: " + "; ".join(out["problems"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
