"""Where the test suite's time goes, from the per-test log ``tests/conftest.py`` writes (issue 12).

    BAYES_SIDESWIPE_COMPILE_LOG=/tmp/suite.jsonl bash .ci/run
    python bench/suite_time.py /tmp/suite.jsonl [--top 15]

Prints each worker's busy seconds and XLA compile seconds, then per test
module and for the slowest tests: wall time, backend compile, tracing and
lowering (seconds; a test's setup, call and teardown together), then which
compiled functions the compile time went to and what the persistent cache saved.
"""

import argparse
import collections
import json

KEYS = ("wall", "backend_compile", "jaxpr_trace", "jaxpr_to_mlir")


def load(path):
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def totals(rows, by):
    out = collections.defaultdict(lambda: dict.fromkeys(KEYS + ("tests",), 0.0))
    for r in rows:
        t = out[by(r)]
        t["tests"] += 1
        for k in KEYS:
            t[k] += r.get(k, 0.0)
    return sorted(out.items(), key=lambda kv: -kv[1]["wall"])


def table(title, items):
    print(f"\n{title:<60} {'tests':>5} {'wall s':>8} {'compile':>8} {'trace':>6} {'lower':>6}")
    for name, t in items:
        print(f"{name[:60]:<60} {t['tests']:5.0f} {t['wall']:8.1f} {t['backend_compile']:8.1f} "
              f"{t['jaxpr_trace']:6.1f} {t['jaxpr_to_mlir']:6.1f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log")
    parser.add_argument("--top", type=int, default=15)
    args = parser.parse_args(argv)
    rows = load(args.log)
    wall = sum(r["wall"] for r in rows)
    compile_ = sum(r.get("backend_compile", 0.0) for r in rows)
    print(f"{len(rows)} tests, {wall:.0f} s of worker time, XLA backend compilation {compile_:.0f} s "
          f"({100 * compile_ / max(wall, 1e-9):.0f} %)")
    table("worker", totals(rows, lambda r: r["worker"]))
    table("module", totals(rows, lambda r: r["test"].split("::")[0]))
    table(f"slowest {args.top} tests", totals(rows, lambda r: r["test"].split("/")[-1])[:args.top])
    by_fun = collections.defaultdict(list)  # compiles of 1 s or more, by function name
    for r in rows:
        for fun, seconds in r.get("compiles", ()):
            by_fun[fun].append(seconds)
    if by_fun:
        print(f"\n{'compiled function (compiles >= 1 s)':<60} {'count':>5} {'total s':>8} {'max s':>8}")
        for fun, s in sorted(by_fun.items(), key=lambda kv: -sum(kv[1]))[:args.top]:
            print(f"{fun[:60]:<60} {len(s):5d} {sum(s):8.1f} {max(s):8.1f}")
        big = sum(sum(s) for s in by_fun.values())
        total = sum(r.get("n_compiles", 0) for r in rows)
        print(f"compiles under 1 s: {compile_ - big:.0f} s" + (f" ({total} compiles in all)" if total else ""))
        saved = sum(r.get("cache_saved", 0.0) for r in rows)
        read = sum(r.get("cache_read", 0.0) for r in rows)
        print(f"persistent-cache hits saved {saved:.0f} s of compilation"
              + (f" (reading them took {read:.0f} s)" if any("cache_read" in r for r in rows) else ""))


if __name__ == "__main__":
    main()
