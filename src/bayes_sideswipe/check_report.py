"""Tables, terminal text and figures of a model check (:func:`bayes_sideswipe.check.run_check`).

Everything is written atomically (temporary file, then rename); the error
history file is appended to, never rewritten in place.
"""

import json
import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ._io import save_figure_atomic, write_text_atomic

COVARIATES = (("overlap", "overlap", 1.0), ("v0", "v0 [km/h]", 3.6), ("mass", "mass [kg]", 1.0),
              ("k", "radius of gyration k [m]", 1.0), ("gamma", "Gamma [deg]", 180 / math.pi),
              ("mu_frac", "mu/mu0 (posterior median)", 1.0))
CATEGORIES = ("barrier_type", "vehicle_type", "group")


def tests_table(report, which="base"):
    """One row per (test, measured channel): measured, 90 % predictive, standardised LOO residual, p-values."""
    from . import instruments as I

    import pandas as pd

    fit_, meta = report["_fits"][which], report["_meta"]
    arrays = meta["arrays"]
    rows = []
    mask = arrays["mask"] > 0
    for i, test in enumerate(arrays["test_id"]):
        for j, ch in enumerate(I.CHANNELS):
            if not mask[i, j]:
                continue
            pit = fit_.loo_pit[i, j]
            p_loo = 2 * min(pit, 1 - pit)
            rows.append({"test_id": test, "group": arrays["group"][i], "channel": ch, "unit": I.UNITS[ch],
                         "measured": arrays["obs"][i, j], "sigma": arrays["sigma"][i, j],
                         "predictive_5": fit_.interval90[i, j, 0], "predictive_95": fit_.interval90[i, j, 1],
                         "z_loo": fit_.z_loo[i, j], "ppc_p": fit_.ppc_p[i, j], "loo_pit": pit, "loo_p": p_loo,
                         "flagged": bool(p_loo < 0.01)})
    return pd.DataFrame(rows)


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def to_json(report):
    """The JSON-ready part of a check report."""
    return _plain(report)


def _tau_text(taus):
    """One line of the discrepancy's extra sd per channel or group and channel (check.discrepancy_summary), SI;
    or of each channel's noise scale (``discrepancy="scale"``)."""
    if any("prior_sd_log" in t for t in taus.values()):
        return ("sigma times a noise scale, median [90 %] (prior sd of its log): "
                + "; ".join(f"{c} {t['median']:.3g} [{t['eti90'][0]:.3g}, {t['eti90'][1]:.3g}] "
                            f"({t['prior_sd_log']:.3g})" for c, t in taus.items()))
    return ("extra sd, median [90 %] (prior scale): "
            + "; ".join(f"{c} {t['median']:.3g} [{t['eti90'][0]:.3g}, {t['eti90'][1]:.3g}] ({t['prior_scale']:.3g})"
                        for c, t in taus.items()))


