"""Output files of a reconstruction (bayes_sideswipe.report): content, not just existence.

One tiny real reconstruction per module: the shipped example case
``cases/pickup_crossover.yaml`` (the paper's Example Reconstruction) with
2 chains x (200 + 200) draws, so its diagnostics may well fail: the report
must then say so, which is tested too (and the reliable verdict with a forged
summary). The case name is replaced by one full of typst markup characters,
which the PDF must print as typed.

Needs ``pypdf`` (test extra) to read the PDF's text back.
"""

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from bayes_sideswipe import __version__, report
from bayes_sideswipe.case import load_case, resolve
from bayes_sideswipe.priors import load_priors

import pypdf  # noqa: E402  (test extra)

KMH = 3.6
CASE_FILE = Path(__file__).resolve().parents[1] / "cases" / "pickup_crossover.yaml"
CASE_NAME = "pickup #1 *draft* $x_y$ <a> @b"  # typst-active characters, printed as typed
SEED = 7
COMMAND = "bayes-sideswipe reconstruct --case 'cases/pickup #1.yaml' --seed 7"


@pytest.fixture(scope="module")
def case():
    c = load_case(CASE_FILE)
    sampler = dataclasses.replace(c.sampler, chains=2, warmup=200, draws=200, seed=SEED)
    return dataclasses.replace(c, name=CASE_NAME, sampler=sampler)


@pytest.fixture(scope="module")
def resolved(case):
    return resolve(case)


EXPECTED_KEYS = {"posterior", "resolved_case", "summary", "speeds", "collision_parameters", "rank", "pair",
                 "evidence", "report", "report_source", "report_data"}


@pytest.fixture(scope="module")
def rec(case):
    from bayes_sideswipe.reconstruct import reconstruct

    return reconstruct(case, priors=load_priors(version=1), progress=False, prior_draws=1000)


