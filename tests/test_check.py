"""Model criticism finds, names and sizes a hidden effect (issue: model criticism).

Databases and fixtures: tests/check_databases.py and conftest.py.
"""

import json
from pathlib import Path

import pytest
from check_databases import MODERATE

from bayes_sideswipe import check_report as R

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("effect", sorted(MODERATE))
def test_hidden_effect_is_found_named_and_sized(hidden_check, effect):
    rep = hidden_check(effect, MODERATE[effect])
    assert rep["base"]["fails"], rep["base"]
    step = rep["steps"][0]
    assert step["ranking"][0]["effect"] == effect
    assert step["effect"] == effect and step["accepted"]
    assert step["rmse_after"] <= 0.5 * step["rmse_before"], (step["rmse_before"], step["rmse_after"])
    assert step["elpd_diff"] > 2 * step["elpd_diff_se"]
    for name, s in step["effect_sizes"].items():
        truth = MODERATE[effect][name.split(".")[1]]
        lo, hi = s["eti90"]
        assert lo <= truth <= hi, (name, truth, lo, hi)
    assert rep["conclusion"]["named"] == effect
    assert not rep["base_diagnostics"] and not step["diagnostics"]


def test_error_history_falls_and_outputs_are_written(hidden_check, tmp_path):
    rep = hidden_check("tire_impulse", MODERATE["tire_impulse"])
    hist = rep["history"]
    assert [h["model"] for h in hist] == ["base (rigid-body PIM)", "base + tire_impulse"]
    assert hist[1]["rmse"] < hist[0]["rmse"] and hist[1]["elpd"] > hist[0]["elpd"]
    files = R.write_outputs(rep, tmp_path / "out", history_file=tmp_path / "history.json")
    R.append_history(tmp_path / "history.json", rep)
    assert len(json.loads((tmp_path / "history.json").read_text())) == 4  # appended, never overwritten
    report = json.loads(Path(files["json"]).read_text())
    assert report["conclusion"]["named"] == "tire_impulse"
    table = R.tests_table(rep, "base")
    assert len(table) == 40 * 9 and table["flagged"].sum() == rep["base"]["flagged"]
    for name in ("calibration", "residuals_vs_covariates", "residuals_by_channel", "error_history"):
        assert Path(files[name]).stat().st_size > 10_000
    text = R.format_check(rep)
    assert "FAILS" in text and "CONCLUSION: tire_impulse" in text
    assert not list((tmp_path / "out").glob(".*"))  # no temporary files left
