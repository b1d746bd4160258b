"""Prior updates on hand-written tests, the folder lock and crash safety (issue: prior updates, 15).

Split from test_priors_update.py so that pytest-xdist (one file per worker)
can run these beside it: both files hold full-size fits.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

from bayes_sideswipe import hierarchical as H
from bayes_sideswipe import priors as P
from bayes_sideswipe import prior_update as U
from test_priors_update import (CREATED, SHIFTED_ROWS, _seed_added_database, digest_tree, fresh_priors_dir, run,
                                synthetic_rows, write_csv)


HANDWRITTEN = Path(__file__).parent / "data" / "handwritten_barrier_tests.csv"
# Subprocess updates use a tiny fit (1 x (40 + 40), --allow-unreliable): these tests are about the files. Their new
# tests are test_priors_update.py's: the first 5, then the next 15 of SHIFTED_ROWS, the data of fits there (a fresh
# process finds those compilations in the persistent cache, about 40 s each when cold; issue 12).
TINY_ARGS = ["--chains", "1", "--warmup", "40", "--draws", "40", "--allow-unreliable", "--created", CREATED,
             "--discrepancy-draws", "0"]


def published(folder):
    """digest_tree without the update's hidden staging/journal folders."""
    return {k: v for k, v in digest_tree(folder).items() if not k.startswith(".update-")}