def format_check(report):
    """Terminal text: verdict, where the model fails, ranking, before -> after, identifiability."""
    b = report["base"]
    from .check import tests_counted

    tests = tests_counted(len(report["tests"]), report.get("vehicle_to_vehicle_tests", 0))
    lines = [f"Model check of {tests} from {report['source']}  (priors {report['priors']})",
             f"Instruments on every test: {', '.join(report['instruments']['every_test']) or 'none'}"
             f"; on some: {', '.join(report['instruments']['some_tests']) or 'none'}"
             + ("; load cells only ever on barrier tests (none between two vehicles)"
                if report.get("vehicle_to_vehicle_tests") and "load_cells" in report["instruments"]["some_tests"]
                else "")]
    if report.get("skipped_tests"):
        lines.append("Skipped (no measurement to check, e.g. fitted parameters only; or nothing to model it with): "
                     + ", ".join(report["skipped_tests"]))
    problems = report["base_diagnostics"] + report["final_diagnostics"]
    if problems:
        lines += ["!" * 78, "SAMPLER DIAGNOSTICS FAIL: the numbers below are not trustworthy:"]
        lines += [f"  - {p}" for p in dict.fromkeys(problems)]
        lines.append("!" * 78)
    lines.append("\nBase model (rigid-body PIM): "
                 + ("FAILS" if b["fails"] else
                    # between the nominal rate and the failure bar: say so rather than "no evidence"
                    "more outliers than chance, short of the p < 0.001 bar for failing" if b["p_binomial"] < 0.05
                    else "no evidence of failure")
                 + f": {b['flagged']} of {b['items']} measurements outside their leave-one-out predictive "
                 f"(p < 0.01; {b['expected']:.1f} expected by chance, binomial p = {b['p_binomial']:.2g}); "
                 f"standardised-residual RMSE {b['rmse']:.2f}")
    lines.append("  flagged by channel: " + ", ".join(f"{c} {n}" for c, n in b["by_channel"].items()))
    lines.append("  by group: " + ", ".join(f"{g} {v['flagged']}/{v['items']} (RMSE {v['rmse']:.2f})"
                                            for g, v in b["by_group"].items()))
    if b["tests"]:
        shown = b["tests"][:12]
        lines.append("  tests: " + "; ".join(f"{t['test_id']} ({', '.join(t['channels'])})" for t in shown)
                     + (f"; ... {len(b['tests']) - 12} more" if len(b["tests"]) > 12 else ""))
    if (report.get("discrepancy") or {}).get("base"):
        lines.append("  model discrepancy (base): " + _tau_text(report["discrepancy"]["base"]))
    open_p = (report.get("p_sideswipe") or {}).get("final") or {}
    if open_p:  # records without a group: the mixture's posterior (check.prepare)
        lines.append("  no group given; P(sideswipe) in the final model: "
                     + ", ".join(f"{t} {p:.2f}" for t, p in open_p.items()))
    ident = report["identifiability"]
    if ident:
        lines.append("\nCandidate effects (score test at the effect's null, per-test parameters profiled out)")
        lines.append(f"  {'effect':<18}{'LM':>9}{'df':>4}{'p':>10}{'explains':>10}   smallest detectable size")
        for r in ident["ranking"]:
            mde = ", ".join(f"{k} {v:.3g}" for k, v in r["mde"].items())
            lines.append(f"  {r['effect']:<18}{r['lm']:>9.1f}{r['df']:>4}{r['p']:>10.2g}{100 * r['explains']:>9.1f}%"
                         f"   {mde}{'' if r['detectable'] else '  (not detectable at plausible sizes)'}")
    none_size = (report.get("conclusion") or {}).get("consistent_with_none", [])
    for step in report["steps"]:
        verdict = "kept" if step["accepted"] else "not kept"
        lines.append(f"\nConfirming fit + {step['effect']}: ELPD-LOO {step['elpd_diff']:+.1f} ± {step['elpd_diff_se']:.1f} "
                     f"({verdict}: needs > 2 SE); standardised-residual RMSE {step['rmse_before']:.2f} -> "
                     f"{step['rmse_after']:.2f}")
        for name, e in step["effect_sizes"].items():
            lines.append(f"  {name} = {e['median']:.4g}   90 %: {e['eti90'][0]:.4g} to {e['eti90'][1]:.4g}")
        if step.get("discrepancy"):
            lines.append("  model discrepancy: " + _tau_text(step["discrepancy"]))
        if step["accepted"] and step["effect"] in none_size:
            lines.append(f"  kept, but its size is consistent with none: every 90 % interval of {step['effect']} "
                         "contains its null value")
        for p in step["diagnostics"]:
            lines.append(f"  WARNING: {p}")
        for p in step["loo_warnings"]:
            lines.append(f"  note: {p}")
    for p in report["history"][0]["loo_warnings"]:
        lines.append(f"  note (base model): {p}")
    lines.append("\nError history")
    lines.append(f"  {'model':<40}{'RMSE':>7}{'ELPD-LOO':>12}{'flagged':>10}")
    for h in report["history"]:
        lines.append(f"  {h['model']:<40}{h['rmse']:>7.2f}{h['elpd']:>9.1f}±{h['elpd_se']:<5.1f}{h['flagged']:>6}/{h['items']}")
    if ident:
        lines.append("\nIdentifiability (residual signatures under this database's instrumentation)")
        for a, c, v in ident["now"]["pairs"]:
            lines.append(f"  {a} vs {c}: signature correlation {v:.2f}")
        for o in ident["options"][:4]:
            lines.append(f"  adding {' + '.join(o['instruments'])}: correlation {o['max_similarity']:.2f}"
                         f"{', separates them' if o['separable'] else ''}"
                         + (f"; still undetectable: {', '.join(o['undetectable'])}" if o["undetectable"] else ""))
    if report.get("conclusion"):
        lines.append(f"\nCONCLUSION: {report['conclusion']['text']}")
    return "\n".join(lines)


