"""Maintaining the prior files: ``priors update``, ``priors show``, ``priors diff``.

* :func:`update` adds crash tests (test-record CSV, :mod:`bayes_sideswipe.records`)
  to the append-only database of a priors folder, refits the hierarchical
  model of :mod:`bayes_sideswipe.hierarchical` on the shipped Appendix 2
  tests plus every added test, and writes the next version
  ``iihs-hierarchical-v{N+1}.yaml``. It writes nothing unless every new row is
  valid, new (test ID neither in the file twice nor in the database) and the
  fit's diagnostics pass (or ``allow_unreliable``).
* :func:`show_text` / :func:`show_figure`: a version's distributions, how they
  moved from its predecessor, and which tests moved them most.
* :func:`diff_text`: two versions side by side.

The database: the shipped CSVs (``bayes_sideswipe/data/iihs_*.csv``) stay the
base; added tests go to ``<priors>/database/added_tests.csv`` in SI (headers
without units), one row per vehicle, each row's ``source`` naming the input
file, its sha256 and the date. The file is only ever appended to: its old bytes
are a prefix of its new bytes. Every write is atomic (temporary file, then
rename). See ``docs/hierarchical.md``.
"""

import csv
import hashlib
import io
import math
import os
import tempfile
from pathlib import Path

from ._io import write_atomic
from .errors import RecordError

EXIT_BAD_INPUT = 2
EXIT_UNRELIABLE = 3


class UnreliableFit(RecordError):
    """The refit's diagnostics fail; nothing was written."""


# --------------------------------------------------------------------------
# the added-tests database


def known_test_ids(priors_dir):
    """{test_id: where} of the shipped Appendix 2 tests and the tests already added in ``priors_dir``."""
    from .database import BARRIER_CSV, VEHICLE_CSV, added_tests_path, load_added_tests, load_barrier_tests, \
        load_vehicle_tests

    known = {}
    for frame, where in ((load_barrier_tests(), BARRIER_CSV), (load_vehicle_tests(), VEHICLE_CSV)):
        known.update({str(t): f"the shipped database ({where})" for t in frame["test_id"]})
    added, _ = load_added_tests(priors_dir)
    if added is not None:
        known.update({str(t): f"the added tests ({added_tests_path(priors_dir)})" for t in added["test_id"]})
    return known


def read_new_tests(path, priors_dir):
    """Read and check a file of new tests; returns ``(records, sha256)``. Writes nothing.

    Checks, all problems at once, each naming the file, data row and column:
    the test-record schema (:func:`bayes_sideswipe.records.read_test_records`),
    how each row can enter the model
    (:func:`bayes_sideswipe.hierarchical.split_added_tests`), and that no test
    ID is already in the database.
    """
    from .hierarchical import split_added_tests
    from .records import read_test_records

    path = Path(path)
    records = read_test_records(path)
    split_added_tests(records, str(path))
    known = known_test_ids(priors_dir)
    problems = [
        f"{path}, data row {i + 1} (test_id {t!r}), column 'test_id': already in {known[str(t)]}; "
        "expected a test not yet in the database (the database is append-only)"
        for i, t in enumerate(records["test_id"]) if str(t) in known
    ]
    if problems:
        raise RecordError(f"{path}: {len(problems)} test(s) already present:\n  - " + "\n  - ".join(problems))
    return records, hashlib.sha256(path.read_bytes()).hexdigest()


