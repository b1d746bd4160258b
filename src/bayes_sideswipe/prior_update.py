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

Crash safety across the two files (issue 15). An update holds an exclusive
lock on the folder (:func:`folder_lock`; a second update refuses, exit 4),
then stages the new prior file, the new database and a journal in a hidden
folder and commits them with one rename (``.update-pending``). Only then are
the database and, after it, the prior file moved into place. A process killed
before the commit leaves only a staging folder, which the next update deletes
(the folder is as before); killed after it, the next update (or the same one
rerun) finishes the committed version from the journal. ``priors show`` flags
a pending update and any version whose provenance does not match the database
(:func:`provenance_problems`).
"""

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

from .errors import RecordError

EXIT_BAD_INPUT = 2
EXIT_UNRELIABLE = 3
EXIT_BUSY = 4

FAULT_ENV = "BAYES_SIDESWIPE_FAULT"  # test-only fault injection, see :func:`_fault`
FAULT_EXIT = 75
STAGING_PREFIX = ".update-staging-"
PENDING = ".update-pending"
DONE_PREFIX = ".update-done-"
JOURNAL = "journal.json"
STAGED_DATABASE = "added_tests.csv"


class UnreliableFit(RecordError):
    """The refit's diagnostics fail; nothing was written."""


class FolderBusy(RecordError):
    """Another update holds the folder's lock; nothing was written."""


def _fault(point):
    """Test-only fault injection at a named point of an update (environment variable ``BAYES_SIDESWIPE_FAULT``).

    ``POINT``: end the process there with ``os._exit`` (no cleanup, no
    ``finally``: what a kill -9 leaves). ``POINT:pause:FILE``: create
    ``FILE.reached`` and wait (at most 120 s) until ``FILE`` exists, so a test
    can act while the update holds its lock. Points: ``locked``, ``commit``
    (staged, not committed), ``database`` (committed; before the database
    write), ``prior`` (database written; before the prior-file write),
    ``cleanup`` (both written; journal not yet removed).
    """
    spec = os.environ.get(FAULT_ENV)
    if not spec:
        return
    name, _, action = spec.partition(":")
    if name != point:
        return
    if action.startswith("pause:"):
        release = Path(action[len("pause:"):])
        Path(f"{release}.reached").write_text(str(os.getpid()))
        deadline = time.monotonic() + 120.0
        while not release.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        return
    os._exit(FAULT_EXIT)