def cli_process(args, fault=None, **popen):
    """``priors update`` in a separate Python process (``BAYES_SIDESWIPE_FAULT`` set to ``fault``)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != U.FAULT_ENV}
    if fault:
        env[U.FAULT_ENV] = fault
    src = str(Path(U.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    command = [sys.executable, "-m", "bayes_sideswipe.prior_update", "update", *args]
    if popen.pop("background", False):
        return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)


def assert_consistent(folder):
    problems, pending = U.provenance_problems(folder)
    assert problems == {} and pending is None, (problems, pending)


@pytest.fixture(scope="module")
def handwritten_update(tmp_path_factory):
    """The default update (4 x (500 + 1000); retried once with longer adaptation if needed) with five hand-written tests."""
    folder = fresh_priors_dir(tmp_path_factory.mktemp("handwritten"))
    notes = []
    # The gate is about the fit; the discrepancy re-estimate is tested in test_priors_update.py.
    out = U.update(HANDWRITTEN, priors_dir=folder, created=CREATED, log=notes.append, discrepancy_draws=0)
    return out, notes, folder


def test_handwritten_tests_are_plausible_and_hand_written():
    """The file is a lab's (paper-style ΔVx, ΔVy, Ω in ft/s and deg/s), not model draws; least squares on each
    row (radius of gyration free) gives e, mu/mu0 inside the paper's ranges, one non-sideswipe row at
    0.97 < mu/mu0 < 1 and one sideswipe row at e = 0."""
    from scipy.optimize import least_squares

    from bayes_sideswipe.records import read_test_records

    text = HANDWRITTEN.read_text()
    assert "dvx_reported [ft/s]" in text and "vx_post" not in text
    rows = read_test_records(HANDWRITTEN)
    fitted = {}
    for _, row in rows.iterrows():
        obs = np.array([row.vx_post, row.vy_post, row.omega_post])

        def residual(p, row=row):
            return (np.asarray(H.post_velocity(row.v0, row.d, row.phi, row.gamma, *p)) - obs) / np.asarray(H.SIGMA)

        fits = [least_squares(residual, start, bounds=([0, 0.3, 1.0], [1, 1, 1.9]))
                for start in ([0.05, 0.8, 1.3], [0.2, 0.95, 1.5])]
        fitted[row.test_id] = (row.group, min(fits, key=lambda f: f.cost).x)
    print(fitted)
    assert all(0 <= x[0] <= 0.31 and 0.72 <= x[1] <= 1.0 for _, x in fitted.values())
    assert any(g == "non_sideswipe" and 0.97 < x[1] < 0.995 for g, x in fitted.values())
    assert any(g == "sideswipe" and x[0] < 0.01 for g, x in fitted.values())


@pytest.mark.slow
def test_default_update_with_handwritten_tests_passes_the_gate(handwritten_update):
    out, notes, folder = handwritten_update
    d = out["result"]["diagnostics"]
    print("diagnostics", {k: v for k, v in d.items() if k != "population"}, "notes", notes)
    assert out["problems"] == [] and "unreliable" not in out["document"]["diagnostics"]
    assert d["max_r_hat"] <= 1.01 and d["min_ess"] >= 400 and d["divergences"] == 0
    assert not any("retried" in n for n in notes) and "retried" not in out["document"]["diagnostics"]  # first run
    # The near-one non-sideswipe model (default from v4) keeps every non-sideswipe test in [0.97, 1].
    ns = [j for j, g in enumerate(out["result"]["groups"]) if g == "non_sideswipe"]
    mu = out["result"]["samples"]["mu_frac"][..., ns]
    assert mu.min() >= 0.97 and mu.max() <= 1.0
    assert "--ns-mu beta keeps it" in out["model_note"]  # v3 had the Beta; the note says the model changed
    assert out["document"]["added_tests"] == [f"LAB-10{i}" for i in range(1, 6)]
    assert_consistent(folder)


def test_retry_once_with_longer_adaptation_then_refuse(tmp_path, monkeypatch):
    """A fit that fails the gate is retried once (warmup x 2, target_accept >= 0.9), said so, then refused."""
    calls = []

    def failing_fit(settings, added, progress):
        calls.append(settings)
        return {"diagnostics": {"max_r_hat": 1.03, "min_ess": 120.0, "divergences": 0}}

    monkeypatch.setattr(H, "fit", failing_fit)
    folder = fresh_priors_dir(tmp_path)
    new = write_csv(tmp_path / "new.csv", synthetic_rows(2, 7))
    before = digest_tree(folder)
    notes = []
    with pytest.raises(U.UnreliableFit, match="UNRELIABLE FIT after one retry with longer adaptation, nothing"):
        U.update(new, priors_dir=folder, created=CREATED, log=notes.append)
    assert [(s.warmup, s.target_accept) for s in calls] == [(500, 0.8), (1000, 0.9)]
    assert len(notes) == 1 and "retried once with longer adaptation: warmup 500 -> 1000" in notes[0]
    assert "max R-hat 1.0300 > 1.01" in notes[0]
    assert digest_tree(folder) == before
    calls.clear()
    with pytest.raises(U.UnreliableFit, match=r"^UNRELIABLE FIT, nothing written"):
        U.update(new, priors_dir=folder, created=CREATED, retry=False)
    assert len(calls) == 1


@pytest.mark.slow
def test_killed_update_leaves_a_consistent_folder_and_completes(tmp_path, capsys):
    """kill (os._exit, as kill -9: no cleanup) at the database write and at the prior-file write: the published files are as before or the complete new version; the same update then completes."""
    from bayes_sideswipe.database import added_tests_path

    folder = fresh_priors_dir(tmp_path)
    before = published(folder)
    first = write_csv(tmp_path / "first.csv", SHIFTED_ROWS[:5])
    ids = [r["test_id"] for r in SHIFTED_ROWS[:20]]
    args = ["--tests", str(first), "--priors-dir", str(folder), *TINY_ARGS]

    (folder / f"{U.STAGING_PREFIX}killed").mkdir()  # what a kill before the commit leaves: removed, ignored
    killed = cli_process(args, fault="database")  # committed; killed at the database write
    assert killed.returncode == U.FAULT_EXIT, killed.stderr
    assert published(folder) == before and (folder / U.PENDING).is_dir()
    assert not list(folder.glob(U.STAGING_PREFIX + "*"))
    assert run(["show", "--priors-dir", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "WARNING: an update to v4 (iihs-hierarchical-v4.yaml, from first.csv) was interrupted" in out

    done = cli_process(args)  # the same update: finished from its journal, no refit
    assert done.returncode == 0, done.stderr
    assert "interrupted after it was committed; finished it now: v4" in done.stderr
    v4 = P.load_priors(version=4, priors_dir=folder)
    assert v4["added_tests"] == ids[:5]
    assert_consistent(folder)
    assert sorted(set(published(folder)) - set(before)) == ["database/added_tests.csv", "iihs-hierarchical-v4.yaml"]
    v4_state = published(folder)

    second = write_csv(tmp_path / "second.csv", SHIFTED_ROWS[5:20])
    args = ["--tests", str(second), "--priors-dir", str(folder), *TINY_ARGS]
    killed = cli_process(args, fault="prior")  # database written, killed at the prior-file write
    assert killed.returncode == U.FAULT_EXIT, killed.stderr
    assert "iihs-hierarchical-v5.yaml" not in published(folder)
    assert ids[5] in added_tests_path(folder).read_text()  # database first: its rows, no version yet
    assert U.provenance_problems(folder)[0] == {}  # no published version contradicts the database
    done = cli_process(args)
    assert done.returncode == 0, done.stderr
    assert "finished it now: v5" in done.stderr
    assert_consistent(folder)
    assert P.load_priors(version=5, priors_dir=folder)["added_tests"] == ids
    assert {k: v for k, v in published(folder).items() if k != "database/added_tests.csv"
            and k != "iihs-hierarchical-v5.yaml"} == {k: v for k, v in v4_state.items()
                                                      if k != "database/added_tests.csv"}
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]  # no staging or journal left


@pytest.mark.slow
def test_two_concurrent_updates_one_wins_the_other_refuses(tmp_path, capsys):
    import time

    folder = fresh_priors_dir(tmp_path)
    a = write_csv(tmp_path / "a.csv", SHIFTED_ROWS[:5])
    b = write_csv(tmp_path / "b.csv", synthetic_rows(2, 22, prefix="B"))
    b_bytes = b.read_bytes()
    go = tmp_path / "go"
    winner = cli_process(["--tests", str(a), "--priors-dir", str(folder), *TINY_ARGS], fault=f"locked:pause:{go}",
                         background=True)
    try:
        deadline = time.monotonic() + 120
        while not Path(f"{go}.reached").exists():  # the winner holds the lock
            assert winner.poll() is None and time.monotonic() < deadline, winner.communicate()
            time.sleep(0.05)
        before = digest_tree(folder)
        assert run(["update", "--tests", str(b), "--priors-dir", str(folder), *TINY_ARGS]) == U.EXIT_BUSY
        err = capsys.readouterr().err
        assert "another priors update is running on this folder" in err and "nothing written" in err
        assert digest_tree(folder) == before and b.read_bytes() == b_bytes
    finally:
        go.write_text("go")
    out, err = winner.communicate(timeout=600)
    assert winner.returncode == 0, err
    v4 = P.load_priors(version=4, priors_dir=folder)
    assert v4["added_tests"] == [r["test_id"] for r in SHIFTED_ROWS[:5]]
    assert "B22-000" not in (folder / "database" / "added_tests.csv").read_text()
    assert_consistent(folder)


def test_show_flags_a_version_whose_provenance_does_not_match(tmp_path, capsys):
    """The issue's state: a published v4 whose added tests never reached added_tests.csv."""
    folder = fresh_priors_dir(tmp_path)
    assert run(["show", "--priors-dir", str(folder)]) == 0
    assert f"provenance: every version in {folder} matches its database" in capsys.readouterr().out
    document = yaml.safe_load((folder / "iihs-hierarchical-v3.yaml").read_text())
    document.update(prior_version=4, name="iihs-hierarchical-v4", previous_version=3, added_tests=["LOST-1"],
                    database_sha256="0" * 64)
    (folder / "iihs-hierarchical-v4.yaml").write_text(yaml.safe_dump(document, sort_keys=False))
    _seed_added_database(folder, [{**synthetic_rows(1, 9)[0], "test_id": "OTHER-1"}])
    assert run(["show", "--priors-dir", str(folder), "--version", "3"]) == 0
    out = capsys.readouterr().out
    assert (f"WARNING: v4 (iihs-hierarchical-v4.yaml): provenance does not match the database in {folder}: "
            "database_sha256 000000000000... names no state of the database") in out
    assert "added tests not in the database: LOST-1" in out
    assert "WARNING: v3" not in out and "every version" not in out
    # a version naming a real state of the database but claiming a test that state does not hold
    from bayes_sideswipe.database import database_hash

    document.update(database_sha256=database_hash(b""))
    (folder / "iihs-hierarchical-v4.yaml").write_text(yaml.safe_dump(document, sort_keys=False))
    problems, pending = U.provenance_problems(folder)
    assert problems == {4: ["added tests not in that state of the database: LOST-1"]} and pending is None