def _figures(report, out):
    from . import instruments as I
    from .check import mu_used

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = {}
    fits, meta = report["_fits"], report["_meta"]
    arrays = meta["arrays"]
    rows = arrays["rows"]

    # calibration: LOO-PIT ECDF minus uniform, base and final, with a 95 % simultaneous-ish band
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for label, f in (("base", fits["base"]), ("final: " + (" + ".join(report["final_model"]) or "base"), fits["final"])):
        pit = np.sort(f.loo_pit[np.isfinite(f.loo_pit)])
        n = len(pit)
        axes[0].plot(pit, np.arange(1, n + 1) / n - pit, label=label)
        axes[1].hist(f.z_loo[np.isfinite(f.z_loo)], bins=30, alpha=0.5, density=True, label=label)
    n = int(np.isfinite(fits["base"].loo_pit).sum())
    band = 1.36 / math.sqrt(max(n, 1))  # Kolmogorov-Smirnov 95 %
    axes[0].axhspan(-band, band, color="0.9", zorder=0)
    axes[0].set(xlabel="LOO-PIT", ylabel="ECDF - uniform", title="Calibration (grey: KS 95 % band)")
    x = np.linspace(-4, 4, 200)
    axes[1].plot(x, np.exp(-x**2 / 2) / math.sqrt(2 * math.pi), "k--", label="N(0, 1)")
    axes[1].set(xlabel="standardised LOO residual", title="Residuals")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    files["calibration"] = save_figure_atomic(fig, out / "calibration.png", dpi=110)
    plt.close(fig)

    # residuals against covariates: per-test RMS of the base model's standardised residuals
    base = fits["base"]
    per_test = np.sqrt(np.nanmean(base.z_loo**2, axis=1))
    s = {k: v.reshape((-1,) + v.shape[2:]) for k, v in base.samples.items()}
    cov = {"overlap": np.asarray(rows["overlap"], float) if "overlap" in rows else None,
           "v0": np.asarray(arrays["v0"]), "mass": np.where(np.isfinite(rows["mass"].astype(float)), rows["mass"], np.nan)
           if "mass" in rows else None,
           "k": np.where(arrays["has_inertia"], np.sqrt(arrays["inertia"] / arrays["mass"]), np.median(s["k"], 0)),
           "gamma": np.asarray(arrays["gamma"]), "mu_frac": np.median(mu_used(s, report["_data"]), 0)}
    panels = [(k, lab, sc) for k, lab, sc in COVARIATES if cov.get(k) is not None and np.isfinite(cov[k]).any()]
    cats = [c for c in CATEGORIES if c in rows and rows[c].notna().any()]
    ncol = 3
    nrow = math.ceil((len(panels) + len(cats)) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(11, 3.2 * nrow), squeeze=False)
    flat = list(axes.ravel())
    for ax, (k, lab, sc) in zip(flat, panels):
        ax.scatter(cov[k] * sc, per_test, s=12)
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.set(xlabel=lab, ylabel="RMS standardised residual")
    for ax, c in zip(flat[len(panels):], cats):
        labels = sorted({str(v) for v in rows[c]})
        pos = [labels.index(str(v)) for v in rows[c]]
        ax.scatter(np.asarray(pos) + np.linspace(-0.15, 0.15, len(pos)), per_test, s=12)
        ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.set(xlabel=c, ylabel="RMS standardised residual")
    for ax in flat[len(panels) + len(cats):]:
        ax.axis("off")
    fig.suptitle("Base model: per-test residuals against covariates")
    fig.tight_layout()
    files["residuals_vs_covariates"] = save_figure_atomic(fig, out / "residuals_vs_covariates.png", dpi=110)
    plt.close(fig)

    # residuals by channel, base vs final
    fig, ax = plt.subplots(figsize=(10, 3.8))
    shown = [j for j in range(len(I.CHANNELS)) if (arrays["mask"][:, j] > 0).any()]
    for shift, (label, f) in zip((-0.15, 0.15), (("base", fits["base"]), ("final", fits["final"]))):
        for pos, j in enumerate(shown):
            z = f.z_loo[:, j]
            z = z[np.isfinite(z)]
            ax.scatter(np.full(len(z), pos + shift), z, s=8, color="C0" if label == "base" else "C1",
                       label=label if pos == 0 else None)
    ax.axhspan(-2, 2, color="0.92", zorder=0)
    ax.set_xticks(range(len(shown)), [I.CHANNELS[j] for j in shown], rotation=20, fontsize=8)
    ax.set(ylabel="standardised LOO residual", title="Where the model fails: residuals by channel")
    ax.legend(fontsize=8)
    fig.tight_layout()
    files["residuals_by_channel"] = save_figure_atomic(fig, out / "residuals_by_channel.png", dpi=110)
    plt.close(fig)
    files["error_history"] = plot_history(report["history"], out / "error_history.png")
    return files


