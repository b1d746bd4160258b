"""Detection power of ``check`` against the size of a hidden effect, one task per database (issue 13).

Each task: a synthetic database of barrier tests with one effect hidden in
its truth (:func:`bayes_sideswipe.synthetic.generate`, ``nuisance`` "model" or
"off"), then :func:`bayes_sideswipe.check.run_check` with every candidate
(the built-in three and a user effect file). A row says whether the base
model was flagged, the hidden effect ranked first, its confirming fit was
kept (ELPD-LOO > 2 SE), the conclusion named it (and its reason), the 90 %
interval of its fitted size covered the truth, the RMSE before and after, and
whether the base and confirming fits passed their sampler diagnostics. Size 0 (effect
``none``) is the control: only "flagged" and "any kept" mean anything there.

Tasks run on :mod:`bayes_sideswipe.batch`'s executors (serial, or dask with
``--workers``/``--scheduler``); a task's numbers depend only on its job (the
database seed is ``100 + seed``), so a sweep gives the same rows serially and
on a cluster (the RMSEs once differed in the 14th digit between the two on a loaded
machine; ``tests/test_batch.py``). ``bench/hidden_effect_sweep.py`` is this command.
"""

import csv
import dataclasses
import io
import time
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "effects"
# Moderate sizes (the hidden-effect tests use these): each effect's parameters at size 1.
MODERATE = {"tire_impulse": {"tau": 1.0}, "contact_moment": {"lam": 0.1},
            "marker_offset": {"dx": 0.35, "dy": 0.25}, "gyro_bias": {"bias": 0.05}, "video_scale": {"s": 0.05},
            "none": {}}
BUILT_IN = ("tire_impulse", "contact_moment", "marker_offset")
COLUMNS = ("effect", "size", "seed", "level", "pairs", "nuisance", "population", "e_prior", "channels", "discrepancy",
           "flagged", "first", "kept", "named", "cover90", "any_kept", "rmse_before", "rmse_after", "diagnostics_ok",
           "reason", "tried", "elpd_diff", "elpd_diff_se", "sizes", "cover90_region", "pit", "recommend", "seconds")
# The columns the summary averages. "tried" (the first confirming fit's effect) and its ELPD-LOO
# difference +- SE say, without a rerun, how close a kept or rejected fit was to the 2-SE line;
# "sizes" (the tried effect's medians and 90 % intervals) how close an interval came to the truth, "pit"
# (truth_pit) where in the posterior it fell; "recommend" the instruments the conclusion names.
SCORED = tuple(c for c in COLUMNS[COLUMNS.index("flagged"):]
               if c not in ("reason", "tried", "sizes", "pit", "recommend"))
REGION = 0.9  # the posterior region of cover90_region (see region_covers)


@dataclasses.dataclass(frozen=True)
class Job:
    """One database and its check (everything a worker needs; picklable)."""

    effect: str
    size: float
    seed: int
    user: str  # the user effect file among the candidates
    n_tests: int = 40
    pairs: int = 0  # vehicle-to-vehicle tests besides the n_tests barrier tests
    level: str = "full"
    nuisance: str = "model"
    chains: int = 4
    warmup: int = 500
    draws: int = 750
    population: str = "learned"  # check.Settings.population
    e_prior: str = "bernstein"  # check.Settings.e_prior
    channels: str = "normal"  # check.Settings.channels
    discrepancy: str = ""  # check.Settings.discrepancy


def jobs(effects, sizes, seeds, *, first_seed=0, user=None, **options):
    """The jobs of a sweep in table order: effect, then size, then seed."""
    from .errors import RecordError

    user = str(user or EXAMPLES / "gyro_bias.py")
    for name in effects:
        if name not in MODERATE:
            raise RecordError(f"--effects: unknown effect {name!r}; expected some of {', '.join(MODERATE)}")
    return [Job(name, float(size), seed, user, **options)
            for name in effects for size in sizes for seed in range(first_seed, first_seed + seeds)]