def _cell(value):
    """A CSV cell that reads back to the same SI value (floats by repr: exact round trip)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    try:
        import pandas as pd

        if pd.isna(value):
            return ""
    except (TypeError, ValueError):
        pass
    if hasattr(value, "item"):  # numpy scalars
        return _cell(value.item())
    return str(value)


def added_rows(records, columns, source):
    """CSV lines (no newline) of ``records`` under header ``columns``, ``source`` recorded per row."""
    problems = []
    lines = []
    for i, row in enumerate(records.to_dict("records")):
        own = row.get("source")
        row["source"] = f"{own}; {source}" if isinstance(own, str) and own else source
        for column, value in row.items():
            if column not in columns and _cell(value) != "":
                problems.append(f"data row {i + 1} (test_id {row['test_id']!r}), column {column!r}: the added-tests "
                                "file has no such column (its header is fixed when it is created)")
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="").writerow([_cell(row.get(c)) for c in columns])
        lines.append(buffer.getvalue())
    if problems:
        raise RecordError("new tests: " + "; ".join(problems))
    return lines


def appended_database(priors_dir, records, source):
    """``(new bytes, old bytes)`` of the added-tests file with ``records`` appended (nothing written)."""
    from . import records as R
    from .database import append_text, load_added_tests

    _, old = load_added_tests(priors_dir)
    if old:
        columns = next(csv.reader(io.StringIO(old.decode("utf-8").splitlines()[0])))
    else:
        columns = list(R.schema()["properties"])
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="").writerow(columns)
    return append_text(old, buffer.getvalue(), added_rows(records, columns, source)), old


def _write_bytes_atomic(path, data):
    """Binary twin of :func:`bayes_sideswipe._io.write_atomic` (temporary file in the folder, then rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


# --------------------------------------------------------------------------
# update


def update(tests_csv, *, priors_dir, settings=None, created=None, allow_unreliable=False, min_ess=400,
           package_version=None, progress=False):
    """Add the tests of ``tests_csv`` and write the next prior version; returns a dict (path, result, ...).

    Order: validate the new file (no write), build the appended database in
    memory and read it back through the schema, refit, check diagnostics
    (R-hat <= 1.01, no divergences, ESS >= ``min_ess``; else
    :class:`UnreliableFit` unless ``allow_unreliable``), then write the prior
    file (refusing an existing version) and the database, both atomically. If
    the database write fails the new prior file is removed again.
    """
    import datetime

    from . import hierarchical as H
    from . import priors as P
    from .database import added_tests_path, database_hash
    from .records import read_test_records

    priors_dir = Path(priors_dir)
    settings = settings or H.Settings()
    created = created or datetime.datetime.now(datetime.timezone.utc).date().isoformat()
    tests_csv = Path(tests_csv)
    records, sha = read_new_tests(tests_csv, priors_dir)
    new_bytes, old_bytes = appended_database(priors_dir, records, f"{tests_csv.name} sha256:{sha} added {created}")
    with tempfile.TemporaryDirectory() as scratch:  # what will be written must read back through the schema
        check = Path(scratch) / "added_tests.csv"
        check.write_bytes(new_bytes)
        added = read_test_records(check)
    versions = P.versions_in(priors_dir)
    previous = max(versions) if versions else None
    version = (previous or 0) + 1
    target = priors_dir / f"{H.HIER_NAME}-v{version}.yaml"
    if target.exists():
        raise RecordError(f"{target}: exists; a published version is never overwritten")

    model_note = model_change_note(P.load_priors(versions[previous]), settings) if previous else None
    result = H.fit(settings=settings, added=added, progress=progress)
    problems = H.diagnostics_problems(result["diagnostics"], min_ess=min_ess)
    if problems and not allow_unreliable:
        raise UnreliableFit(f"UNRELIABLE FIT, nothing written ({'; '.join(problems)}); rerun with more draws "
                            "(--warmup/--draws/--chains) or, knowingly, --allow-unreliable")
    extras = {
        "previous_version": previous,
        "added_tests": [str(t) for t in dict.fromkeys(added["test_id"])],
        "settings": H._settings_record(result),
        "diagnostics": _rounded(result["diagnostics"]),
        "influence": H.influence(result),
    }
    if previous is None:
        extras.pop("previous_version")
    if problems:
        extras["diagnostics"]["unreliable"] = "; ".join(problems)
    text, document = H.prior_file_text(result, version=version, created=created, package_version=package_version,
                                       database_sha256=database_hash(new_bytes), extras=extras)
    database = added_tests_path(priors_dir)
    database.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        raise RecordError(f"{target}: exists; a published version is never overwritten")
    write_atomic(target, lambda stream: stream.write(text))
    try:
        if database.exists() and database.read_bytes() != old_bytes:
            raise RecordError(f"{database}: changed during the update; nothing added")
        _write_bytes_atomic(database, new_bytes)
    except BaseException:
        target.unlink(missing_ok=True)
        raise
    P.load_priors(target)
    return {"path": target, "version": version, "previous_version": previous, "result": result,
            "document": document, "problems": problems, "database": database, "model_note": model_note}


def model_change_note(previous, settings):
    """A note when the refit's e population differs from the previous hierarchical version's (else None).

    A version's shift should be the new tests', not a change of model.
    """
    from . import hierarchical as H

    if not previous["name"].startswith(H.HIER_NAME):
        return None
    was = "censored" if "censored" in previous["fit_method"] else "beta"
    if was == settings.e_population:
        return None
    return (f"v{previous['prior_version']} was fitted with the {was} e population, this update uses "
            f"{settings.e_population}: the shift includes that change of model (--e-population {was} keeps it)")


def _rounded(value):
    from .priors import _r

    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    if isinstance(value, float):
        return _r(value)
    return value


# --------------------------------------------------------------------------
# show and diff


def resolve(spec, priors_dir=None):
    """A prior file from a path or a version (``3`` or ``v3``): ``(document, label)``."""
    from . import priors as P

    text = str(spec)
    if text.lower().lstrip("v").isdigit() and not Path(text).exists():
        version = int(text.lower().lstrip("v"))
        path = P.version_path(version, priors_dir)
        return P.load_priors(path, version), f"v{version} ({path.name})"
    return P.load_priors(Path(text)), str(text)


def previous_of(document, priors_dir=None):
    """The version a document moved from: its ``previous_version``, else the next lower version shipped."""
    from . import priors as P

    prev = document.get("previous_version")
    if prev is None:
        lower = [v for v in P.available_versions(priors_dir) if v < document["prior_version"]]
        prev = max(lower) if lower else None
    return None if prev is None else P.load_priors(P.version_path(prev, priors_dir), prev)


def summary(dist):
    """(mean, sd, 5 %, 95 %) of a prior-file distribution (Beta; Normal in degrees)."""
    from scipy import stats

    if dist["distribution"] == "beta":
        d = stats.beta(dist["a"], dist["b"])
    else:
        d = stats.norm(dist["mean_deg"], dist["sd_deg"])
    lo, hi = d.ppf([0.05, 0.95])
    return float(d.mean()), float(d.std()), float(lo), float(hi)


QUANTITIES = ("e", "mu_frac", "gamma")


def _fmt(values):
    return " ".join(f"{v:8.3f}" for v in values)


def comparison_rows(a, b):
    """[(group, quantity, summary in a, summary in b)] for every group and quantity."""
    from .priors import GROUPS

    return [(g, q, summary(a["groups"][g][q]), summary(b["groups"][g][q])) for g in GROUPS for q in QUANTITIES]


def show_text(document, previous=None):
    """Table: each group's distributions, their shift from ``previous``, the most influential tests."""
    lines = [f"{document['name']} (version {document['prior_version']}, created {document['created']}; "
             f"database sha256 {document['database_sha256'][:12]}...)"]
    if previous is not None:
        lines.append(f"moved from {previous['name']}; shift = this - previous "
                     "(gamma in deg; 90 % = central interval)")
    head = f"{'group':<22} {'q':<8} {'mean':>8} {'sd':>8} {'5%':>8} {'95%':>8}"
    if previous is not None:
        head += f" | {'d mean':>8} {'d sd':>8} {'d 5%':>8} {'d 95%':>8}"
    lines += ["", head, "-" * len(head)]
    for g, q, now, before in comparison_rows(document, previous or document):
        line = f"{g:<22} {q:<8} {_fmt(now)}"
        if previous is not None:
            line += " | " + _fmt([x - y for x, y in zip(now, before)])
        lines.append(line)
    if previous is not None:
        for g in document["groups"]:
            added = sorted(set(document["groups"][g]["tests"]) - set(previous["groups"][g]["tests"]))
            if added:
                lines.append(f"{g}: {len(added)} test(s) new since {previous['name']}: {_listed(added)}")
    influence = {g: v["influence"] for g, v in document["groups"].items() if "influence" in v}
    if influence:
        lines += ["", "Tests that moved each group's predictive mean most (PSIS leave-one-test-out; shift = with - "
                  "without the test; pareto_k > 0.7: unreliable):"]
        for g, rows in influence.items():
            lines.append(f"  {g}:")
            lines += [f"    {r['test']:<12} e {r['e_mean_shift']:+.4f}  mu_frac {r['mu_frac_mean_shift']:+.4f}  "
                      f"k {r['pareto_k']:.2f}{'  (k > 0.7: unreliable)' if r['pareto_k'] > 0.7 else ''}"
                      for r in rows[:5]]
    else:
        lines += ["", "(no per-test influence stored in this file: written before priors update)"]
    return "\n".join(lines) + "\n"


def show_figure(document, path, previous=None):
    """PNG (written atomically): each group's e, mu_frac, gamma densities, this version solid, previous dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from scipy import stats

    from .priors import GROUPS

    fig, axes = plt.subplots(len(GROUPS), 3, figsize=(11, 2.4 * len(GROUPS)), constrained_layout=True)
    for i, g in enumerate(GROUPS):
        for j, q in enumerate(QUANTITIES):
            ax = axes[i, j]
            for doc, style in ((document, "-"), (previous, "--")):
                if doc is None:
                    continue
                dist = doc["groups"][g][q]
                if dist["distribution"] == "beta":
                    x = np.linspace(0.0005, 0.9995, 800)
                    y = stats.beta(dist["a"], dist["b"]).pdf(x)
                else:
                    m, s = dist["mean_deg"], dist["sd_deg"]
                    x = np.linspace(m - 4 * s, m + 4 * s, 400)
                    y = stats.norm(m, s).pdf(x)
                ax.plot(x, y, style, label=f"{doc['name']} (mean {summary(dist)[0]:.3f})")
            ax.set_title(f"{g}: {q}", fontsize=9)
            ax.set_xlabel({"e": "e", "mu_frac": "mu/mu0", "gamma": "Gamma (deg)"}[q], fontsize=8)
            ax.legend(fontsize=6)
            if q != "gamma":
                ax.set_ylim(0, min(ax.get_ylim()[1], 30))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    return _write_bytes_atomic(path, buffer.getvalue())


_PROVENANCE = ("prior_version", "name", "created", "package_version", "database_sha256", "previous_version",
               "fit_method", "outlier_rule", "excluded_tests", "settings", "diagnostics")


def _short(value, width=70, start=0):
    text = str(value)
    if start > 20:
        text = "..." + text[start - 20:]
    return text if len(text) <= width else text[: width - 3] + "..."


def _first_difference(a, b):
    a, b = str(a), str(b)
    return next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))


def _listed(ids, most=10):
    return ", ".join(ids[:most]) + (f" ... and {len(ids) - most} more" if len(ids) > most else "") if ids else "none"


def diff_text(a, b, label_a="A", label_b="B"):
    """Per group and parameter: A and B side by side and B - A; tests added/removed; provenance differences."""
    from .priors import GROUPS

    lines = [f"A = {label_a}: {a['name']}", f"B = {label_b}: {b['name']}", ""]
    head = f"{'group':<22} {'q':<8} {'param':<6} {'A':>10} {'B':>10} {'B - A':>10}"
    lines += [head, "-" * len(head)]
    for g, q, sa, sb in comparison_rows(a, b):
        for name, x, y in zip(("mean", "sd", "5%", "95%"), sa, sb):
            lines.append(f"{g:<22} {q:<8} {name:<6} {x:10.4f} {y:10.4f} {y - x:+10.4f}")
        da, db = a["groups"][g][q], b["groups"][g][q]
        if da["distribution"] == "beta":
            lines.append(f"{g:<22} {q:<8} {'a, b':<6} {da['a']:.4g}, {da['b']:.4g} -> {db['a']:.4g}, {db['b']:.4g}")
    lines.append("")
    for g in GROUPS:
        ta, tb = a["groups"][g]["tests"], b["groups"][g]["tests"]
        added = [t for t in tb if t not in set(ta)]
        removed = [t for t in ta if t not in set(tb)]
        lines.append(f"{g}: n {len(ta)} -> {len(tb)}; added: {_listed(added)}; removed: {_listed(removed)}")
    lines += ["", "provenance (keys that differ):"]
    same = True
    for key in _PROVENANCE:
        if a.get(key) != b.get(key):
            same = False
            va, vb = a.get(key, "(absent)"), b.get(key, "(absent)")
            at = _first_difference(va, vb)
            lines.append(f"  {key}:\n    A: {_short(va, start=at)}\n    B: {_short(vb, start=at)}")
    if same:
        lines.append("  none")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------
# command line: the ``priors`` subcommand


def add_cli_arguments(parser):
    """``fit`` (:mod:`bayes_sideswipe.hierarchical`), ``update``, ``show``, ``diff`` on a ``priors`` parser."""
    from . import hierarchical as H
    from .priors import REPO_PRIORS_DIR

    sub = parser.add_subparsers(dest="priors_command", required=True)
    H.add_fit_parser(sub)
    d = H.Settings()
    u = sub.add_parser("update", help="add new tests to the database and write the next prior version")
    u.add_argument("--tests", required=True, help="CSV of new tests (test-record schema, docs/test-records.md)")
    u.add_argument("--priors-dir", default=str(REPO_PRIORS_DIR), help="priors folder (default: the repo's priors/)")
    u.add_argument("--created", default=None, help="date written into the file and the sources (default: today, UTC)")
    u.add_argument("--seed", type=int, default=d.seed)
    u.add_argument("--chains", type=int, default=d.chains)
    u.add_argument("--warmup", type=int, default=d.warmup)
    u.add_argument("--draws", type=int, default=d.draws)
    u.add_argument("--target-accept", type=float, default=d.target_accept)
    u.add_argument("--e-population", choices=H.E_POPULATIONS, default=d.e_population,
                   help="population of e (default censored; 'beta' is v2's model)")
    u.add_argument("--min-ess", type=float, default=400.0, help="smallest acceptable ESS (default 400)")
    u.add_argument("--allow-unreliable", action="store_true",
                   help="write even if R-hat > 1.01, divergences or low ESS (recorded in the file)")
    for name, help_text in (("show", "a version's distributions, their shift from the previous one, influential tests"),
                            ("diff", "two versions side by side")):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("--priors-dir", default=None, help="priors folder (default: the shipped one)")
        if name == "show":
            p.add_argument("file", nargs="?", default=None, help="prior file (default: the latest version)")
            p.add_argument("--version", type=int, default=None)
            p.add_argument("--figure", default=None, help="PNG to write (atomically)")
        else:
            p.add_argument("a", help="prior file or version (3 or v3)")
            p.add_argument("b", help="prior file or version")
    return parser


def run_cli(args):
    """Run the parsed ``priors`` command; 0 ok, 2 bad input (nothing written), 3 unreliable fit (nothing written)."""
    import sys

    from . import hierarchical as H
    from . import priors as P

    command = args.priors_command
    if command == "fit":
        return H.run_cli(args)
    try:
        if command == "update":
            settings = H.Settings(seed=args.seed, chains=args.chains, warmup=args.warmup, draws=args.draws,
                                  target_accept=args.target_accept, e_population=args.e_population)
            out = update(args.tests, priors_dir=args.priors_dir, settings=settings, created=args.created,
                         allow_unreliable=args.allow_unreliable, min_ess=args.min_ess)
            d = out["result"]["diagnostics"]
            if out["model_note"]:
                print(f"NOTE: {out['model_note']}", file=sys.stderr)
            if out["problems"]:
                print("WARNING: UNRELIABLE FIT written on request (--allow-unreliable): " + "; ".join(out["problems"]),
                      file=sys.stderr)
            print(f"{out['path']}: version {out['version']} (from v{out['previous_version']}); max R-hat "
                  f"{d['max_r_hat']:.4f}, min ESS {d['min_ess']:.0f}, divergences {d['divergences']}; "
                  f"database {out['database']}")
            previous = P.load_priors(P.version_path(out["previous_version"], args.priors_dir)) \
                if out["previous_version"] else None
            print(show_text(out["document"], previous), end="")
            return 0
        if command == "show":
            if args.file is not None:
                document, _ = resolve(args.file, args.priors_dir)
            else:
                document = P.load_priors(version=args.version, priors_dir=args.priors_dir)
            previous = previous_of(document, args.priors_dir)
            print(show_text(document, previous), end="")
            if args.figure:
                print(f"figure: {show_figure(document, args.figure, previous)}")
            return 0
        if command == "diff":
            a, la = resolve(args.a, args.priors_dir)
            b, lb = resolve(args.b, args.priors_dir)
            print(diff_text(a, b, la, lb), end="")
            return 0
    except UnreliableFit as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_UNRELIABLE
    except RecordError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"error: unknown priors command {command!r}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(prog="python -m bayes_sideswipe.prior_update", description=__doc__.splitlines()[0])
    add_cli_arguments(parser)
    return run_cli(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(_main())
