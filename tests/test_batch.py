"""Batches (issue 13): serial and dask give the same bytes; failing cases are rows; resume redoes only what is missing."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bayes_sideswipe import batch
from bayes_sideswipe.cli import main

CF11002 = Path(__file__).resolve().parents[1] / "cases" / "cf11002.yaml"
SMALL = "sampler: {chains: 2, warmup: 150, draws: 150, seed: %d}\n"


def _variant(folder, name, sampler, yaw="102.75 deg/s"):
    text = CF11002.read_text(encoding="utf-8").replace('"102.75 deg/s"', f'"{yaw}"')
    path = folder / f"{name}.yaml"
    path.write_text(text + sampler, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """Two good cases of one shape (different numbers and seeds) and a broken file."""
    folder = tmp_path_factory.mktemp("cases")
    a = _variant(folder, "a", SMALL % 1)
    b = _variant(folder, "b", SMALL % 2, yaw="98.0 deg/s")
    bad = folder / "bad.yaml"
    bad.write_text(CF11002.read_text(encoding="utf-8").replace("configuration: barrier", "configuration: wall"))
    return [a, b, bad]


@pytest.fixture(scope="module")
def serial(cases, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    records, summary = batch.run_batch(cases, out)
    return out, records, summary.read_bytes()


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    import logging

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=logging.ERROR) as c, distributed.Client(c) as client:
        yield batch.DaskExecutor(client)


def test_bad_file_is_a_row_with_its_error_and_others_finish(serial, cases):
    out, records, _ = serial
    by = {r["case"]: r for r in records}
    assert [r["case"] for r in records] == ["a", "b", "bad"]  # submission order
    assert by["bad"]["status"] == "error" and by["bad"]["verdict"] == "ERROR"
    assert str(cases[2]) in by["bad"]["error"] and "configuration" in by["bad"]["error"]
    for name in ("a", "b"):
        assert by[name]["status"] in ("ok", "unreliable")
        assert 30 < by[name]["speeds"][0]["median"] < 100
        assert (out / name / "report.pdf").is_file() and (out / name / batch.MARKER).is_file()
    assert not (out / "bad").exists()
    # Different evidence and seed: different numbers.
    assert by["a"]["speeds"][0]["median"] != by["b"]["speeds"][0]["median"]


def test_summary_table_rows_and_columns(serial):
    import pandas as pd

    out, records, _ = serial
    t = pd.read_csv(out / "batch-summary.csv", keep_default_na=False)
    assert tuple(t.columns) == batch.COLUMNS
    assert list(t.case) == ["a", "b", "bad"]
    a = t[t.case == "a"].iloc[0]
    summary = json.loads((out / "a" / "summary.json").read_text())
    assert float(a.median_kmh) == summary["speeds"]["fusion"]["kmh"]["median"]
    assert [float(a.eti90_low_kmh), float(a.eti90_high_kmh)] == summary["speeds"]["fusion"]["kmh"]["eti90"]
    assert a.vehicle == "fusion" and int(a.seed) == 1 and int(a.draws) == 150
    assert str(a.trustworthy) == str(summary["trustworthy"])
    assert str(a.validated) == str(summary["validation"]["validated"])
    assert t[t.case == "bad"].iloc[0].median_kmh == ""


def test_dask_two_workers_gives_the_same_bytes(serial, cases, cluster, tmp_path):
    records, summary = batch.run_batch(cases, tmp_path, ex=cluster)
    assert summary.read_bytes() == serial[2]
    import os

    assert all(r["pid"] not in (None, os.getpid()) for r in records)  # ran in the worker processes


def test_resume_redoes_only_what_is_missing(serial, cases, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(serial[0], out)
    (out / "b" / "report.pdf").unlink()  # interrupted while b's outputs were being moved into place
    (out / "batch-summary.csv").unlink()
    records, summary = batch.run_batch(cases, out)
    assert [r["resumed"] for r in records] == [True, False, False]
    assert summary.read_bytes() == serial[2]
    # An edited case file (new hash) or other sampler settings are not resumed; the same file is.
    import dataclasses

    from bayes_sideswipe.case import load_case

    case = load_case(cases[0])
    assert batch._resumable(out / "a", case) is not None
    assert batch._resumable(out / "a", dataclasses.replace(case, sha256="0" * 64)) is None
    assert batch._resumable(out / "a", batch._apply_overrides(case, {"seed": 7})) is None


def test_diagnostics_failure_is_reported_and_cli_exits_nonzero(serial, cases, tmp_path, capsys):
    # 2 chains x 150 draws cannot reach the gate's bulk ESS of 400: the case is a row marked unreliable.
    out, records, _ = serial
    a = records[0]
    assert a["status"] == "unreliable" and a["verdict"] == "UNRELIABLE" and not a["diagnostics_passed"]
    assert "ESS" in a["problems"] and a["min_ess_bulk"] < 400
    shutil.copytree(out, tmp_path / "o")
    assert main(["batch", str(cases[0]), str(cases[2]), "--out", str(tmp_path / "o"), "--no-progress",
                 "--allow-unreliable"]) == 1  # the bad file still fails
    cap = capsys.readouterr()
    assert "a: UNRELIABLE" in cap.err and "bad: ERROR" in cap.err and "1 already done" in cap.out
    assert main(["batch", str(cases[0]), "--out", str(tmp_path / "o"), "--no-progress"]) == 1
    assert main(["batch", str(cases[0]), "--out", str(tmp_path / "o"), "--no-progress", "--allow-unreliable"]) == 0


def test_sbc_on_dask_and_validate_on_an_executor(cases, cluster):
    import dataclasses

    from bayes_sideswipe import validate
    from bayes_sideswipe.calibration import simulate_and_reconstruct
    from bayes_sideswipe.case import load_case

    case = load_case(cases[0])  # the batch's shape: every process has its sampler compiled already
    serial = simulate_and_reconstruct(case, 3, seed=3)
    mapped = simulate_and_reconstruct(case, 3, seed=3, executor=cluster)
    assert serial.ranks.tolist() == mapped.ranks.tolist() and len(set(serial.ranks.tolist())) > 1
    assert all((serial.covered[p] == mapped.covered[p]).all() for p in serial.covered)

    # validate maps validate_test over picklable jobs (what dask ships) and keeps test order.
    import pickle

    class Recording(batch.SerialExecutor):
        def map(self, fn, items, **kw):
            self.fn, self.items = fn, [pickle.loads(pickle.dumps(x)) for x in items]
            return super().map(fn, self.items, **kw)

    ex, seen = Recording(), []
    settings = validate.Settings(discrepancy=False, sampler=dataclasses.replace(case.sampler, warmup=50, draws=50))
    table, _ = validate.validate(settings, tests=["CF11002", "CEN1201"], executor=ex,
                                 progress=lambda i, n, r: seen.append((i, n, r["test_id"])))
    assert ex.fn is validate.validate_test and [j[1:3] for j in ex.items] == [(0, "CEN1201"), (1, "CF11002")]
    assert table.test_id.tolist() == ["CEN1201", "CF11002"] and [x[:2] for x in seen] == [(1, 2), (2, 2)]
    assert table.median_kmh.iloc[0] != table.median_kmh.iloc[1]


@pytest.mark.slow
def test_sweep_serial_and_on_dask_give_the_same_rows(cluster, tmp_path, capsys):
    """The hidden-effect sweep is a command on the same executors: one database, the same row both ways.

    Every column is equal, the RMSEs and ELPD differences to 1e-10 relative: since the effect fit's dense mass-matrix
    block took e and mu/mu0 (issue 11), one loaded CI run gave an rmse_after that differed between
    the two in the 14th digit (every other column identical); cause not found (a dask worker runs its
    BLAS single-threaded, the test process does not; the same run passed alone, cold cache too).
    """
    from bayes_sideswipe import sweep

    # 40 tests (the default), not fewer: the database, candidates and shapes of test_check.py's tire-impulse check,
    # so the score tests', start's and model's compilations are shared through the persistent cache (an 8-test
    # database compiled them all afresh: 151 s of this test's 205 s on a loaded CI worker; issue 12).
    jobs = sweep.jobs(["tire_impulse"], [1.0], 1, chains=1, warmup=60, draws=60)
    serial = sweep.run_sweep(jobs, batch.SerialExecutor())
    mapped = sweep.run_sweep(jobs, cluster)
    floats = ("rmse_before", "rmse_after", "elpd_diff", "elpd_diff_se")
    strip = lambda rows: [{k: v for k, v in r.items() if k not in floats + ("seconds",)} for r in rows]  # noqa: E731
    assert strip(serial) == strip(mapped)
    for a, b in zip(serial, mapped):
        np.testing.assert_allclose([a[k] for k in floats], [b[k] for k in floats], rtol=1e-10)
    assert serial[0]["flagged"] and serial[0]["rmse_after"] < serial[0]["rmse_before"]  # a real check ran
    assert serial[0]["tried"] == "tire_impulse" and serial[0]["elpd_diff_se"] > 0
    pit = sweep.parse_pit(serial[0]["pit"])  # the truth's PIT under the kept fit; none when not kept
    assert (list(pit), all(0 <= p <= 1 for p in pit.values())) == ((["tau"], True) if serial[0]["kept"] else ([], True))
    assert isinstance(serial[0]["recommend"], str)
    summary = sweep.summary_table(serial)
    assert summary.splitlines()[1].split()[:3] == ["tire_impulse", "1.00", "1"]
    with pytest.raises(Exception, match="unknown effect 'tyre'"):
        sweep.jobs(["tyre"], [1.0], 1)


def test_expand_cases_folders_globs_and_clashes(tmp_path, cases):
    folder = cases[0].parent
    assert batch.expand_cases([str(folder)]) == sorted(cases)
    assert batch.expand_cases([str(folder / "[ab].yaml"), str(cases[0])]) == cases[:2]
    with pytest.raises(batch.BatchError, match="no such file"):
        batch.expand_cases([str(tmp_path / "missing*.yaml")])
    (tmp_path / "sub").mkdir()
    shutil.copy(cases[0], tmp_path / "sub" / "a.yaml")
    with pytest.raises(batch.BatchError, match="output folder a/"):
        batch.expand_cases([str(cases[0]), str(tmp_path / "sub" / "a.yaml")])
    with pytest.raises(batch.BatchError, match="expected case files"):
        batch.expand_cases([str(tmp_path / "sub" / "nothing")])