def job_database(job, by_name):
    """The job's synthetic database, its hidden effect's true parameters, the check's settings and the
    generator's truth (:func:`bayes_sideswipe.synthetic.generate`'s second value: each test's nuisance).

    ``by_name``: effect name -> effect object (the hidden one must be among them unless the job is a control).
    """
    from . import check as C
    from . import synthetic

    truth_params = {k: v * job.size for k, v in MODERATE[job.effect].items()}
    hidden = ((by_name[job.effect],), (truth_params,)) if job.effect != "none" and job.size else ((), ())
    records, truth = synthetic.generate(job.n_tests, effects=hidden[0], effect_params=hidden[1], level=job.level,
                                        seed=100 + job.seed, nuisance=job.nuisance, pairs=job.pairs)
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"], max_effects=1, chains=job.chains,
                          warmup=job.warmup, draws=job.draws, population=job.population, e_prior=job.e_prior,
                          channels=job.channels, discrepancy=job.discrepancy)
    return records, truth_params, settings, truth


def sweep_task(job):
    """Generate the job's database, check it, score the check against the truth (a row dict)."""
    from . import check as C
    from . import effects as E
    from .batch import _TASK_LOCK, _task_setup

    _task_setup()
    with _TASK_LOCK:
        t0 = time.perf_counter()
        # Once per process: check's compiled samplers are keyed by the effect objects.
        candidates = E.load_effects_once(BUILT_IN + (job.user,))
        records, truth_params, settings, _ = job_database(job, {c.name: c for c in candidates})
        rep = C.run_check(records, candidates, settings)
        step = rep["steps"][0]
        kept = bool(step["accepted"] and step["effect"] == job.effect)
        cover = kept and all(lo <= truth_params[k.split(".")[1]] <= hi
                             for k, v in step["effect_sizes"].items() for lo, hi in [v["eti90"]])
        return {"effect": job.effect, "size": job.size, "seed": job.seed, "level": job.level, "pairs": job.pairs,
                "nuisance": job.nuisance, "population": job.population, "e_prior": job.e_prior,
                "channels": job.channels, "discrepancy": job.discrepancy, "flagged": bool(rep["base"]["fails"]),
                "first": step["ranking"][0]["effect"] == job.effect,
                "kept": kept, "named": rep["conclusion"]["named"] == job.effect, "cover90": bool(cover),
                "any_kept": bool(step["accepted"]), "rmse_before": float(step["rmse_before"]),
                "rmse_after": float(step["rmse_after"]),
                "diagnostics_ok": not rep["base_diagnostics"] and not step["diagnostics"],
                "reason": str(rep["conclusion"].get("reason", "")), "tried": step["effect"],
                "elpd_diff": float(step["elpd_diff"]), "elpd_diff_se": float(step["elpd_diff_se"]),
                "cover90_region": bool(kept and region_covers(rep["_fits"]["final"].samples, job.effect,
                                                              truth_params)),
                "sizes": "; ".join(f"{k.split('.')[1]} {v['median']:.4g} [{v['eti90'][0]:.4g}, {v['eti90'][1]:.4g}]"
                                   for k, v in step["effect_sizes"].items()),
                "pit": format_pit(truth_pit(rep["_fits"]["final"].samples, job.effect, truth_params) if kept else {}),
                # The instruments the conclusion says would separate the leading candidates (video-only must-show).
                "recommend": " and ".join((rep["identifiability"] or {}).get("recommend") or ()),
                "seconds": time.perf_counter() - t0}


def region_covers(samples, effect, truth_params, level=REGION):
    """Whether the truth lies in the central ``level`` region of the effect's posterior (all its parameters jointly).

    The region is the draws' Mahalanobis depth: a point is inside if fewer than ``level`` of the draws
    lie closer to the posterior mean (in the draws' covariance). For a two-parameter effect (the marker
    offset's dx, dy) this is the 90 % region the issue's "90 % interval of its size" asks of a vector;
    ``cover90`` (both marginal 90 % intervals cover) covers less often: a calibrated pair of independent
    components passes it in about 81 % of databases. One parameter: the interval about the mean.
    """
    names = list(truth_params)
    x = np.stack([np.ravel(samples[f"{effect}.{k}"]) for k in names], -1)  # (draws, q)
    mean = x.mean(0)
    prec = np.linalg.pinv(np.atleast_2d(np.cov(x, rowvar=False)))  # pinv: draws pinned at a bound stay finite

    def dist2(y):
        z = np.atleast_2d(y) - mean
        return np.einsum("ni,ij,nj->n", z, prec, z)

    return bool(np.mean(dist2(x) < dist2(np.asarray([truth_params[k] for k in names]))[0]) < level)


