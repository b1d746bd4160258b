"""Command line: ``bayes-sideswipe COMMAND``. Each command loads, calls one library function, prints.

Library imports happen inside the commands so that ``--help`` does not pay
for JAX.
"""

import argparse
import sys

from . import __version__


def _reproduce(args):
    import numpy as np

    from .paper import reproduce_cf11002

    comparisons, paper, fit = reproduce_cf11002()
    print("IIHS test CF11002 (2008 Ford Fusion, flat steel wall 15 cm; paper Table 2, Appendix 2 Part 1)")
    print(f"\nForward: PIM with the paper's phi = {np.degrees(paper['phi']):.2f} deg, e = {paper['e']:.2f}, "
          f"mu/mu0 = {100 * paper['mu_frac']:.2f} %, Gamma = {np.degrees(paper['gamma']):.2f} deg")
    print(f"  {'quantity':<26}{'measured':>12}{'predicted':>12}{'error':>9}")
    for c in comparisons:
        print(f"  {c.quantity + ' [' + c.unit + ']':<26}{c.measured:>12.3f}{c.predicted:>12.3f}{100 * c.rel_error:>8.2f}%")
    print("\nInverse: least squares of (phi, e, mu/mu0) from the measured Vx, Vy, Omega (paper's units and weights)")
    print(f"  {'parameter':<12}{'paper':>10}{'fitted':>10}")
    for name, scale, unit in (("phi", 180 / np.pi, "deg"), ("e", 1, ""), ("mu_frac", 100, "%")):
        print(f"  {name + (' [' + unit + ']' if unit else ''):<12}{paper[name] * scale:>10.2f}{getattr(fit, name) * scale:>10.2f}")
    print(f"  residuals (measured - predicted): Vx {fit.residuals[0]:+.3f} m/s, Vy {fit.residuals[1]:+.3f} m/s, "
          f"Omega {np.degrees(fit.residuals[2]):+.3f} deg/s; active bounds: {', '.join(fit.active_bounds) or 'none'}")
    return 0


def _appendix2(args):
    from .paper import appendix2_radii_of_gyration

    if args.write_body_styles:
        from ._io import write_text_atomic
        from .paper import body_style_text

        write_text_atomic(args.write_body_styles, body_style_text())
        print(f"wrote {args.write_body_styles}")
        return 0
    print("Appendix 2 Part 1: radius of gyration k in [1.1, 1.7] m that reproduces each test's Omega")
    print(f"  {'test':<9}{'group':<15}{'k [m]':>8}{'dV model':>10}{'dV paper':>10}{'error':>8}")
    for r in appendix2_radii_of_gyration():
        if not r["roots"]:
            print(f"  {r['test_id']:<9}{r['group']:<15}{'none':>8}{'':>10}{r['dv_reported']:>10.3f}   (Omega not reached)")
        for k, dv in r["roots"]:
            print(f"  {r['test_id']:<9}{r['group']:<15}{k:>8.3f}{dv:>10.3f}{r['dv_reported']:>10.3f}"
                  f"{100 * (dv / r['dv_reported'] - 1):>7.2f}%")
    return 0


def _format_interval(d, unit):
    return (f"{d['median']:7.1f} {unit}   90 %: {d['eti90'][0]:6.1f} to {d['eti90'][1]:6.1f}"
            f"   95 %: {d['eti95'][0]:6.1f} to {d['eti95'][1]:6.1f}")


