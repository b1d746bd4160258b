"""Write a :class:`~bayes_sideswipe.reconstruct.Reconstruction` to disk: :func:`write_outputs`.

One output folder per reconstruction::

    posterior.nc            arviz DataTree (NetCDF, h5netcdf), provenance in the root attrs
    resolved_case.yaml      the case exactly as used (defaults filled), with a header comment
    summary.json            ``rec.summary`` (strict JSON: no NaN, no numpy types)
    speeds.png              posterior of each unknown speed vs its uniform prior
    collision_parameters.png  e, mu/mu0 (%), Gamma (deg): posterior vs prior
    rank.png                rank histograms per chain of every sampled site
    pair.png                each unknown speed vs mu/mu0 and vs Gamma
    evidence.png            each evidence item vs its prior and posterior predictive
    report.typ              typst source of the report (templates/report.typ, unchanged)
    report-data.json        every number and text the report prints, pre-formatted
    report.pdf              the expert report

Atomicity: everything is first written into a hidden staging folder inside
``outdir`` (same file system), and only when every file, the PDF included, has
been produced are they moved into place with :func:`os.replace`. A failure
midway removes the staging folder and leaves ``outdir`` as it was.

Escaping: the typst source contains no user text at all. Case names,
descriptions, assumptions, the command line... travel in
``report-data.json``, which the template reads with typst's ``json()``; a
string read that way is shown as text, never parsed as markup, so ``#``,
``*``, ``_``, ``$``, ``<``, ``@`` in a name are printed as typed.

Units: SI inside (``rec`` and ``posterior.nc``); the report and figures show
speeds and delta-V in km/h (headline speeds also in mph), angles in degrees,
yaw rates in deg/s, mu/mu0 in %.
"""

import datetime as _dt
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from . import __version__
from .units import MS_TO_KMH, MS_TO_MPH, RAD_TO_DEG


STATUS_RELIABLE = "RESULT RELIABLE"
STATUS_UNRELIABLE = "RESULT UNRELIABLE — do not use these intervals"
STATUS_NOT_VALIDATED = "SOUND IN ITS MODEL — NOT VALIDATED ON REAL CRASHES"

FIGURES = ("speeds", "collision_parameters", "rank", "pair", "evidence")
DPI = 150
# zlib level 1: the PNGs are a few per cent larger, their encoding (a tenth of the report's time) a quarter
PNG_OPTIONS = {"dpi": DPI, "pil_kwargs": {"compress_level": 1}}

# Display of each evidence kind: (scale from SI, unit, decimals).
_KIND_DISPLAY = {
    "speed": (MS_TO_KMH, "km/h", 1),
    "delta_v_long": (MS_TO_KMH, "km/h", 1),
    "delta_v_lat": (MS_TO_KMH, "km/h", 1),
    "delta_v": (MS_TO_KMH, "km/h", 1),
    "post_speed": (MS_TO_KMH, "km/h", 1),
    "departure_angle": (RAD_TO_DEG, "deg", 1),
    "yaw_rate": (RAD_TO_DEG, "deg/s", 1),
    "rest_x": (1.0, "m", 2), "rest_y": (1.0, "m", 2), "path_x": (1.0, "m", 2), "path_y": (1.0, "m", 2),
    "rest_heading": (RAD_TO_DEG, "deg", 1), "travel_distance": (1.0, "m", 1),
}
_KIND_NAMES = {
    "speed": "pre-impact speed",
    "delta_v_long": "ΔV longitudinal",
    "delta_v_lat": "ΔV lateral",
    "delta_v": "ΔV magnitude",
    "post_speed": "post-impact speed",
    "departure_angle": "departure angle",
    "yaw_rate": "post-impact yaw rate",
    "rest_x": "rest position x", "rest_y": "rest position y", "path_x": "path point x", "path_y": "path point y",
    "rest_heading": "heading at rest", "travel_distance": "travel distance to rest",
}
# Collision parameters: (label, scale from SI, unit, decimals).
_PARAM_DISPLAY = {
    "e": ("e (restitution)", 1.0, "", 3),
    "mu_frac": ("μ/μ₀ (impulse ratio)", 100.0, "%", 1),
    "gamma": ("Γ (contact-surface angle)", RAD_TO_DEG, "deg", 1),
    "mu_ns": ("non-sideswipe μ/μ₀", 100.0, "%", 2),
}


# --------------------------------------------------------------------------
# public