@pytest.fixture(scope="module")
def written(rec, resolved, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "out"  # not there yet: write_outputs creates it
    files = report.write_outputs(rec, out, resolved_case=resolved, command=COMMAND)
    return out, files


def pdf_text(path):
    text = "\n".join(page.extract_text() for page in pypdf.PdfReader(path).pages)
    return " ".join(text.split())  # line breaks inside a cell are layout, not content


@pytest.fixture(scope="module")
def text(written):
    return pdf_text(written[1]["report"])


def forged(rec, **summary):
    return dataclasses.replace(rec, summary={**rec.summary, **summary})


@pytest.fixture
def reuse_figures(written, monkeypatch):
    """Copy the module run's figures instead of drawing them again (they are tested on their own)."""
    import shutil

    def copy(rec, folder, **kwargs):
        return {name: shutil.copy(written[1][name], folder) for name in report.FIGURES}

    monkeypatch.setattr(report, "make_figures", copy)


# --------------------------------------------------------------------------


def test_every_file_written_and_nothing_else(written):
    out, files = written
    assert set(files) == EXPECTED_KEYS
    assert all(p.parent == out and p.is_file() and p.stat().st_size > 0 for p in files.values())
    assert sorted(os.listdir(out)) == sorted(p.name for p in files.values())  # no staging leftovers


def test_summary_json_is_strict_and_matches_posterior(written, rec, case):
    import arviz as az

    out, files = written

    def no_constants(name):
        raise AssertionError(f"summary.json contains {name}")

    summary = json.loads(files["summary"].read_text(), parse_constant=no_constants)
    dt = az.from_netcdf(files["posterior"])
    for name, entry in summary["speeds"].items():
        draws = np.asarray(dt["posterior"][entry["site"]]).ravel()
        assert draws.size == case.sampler.chains * case.sampler.draws
        assert entry["kmh"]["median"] == pytest.approx(np.median(draws * KMH), rel=1e-12)
        lo, hi = np.quantile(draws * KMH, [0.05, 0.95])
        assert entry["kmh"]["eti90"] == pytest.approx([lo, hi], rel=1e-12)
    assert summary["case"]["sha256"] == case.sha256
    assert summary["sampler"]["seed"] == SEED
    assert summary["problems"] == list(rec.summary["problems"])


def test_posterior_netcdf_carries_provenance(written, rec, case):
    import arviz as az

    dt = az.from_netcdf(written[1]["posterior"])
    attrs = dt.attrs
    assert attrs["bayes_sideswipe_package_version"] == __version__
    assert attrs["bayes_sideswipe_case_sha256"] == case.sha256
    assert attrs["bayes_sideswipe_prior_name"] == "iihs-appendix2-v1"
    assert int(attrs["bayes_sideswipe_prior_version"]) == 1
    assert int(attrs["bayes_sideswipe_seed"]) == SEED
    assert int(attrs["bayes_sideswipe_sampler_chains"]) == 2
    assert int(attrs["bayes_sideswipe_sampler_draws"]) == 200
    assert attrs["bayes_sideswipe_command"] == COMMAND
    assert {"posterior", "sample_stats", "log_likelihood", "posterior_predictive", "observed_data"} <= set(dt.children)
    assert not any(k.startswith("bayes_sideswipe_") for k in rec.datatree.attrs)  # caller's tree untouched


def test_resolved_case_round_trips_with_header(written, case, resolved):
    path = written[1]["resolved_case"]
    raw = path.read_text(encoding="utf-8")
    header = [line for line in raw.splitlines() if line.startswith("#")]
    assert any(case.sha256 in line for line in header) and any(__version__ in line for line in header)
    assert yaml.safe_load(raw) == report.jsonable(resolved)


def test_pdf_states_provenance_status_and_headline_numbers(text, rec, case):
    assert case.sha256 in text
    assert f"Seed {SEED}" in text
    assert CASE_NAME in text  # printed as typed, not read as typst markup
    assert COMMAND in text
    assert report.status_line(rec.summary) in text
    assert "iihs-appendix2-v1" in text
    for name, entry in rec.summary["speeds"].items():
        assert f"{report.format_kmh(entry['kmh']['median'])} km/h" in text
        assert f"{report.format_kmh(entry['least_squares_kmh'])} km/h" in text
    for problem in rec.summary["problems"]:
        assert problem in text
    for v in case.vehicles:  # the vehicles' assumption notes, as written in the case
        assert " ".join(v.assumptions.split())[:60] in text


@pytest.mark.parametrize("name", ["speeds", "collision_parameters", "rank", "pair", "evidence"])
def test_figures_are_real_pngs(written, name):
    from PIL import Image

    path = written[1][name]
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        width, height = im.size
        pixels = np.asarray(im.convert("L"), dtype=float)
    assert 900 <= width <= 2000 and 300 <= height <= 3000
    assert pixels.std() > 10  # not a blank canvas
    assert (pixels < 128).mean() > 0.005  # some ink: axes, labels, data


def test_figures_drawn_by_the_helper_process_are_the_same_files(written, rec, tmp_path):
    """The CLI's helper process draws HELPER_FIGURES while this one draws the rest (issue 12): the same bytes as
    drawn here alone (the module's files); a helper shut down or dead is replaced by drawing here."""
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    helper = report.figure_helper()
    assert helper is not None
    sent, submit = [], helper.submit
    helper.submit = lambda *args, **kwargs: sent.append(submit(*args, **kwargs)) or sent[-1]
    try:
        files = report.make_figures(rec, tmp_path, helper=helper)
        assert set(files) == set(report.FIGURES) and set(report.HELPER_FIGURES) <= set(files)
        assert len(sent) == len(report.HELPER_FIGURES) and all(f.exception() is None for f in sent)  # drawn there
        for name, path in files.items():
            assert path.read_bytes() == written[1][name].read_bytes(), name
        helper.shutdown()
        (tmp_path / "shut").mkdir()
        files = report.make_figures(rec, tmp_path / "shut", helper=helper)  # shut down: submit raises
        assert all(files[n].read_bytes() == written[1][n].read_bytes() for n in report.HELPER_FIGURES)
    finally:
        helper.shutdown()

    class Died:  # a helper process that died with the figures sent to it
        def submit(self, *args, **kwargs):
            future = Future()
            future.set_exception(BrokenProcessPool("the helper process died"))
            return future

    (tmp_path / "died").mkdir()
    files = report.make_figures(rec, tmp_path / "died", helper=Died())
    assert all(files[n].read_bytes() == written[1][n].read_bytes() for n in report.FIGURES)


def test_unreliable_result_says_so(rec, resolved, tmp_path, reuse_figures):
    files = report.write_outputs(forged(rec, problems=["forged problem: R-hat 1.5"], trustworthy=False),
                                 tmp_path, resolved_case=resolved, command=COMMAND)
    text = pdf_text(files["report"])
    assert report.STATUS_UNRELIABLE in text
    assert "forged problem: R-hat 1.5" in text
    assert json.loads(files["summary"].read_text())["problems"] == ["forged problem: R-hat 1.5"]


def test_reliable_result_says_so(rec, resolved, tmp_path, reuse_figures):
    validation = {"validated": True, "statement": "on 41 IIHS barrier tests (test), k of 41", "reasons": []}
    files = report.write_outputs(forged(rec, problems=[], trustworthy=True, validation=validation), tmp_path,
                                 resolved_case=resolved, command=COMMAND)
    text = pdf_text(files["report"])
    assert report.STATUS_RELIABLE in text
    assert "UNRELIABLE" not in text and "NOT VALIDATED" not in text
    assert "on 41 IIHS barrier tests (test), k of 41" in text


def test_sound_but_unvalidated_case_is_not_called_reliable(rec, resolved, tmp_path, reuse_figures):
    # The pickup case is vehicle-to-vehicle: outside what validate measured.
    assert rec.summary["validation"]["validated"] is False
    assert any("vehicle-to-vehicle" in r for r in rec.summary["validation"]["reasons"])
    files = report.write_outputs(forged(rec, problems=[], trustworthy=True), tmp_path,
                                 resolved_case=resolved, command=COMMAND)
    text = " ".join(pdf_text(files["report"]).split())
    assert report.STATUS_NOT_VALIDATED in text and report.STATUS_RELIABLE not in text
    assert "vehicle-to-vehicle cases are not validated" in text


def test_reference_values_only_from_argument(rec, resolved, tmp_path, text, reuse_figures):
    label = "published least squares (test)"
    assert label not in text
    files = report.write_outputs(rec, tmp_path, resolved_case=resolved, command=COMMAND,
                                 reference={"pickup": 65.6}, reference_label=label)
    with_ref = pdf_text(files["report"])
    assert label in with_ref and "65.6 km/h" in with_ref


def test_failure_midway_leaves_outdir_as_it_was(rec, resolved, tmp_path, monkeypatch, reuse_figures):
    (tmp_path / "summary.json").write_text("old run\n")
    (tmp_path / "notes.txt").write_text("keep me\n")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def boom(*args, **kwargs):
        raise RuntimeError("typst failed")

    monkeypatch.setattr(report, "_compile_pdf", boom)
    with pytest.raises(RuntimeError, match="typst failed"):
        report.write_outputs(rec, tmp_path, resolved_case=resolved, command=COMMAND)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_summary_with_nan_is_written_as_null():
    assert report.jsonable({"a": np.float64("nan"), "b": (np.int64(2), np.float32(0.5)), "c": np.bool_(True)}) == \
        {"a": None, "b": [2, 0.5], "c": True}