def plot_history(history, path):
    """RMSE and ELPD-LOO (± SE) per model version: the error falling as effects are added."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    labels = [h["model"].replace(" + ", "\n+ ") for h in history]
    x = np.arange(len(history))
    axes[0].plot(x, [h["rmse"] for h in history], "o-")
    axes[0].axhline(1.0, color="0.6", lw=0.8)
    axes[0].set(ylabel="standardised-residual RMSE", title="Error history")
    axes[1].errorbar(x, [h["elpd"] for h in history], yerr=[2 * h["elpd_se"] for h in history], fmt="o-", capsize=3)
    axes[1].set(ylabel="ELPD-LOO (± 2 SE)")
    for ax in axes:
        ax.set_xticks(x, labels, fontsize=7)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(report, out, *, history_file=None):
    """check.json, tests_base.csv, tests_final.csv and figures into ``out``; append to ``history_file``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"json": write_text_atomic(out / "check.json", json.dumps(to_json(report), indent=1) + "\n")}
    for which in ("base", "final"):
        table = tests_table(report, which)
        files[f"tests_{which}"] = write_text_atomic(out / f"tests_{which}.csv", table.to_csv(index=False))
    files.update(_figures(report, out))
    if history_file is not None:
        append_history(history_file, report)
        files["history"] = Path(history_file)
    return files


def append_history(path, report):
    """Append this run's model versions to a JSON error-history file (atomic rewrite of old + new)."""
    path = Path(path)
    old = json.loads(path.read_text("utf-8")) if path.exists() else []
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    new = old + [dict(_plain(h), run=stamp, source=report["source"]) for h in report["history"]]
    write_text_atomic(path, json.dumps(new, indent=1) + "\n")
    return new


# --------------------------------------------------------------------------
# command line (cli.py wires ``bayes-sideswipe check``)