def format_summary(summary):
    """The terminal summary of a reconstruction (from its JSON-ready summary)."""
    lines = [f"Reconstruction: {summary['case']['name']}  (case sha256 {summary['case']['sha256'][:12]}…, "
             f"seed {summary['sampler']['seed']}, priors {summary['priors']['name']} v{summary['priors']['version']})"]
    val = summary.get("validation") or {}
    if summary["trustworthy"] and val.get("validated"):
        lines.append(f"STATUS: RELIABLE within what was validated: diagnostics pass, the model reproduces the "
                     f"evidence, and {val['statement']}")
    elif summary["trustworthy"]:
        lines.append("STATUS: diagnostics pass and the model reproduces the evidence, but this case is NOT "
                     "VALIDATED on real crashes, so its error rate is unknown:")
        lines += [f"  - {r}" for r in val.get("reasons", [])]
        if val.get("statement"):
            lines.append(f"  (validated configuration: {val['statement']})")
    else:
        lines.append("!" * 78)
        lines.append("STATUS: UNRELIABLE — do not use these intervals:")
        lines += [f"  - {p}" for p in summary["problems"]]
        lines.append("!" * 78)
    lines.append("\nPre-impact speeds (posterior median, equal-tailed intervals)")
    for name, s in summary["speeds"].items():
        lines.append(f"  {name}: {_format_interval(s['kmh'], 'km/h')}")
        lines.append(f"  {'':{len(name)}}  {_format_interval(s['mph'], 'mph ')}")
        lo, hi = s["least_squares_range_kmh"]
        uniq = "" if hi - lo < 0.05 else f" (other least-squares minima: {lo:.1f} to {hi:.1f} km/h)"
        lines.append(f"  {'':{len(name)}}  least squares (paper's method, Eq. 7): {s['least_squares_kmh']:.1f} km/h{uniq}")
    lines.append("\nCollision parameters: posterior vs prior (median [90 %])")
    for name, p in summary["collision"].items():
        post, prior = p["posterior"], p["prior"]
        lines.append(f"  {name:<8} posterior {post['median']:7.3f} [{post['eti90'][0]:.3f}, {post['eti90'][1]:.3f}]"
                     f"   prior {prior['median']:7.3f} [{prior['eti90'][0]:.3f}, {prior['eti90'][1]:.3f}]"
                     f"   least squares {p['least_squares']:.3f} {p['unit']}")
    eff = summary.get("effects") or {}
    if eff.get("selected"):
        lines.append(f"  effects added to PIM: {', '.join(eff['selected'])}"
                     + (f"; fixed {', '.join(f'{k} = {v:g}' for k, v in eff['fixed'].items())}" if eff["fixed"] else ""))
        for site, p in eff["parameters"].items():
            post, prior = p["posterior"], p["prior"]
            lines.append(f"  {site:<8} posterior {post['median']:7.3f} [{post['eti90'][0]:.3f}, {post['eti90'][1]:.3f}]"
                         f"   prior {prior['median']:7.3f} [{prior['eti90'][0]:.3f}, {prior['eti90'][1]:.3f}]")
    if summary["p_sideswipe"] is not None:
        lines.append(f"  P(sideswipe group | evidence) = {summary['p_sideswipe']:.3f}   "
                     f"P(mu/mu0 < 0.97) = {summary['p_mu_frac_below_0.97']:.3f}")
    if summary.get("inputs"):
        lines.append("\nVehicle inputs (value ± standard uncertainty; ± 0 = taken as exact)")
        for name, v in summary["inputs"].items():
            lines.append(f"  {name}: " + ", ".join(f"{n} {x['value']:.4g} ± {x['sd']:.3g} {x['unit']}"
                                                   for n, x in v["values"].items()))
    disc = summary.get("discrepancy") or {}
    if disc.get("on"):
        from .reconstruct import discrepancy_text

        lines.append(f"Model discrepancy (added to each sigma in quadrature; {disc['source']}):")
        lines += [f"  {g}: {discrepancy_text(chans)}" for g, chans in disc["groups"].items()]
    lines.append("\nEvidence vs posterior predictive (SI units: m/s, rad, rad/s)")
    for ev in summary["evidence"]:
        lo, hi = ev["posterior_predictive_90"]
        flag = "  <-- not reproduced" if ev["posterior_p"] < 0.01 else ""
        lines.append(f"  {ev['label']:<32} measured {ev['observed']:9.4f} ± {ev['sigma']:.4f}   "
                     f"90 % predictive {lo:9.4f} to {hi:9.4f}   p = {ev['posterior_p']:.2f}{flag}")
    d = summary["diagnostics"]
    lines.append(f"\nDiagnostics: {'PASS' if d['passed'] else 'FAIL'}   divergences {d['divergences']}, "
                 f"E-BFMI min {min(d['ebfmi']):.2f}")
    for site in d["rhat"]:
        lines.append(f"  {site:<20} R-hat {d['rhat'][site]:.3f}   ESS bulk {d['ess_bulk'][site]:6.0f}   "
                     f"tail {d['ess_tail'][site]:6.0f}")
    if summary["sensitivity"]:
        lines.append("\nPrior sensitivity (power scaling; speed median [90 %] in km/h)")
        for s in summary["sensitivity"]:
            lines.append(f"  {s['vehicle']:<20} {s['component']:<10} alpha {s['alpha']:<4} "
                         f"{s['median_kmh']:6.1f} [{s['eti90_kmh'][0]:6.1f}, {s['eti90_kmh'][1]:6.1f}]"
                         f"   weight ESS {100 * s['weight_ess_fraction']:.0f} %"
                         + ("  (too few effective draws: estimate unreliable)" if s["weight_ess_fraction"] < 0.1 else ""))
    for site, vs in summary.get("variance_shares", {}).items():
        shares = ", ".join(f"{k} {v:.2f}" for k, v in sorted(vs["shares"].items(), key=lambda kv: -kv[1]))
        lines.append(f"\nWidth of {site}: share of its posterior variance explained by each input: {shares}; "
                     f"all together {vs['joint']:.2f} (the rest is evidence uncertainty)")
    for w in summary["warnings"]:
        lines.append(f"WARNING: {w}")
    return "\n".join(lines)