def truth_pit(samples, effect, truth_params):
    """Each parameter's posterior probability of lying below its true value (the truth's PIT).

    Across databases these are uniform on (0, 1) when the posterior is calibrated, whatever its shape, so
    they test calibration with more power than one coverage count: a central 90 % interval covers exactly
    when the PIT is in [0.05, 0.95], and PITs piled near 0 and 1 mean intervals too narrow, one side
    alone a biased size.
    """
    return {k: float(np.mean(np.ravel(samples[f"{effect}.{k}"]) < v)) for k, v in truth_params.items()}


def format_pit(pit):
    """:func:`truth_pit`'s dict as a CSV cell, ``"dx 0.2413; dy 0.6293"``."""
    return "; ".join(f"{k} {v:.4f}" for k, v in pit.items())


def parse_pit(text):
    """:func:`format_pit`'s text back to a dict (a CSV row's ``pit``; empty when the effect was not kept)."""
    return {k: float(v) for k, v in (item.split() for item in str(text or "").split(";") if item.strip())}


def calibration_lines(rows):
    """Per (effect, size, parameter) with kept fits: how many PITs, the share in each fifth of (0, 1), the
    share outside [0.05, 0.95] (a 90 % interval's misses; 0.10 if calibrated) and a Kolmogorov-Smirnov
    p-value against the uniform (text; nothing for controls)."""
    from scipy import stats

    lines = []
    for key in dict.fromkeys((r["effect"], r["size"]) for r in rows):
        pits = [parse_pit(r.get("pit")) for r in rows if (r["effect"], r["size"]) == key]
        for name in dict.fromkeys(k for p in pits for k in p):
            u = np.asarray([p[name] for p in pits if name in p])
            fifths = np.histogram(u, bins=5, range=(0, 1))[0] / len(u)
            lines.append(f"{key[0]:<16}{key[1]:>6.2f} {name:<5} n {len(u):>3}, PIT by fifths "
                         f"{' '.join(f'{f:.2f}' for f in fifths)}, outside [0.05, 0.95] "
                         f"{np.mean((u < 0.05) | (u > 0.95)):.2f}, KS p {stats.kstest(u, 'uniform').pvalue:.2f}")
    return lines


def run_sweep(job_list, ex, *, on_result=None):
    """Rows of :func:`sweep_task`, in job order, on executor ``ex`` (:func:`bayes_sideswipe.batch.executor`)."""
    return ex.map(sweep_task, job_list, on_result=on_result)