@contextlib.contextmanager
def folder_lock(priors_dir):
    """Exclusive, non-blocking lock of ``priors_dir`` for one update (else :class:`FolderBusy`).

    ``flock`` on the folder itself: no lock file to leave behind or go stale,
    and the kernel releases it when the process ends, kill -9 included.
    """
    import fcntl

    priors_dir = Path(priors_dir)
    if not priors_dir.is_dir():
        raise RecordError(f"{priors_dir}: no such priors folder")
    fd = os.open(priors_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusy(f"{priors_dir}: another priors update is running on this folder (it holds the "
                             "folder's lock); nothing written. Run this update again when that one has finished."
                             ) from None
        yield priors_dir
    finally:
        os.close(fd)  # releases the lock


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


def _fsync_dir(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sha(data):
    return hashlib.sha256(data).hexdigest()


def _stage(priors_dir, journal, text, new_bytes):
    """Write the prior file, the new database and the journal to a staging folder; commit with one rename."""
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=priors_dir))
    os.chmod(staging, 0o755)
    for name, data in ((journal["target"], text.encode("utf-8")), (STAGED_DATABASE, new_bytes),
                       (JOURNAL, (json.dumps(journal, indent=1, sort_keys=True) + "\n").encode("utf-8"))):
        with open(staging / name, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(staging / name, 0o644)
    _fsync_dir(staging)
    _fault("commit")
    os.rename(staging, priors_dir / PENDING)  # the commit point (refuses if one is pending)
    _fsync_dir(priors_dir)


def _finish_pending(priors_dir):
    """Move a committed update's files into place, database first; idempotent. Returns its journal."""
    from .database import added_tests_path

    pending = priors_dir / PENDING
    journal = json.loads((pending / JOURNAL).read_text(encoding="utf-8"))
    database, target = added_tests_path(priors_dir), priors_dir / journal["target"]
    staged_database, staged_prior = pending / STAGED_DATABASE, pending / journal["target"]
    if staged_database.exists():
        current = _sha(database.read_bytes()) if database.exists() else _sha(b"")
        if current not in (journal["old_database_sha256"], journal["new_database_sha256"]):
            raise RecordError(f"{database}: neither the database before nor after the interrupted update to "
                              f"{journal['target']} (changed by hand?); left {pending} as it is")
        database.parent.mkdir(parents=True, exist_ok=True)
        _fault("database")
        os.replace(staged_database, database)
        _fsync_dir(database.parent)
    if staged_prior.exists():
        if target.exists() and target.read_bytes() != staged_prior.read_bytes():
            raise RecordError(f"{target}: exists and differs from the interrupted update's; left {pending} as it is")
        _fault("prior")
        os.replace(staged_prior, target)
        _fsync_dir(priors_dir)
    _fault("cleanup")
    done = Path(tempfile.mkdtemp(prefix=DONE_PREFIX, dir=priors_dir))
    os.replace(pending, done)  # one rename retires the journal; the rest is garbage
    shutil.rmtree(done, ignore_errors=True)
    return journal


def recover(priors_dir):
    """Clean up after a killed update (call under :func:`folder_lock`); returns the finished journal or None.

    Uncommitted staging folders are deleted (that update never happened); a
    committed one is finished (:func:`_finish_pending`).
    """
    priors_dir = Path(priors_dir)
    for junk in sorted(priors_dir.glob(STAGING_PREFIX + "*")) + sorted(priors_dir.glob(DONE_PREFIX + "*")):
        shutil.rmtree(junk, ignore_errors=True)
    if (priors_dir / PENDING).is_dir():
        return _finish_pending(priors_dir)
    return None


def _resumed(journal, priors_dir):
    """The result of an update that a crash interrupted after its commit and recovery finished."""
    from . import priors as P
    from .database import added_tests_path

    document = P.load_priors(priors_dir / journal["target"])
    unreliable = document.get("diagnostics", {}).get("unreliable")
    return {"path": priors_dir / journal["target"], "version": journal["version"],
            "previous_version": journal["previous_version"], "result": None, "document": document,
            "problems": [unreliable] if unreliable else [], "database": added_tests_path(priors_dir),
            "model_note": None, "notes": [f"this update ({journal['input_name']}) was interrupted after it was "
                                          f"committed; finished it now: v{journal['version']}"]}


# --------------------------------------------------------------------------
# update


DISCREPANCY_DRAWS = 10000
"""Prior draws per test when an update re-estimates the model discrepancy (bayes_sideswipe.discrepancy)."""


def update(tests_csv, *, priors_dir, settings=None, created=None, allow_unreliable=False, min_ess=400,
           package_version=None, progress=False, retry=True, log=None, discrepancy_draws=DISCREPANCY_DRAWS):
    """Add the tests of ``tests_csv`` and write the next prior version; returns a dict (path, result, ...).

    Under the folder's lock (:func:`folder_lock`), after finishing or
    discarding a killed update (:func:`recover`; if that was this same input
    file, its finished version is returned): validate the new file (no
    write), build the appended database in memory and read it back through
    the schema, refit (``settings``, default
    :class:`bayes_sideswipe.hierarchical.Settings`), check diagnostics
    (R-hat <= 1.01, no divergences, ESS >= ``min_ess``). A failing fit is
    retried once with twice the warmup and target_accept at least 0.9
    (``retry``; not with ``allow_unreliable``), then refused
    (:class:`UnreliableFit`) unless ``allow_unreliable``. Then stage, commit
    and write the prior file and the database (module docstring). ``log``:
    called with each note (the retry) as it happens; ``notes`` in the result.
    The model discrepancy is re-estimated on the shipped and added barrier
    tests with measurements, under the new version's groups
    (``discrepancy_draws`` prior draws per test; 0 keeps the section in
    force before, and the file says so).
    """
    import dataclasses
    import datetime

    from . import hierarchical as H
    from . import priors as P
    from .database import added_tests_path, database_hash
    from .records import read_test_records

    priors_dir = Path(priors_dir)
    settings = settings or H.Settings()
    created = created or datetime.datetime.now(datetime.timezone.utc).date().isoformat()
    tests_csv = Path(tests_csv)
    notes = []

    def note(text):
        notes.append(text)
        if log is not None:
            log(text)

    with folder_lock(priors_dir):
        _fault("locked")
        finished = recover(priors_dir)
        if finished is not None:
            if tests_csv.is_file() and _sha(tests_csv.read_bytes()) == finished["input_sha256"]:
                return _resumed(finished, priors_dir)
            note(f"finished an update interrupted after its commit: v{finished['version']} "
                 f"({finished['input_name']})")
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
        retried = None
        if problems and retry and not allow_unreliable:
            longer = dataclasses.replace(settings, warmup=2 * settings.warmup,
                                         target_accept=max(settings.target_accept, 0.9))
            retried = (f"first run failed the diagnostics gate ({'; '.join(problems)}); retried once with longer "
                       f"adaptation: warmup {settings.warmup} -> {longer.warmup}, target_accept "
                       f"{settings.target_accept} -> {longer.target_accept}")
            note(retried)
            result = H.fit(settings=longer, added=added, progress=progress)
            problems = H.diagnostics_problems(result["diagnostics"], min_ess=min_ess)
        if problems and not allow_unreliable:
            after = " after one retry with longer adaptation" if retried else ""
            raise UnreliableFit(f"UNRELIABLE FIT{after}, nothing written ({'; '.join(problems)}); rerun with more "
                                "draws (--warmup/--draws/--chains) or, knowingly, --allow-unreliable")
        extras = {
            "previous_version": previous,
            "added_tests": [str(t) for t in dict.fromkeys(added["test_id"])],
            "settings": H._settings_record(result),
            "diagnostics": _rounded(result["diagnostics"]),
            "influence": H.influence(result),
        }
        if previous is None:
            extras.pop("previous_version")
        if retried:
            extras["diagnostics"]["retried"] = retried
        if problems:
            extras["diagnostics"]["unreliable"] = "; ".join(problems)
        new_sha256 = database_hash(new_bytes)
        fields = dict(version=version, created=created, package_version=package_version, database_sha256=new_sha256)
        # The new groups first: the discrepancy is re-estimated under them.
        extras["discrepancy"] = _discrepancy(H.prior_document(result, extras=extras, **fields), added,
                                             discrepancy_draws, settings.seed,
                                             P.load_priors(versions[previous]) if previous else None, new_sha256)
        text, document = H.prior_file_text(result, extras=extras, **fields)
        database = added_tests_path(priors_dir)
        current = database.read_bytes() if database.exists() else b""
        if current != old_bytes:  # under the lock only a hand edit can do this
            raise RecordError(f"{database}: changed during the update; nothing added")
        journal = {"version": version, "previous_version": previous, "target": target.name,
                   "input_name": tests_csv.name, "input_sha256": sha, "old_database_sha256": _sha(old_bytes),
                   "new_database_sha256": _sha(new_bytes), "created": created}
        _stage(priors_dir, journal, text, new_bytes)
        _finish_pending(priors_dir)
    P.load_priors(target)
    return {"path": target, "version": version, "previous_version": previous, "result": result,
            "document": document, "problems": problems, "database": database, "model_note": model_note,
            "notes": notes}


def _discrepancy(document, added, draws, seed, previous, database_sha256):
    """The new version's discrepancy section: re-estimated on shipped + added barrier tests, or carried over."""
    import pandas as pd

    from . import inference
    from .database import load_barrier_tests

    if not draws:
        carried = dict(inference.discrepancy_section(previous))
        carried["note"] = (carried.get("note", "") + " Carried over unchanged by priors update "
                           "(--discrepancy-draws 0): not re-estimated with the added tests.").strip()
        return carried
    from .validate import fit_discrepancy_document, measured_barrier_rows

    rows = added[added.configuration == "barrier"] if "configuration" in added else added.iloc[0:0]
    tests = pd.concat([load_barrier_tests(), rows], ignore_index=True)
    n_added = len(measured_barrier_rows(rows)) if len(rows) else 0
    return fit_discrepancy_document(tests, document, seed=seed, draws=draws,
                                    source=f"{len(measured_barrier_rows(tests))} barrier tests ({n_added} added with "
                                           f"measurements; database sha256 {database_sha256[:16]}), the groups of "
                                           f"this version, seed {seed}, {draws} prior draws per test")


def model_change_note(previous, settings):
    """A note when the refit's model (e population, non-sideswipe mu_frac) differs from the previous
    hierarchical version's (else None). A version's shift should be the new tests', not a change of model.
    """
    from . import hierarchical as H

    if not previous["name"].startswith(H.HIER_NAME):
        return None
    method = previous["fit_method"]
    was = {"e_population": "censored" if "censored" in method else "beta",
           "ns_mu": "near_one" if "non-sideswipe groups: mu_frac = 1 -" in method else "beta"}
    flags = {"e_population": "--e-population", "ns_mu": "--ns-mu"}
    what = {"e_population": "e population", "ns_mu": "non-sideswipe mu_frac model"}
    changed = [k for k in was if was[k] != getattr(settings, k)]
    if not changed:
        return None
    return (f"v{previous['prior_version']} was fitted with the "
            + " and the ".join(f"{was[k]} {what[k]}" for k in changed) + ", this update uses "
            + " and ".join(str(getattr(settings, k)) for k in changed)
            + ": the shift includes that change of model ("
            + " ".join(f"{flags[k]} {was[k]}" for k in changed) + " keeps it)")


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
# provenance against the database


def _database_states(priors_dir):
    """{database_sha256: test IDs added up to there} for every state the append-only database has passed through.

    A state is the shipped tables plus a prefix of ``added_tests.csv`` ending
    at a row (the empty prefix: the shipped tables alone, v1 to v3).
    """
    from .database import added_tests_path, database_hash

    path = added_tests_path(priors_dir)
    raw = path.read_bytes() if path.is_file() else b""
    states = {database_hash(b""): []}
    lines = raw.splitlines(keepends=True)
    if not lines:
        return states
    reader_header = next(csv.reader([lines[0].decode("utf-8")]))
    column = reader_header.index("test_id") if "test_id" in reader_header else 0
    ids, offset = [], len(lines[0])
    for line in lines[1:]:
        offset += len(line)
        row = next(csv.reader([line.decode("utf-8")]), [])
        if len(row) > column:
            ids.append(row[column])
        if line.endswith(b"\n"):
            states[database_hash(raw[:offset])] = list(ids)
    return states


def document_provenance_problems(document, states):
    """Why a prior document's ``database_sha256`` / ``added_tests`` do not match the database (empty: they do)."""
    problems = []
    sha = document["database_sha256"]
    everything = max(states.values(), key=len)
    if sha not in states:
        problems.append(f"database_sha256 {sha[:12]}... names no state of the database (shipped tables plus a "
                        "prefix of database/added_tests.csv)")
        ids = set(everything)
    else:
        ids = set(states[sha])
    missing = [t for t in document.get("added_tests", []) if t not in ids]
    if missing:
        problems.append(f"added tests not in {'that state of ' if sha in states else ''}the database: "
                        f"{_listed(missing)}")
    return problems


def provenance_problems(priors_dir):
    """``({version: [problem]}, pending)``: versions in ``priors_dir`` whose provenance does not match its
    database, and the journal of a committed but unfinished update (None if there is none)."""
    from . import priors as P

    priors_dir = Path(priors_dir)
    states = _database_states(priors_dir)
    out = {}
    for version, path in sorted(P.versions_in(priors_dir).items()):
        try:
            document = P.load_priors(path)
        except RecordError as error:
            out[version] = [f"unreadable: {error}"]
            continue
        problems = document_provenance_problems(document, states)
        if problems:
            out[version] = problems
    pending = None
    journal = priors_dir / PENDING / JOURNAL
    if journal.is_file():
        pending = json.loads(journal.read_text(encoding="utf-8"))
    return out, pending


def _shipped_folder():
    """The folder ``show`` reads without ``--priors-dir`` (the repo's priors/, else the package copy)."""
    from . import priors as P

    path = P.version_path(P.available_versions()[-1])
    return path.parent


def provenance_text(priors_dir, document=None):
    """``priors show``'s provenance lines: a warning per mismatching version, an unfinished update, else one
    line saying every version matches."""
    from . import priors as P

    problems, pending = provenance_problems(priors_dir)
    lines = [""]
    versions = P.versions_in(priors_dir)
    if document is not None and document["prior_version"] not in versions:  # a file outside the folder
        own = document_provenance_problems(document, _database_states(priors_dir))
        if own:
            problems = {**problems, document["prior_version"]: own}
    for version, reasons in sorted(problems.items()):
        name = versions[version].name if version in versions else document["name"]
        lines.append(f"WARNING: v{version} ({name}): provenance does not match the database in {priors_dir}: "
                     + "; ".join(reasons))
    if pending is not None:
        lines.append(f"WARNING: an update to v{pending['version']} ({pending['target']}, from {pending['input_name']}) "
                     f"was interrupted after its commit; the next `priors update` on {priors_dir} finishes it")
    if len(lines) == 1:
        lines.append(f"provenance: every version in {priors_dir} matches its database")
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
    u.add_argument("--ns-mu", choices=H.NS_MU_MODELS, default=d.ns_mu,
                   help="non-sideswipe mu/mu0: 1 - 0.03 u, u ~ Beta(1, b) (near_one, default) or a Beta on [0, 1] "
                        "(beta: v2's and v3's model)")
    u.add_argument("--min-ess", type=float, default=400.0, help="smallest acceptable ESS (default 400)")
    u.add_argument("--no-retry", action="store_true",
                   help="refuse a fit that fails the diagnostics at once (default: retry once with twice the warmup "
                        "and target_accept >= 0.9)")
    u.add_argument("--allow-unreliable", action="store_true",
                   help="write even if R-hat > 1.01, divergences or low ESS (recorded in the file)")
    u.add_argument("--discrepancy-draws", type=int, default=DISCREPANCY_DRAWS,
                   help=f"prior draws per test for re-estimating the model discrepancy (default {DISCREPANCY_DRAWS}; "
                        "0 carries the previous section over, and the file says so)")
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
    """Run the parsed ``priors`` command; 0 ok, 2 bad input, 3 unreliable fit, 4 folder busy (nothing written)."""
    import sys

    from . import hierarchical as H
    from . import priors as P

    command = args.priors_command
    if command == "fit":
        return H.run_cli(args)
    try:
        if command == "update":
            settings = H.Settings(seed=args.seed, chains=args.chains, warmup=args.warmup, draws=args.draws,
                                  target_accept=args.target_accept, e_population=args.e_population,
                                  ns_mu=args.ns_mu)
            out = update(args.tests, priors_dir=args.priors_dir, settings=settings, created=args.created,
                         allow_unreliable=args.allow_unreliable, min_ess=args.min_ess, retry=not args.no_retry,
                         log=lambda text: print(f"NOTE: {text}", file=sys.stderr),
                         discrepancy_draws=args.discrepancy_draws)
            d = out["document"]["diagnostics"]
            if out["result"] is None:  # finished from the journal of an interrupted run of this update
                print(f"NOTE: {out['notes'][0]}", file=sys.stderr)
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
            folder = Path(args.priors_dir) if args.priors_dir else _shipped_folder()
            print(provenance_text(folder, document), end="")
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
    except FolderBusy as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BUSY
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