def _reconstruct(args):
    import dataclasses
    import shlex
    from pathlib import Path

    from .case import load_case, resolve

    case = load_case(args.case)  # validation first: cheap, before JAX is imported
    overrides = {k: v for k, v in (("seed", args.seed), ("chains", args.chains), ("draws", args.draws),
                                   ("warmup", args.warmup), ("chain_method", args.chain_method)) if v is not None}
    case = dataclasses.replace(case, sampler=dataclasses.replace(case.sampler, **overrides))
    if case.sampler.chain_method == "parallel":
        # Must happen before any JAX operation, or numpyro silently runs sequentially.
        import numpyro

        numpyro.set_host_device_count(case.sampler.chains)
    from .report import figure_helper, write_outputs

    helper = figure_helper()  # its imports run while this process samples (issue 12)
    try:
        from .reconstruct import reconstruct

        rec = reconstruct(case, progress=not args.no_progress)
        print(format_summary(rec.summary))
        out = Path(args.out or f"out/{Path(args.case).stem}")
        files = write_outputs(rec, out, resolved_case=resolve(case), command=shlex.join(sys.argv), helper=helper)
    finally:
        if helper is not None:
            helper.shutdown(cancel_futures=True)
    print(f"\nWrote {len(files)} files to {out}/: " + ", ".join(sorted(Path(p).name for p in files.values())))
    if not rec.trustworthy and not args.allow_unreliable:
        print("\nexit status 1: the result is unreliable (pass --allow-unreliable to exit 0)", file=sys.stderr)
        return 1
    return 0


def add_reconstruct_arguments(p):
    p.add_argument("--case", required=True, help="case file (YAML), e.g. cases/pickup_crossover.yaml")
    p.add_argument("--out", help="output folder (default: out/<case name>)")
    p.add_argument("--seed", type=int, help="override the case's sampler seed")
    p.add_argument("--chains", type=int)
    p.add_argument("--draws", type=int)
    p.add_argument("--warmup", type=int)
    p.add_argument("--chain-method", choices=("sequential", "parallel", "vectorized"))
    p.add_argument("--no-progress", action="store_true", help="no progress messages while sampling")
    p.add_argument("--allow-unreliable", action="store_true",
                   help="exit 0 even when diagnostics or evidence checks fail (the report still says so)")
    p.set_defaults(func=_reconstruct)


def reconstruct_main(argv=None):
    """Console script ``reconstruct --case FILE``."""
    parser = argparse.ArgumentParser(prog="reconstruct", description="Posterior pre-impact speeds for a case file.")
    add_reconstruct_arguments(parser)
    return _run(parser.parse_args(argv))