def rows_csv(rows, *, timings=False):
    """The rows as CSV text (``seconds`` only with ``timings``: without, the same seeds give the same bytes)."""
    columns = [c for c in COLUMNS if timings or c != "seconds"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def summary_table(rows):
    """Per (effect, size): the share flagged, first, kept, named; coverage among kept (both marginal intervals,
    and the joint region of :func:`region_covers`); mean RMSEs (text)."""
    lines = [f"{'effect':<16}{'size':>6}{'n':>4}{'flagged':>9}{'first':>7}{'kept':>6}{'named':>7}{'cover90':>9}"
             f"{'region':>8}{'any kept':>9}{'RMSE before->after':>22}{'diag ok':>8}{'s/run':>7}"]
    for key in dict.fromkeys((r["effect"], r["size"]) for r in rows):
        sel = [r for r in rows if (r["effect"], r["size"]) == key]
        a = {c: np.asarray([r[c] for r in sel], dtype=float) for c in SCORED}
        cover, region = (a[c].sum() / max(a["kept"].sum(), 1) for c in ("cover90", "cover90_region"))
        lines.append(f"{key[0]:<16}{key[1]:>6.2f}{len(sel):>4}{a['flagged'].mean():>9.2f}{a['first'].mean():>7.2f}"
                     f"{a['kept'].mean():>6.2f}{a['named'].mean():>7.2f}{cover:>9.2f}{region:>8.2f}"
                     f"{a['any_kept'].mean():>9.2f}{a['rmse_before'].mean():>13.2f} -> {a['rmse_after'].mean():.2f}"
                     f"{a['diagnostics_ok'].mean():>8.2f}{a['seconds'].mean():>7.1f}")
    return "\n".join(lines)


def add_cli_arguments(p):
    """``sweep``: the hidden-effect sweep (serial, or on dask with ``--workers``/``--scheduler``)."""
    from .batch import add_executor_arguments
    from .synthetic import LEVELS, NUISANCES

    p.add_argument("--effects", default="tire_impulse,contact_moment,marker_offset,gyro_bias",
                   help=f"hidden effects, comma-separated (of {', '.join(MODERATE)}; 'none' = control)")
    p.add_argument("--sizes", default="0.25,0.5,1.0", help="multiples of the moderate size (default 0.25,0.5,1.0)")
    p.add_argument("--seeds", type=int, default=5, help="databases per (effect, size) (default 5)")
    p.add_argument("--first-seed", type=int, default=0, help="database seeds are 100 + first-seed ... (split runs)")
    p.add_argument("--nuisance", default="model", choices=NUISANCES,
                   help="off: the out-of-model robustness suite (issue 11): nuisance unlike the fitting model's")
    p.add_argument("--user", default=None, help="the user effect file among the candidates "
                                                "(default examples/effects/gyro_bias.py)")
    p.add_argument("--n-tests", type=int, default=40, help="barrier tests per database (default 40)")
    p.add_argument("--pairs", type=int, default=0, help="vehicle-to-vehicle tests per database besides (default 0)")
    p.add_argument("--level", default="full", choices=sorted(LEVELS),
                   help="instrumentation of the synthetic tests (default full; mixed: issue 11's video, measured phi "
                        "and load cells on most)")
    for name, default in (("chains", 4), ("warmup", 500), ("draws", 750)):
        p.add_argument(f"--{name}", type=int, default=default, help=f"check's sampler (default {default})")
    p.add_argument("--population", choices=("fixed", "learned", "bernstein"), default="learned",
                   help="check's per-test mu/mu0: populations learned from the tests (default; bernstein: the "
                        "sideswipe one a Bernstein mixture) or the group priors")
    p.add_argument("--e-prior", choices=("weak", "group", "learned", "bernstein"), default="bernstein",
                   help="check's per-test e: a learned Bernstein mixture population (default), Uniform(0, 1), "
                        "the group prior's Beta or a learned Beta population")
    p.add_argument("--channels", choices=("normal", "student", "outlier"), default="normal",
                   help="check's channel law: Normal (default), Student-t with 5 df, or Normal with 5 %% gross "
                        "errors of 4 sigma (outlier) (check.Settings.channels)")
    p.add_argument("--discrepancy", nargs="?", const="channel", default="", choices=("channel", "group", "scale"),
                   help="check learns an extra sd per channel (bare flag or 'channel') or per channel and group "
                        "('group'), or a factor on each channel's sigma ('scale') (check.Settings.discrepancy)")
    p.add_argument("--out", metavar="CSV", help="write every run's row here (atomically; timings included)")
    add_executor_arguments(p)  # one database per task
    p.set_defaults(func=run_cli)


def run_cli(args):
    import sys

    from ._io import write_text_atomic
    from .batch import executor

    job_list = jobs(args.effects.split(","), [float(s) for s in args.sizes.split(",")], args.seeds,
                    first_seed=args.first_seed, user=args.user, n_tests=args.n_tests, pairs=args.pairs,
                    level=args.level, nuisance=args.nuisance, chains=args.chains, warmup=args.warmup,
                    draws=args.draws, population=args.population, e_prior=args.e_prior,
                    channels=args.channels, discrepancy=args.discrepancy)
    t0 = time.perf_counter()
    done = []

    def on_result(i, row):
        done.append(row)
        print(f"[{len(done)}/{len(job_list)}] {row['effect']} size {row['size']:g} seed {row['seed']}: "
              f"flagged {row['flagged']}, first {row['first']}, kept {row['kept']}, named {row['named']} "
              f"({row['seconds']:.0f} s)", file=sys.stderr, flush=True)

    with executor(args.workers, args.scheduler) as ex:
        rows = run_sweep(job_list, ex, on_result=on_result)
        print(summary_table(rows))
        calibration = calibration_lines(rows)
        if calibration:
            print("Calibration of the kept sizes (the truth's PIT under each posterior; uniform if calibrated):")
            print("\n".join(calibration))
        print(f"{len(rows)} databases in {time.perf_counter() - t0:.0f} s ({ex.description})")
    if args.out:
        write_text_atomic(args.out, rows_csv(rows, timings=True))
        print(f"wrote {args.out}")
    return 0