def write_outputs(rec, outdir, *, resolved_case, command, reference=None, reference_label="reference", helper=None):
    """Write the posterior, the resolved case, the summary, the figures and the PDF report.

    **Arguments:**

    - ``rec``: a :class:`~bayes_sideswipe.reconstruct.Reconstruction`.
    - ``outdir``: output folder, created if missing. Existing files of the
      same names are replaced, others are left alone.

    **Other arguments:**

    - ``resolved_case``: the case as used, a plain mapping (defaults filled);
      written to ``resolved_case.yaml`` and reprinted in the report's appendix.
    - ``command``: the command line that produced ``rec`` (printed in the report).
    - ``reference``: optional ``{vehicle name: speed in km/h}`` of reference
      values (e.g. a published reconstruction) to mark on ``speeds.png`` and
      print beside the posterior; nothing is ever looked up by case name.
    - ``reference_label``: what the reference values are called ("paper", ...).
    - ``helper``: a :func:`figure_helper` to draw some figures in parallel (optional; the files are the same).

    **Returns** ``{name: Path}`` of every file written (``posterior``,
    ``resolved_case``, ``summary``, ``report``, ``report_source``,
    ``report_data`` and one entry per figure).
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    reference = {str(k): float(v) for k, v in (reference or {}).items()}
    unknown = sorted(set(reference) - set(rec.summary["speeds"]))
    if unknown:
        raise ValueError(f"reference: no unknown speed of vehicle(s) {', '.join(map(repr, unknown))}; "
                         f"known: {', '.join(map(repr, rec.summary['speeds']))}")
    prov = provenance(rec, command)
    staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=outdir))
    try:
        names = {
            "posterior": "posterior.nc",
            "resolved_case": "resolved_case.yaml",
            "summary": "summary.json",
            **{f: f"{f}.png" for f in _figures(rec)},
            "report_data": "report-data.json",
            "report_source": "report.typ",
            "report": "report.pdf",
        }
        staged = {k: staging / v for k, v in names.items()}
        _write_posterior(rec.datatree, staged["posterior"], prov)
        _write_resolved_case(resolved_case, staged["resolved_case"], prov)
        staged["summary"].write_text(json.dumps(jsonable(rec.summary), indent=2, allow_nan=False) + "\n",
                                     encoding="utf-8")
        make_figures(rec, staging, reference=reference, reference_label=reference_label, helper=helper)
        data = report_data(rec, resolved_case=resolved_case, prov=prov, reference=reference,
                           reference_label=reference_label, figures={f: names[f] for f in _figures(rec)})
        staged["report_data"].write_text(json.dumps(data, indent=1, ensure_ascii=False, allow_nan=False),
                                         encoding="utf-8")
        staged["report_source"].write_text(template(), encoding="utf-8")
        _compile_pdf(staged["report_source"], staged["report"])
        for key in names:
            if not staged[key].is_file() or staged[key].stat().st_size == 0:
                raise RuntimeError(f"report: {names[key]} was not written")
        # Everything exists: move into place (os.replace is atomic per file).
        written = {}
        for key, name in names.items():
            os.replace(staged[key], outdir / name)
            written[key] = outdir / name
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def status_line(summary):
    """The report's verdict: :data:`STATUS_RELIABLE`, :data:`STATUS_NOT_VALIDATED` or :data:`STATUS_UNRELIABLE`.

    Reliable needs sound computation *and* a case inside what ``validate``
    measured on real crashes (:mod:`bayes_sideswipe.validated`).
    """
    if summary["problems"]:
        return STATUS_UNRELIABLE
    val = summary.get("validation")
    return STATUS_RELIABLE if val is None or val["validated"] else STATUS_NOT_VALIDATED


def format_kmh(value):
    """A speed in km/h as the report prints it (one decimal)."""
    return _num(value, 1)


def provenance(rec, command, *, created=None):
    """What produced ``rec``: flat string/number attributes for ``posterior.nc`` and the report."""
    s = rec.summary
    sampler = s["sampler"]
    created = created or _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0)
    return {
        "package": "bayes-sideswipe",
        "package_version": str(s.get("package_version", __version__)),
        "created_utc": created.isoformat(),
        "command": str(command),
        "case_name": str(s["case"]["name"]),
        "case_path": str(s["case"]["path"]),
        "case_sha256": str(s["case"]["sha256"]),
        "prior_name": str(s["priors"]["name"]),
        "prior_version": _attr(s["priors"]["version"]),
        "prior_groups": ", ".join(f"{g['name']} ({g['weight']:g})" for g in s["priors"]["groups"]),
        "seed": int(sampler["seed"]),
        "sampler": "NUTS (numpyro), dense mass matrix",
        "sampler_chains": int(sampler["chains"]),
        "sampler_warmup": int(sampler["warmup"]),
        "sampler_draws": int(sampler["draws"]),
        "sampler_chain_method": str(sampler["chain_method"]),
        "sampler_target_accept": float(sampler["target_accept"]),
        "trustworthy": int(not s["problems"]),
    }


def jsonable(obj):
    """``obj`` with numpy scalars/arrays and tuples turned into plain JSON types.

    Non-finite floats (an undefined ESS, say) become ``None``: strict JSON has no NaN.
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"summary: cannot write {type(obj).__name__} {obj!r} as JSON")


# --------------------------------------------------------------------------
# data files


def _attr(value):
    return "" if value is None else value


def _write_posterior(datatree, path, prov):
    dt = datatree.copy()  # shallow: the caller's tree keeps its attrs
    dt.attrs = {**dict(datatree.attrs), **{f"bayes_sideswipe_{k}": v for k, v in prov.items()}}
    dt.to_netcdf(path, engine="h5netcdf")


def _write_resolved_case(resolved_case, path, prov):
    import yaml

    header = (
        f"# Resolved case: the case file as used by bayes-sideswipe {prov['package_version']}, defaults filled in.\n"
        f"# Case file: {_one_line(prov['case_path'])}\n"
        f"# Case file sha256: {prov['case_sha256']}\n"
        f"# Written {prov['created_utc']} with prior {_one_line(prov['prior_name'])}, seed {prov['seed']}.\n"
    )
    body = yaml.safe_dump(jsonable(resolved_case), sort_keys=False, allow_unicode=True, width=100)
    path.write_text(header + body, encoding="utf-8")


def _one_line(text):
    return " ".join(str(text).split())


def _compile_pdf(source, output):
    import typst

    # Embedded fonts only, so that the PDF looks the same on every machine.
    typst.compile(str(source), output=str(output), root=str(source.parent), format="pdf",
                  ignore_system_fonts=True)


# --------------------------------------------------------------------------
# figures


def _figure(width, height):
    # No pyplot: no global state, no GUI backend, safe in threads and notebooks.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _draws(rec, site):
    return np.asarray(rec.datatree["posterior"][site])  # (chain, draw), SI


def _speed_entries(rec):
    """(vehicle name, site, summary entry) of each unknown speed, in case order."""
    return [(name, entry["site"], entry) for name, entry in rec.summary["speeds"].items()]


def _figures(rec):
    """The figures of this reconstruction: :data:`FIGURES`, and ``scene`` when the case has scene evidence."""
    from .inference import drag_sites

    return FIGURES + (("scene",) if drag_sites(rec.case) else ())


def make_figures(rec, folder, *, reference=None, reference_label="reference", helper=None):
    """Write the PNG figures into ``folder`` (:func:`_figures`); returns ``{name: Path}``.

    ``helper``: a :func:`figure_helper`, which draws :data:`HELPER_FIGURES`
    while this process draws the others (the same files, byte for byte); a
    figure it fails to deliver is drawn here.
    """
    folder = Path(folder)
    out = {name: folder / f"{name}.png" for name in _figures(rec)}
    sent = {}
    if helper is not None:
        for name in (n for n in HELPER_FIGURES if n in out):
            try:
                sent[name] = helper.submit(_draw_figure, rec, name, out[name], reference, reference_label)
            except Exception:  # a broken or shut-down helper (or rec not picklable): drawn here instead
                break
    for name in out:
        if name not in sent:
            _draw_figure(rec, name, out[name], reference, reference_label)
    for name, future in sent.items():
        try:
            future.result()
        except Exception:  # the helper died or could not take rec: this process draws it (and raises a real error)
            _draw_figure(rec, name, out[name], reference, reference_label)
    return out


