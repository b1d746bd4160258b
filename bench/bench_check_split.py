"""Where a whole ``bayes-sideswipe check`` run spends its time (issue 12): the split that shows the next bottleneck.

    python bench/bench_check_split.py [--tests FILE] [check options ...]

Runs the check command in this process (default: the shipped IIHS barrier
tests, the default settings; any further arguments go to ``check``) and
prints its wall time split into: import, the Laplace starts, the chains'
starts and sampling loops (``inference.run_sequential_loop``; JAX runs
asynchronously, so a loop's time is counted where its draws are read),
JAX's tracing, lowering, compiling and persistent-cache reads (inside the
parts above, from ``jax.monitoring``), and the rest (data, score tests,
criticism, figures). Run it twice: the second run is the warm figure.
"""

import collections
import sys
import time

T0 = time.perf_counter()


def main(argv=None):
    from jax import monitoring

    jax_seconds = collections.defaultdict(float)

    def listen(name, seconds, **kwargs):
        for key in ("jaxpr_trace", "jaxpr_to_mlir", "backend_compile", "cache_retrieval"):
            if key in name:
                jax_seconds[key] += seconds

    monitoring.register_event_duration_secs_listener(listen)
    from bayes_sideswipe import cli, inference

    parts = collections.defaultdict(float)

    def timed(module, name, part):
        original = getattr(module, name)

        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                parts[part] += time.perf_counter() - t

        setattr(module, name, wrapper)

    timed(inference, "laplace_start_items", "Laplace starts")
    timed(inference, "run_sequential_loop", "chains (starts + sampling loops)")
    t_import = time.perf_counter() - T0
    t1 = time.perf_counter()
    code = cli.main(["check", "--no-progress", "--out", "/tmp/bench_check_split"] + list(argv or sys.argv[1:]))
    wall = time.perf_counter() - t1
    print(f"\ncheck exit status {code}; import {t_import:.1f} s, check {wall:.1f} s")
    for part, seconds in parts.items():
        print(f"  {part:40s} {seconds:6.1f} s")
    print(f"  {'rest (data, scores, criticism, figures)':40s} {wall - sum(parts.values()):6.1f} s")
    print("  JAX, inside the above: " + ", ".join(f"{k} {v:.1f} s" for k, v in jax_seconds.items()))


if __name__ == "__main__":
    main()
