"""The contact moment off model with one nuisance switched back to the fitting model's (issue 11, session 28).

    python bench/contact_moment_take_apart.py e_prior 0,1,2,3,4     # e from the group Betas, the rest off model
    python bench/contact_moment_take_apart.py mu_prior 0,1,2,3,4    # the sideswipe mu/mu0 from its Beta instead

The mixed-level off-model sweep gave lambda about 10 % low (all ten PITs above 0.45). This patches
``synthetic._draw_test_off`` in this process (so it runs serially; start one process per core with
other seeds) and prints one JSON line per database: kept, covered, the size and the truth's PIT.
The extra draw shifts the random stream, so the databases are not the sweep's seed for seed.
Session 29: ten more databases (seeds 10-19) gave lambda high, and over 20 the default's PITs are
consistent with uniform (docs/criticism.md "Session 29"), so this contrast showed no cause.
"""

import json
import sys

import numpy as np

from bayes_sideswipe import batch, sweep, synthetic

variant, seeds = sys.argv[1], [int(s) for s in sys.argv[2].split(",")]
orig = synthetic._draw_test_off

def patched(rng, groups):
    t = orig(rng, groups)
    g = t["group"]
    if variant == "e_prior":  # e from the group's Beta (the fitting model's), the rest off
        t["e"] = float(np.clip(rng.beta(*groups[g]["e"]), 0.0, 0.6))
    elif variant == "mu_prior" and g == "sideswipe":
        t["mu_frac"] = float(np.clip(rng.beta(*groups[g]["mu_frac"]), 0.05, 1.0))
    return t

synthetic._draw_test_off = patched
jobs = [j for j in sweep.jobs(["contact_moment"], [1.0], 10, user="examples/effects/video_scale.py", level="mixed",
                              nuisance="off") if j.seed in seeds]
for row in sweep.run_sweep(jobs, batch.SerialExecutor()):
    print(json.dumps({k: row[k] for k in ("seed", "kept", "cover90", "sizes", "pit")}), flush=True)