def _draw_figure(rec, name, path, reference, reference_label):
    fig = figure_makers(rec, reference=reference, reference_label=reference_label)[name]()
    fig.savefig(path, **PNG_OPTIONS)


HELPER_FIGURES = ("rank", "speeds")
"""What a :func:`figure_helper` draws: about half the drawing time of the pickup case (rank 1.3 s, speeds 0.5 s
of 3.6 s: matplotlib's text layout and rendering run under the GIL, so threads would not overlap)."""


def figure_helper():
    """One helper process (spawned, so no fork of a process running JAX's threads) that draws figures for
    :func:`make_figures`; it imports what it needs as soon as it starts, so a caller that starts it before the
    reconstruction has it ready when the report is written (issue 12). None if no process can be started.
    The caller shuts it down (``helper.shutdown()``)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    try:
        helper = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                     initializer=_helper_imports)
        helper.submit(int)  # start the process now, not at the first figure
    except Exception:  # e.g. no process may be spawned here: the figures are drawn in this process
        return None
    return helper


def _helper_imports():
    import importlib

    # The figures' matplotlib, and what unpickling a Reconstruction imports (JAX, numpyro, arviz).
    for module in ("matplotlib.backends.backend_agg", "matplotlib.figure", f"{__package__}.reconstruct"):
        importlib.import_module(module)


def figure_makers(rec, *, reference=None, reference_label="reference"):
    """``{name: function returning its Figure}`` of :func:`_figures` (``make_figures``; ``bench/bench_report.py``)."""
    makers = {
        "speeds": lambda: _fig_speeds(rec, reference or {}, reference_label),
        "collision_parameters": lambda: _fig_collision(rec),
        "rank": lambda: _fig_rank(rec),
        "pair": lambda: _fig_pair(rec),
        "evidence": lambda: _fig_evidence(rec),
        "scene": lambda: _fig_scene(rec),
    }
    return {k: v for k, v in makers.items() if k in _figures(rec)}


def _fig_speeds(rec, reference, reference_label):
    entries = _speed_entries(rec)
    n = max(1, len(entries))
    fig = _figure(7.5, 2.9 * n)
    axes = np.atleast_1d(fig.subplots(n, 1, squeeze=False)[:, 0])
    for ax, (name, site, entry) in zip(axes, entries):
        x = _draws(rec, site).ravel() * MS_TO_KMH
        lo90, hi90 = entry["kmh"]["eti90"]
        median = entry["kmh"]["median"]
        lsq = entry["least_squares_kmh"]
        prior_lo, prior_hi = entry["prior_kmh"]
        marks = [lsq, *entry["least_squares_range_kmh"]] + ([reference[name]] if name in reference else [])
        # Zoom on the posterior, widened to show the least-squares point and
        # any reference: the prior range (0-250 km/h) would squash the posterior.
        span = max(np.ptp(x), 1.0)
        left = min(x.min(), *marks) - 0.15 * span
        right = max(x.max(), *marks) + 0.15 * span
        left, right = max(left, prior_lo - 0.02 * span), min(right, prior_hi + 0.02 * span)
        # stairs: one artist where ax.hist draws 50 bars (each laid out and drawn; issue 12)
        counts, edges = np.histogram(x, bins=50, range=(left, right), density=True)
        ax.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.55, label=f"posterior ({x.size} draws)")
        ax.axvspan(lo90, hi90, color="tab:blue", alpha=0.12, label=f"90 % interval {lo90:.1f} to {hi90:.1f} km/h")
        ax.axvline(median, color="tab:blue", lw=2, label=f"posterior median {median:.1f} km/h")
        ax.hlines(1 / (prior_hi - prior_lo), max(left, prior_lo), min(right, prior_hi), color="0.3", ls=":", lw=1.5,
                  label=f"prior: uniform {prior_lo:.0f} to {prior_hi:.0f} km/h")
        lsq_lo, lsq_hi = entry["least_squares_range_kmh"]
        if lsq_hi - lsq_lo > 0.05:
            ax.axvspan(lsq_lo, lsq_hi, ymin=0, ymax=0.06, color="tab:orange", alpha=0.8,
                       label=f"least-squares range {lsq_lo:.1f} to {lsq_hi:.1f} km/h")
        ax.axvline(lsq, color="tab:orange", lw=1.8, ls="--", label=f"least squares {lsq:.1f} km/h")
        if name in reference:
            ax.axvline(reference[name], color="tab:red", lw=1.5, ls="-.",
                       label=f"{reference_label} {reference[name]:.1f} km/h")
        ax.set_xlim(left, right)
        ax.set_title(f"Pre-impact speed of {name}", fontsize=11)
        ax.set_xlabel("speed (km/h)")
        ax.set_ylabel("density (1 / (km/h))")
        top = ax.secondary_xaxis("top", functions=(lambda v: v / MS_TO_KMH * MS_TO_MPH, lambda v: v / MS_TO_MPH * MS_TO_KMH))
        top.set_xlabel("speed (mph)", fontsize=8)
        top.tick_params(labelsize=8)
        ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    return fig


def _fig_scene(rec, n_paths=60, seed=0):
    """Scene plot: CG paths of posterior draws (spaghetti), measured rest positions with 1σ and 2σ ellipses,
    beside the speed posteriors."""
    import jax

    from matplotlib.patches import Ellipse

    from . import inference

    case, post = rec.case, rec.datatree["posterior"]
    shape, data = inference.case_shape(case, ()), inference.case_data(case)
    n_total = post.sizes["chain"] * post.sizes["draw"]
    pick = np.random.default_rng(seed).choice(n_total, size=min(n_paths, n_total), replace=False)
    sites = [s for s in inference.unknown_sites(case, rec.components) if s in post]
    draws = {s: np.asarray(post[s]).reshape(-1)[pick] for s in sites}
    # The mu/mu0 a draw used (its group's): as in reconstruct.
    group = np.asarray(post["group"]).reshape(-1)[pick]
    ss = np.array([c.sideswipe for c in rec.components])[group]
    draws["mu_frac"] = np.where(ss, draws.get("mu_frac", 1.0), draws.get("mu_ns", 1.0))

    def paths(values):
        speeds = inference._speeds(shape, data, values)
        res = inference.physics(shape, data, speeds, values["e"], values["mu_frac"], values["gamma"], values)
        return {i: p.position for i, (_, p) in inference.scene_paths(shape, data, res, values).items()}

    tracks = jax.jit(jax.vmap(paths))({k: np.asarray(v, dtype=float) for k, v in draws.items()})
    entries = _speed_entries(rec)
    fig = _figure(11, 4.6)
    grid = fig.add_gridspec(max(1, len(entries)), 2, width_ratios=[2.2, 1])
    ax = fig.add_subplot(grid[:, 0])
    colours = ["tab:blue", "tab:orange", "tab:green"]
    for i, xy in tracks.items():
        xy = np.asarray(xy)
        name, col = case.vehicles[i].name, colours[i % 3]
        for k in range(xy.shape[0]):
            ax.plot(xy[k, :, 0], xy[k, :, 1], color=col, lw=0.6, alpha=0.25,
                    label=f"{name}: CG path, {xy.shape[0]} posterior draws" if k == 0 else None)
        ax.plot(xy[:, -1, 0], xy[:, -1, 1], ".", color=col, ms=3)
        rest = {e.kind: e for e in case.evidence if e.vehicle == i and e.kind in ("rest_x", "rest_y")}
        if len(rest) == 2:
            x, y = rest["rest_x"], rest["rest_y"]
            for k, ls in ((1, "-"), (2, "--")):
                ax.add_patch(Ellipse((x.value, y.value), 2 * k * x.sigma, 2 * k * y.sigma, fill=False, color="k",
                                     ls=ls, lw=1))
            ax.plot(x.value, y.value, "k+", ms=9, label=f"{name}: measured rest (1σ, 2σ)")
        for e in case.evidence:
            if e.vehicle == i and e.kind == "path_x":
                ax.plot(*e.point, "kx", ms=6)
    ax.plot(*case.impact_point, "r*", ms=11, label="point of impact")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m), scene frame")
    ax.set_ylabel("y (m)")
    ax.set_title("Post-impact paths to rest (posterior draws)", fontsize=11)
    ax.legend(fontsize=7, loc="best")
    for row, (name, site, entry) in enumerate(entries):
        a = fig.add_subplot(grid[row, 1])
        x = _draws(rec, site).ravel() * MS_TO_KMH
        a.hist(x, bins=40, density=True, color="tab:blue", alpha=0.6)
        lo, hi = entry["kmh"]["eti90"]
        a.axvspan(lo, hi, color="tab:blue", alpha=0.12)
        a.set_title(f"{name}: {entry['kmh']['median']:.1f} km/h, 90 % {lo:.1f}-{hi:.1f}", fontsize=9)
        a.set_xlabel("pre-impact speed (km/h)", fontsize=8)
        a.tick_params(labelsize=7)
    return fig


def _fig_collision(rec):
    fig = _figure(10, 3.5)
    axes = fig.subplots(1, 3)
    c = rec.case.collision
    bounds = {"e": c.e_bounds, "mu_frac": c.mu_frac_bounds, "gamma": c.gamma_bounds}
    for ax, site in zip(axes, ("e", "mu_frac", "gamma")):
        label, scale, unit, _ = _PARAM_DISPLAY[site]
        if site not in _sampled(rec):
            ax.text(0.5, 0.5, f"{label}\nnot sampled: fixed at {_fixed_text(site)}", ha="center", va="center",
                    transform=ax.transAxes, fontsize=9)
            ax.set_axis_off()
            continue
        post = _draws(rec, site).ravel() * scale
        prior = np.asarray(rec.prior_draws[site]) * scale
        lo, hi = (b * scale for b in bounds[site])
        lsq = rec.summary["collision"][site].get("least_squares")
        if lsq is not None:
            lsq *= 100.0 if site == "mu_frac" else 1.0  # the summary holds e, mu_frac as fractions, gamma in deg
        # Zoom on where the prior and posterior are (a narrow Γ prior in 0-90 deg
        # would be one bar), but never beyond the case bounds.
        ends = [np.quantile(prior, [0.002, 0.998]), np.quantile(post, [0.002, 0.998])]
        left = min(x[0] for x in ends + [[lsq]] if x[0] is not None)
        right = max(x[-1] for x in ends + [[lsq]] if x[-1] is not None)
        pad = 0.08 * (right - left) or 0.05 * (hi - lo)
        lo, hi = max(lo, left - pad), min(hi, right + pad)
        # A point mass (mu = mu0 under the non-sideswipe group: exactly 100 %)
        # has no density: draw the continuous part, scaled to its share, and
        # say how much probability sits on the point.
        for draws, kw in ((prior, dict(fill=False, color="0.35", lw=1.5, label="prior (case bounds)")),
                          (post, dict(fill=True, color="tab:blue", alpha=0.55, label="posterior"))):
            atom = np.isclose(draws, 1.0 * scale, rtol=0, atol=1e-12) if site == "mu_frac" else np.zeros(draws.size, bool)
            cont = draws[~atom]
            if cont.size:
                w = np.full(cont.size, 1.0 / (draws.size * (hi - lo) / 40))
                ax.stairs(*np.histogram(cont, bins=40, range=(lo, hi), weights=w), **kw)  # one artist (as above)
            if atom.any():
                ax.annotate(f"{kw['label'].split(' ')[0]}: P(μ/μ₀ = 100 %) = {atom.mean():.2f}",
                            xy=(hi, 0), xytext=(0.04, 0.72 if kw["fill"] else 0.85),
                            textcoords="axes fraction", ha="left", fontsize=7.5, color=kw["color"],
                            arrowprops=dict(arrowstyle="->", color=kw["color"], lw=1))
        med = np.median(post)
        nd = _PARAM_DISPLAY[site][3]
        u = f" {unit}" if unit else ""
        ax.axvline(med, color="tab:blue", lw=2, label="posterior median")
        title = f"posterior median {med:.{nd}f}{u}"
        if lsq is not None:
            ax.axvline(lsq, color="tab:orange", lw=1.8, ls="--", label="least squares")
            title += f"\nleast squares {lsq:.{nd}f}{u}"
        ax.set_title(title, fontsize=8.5)
        ax.set_xlim(lo, hi)
        ax.set_xlabel(f"{label}" + (f" ({unit})" if unit else " (–)"))
        ax.set_ylabel("density" + (f" (1/{unit})" if unit else ""))
    handles, labels = next(ax for ax in axes if ax.axison).get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    fig.suptitle("Collision parameters: posterior vs prior", fontsize=11)
    return fig


def _sampled(rec):
    """Sites of the posterior that were sampled (speeds, e, Γ and, unless fixed, μ/μ₀)."""
    return list(rec.diagnostics.rhat)


def _fixed_text(site):
    return "100 % (μ = μ₀, the non-sideswipe definition)" if site == "mu_frac" else "its case value"


def _site_label(rec, site):
    for name, s, _ in _speed_entries(rec):
        if s == site:
            return f"speed of {name} (km/h)"
    if site not in _PARAM_DISPLAY:  # an uncertain vehicle input, an effect parameter or a drag factor: SI
        return site
    label, _, unit, _ = _PARAM_DISPLAY[site]
    return f"{label}" + (f" ({unit})" if unit else "")


def _fig_rank(rec, bins=20):
    from scipy import stats

    sites = list(rec.diagnostics.rhat)
    n = len(sites)
    ncols = 2 if n > 1 else 1
    nrows = math.ceil(n / ncols)
    fig = _figure(9, 2.3 * nrows)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax, site in zip(axes, sites):
        draws = _draws(rec, site)
        chains, per_chain = draws.shape
        ranks = stats.rankdata(draws.ravel()).reshape(draws.shape)
        edges = np.linspace(0.5, draws.size + 0.5, bins + 1)
        # Under convergence each chain's ranks are uniform: counts ~ Binomial(draws, 1/bins).
        lo, hi = stats.binom.ppf([0.005, 0.995], per_chain, 1 / bins)
        ax.axhspan(lo, hi, color="0.85", label="99 % band if uniform")
        ax.axhline(per_chain / bins, color="0.4", lw=1)
        for k in range(chains):
            counts, _ = np.histogram(ranks[k], bins=edges)
            ax.stairs(counts, edges, lw=1.4, label=f"chain {k}")
        ax.set_title(f"{_site_label(rec, site)}   R-hat {rec.diagnostics.rhat[site]:.3f}", fontsize=9)
        ax.set_xlabel("rank of draw among all chains")
        ax.set_ylabel("draws per bin")
        ax.set_xlim(edges[0], edges[-1])
    for ax in axes[n:]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 6), fontsize=8)
    fig.suptitle("Rank plots per chain (flat = chains agree)", fontsize=11)
    return fig


def _fig_pair(rec):
    entries = _speed_entries(rec)
    n = max(1, len(entries))
    params = [(p, sc, xl) for p, sc, xl in (("mu_frac", 100.0, "μ/μ₀ (%)"), ("gamma", RAD_TO_DEG, "Γ (deg)"))
              if p in _sampled(rec)]
    fig = _figure(4.5 * len(params), 3.2 * n)
    axes = fig.subplots(n, len(params), squeeze=False)
    diverging = np.asarray(rec.datatree["sample_stats"]["diverging"]).ravel().astype(bool)
    lsq = rec.summary["least_squares"]["values"]
    for row, (name, site, entry) in zip(axes, entries):
        v = _draws(rec, site).ravel() * MS_TO_KMH
        for ax, (p, sc, xl) in zip(row, params):
            x = _draws(rec, p).ravel() * sc
            lsq_x = lsq[p] * sc if p in lsq else None
            ax.scatter(x[~diverging], v[~diverging], s=4, alpha=0.35, color="tab:blue", lw=0,
                       label="posterior draw")
            if diverging.any():
                ax.scatter(x[diverging], v[diverging], s=10, color="tab:red", lw=0,
                           label=f"divergent ({diverging.sum()})")
            if lsq_x is not None and site in lsq:
                ax.scatter([lsq_x], [lsq[site] * MS_TO_KMH], marker="*", s=140, color="tab:orange",
                           edgecolor="k", lw=0.6, zorder=5, label="least squares")
            ax.set_xlabel(xl)
            ax.set_ylabel(f"speed of {name} (km/h)")
    # One legend below the panels, as the other figures: a legend per panel at loc="best" searched the
    # 4000 draws for a free corner, 0.5-0.7 s of this figure's 1.7 s (issue 12)
    legend = {}  # label -> handle, each label once
    for ax in axes.ravel():
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(list(legend.values()), list(legend), loc="outside lower center", ncol=len(legend), fontsize=8)
    fig.suptitle("Unknown speeds against the collision parameters (posterior draws)", fontsize=11)
    return fig


def _evidence_rows(rec):
    """Per evidence item: kind, vehicle name, display scale/unit/decimals, summary entry."""
    rows = []
    for i, entry in enumerate(rec.summary["evidence"]):
        item = rec.case.evidence[i] if i < len(rec.case.evidence) else None
        kind = item.kind if item is not None else entry["label"].split("[", 1)[0]
        vehicle = rec.case.vehicles[item.vehicle].name if item is not None else entry["label"].split("[", 1)[-1][:-1]
        scale, unit, nd = _KIND_DISPLAY.get(kind, (1.0, "SI", 3))
        rows.append({"kind": kind, "vehicle": vehicle, "scale": scale, "unit": unit, "nd": nd, "entry": entry,
                     "source": getattr(item, "source", "") or ""})
    return rows


def _fig_evidence(rec):
    rows = _evidence_rows(rec)
    n = max(1, len(rows))
    ncols = min(n, 2)
    nrows = math.ceil(n / ncols)
    fig = _figure(9, 1.9 * nrows + 0.6)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax, r in zip(axes, rows):
        e, k = r["entry"], r["scale"]
        obs, sigma = e["observed"] * k, e["sigma"] * k
        pr = [x * k for x in e["prior_predictive_90"]]
        po = [x * k for x in e["posterior_predictive_90"]]
        ax.plot(pr, [2, 2], color="0.45", lw=6, solid_capstyle="butt", label="prior predictive 90 %")
        ax.plot(po, [1, 1], color="tab:blue", lw=6, solid_capstyle="butt", label="posterior predictive 90 %")
        if po[1] - po[0] == 0:
            ax.plot(po[0], 1, "|", color="tab:blue", ms=14, mew=3)
        ax.errorbar([obs], [0], xerr=[sigma], fmt="o", color="k", capsize=4, label="observed ± 1σ")
        ax.axvline(obs, color="k", lw=0.7, ls=":")
        ax.set_yticks([0, 1, 2], ["observed", "posterior", "prior"], fontsize=8)
        ax.set_ylim(-0.7, 2.7)
        ax.set_xlabel(f"{_KIND_NAMES.get(r['kind'], r['kind'])} ({r['unit']})", fontsize=9)
        ax.set_title(f"{_KIND_NAMES.get(r['kind'], r['kind'])}, {r['vehicle']}: "
                     f"posterior p = {e['posterior_p']:.2f}, prior p = {e['prior_p']:.2f}", fontsize=8.5)
        ax.grid(axis="x", alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8)
    fig.suptitle("Evidence: observed vs what the model predicts (each in its own unit)", fontsize=11)
    return fig


# --------------------------------------------------------------------------
# report data (every string the PDF prints, formatted here)


def _num(value, nd):
    if value is None or not math.isfinite(float(value)):
        return "—"
    text = f"{float(value):.{nd}f}"
    return "0" + text[2:] if text.startswith("-0") and float(text) == 0 else text.replace("-", "−")


def _interval(pair, nd, unit=""):
    return f"{_num(pair[0], nd)} to {_num(pair[1], nd)}" + (f" {unit}" if unit else "")


def _cell(text, style=None):
    return {"text": str(text), "style": style} if style else str(text)


def _table(header, rows, widths, align=None):
    return {"header": [str(h) for h in header], "rows": rows, "widths": widths,
            "align": align or ["left"] + ["right"] * (len(header) - 1)}


def _site_display(rec, site):
    for name, s, _ in _speed_entries(rec):
        if s == site:
            return f"speed of {name}"
    return {"e": "e", "mu_frac": "μ/μ₀", "gamma": "Γ"}.get(site, site)


def _resolved_vehicle(resolved_case, name):
    for v in (resolved_case or {}).get("vehicles", []) or []:
        if isinstance(v, dict) and v.get("name") == name:
            return v
    return {}


def report_data(rec, *, resolved_case, prov, reference, reference_label, figures):
    import yaml

    s = rec.summary
    case = rec.case
    problems = [str(p) for p in s["problems"]]
    warnings = [str(w) for w in s["warnings"]] + report_checks(rec)
    val = s.get("validation") or {}
    reliable = not problems and val.get("validated", True)
    validation = ([f"Validated error rate: {val['statement']}."] if val.get("statement") else []) + [
        f"Not validated: {r}." for r in val.get("reasons", [])]
    disc = s.get("discrepancy") or {}
    if disc.get("on"):
        from .reconstruct import discrepancy_text

        per = "; ".join(f"{g}: {discrepancy_text(chans)}" for g, chans in disc["groups"].items())
        validation.append(f"Model discrepancy added to each evidence sigma in quadrature (SI units; "
                          f"{disc['source']}): {per}.")
    sampler = s["sampler"]

    meta = [
        ["Case", s["case"]["name"]],
        ["Description", getattr(case, "description", "") or "—"],
        ["Case file", s["case"]["path"]],
        ["Case file SHA-256", _cell(s["case"]["sha256"], "mono")],
        ["Report date", prov["created_utc"].split("T")[0] + f" (UTC {prov['created_utc']})"],
        ["Software", f"bayes-sideswipe {prov['package_version']}"],
        ["Command", _cell(prov["command"], "mono")],
        ["Prior", f"{prov['prior_name']} (version {prov['prior_version']}); groups {prov['prior_groups']}"],
        ["Sampler", f"NUTS (numpyro): {sampler['chains']} chains × ({sampler['warmup']} warm-up + "
                    f"{sampler['draws']} draws), target acceptance {sampler['target_accept']:g}, "
                    f"chain method {sampler['chain_method']}"],
        ["Seed", _cell(str(sampler["seed"]), "mono")],
    ]

    # headline: speeds
    ref_col = bool(reference)
    header = ["Vehicle", "Median", "90 % interval", "95 % interval", "Least squares", "LS range (non-uniqueness)"]
    if ref_col:
        header.append(reference_label)
    speed_rows = []
    for name, site, e in _speed_entries(rec):
        kmh, mph = e["kmh"], e["mph"]
        row = [
            _cell(name, "bold"),
            _cell(f"{format_kmh(kmh['median'])} km/h\n{_num(mph['median'], 1)} mph", "bold"),
            f"{_interval(kmh['eti90'], 1, 'km/h')}\n{_interval(mph['eti90'], 1, 'mph')}",
            f"{_interval(kmh['eti95'], 1, 'km/h')}\n{_interval(mph['eti95'], 1, 'mph')}",
            f"{format_kmh(e['least_squares_kmh'])} km/h\n{_num(e['least_squares_kmh'] / MS_TO_KMH * MS_TO_MPH, 1)} mph",
            _interval(e["least_squares_range_kmh"], 1, "km/h"),
        ]
        if ref_col:
            row.append(f"{format_kmh(reference[name])} km/h" if name in reference else "—")
        speed_rows.append(row)
    speeds = _table(header, speed_rows, ["auto", "auto", "1fr", "1fr", "auto", "1fr"] + (["auto"] if ref_col else []))
    lsq = s["least_squares"]
    lsq_note = (f"Least squares: minimum of Q = Σ((u − u_data)/σ)² over the same unknowns and bounds (the paper's "
                f"Eq. 7, weights 1/σ²), Q = {_sci(lsq['q'])}; {lsq['n_at_minimum']} of {lsq['n_starts']} random starts "
                f"reached that minimum, and the range is the spread of their speeds. A point estimate has no "
                f"uncertainty of its own; a wide range means the evidence does not fix the speed.")
    p_ss = s.get("p_sideswipe")
    prior_ss = sum(comp.weight for comp in rec.components if comp.sideswipe)
    p_sideswipe = None if p_ss is None else {
        "value": f"P(sideswipe | evidence) = {p_ss:.2f}",
        "note": f"(prior probability {prior_ss:.2f}; the posterior mean of the sideswipe group's share of the "
                f"mixture prior density at each draw).",
    }

    # inputs: vehicles
    veh_rows = []
    for v in case.vehicles:
        rv = _resolved_vehicle(resolved_case, v.name)
        if v.speed.known is None:
            speed = f"unknown; prior uniform {_num(v.speed.prior_low * MS_TO_KMH, 0)} to {_num(v.speed.prior_high * MS_TO_KMH, 0)} km/h"
        else:
            speed = f"known: {format_kmh(v.speed.known * MS_TO_KMH)} km/h"
        veh_rows.append([
            _cell(v.name, "bold"), _num(v.mass, 0), _num(v.inertia, 0), _num(v.heading * RAD_TO_DEG, 1),
            _num(v.d, 3), _num(v.phi * RAD_TO_DEG, 1), _num(getattr(v, "travel_angle", 0.0) * RAD_TO_DEG, 1), speed])
        note = rv.get("assumptions") or getattr(v, "assumptions", "") or "none stated"
        inertia = _one_line(rv.get("inertia_source") or getattr(v, "inertia_source", "")).rstrip(".")
        veh_rows.append({"span": f"Assumptions ({v.name}): {_one_line(note)}"
                                 + (f" — Yaw inertia from {inertia}." if inertia else "")})
        sds = {"mass": (1.0, "kg", 0), "radius_of_gyration": (1.0, "m", 3), "heading": (RAD_TO_DEG, "deg", 1),
               "d": (1.0, "m", 3), "phi": (RAD_TO_DEG, "deg", 1)}
        listed = [f"{n.replace('_', ' ')} ± {_num(sd * sds[n][0], sds[n][2])} {sds[n][1]}" for n, sd in v.uncertainty]
        veh_rows.append({"span": f"Standard uncertainties ({v.name}, sampled with the unknowns): "
                                 + (", ".join(listed) + "; every other input exact." if listed
                                    else "none: every input above is taken as exact.")})
    vehicles = _table(["Vehicle", "Mass (kg)", "Yaw inertia (kg·m²)", "Heading θ (deg)", "d (m)", "φ (deg)",
                       "Travel angle (deg)", "Pre-impact speed"], veh_rows,
                      ["auto", "auto", "auto", "auto", "auto", "auto", "auto", "1fr"],
                      ["left"] + ["right"] * 6 + ["left"])
    c = case.collision
    bounds = (f"e {_interval(c.e_bounds, 2)}; μ/μ₀ {_interval([x * 100 for x in c.mu_frac_bounds], 0, '%')}; "
              f"Γ {_interval([x * RAD_TO_DEG for x in c.gamma_bounds], 1, 'deg')} (test frame: from vehicle 1's heading "
              f"to the contact normal, toward its engaged side)")

    # priors
    pri = rec.priors or {}
    prior_meta = [
        ["Prior file", f"{pri.get('name', '—')} (version {pri.get('prior_version', '—')}, created "
                       f"{pri.get('created', '—')}, by bayes-sideswipe {pri.get('package_version', '—')})"],
        ["Source", str(pri.get("source", "—"))],
        ["Fit", str(pri.get("fit_method", "—"))],
        ["Outlier rule", str(pri.get("outlier_rule", "—"))],
        ["Database SHA-256", _cell(str(pri.get("database_sha256", "—")), "mono")],
        ["Case prior group", f"{c.prior_group}"],
        ["Case bounds", bounds],
    ]
    comp_rows = []
    for comp in rec.components:
        g = (pri.get("groups") or {}).get(comp.name, {})
        # The model takes non-sideswipe groups at their definition, mu = mu0
        # (inference.model); only the sideswipe group has a mu/mu0 prior.
        mu_text = f"Beta({comp.mu_frac[0]:.3g}, {comp.mu_frac[1]:.3g})" if comp.sideswipe else "100 % (μ = μ₀)"
        mass = math.exp(comp.log_norm + (getattr(comp, "log_norm_mu", 0.0) if comp.sideswipe else 0.0))
        comp_rows.append([
            _cell(comp.name, "bold"), f"{comp.weight:.2f}", str(g.get("n", "—")),
            f"Beta({comp.e[0]:.3g}, {comp.e[1]:.3g})", mu_text,
            f"Normal({comp.gamma[0] * RAD_TO_DEG:.1f}, {comp.gamma[1] * RAD_TO_DEG:.1f}) deg", f"{mass * 100:.1f} %"])
        if g.get("warning"):
            comp_rows.append({"span": f"WARNING ({comp.name}): {g['warning']}", "style": "warn"})
    components = _table(["Group", "Weight", "Tests", "e", "μ/μ₀", "Γ", "Mass in bounds"], comp_rows,
                        ["auto", "auto", "auto", "1fr", "1fr", "1fr", "auto"])
    par_rows = []
    for site in ("e", "mu_frac", "gamma"):
        label, scale, unit, nd = _PARAM_DISPLAY[site]
        if site not in s["collision"]:
            par_rows.append({"span": f"{label}: not sampled, fixed at {_fixed_text(site)}"})
            continue
        p = s["collision"][site]
        # summary stores gamma in deg already, mu_frac and e as fractions
        sc = 100.0 if site == "mu_frac" else 1.0
        u = f" {unit}" if unit else ""
        par_rows.append([
            _cell(label, "bold"),
            f"{_num(p['prior']['median'] * sc, nd)}{u}", _interval([x * sc for x in p["prior"]["eti90"]], nd, unit),
            f"{_num(p['posterior']['median'] * sc, nd)}{u}",
            _interval([x * sc for x in p["posterior"]["eti90"]], nd, unit),
            _interval([x * sc for x in p["posterior"]["eti95"]], nd, unit),
            f"{_num(p['least_squares'] * sc, nd)}{u}" if p.get("least_squares") is not None else "—"])
    params = _table(["Parameter", "Prior median", "Prior 90 %", "Posterior median", "Posterior 90 %",
                     "Posterior 95 %", "Least squares"], par_rows,
                    ["auto", "auto", "1fr", "auto", "1fr", "1fr", "auto"])

    # evidence
    ev_rows = []
    for r in _evidence_rows(rec):
        e, k, unit, nd = r["entry"], r["scale"], r["unit"], r["nd"]
        flag = "fail" if e["posterior_p"] < _conflict_p() else None
        pflag = "warn" if e["prior_p"] < _conflict_p() else None
        ev_rows.append([
            _cell(f"{_KIND_NAMES.get(r['kind'], r['kind'])}, {r['vehicle']}", "bold"),
            f"{_num(e['observed'] * k, nd)} {unit}",
            f"{_num(e['sigma'] * k, nd + 1)} {unit}",
            _interval([x * k for x in e["posterior_predictive_90"]], nd, unit),
            _cell(f"{e['posterior_p']:.3f}", flag),
            _interval([x * k for x in e["prior_predictive_90"]], nd, unit),
            _cell(f"{e['prior_p']:.3f}", pflag),
        ])
        ev_rows.append({"span": f"Source: {_one_line(r['source']) or 'not stated'}. "
                                f"σ: {_one_line(e.get('sigma_source') or 'not stated')}"})
    evidence = _table(["Item", "Observed", "σ", "Posterior pred. 90 %", "p (post.)", "Prior pred. 90 %", "p (prior)"],
                      ev_rows, ["1fr", "auto", "auto", "auto", "auto", "auto", "auto"])

    # diagnostics
    d = s["diagnostics"]
    th = d["thresholds"]
    diag_rows = []
    for site in d["rhat"]:
        ok_r = d["rhat"][site] is not None and d["rhat"][site] <= th["rhat_max"]
        ok_b = d["ess_bulk"][site] is not None and d["ess_bulk"][site] >= th["ess_min"]
        ok_t = d["ess_tail"][site] is not None and d["ess_tail"][site] >= th["ess_min"]
        ok = ok_r and ok_b and ok_t
        diag_rows.append([
            _cell(_site_display(rec, site), "bold"),
            _cell(_num(d["rhat"][site], 3), None if ok_r else "fail"),
            _cell(_num(d["ess_bulk"][site], 0), None if ok_b else "fail"),
            _cell(_num(d["ess_tail"][site], 0), None if ok_t else "fail"),
            _cell("pass" if ok else "FAIL", "pass" if ok else "fail")])
    diag = _table(["Site", f"R-hat (≤ {th['rhat_max']})", f"bulk ESS (≥ {th['ess_min']})",
                   f"tail ESS (≥ {th['ess_min']})", "Verdict"], diag_rows, ["auto", "1fr", "1fr", "1fr", "auto"])
    ebfmi = d["ebfmi"]
    ok_div = d["divergences"] == 0
    ok_e = all(b is not None and b >= th["ebfmi_min"] for b in ebfmi)
    sampler_rows = [
        ["Divergent transitions (= 0)", _cell(str(d["divergences"]), None if ok_div else "fail"),
         _cell("pass" if ok_div else "FAIL", "pass" if ok_div else "fail")],
        [f"E-BFMI per chain (≥ {th['ebfmi_min']})", _cell(", ".join(_num(b, 2) for b in ebfmi), None if ok_e else "fail"),
         _cell("pass" if ok_e else "FAIL", "pass" if ok_e else "fail")],
    ]
    sampler_tbl = _table(["Sampler check (threshold)", "Value", "Verdict"], sampler_rows, ["1fr", "auto", "auto"])

    # sensitivity
    base = {x["vehicle"]: x for x in s["sensitivity"] if x["component"] == "base"}
    sens_rows = []
    names = {site: name for name, site, _ in _speed_entries(rec)}
    for x in s["sensitivity"]:
        b = base.get(x["vehicle"])
        shift = "—" if b is None or x["component"] == "base" else _num(x["median_kmh"] - b["median_kmh"], 1)
        ess = x["weight_ess_fraction"]
        sens_rows.append([
            _cell(names.get(x["vehicle"], x["vehicle"]), "bold" if x["component"] == "base" else None),
            "none (posterior)" if x["component"] == "base" else f"{x['component']} ^ α",
            f"{x['alpha']:g}", format_kmh(x["median_kmh"]), shift, _interval(x["eti90_kmh"], 1),
            _cell(f"{100 * ess:.0f} %" if ess is not None else "—", "warn" if ess is not None and ess < 0.1 else None)])
    sensitivity = _table(["Vehicle", "Scaled component", "α", "Median (km/h)", "Shift (km/h)", "90 % interval (km/h)",
                          "Weight ESS"], sens_rows, ["1fr", "1fr", "auto", "auto", "auto", "auto", "auto"],
                         ["left", "left", "right", "right", "right", "right", "right"])

    n_draws = sampler["chains"] * sampler["draws"]
    return {
        "title": "Collision reconstruction report",
        "case_name": str(s["case"]["name"]),
        "sha256": str(s["case"]["sha256"]),
        "sha_short": str(s["case"]["sha256"])[:12],
        "package_version": prov["package_version"],
        "date": prov["created_utc"].split("T")[0],
        "reliable": reliable,
        "status": status_line(s),
        "problems": problems,
        "validation": validation,
        "warnings": warnings,
        "meta": meta,
        "speeds": speeds,
        "lsq_note": lsq_note,
        "p_sideswipe": p_sideswipe,
        "p_mu_frac_below": (f"P(μ/μ₀ < 97 % | evidence) = {s['p_mu_frac_below_0.97']:.2f}"
                            if s.get("p_mu_frac_below_0.97") is not None else None),
        "n_draws": f"{n_draws}",
        "vehicles": vehicles,
        "prior_meta": prior_meta,
        "components": components,
        "params": params,
        "evidence": evidence,
        "conflict_p": f"{_conflict_p():g}",
        "diagnostics": diag,
        "sampler_checks": sampler_tbl,
        "sensitivity": sensitivity,
        "figures": figures,
        "resolved_yaml": yaml.safe_dump(jsonable(resolved_case), sort_keys=False, allow_unicode=True, width=88),
    }


def _sci(x):
    """``3.4 × 10⁻¹⁶`` rather than ``3.45e-16``."""
    if x is None or not math.isfinite(x):
        return "—"
    if x == 0 or 1e-3 <= abs(x) < 1e4:
        return f"{x:.3g}"
    mant, exp = f"{x:.2e}".split("e")
    sup = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
    return f"{float(mant):.2g} × 10{str(int(exp)).translate(sup)}"


def report_checks(rec):
    """Consistency checks of the numbers the report prints (shown as warnings; ``rec`` is not changed).

    A Normal measurement with σ > 0 cannot have a zero-width posterior predictive
    interval: if it does, the posterior predictive draws repeat the observation
    and the posterior p-values (and the evidence part of the verdict) mean nothing.
    """
    flat = []
    for r in _evidence_rows(rec):
        e = r["entry"]
        lo, hi = e["posterior_predictive_90"]
        if e["sigma"] and e["sigma"] > 0 and not hi - lo > 1e-9 * max(1.0, abs(e["observed"])):
            flat.append(e["label"])
    if not flat:
        return []
    return [f"report check: the posterior predictive 90 % interval has zero width although σ > 0 for "
            f"{len(flat)} of {len(rec.summary['evidence'])} evidence items ({', '.join(flat)}): the posterior "
            f"predictive draws repeat the observation instead of predicting it, so their posterior p-values and "
            f"the evidence part of the verdict are not meaningful"]


def _conflict_p():
    from .criticism import CONFLICT_P

    return CONFLICT_P


def template():
    """The typst source of the report (``bayes_sideswipe/templates/report.typ``)."""
    from importlib import resources

    return resources.files(__package__).joinpath("templates", "report.typ").read_text(encoding="utf-8")