def _validate(args):
    from pathlib import Path

    from .case import SamplerSpec

    known = tuple(k for k in (args.known or "").split(",") if k)
    bad = [k for k in known if k not in ("radius_of_gyration", "impact_centre")]
    if bad:
        print(f"error: --known: got {', '.join(bad)}; expected radius_of_gyration and/or impact_centre", file=sys.stderr)
        return 2
    from . import validate

    if args.write_discrepancy:
        import yaml

        from ._io import write_text_atomic

        doc = validate.fit_discrepancy_document(seed=args.seed)
        write_text_atomic(args.write_discrepancy, yaml.safe_dump(doc, sort_keys=False, allow_unicode=True))
        print(yaml.safe_dump(doc["groups"], sort_keys=False))
        print(f"wrote {args.write_discrepancy}")
        return 0
    sampler = SamplerSpec(chains=args.chains, warmup=args.warmup, draws=args.draws, seed=args.seed)
    settings = validate.Settings(evidence=args.evidence, known=known, group=args.group,
                                 discrepancy=not args.no_discrepancy, sampler=sampler)
    tests = args.tests.split(",") if args.tests else None

    def progress(i, n, r):
        mark = "covered" if r["covered90"] else "MISSED "
        diag = "" if r["diagnostics_passed"] else "  DIAGNOSTICS FAIL"
        print(f"  [{i:2d}/{n}] {r['test_id']:<9}{r['group']:<14} truth {r['truth_kmh']:5.1f}  median "
              f"{r['median_kmh']:5.1f}  90 % {r['lo90_kmh']:5.1f} to {r['hi90_kmh']:5.1f}  {mark}{diag}", flush=True)

    print(f"Leave-one-out reconstruction of the IIHS barrier tests: evidence {settings.evidence}, "
          f"group {settings.group}, known {', '.join(known) or 'none'}, "
          f"discrepancy {'on' if settings.discrepancy else 'off'}")
    from .batch import executor

    with executor(args.workers, args.scheduler) as ex:
        table, summary = validate.validate(settings, tests=tests, progress=None if args.no_progress else progress,
                                           executor=ex)
    print(validate.format_summary(summary))
    out = Path(args.out)
    validate.write_outputs(table, summary, out)
    print(f"\nWrote validation.csv, validation.json, pit.png, intervals.png to {out}/")
    failed = summary["all"]["diagnostics_failed"]
    if failed and not args.allow_unreliable:
        print(f"\nexit status 1: diagnostics failed in {failed} reconstruction(s) (--allow-unreliable to exit 0)",
              file=sys.stderr)
        return 1
    return 0


def add_validate_arguments(p):
    p.add_argument("--evidence", default="dv_yaw", choices=("dv_yaw", "dvlong_departure"),
                   help="evidence set: video ΔV_long, ΔV_lat and yaw rate (default), or an EDR ΔV_long and a "
                        "departure angle (the paper's example)")
    p.add_argument("--known", help="comma-separated inputs treated as exact: radius_of_gyration (the test's own "
                                   "k, which no reconstructionist has), impact_centre")
    p.add_argument("--group", default="known", choices=("known", "open"),
                   help="known: the printed sideswipe group; open: the mixture, reporting P(sideswipe)")
    p.add_argument("--no-discrepancy", action="store_true", help="treat rigid-body PIM as exact")
    p.add_argument("--tests", help="comma-separated test ids (default: all 41)")
    p.add_argument("--chains", type=int, default=4)
    p.add_argument("--warmup", type=int, default=500)
    p.add_argument("--draws", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/validate", help="output folder (default out/validate)")
    from .batch import add_executor_arguments

    add_executor_arguments(p)  # one fold per task: --workers N (local dask cluster) or --scheduler ADDRESS
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--allow-unreliable", action="store_true", help="exit 0 even when diagnostics fail")
    p.add_argument("--write-discrepancy", metavar="FILE",
                   help="instead: estimate the model discrepancy on all barrier tests and write it to FILE "
                        "(the shipped src/bayes_sideswipe/data/discrepancy-iihs-barrier-v1.yaml)")
    p.set_defaults(func=_validate)


def _batch(args):
    from . import batch

    return batch.run_cli(args)


def add_batch_arguments(p):
    """``batch CASES...``: many cases, serially or on dask (docs/batch.md). No JAX or dask imported here."""
    from .batch import add_executor_arguments

    p.add_argument("cases", nargs="+", metavar="CASES",
                   help="case files, folders of *.yaml files, or globs (quoted, e.g. 'cases/*.yaml')")
    p.add_argument("--out", default="out", help="output root: each case in OUT/<file stem>/ (default out)")
    p.add_argument("--summary", metavar="CSV", help="summary table (default OUT/batch-summary.csv)")
    add_executor_arguments(p)
    p.add_argument("--seed", type=int, help="override every case's sampler seed")
    p.add_argument("--chains", type=int)
    p.add_argument("--draws", type=int)
    p.add_argument("--warmup", type=int)
    p.add_argument("--redo", action="store_true", help="rerun cases whose outputs already exist")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--allow-unreliable", action="store_true",
                   help="exit 0 when no case failed, even if some are unreliable (their rows say so)")
    p.set_defaults(func=_batch)