def add_cli_arguments(p):
    # No package imports here: `bayes-sideswipe --help` must not pay for JAX (defaults: check.Settings).
    p.add_argument("--tests", help="test-record CSV (schema 1.1); default: the shipped IIHS barrier tests (Appendix 2)")
    p.add_argument("--effects", default="tire_impulse,contact_moment,marker_offset",
                   help="comma-separated candidate effects: built-in names and/or paths to .py effect files "
                        "(default: the three built-ins)")
    p.add_argument("--out", help="output folder (default: out/check/<tests file name>)")
    p.add_argument("--history", help="JSON error-history file to append this run's model versions to")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--chains", type=int, help="default 4")
    p.add_argument("--warmup", type=int, help="default 500")
    p.add_argument("--draws", type=int, help="default 750")
    p.add_argument("--phi-prior-sd", type=float, default=0.0,
                   help="deg; sd of phi around a record's non-measured phi (0: fixed, as the paper's fitted values)")
    p.add_argument("--max-effects", type=int, help="forward-selection steps (default 2)")
    p.add_argument("--population", choices=("fixed", "learned", "bernstein"), default="learned",
                   help="per-test mu/mu0: group populations learned from the tests, centred on the group priors "
                        "(learned, default; docs/criticism.md, issue 11), the same with the sideswipe one a "
                        "Bernstein mixture (bernstein) or the group priors themselves (fixed)")
    p.add_argument("--e-prior", choices=("weak", "group", "learned", "bernstein"), default="bernstein",
                   help="per-test e: a Bernstein mixture population learned from the tests (bernstein, default; "
                        "issue 11), Uniform(0, 1) (weak), the group prior's Beta (group) or a Beta population "
                        "learned from the tests (learned)")
    p.add_argument("--channels", choices=("normal", "student", "outlier"), default="normal",
                   help="each measured value about its prediction: Normal with its sigma (default), Student-t "
                        "(5 df) with that sd, heavier-tailed so one outlying test weighs less, or 'outlier': Normal "
                        "except that 5 %% of values may be gross errors of 4 sigma")
    p.add_argument("--discrepancy", nargs="?", const="channel", default="", choices=("channel", "group", "scale"),
                   help="learn a model discrepancy: an extra sd added to each sigma in quadrature, one per channel "
                        "shared by the tests (bare flag or 'channel') or one per channel and group ('group'); "
                        "HalfNormal prior, scale the median sigma of what it acts on; or 'scale': each channel's "
                        "sigma times a factor shared by the tests (LogNormal(0, 0.25) prior), for sigmas misstated")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--allow-unreliable", action="store_true", help="exit 0 even when sampler diagnostics fail")
    p.set_defaults(func=run_cli)
    return p


def run_cli(args):
    import sys

    from .check import Settings, run_check
    from .effects import load_effects
    from .records import read_test_records

    candidates = load_effects([s for s in args.effects.split(",") if s.strip()])
    if args.tests:
        records, source = read_test_records(args.tests), args.tests
    else:
        from .database import load_barrier_tests

        records, source = load_barrier_tests(), "shipped IIHS barrier tests (Appendix 2, Part 1)"
    given = {k: getattr(args, k) for k in ("chains", "warmup", "draws", "max_effects") if getattr(args, k) is not None}
    settings = Settings(seed=args.seed, phi_prior_sd=math.radians(args.phi_prior_sd), population=args.population,
                        e_prior=args.e_prior, channels=args.channels, discrepancy=args.discrepancy, **given)
    report = run_check(records, candidates, settings, source=source, progress=not args.no_progress,
                       log=lambda m: print(m, file=sys.stderr))
    print(format_check(report))
    out = Path(args.out or f"out/check/{Path(args.tests).stem if args.tests else 'iihs_barrier'}")
    files = write_outputs(report, out, history_file=args.history)
    print(f"\nWrote {len(files)} files to {out}/: " + ", ".join(sorted(Path(p).name for p in files.values())))
    if (report["base_diagnostics"] or report["final_diagnostics"]) and not args.allow_unreliable:
        print("\nexit status 1: sampler diagnostics failed (pass --allow-unreliable to exit 0)", file=sys.stderr)
        return 1
    return 0
