"""Wall time of ``reconstruct`` on the pickup case, cold and warm (issue: reconstruct, "Must measure").

For an empty and then a warm JAX compilation cache, in fresh processes:
  * end to end: ``reconstruct --case cases/pickup_crossover.yaml`` (report included), wall time and peak memory;
  * split: import, NUTS compile (first run minus a rerun of the same compiled sampler), sampling (the rerun);
  * bulk ESS of the unknown speed per second of sampling, divergences.
Run: ``.venv/bin/python bench/bench_reconstruct.py``.
"""

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

CASE = "cases/pickup_crossover.yaml"

SPLIT = r"""
import json, time
t0 = time.perf_counter()
import arviz as az
from bayes_sideswipe import inference
from bayes_sideswipe.case import load_case
from bayes_sideswipe.priors import load_priors
t_import = time.perf_counter() - t0
case = load_case(%r)
comps = inference.prior_components(load_priors(), case.collision)
mcmc = inference.build_mcmc(case, comps, progress=False)
import jax  # run_nuts returns while the draws are computed (JAX's async dispatch): wait for them
t0 = time.perf_counter(); jax.block_until_ready(inference.run_nuts(case, comps, mcmc=mcmc)._states); first = time.perf_counter() - t0
t0 = time.perf_counter(); jax.block_until_ready(inference.run_nuts(case, comps, mcmc=mcmc)._states); again = time.perf_counter() - t0
draws = mcmc.get_samples(group_by_chain=True)["speed_pickup"]
ess = float(az.ess(az.convert_to_dataset({"v": draws}))["v"])
div = int(mcmc.get_extra_fields()["diverging"].sum())
# A further case of the same shape in this process (issue 12): new numbers, no new compile.
import dataclasses, tempfile
from bayes_sideswipe import reconstruct, report
case2 = dataclasses.replace(case, evidence=tuple(dataclasses.replace(e, value=e.value * 1.01) for e in case.evidence))
t0 = time.perf_counter(); rec = reconstruct.reconstruct(case2, progress=False); t_rec = time.perf_counter() - t0
with tempfile.TemporaryDirectory() as out:
    t0 = time.perf_counter(); report.write_outputs(rec, out, resolved_case={}, command="bench"); t_rep = time.perf_counter() - t0
# The paper's least squares (Eq. 7) alone, for a third case of the shape (its objective is compiled per shape).
case3 = dataclasses.replace(case, evidence=tuple(dataclasses.replace(e, value=e.value * 0.99) for e in case.evidence))
t0 = time.perf_counter(); inference.least_squares(case3, seed=case3.sampler.seed); t_lsq = time.perf_counter() - t0
print(json.dumps(dict(import_s=t_import, compile_s=first - again, sampling_s=again, ess_bulk=ess, divergences=div,
                      same_shape_reconstruct_s=t_rec, report_s=t_rep, same_shape_least_squares_s=t_lsq)))
""" % CASE


def run(cmd, cache):
    env = {**os.environ, "BAYES_SIDESWIPE_CACHE_DIR": cache}
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if out.returncode not in (0, 1):
        sys.exit(f"{cmd} failed:\n{out.stderr[-3000:]}")
    return wall, max(peak, before) / 1024, out.stdout


def main():
    exe = os.path.join(os.path.dirname(sys.executable), "reconstruct")
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        print(f"case {CASE}; machine: {os.cpu_count()} cores")
        for label in ("cold (empty cache)", "warm"):
            wall, peak, _ = run([exe, "--case", CASE, "--out", out, "--no-progress"], cache)
            print(f"end to end, {label:<18}: {wall:6.1f} s wall, peak RSS so far {peak:6.0f} MiB")
        with tempfile.TemporaryDirectory() as cache2:
            for label, c in (("cold (empty cache)", cache2), ("warm", cache2)):
                _, _, stdout = run([sys.executable, "-c", SPLIT], c)
                r = json.loads(stdout.strip().splitlines()[-1])
                print(f"split, {label:<18}: import {r['import_s']:.1f} s, NUTS compile {r['compile_s']:.1f} s, "
                      f"sampling {r['sampling_s']:.2f} s, bulk ESS(speed) {r['ess_bulk']:.0f} "
                      f"= {r['ess_bulk'] / r['sampling_s']:.0f} per s, divergences {r['divergences']}; "
                      f"a further case of the same shape in the process: reconstruct {r['same_shape_reconstruct_s']:.1f} s "
                      f"+ report {r['report_s']:.1f} s (its least squares alone {r['same_shape_least_squares_s']:.2f} s)")


if __name__ == "__main__":
    main()