def _sbc(args):
    import dataclasses
    import json
    import time

    from .batch import executor
    from .case import load_case

    case = load_case(args.case)  # validation first, before JAX is imported
    sampler = dataclasses.replace(case.sampler, chains=args.chains, warmup=args.warmup or args.draws, draws=args.draws)
    from .calibration import format_calibration, simulate_and_reconstruct

    t0 = time.perf_counter()
    with executor(args.workers, args.scheduler) as ex:
        cal = simulate_and_reconstruct(case, args.sims, seed=args.seed, sampler=sampler, executor=ex)
    print(format_calibration(cal, f"{args.case}: ") + f"\n  {time.perf_counter() - t0:.0f} s "
          f"({args.chains} chains x {sampler.warmup} + {args.draws}, {ex.description})")
    if args.out:
        from ._io import write_text_atomic

        doc = {"case": args.case, "case_sha256": case.sha256, "site": cal.site, "seed": args.seed,
               "sampler": dataclasses.asdict(sampler), "n_rank": cal.n_rank, "ranks": cal.ranks.tolist(),
               "coverage": {str(p): c for p, c in cal.coverage().items()},
               "rank_uniformity_p": {"5": cal.rank_uniformity_p(), "10": cal.rank_uniformity_p(10)}}
        write_text_atomic(args.out, json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


def add_sbc_arguments(p):
    """``sbc --case FILE``: simulation-based calibration of a case, serially or on dask."""
    from .batch import add_executor_arguments

    p.add_argument("--case", required=True, help="case file (YAML); its first unknown speed is calibrated")
    p.add_argument("--sims", type=int, default=100, help="number of simulations (default 100)")
    p.add_argument("--chains", type=int, default=2)
    p.add_argument("--draws", type=int, default=500)
    p.add_argument("--warmup", type=int, help="default: as many as --draws")
    p.add_argument("--seed", type=int, default=11, help="seed of the prior draws (simulation i samples with "
                                                        "the case's seed + 1000 + i)")
    p.add_argument("--out", metavar="JSON", help="also write ranks and coverage to this file")
    add_executor_arguments(p)  # one simulation per task
    p.set_defaults(func=_sbc)


def build_parser():
    parser = argparse.ArgumentParser(prog="bayes-sideswipe", description="Probabilistic reconstruction of vehicle collisions with planar impact mechanics.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("reproduce", help="reproduce IIHS test CF11002 (Table 2): measured vs predicted")
    p.set_defaults(func=_reproduce)
    add_reconstruct_arguments(sub.add_parser("reconstruct", help="posterior pre-impact speeds for a case file"))
    from . import analysis, check_report, doe, prior_update, sweep, synthetic, video

    p = sub.add_parser("priors", help="population priors: hierarchical fit through the PIM likelihood (docs/hierarchical.md)")
    prior_update.add_cli_arguments(p)
    p.set_defaults(func=prior_update.run_cli)

    analysis.add_cli_arguments(sub.add_parser(
        "analyze", help="outliers (3 sigma), ANOVA, sideswipe classification, Appendix 2 summary rows"))

    check_report.add_cli_arguments(sub.add_parser(
        "check", help="model criticism on crash tests: where PIM fails, which effect is missing, what to measure"))
    synthetic.add_cli_arguments(sub.add_parser(
        "synthetic", help="a synthetic barrier-test database, optionally with a hidden effect (for check)"))

    sweep.add_cli_arguments(sub.add_parser(
        "sweep", help="detection power of check against hidden-effect size on synthetic databases (serial or dask)"))

    video.main_args(sub.add_parser("video", help="post-impact Vx, Vy, Omega from a tracked overhead video (Figs. 5-8)"))

    doe.add_cli_arguments(sub.add_parser("doe", help="DOE main effects (Tables 3, 4; Figs. 9-12) and Sobol indices"))
    add_validate_arguments(sub.add_parser(
        "validate", help="leave-one-out reconstruction of the IIHS barrier tests: coverage, error, width"))
    add_batch_arguments(sub.add_parser(
        "batch", help="reconstruct many case files (serial or dask): per-case outputs and one summary CSV"))
    add_sbc_arguments(sub.add_parser(
        "sbc", help="simulation-based calibration of a case: coverage and rank uniformity (serial or dask)"))
    p = sub.add_parser("appendix2", help="radius of gyration reproducing each Appendix 2 barrier test")
    p.add_argument("--write-body-styles", metavar="FILE",
                   help="write the per-body-style default radii of gyration (the shipped "
                        "data/radius-of-gyration-by-body-style.yaml) instead of the table")
    p.set_defaults(func=_appendix2)
    return parser


def main(argv=None):
    return _run(build_parser().parse_args(argv))


def _run(args):
    from .errors import BayesSideswipeError

    try:
        return args.func(args)
    except BayesSideswipeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
