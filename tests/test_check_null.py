"""Model criticism without a findable effect: a control, a user's effect, video-only tests.

Databases and fixtures: tests/check_databases.py and conftest.py.
"""

import pytest
from check_databases import MODERATE

from bayes_sideswipe import check as C

pytestmark = pytest.mark.slow


def test_control_flags_nothing_beyond_the_nominal_rate_and_prefers_no_effect(hidden_check):
    rep = hidden_check()
    assert not rep["base"]["fails"]
    assert rep["base"]["flagged"] <= 3 * rep["base"]["expected"] + 2
    step = rep["steps"][0]
    assert abs(step["elpd_diff"]) <= 2 * step["elpd_diff_se"], (step["elpd_diff"], step["elpd_diff_se"])
    assert not step["accepted"]
    assert rep["conclusion"]["named"] is None


def test_score_test_is_calibrated_under_the_null(hidden_check):
    """Under no hidden effect, the LM p-values of the candidates are not all tiny."""
    rep = hidden_check()
    ps = [r["p"] for r in rep["identifiability"]["ranking"]]
    assert min(ps) > 0.001, ps


def test_user_effect_from_a_file_is_ranked_first_and_the_error_falls(hidden_check):
    rep = hidden_check("gyro_bias", {"bias": 0.05})
    step = rep["steps"][0]
    assert step["ranking"][0]["effect"] == "gyro_bias"
    assert step["accepted"] and step["rmse_after"] < step["rmse_before"]
    lo, hi = step["effect_sizes"]["gyro_bias.bias"]["eti90"]
    assert lo <= 0.05 <= hi
    # Its signature is its own: no built-in mimics it.
    sim = rep["identifiability"]["similarity"]
    i = sim["effects"].index("gyro_bias")
    assert max(v for j, v in enumerate(sim["matrix"][i]) if j != i) < C.SIMILAR


def test_video_only_reports_that_candidates_cannot_be_told_apart(hidden_check):
    rep = hidden_check("tire_impulse", MODERATE["tire_impulse"], level="video")
    assert rep["instruments"]["every_test"] == ["video"]
    c = rep["conclusion"]
    assert c["named"] is None and c["separable"] is False
    assert "cannot be told apart" in c["text"]
    recommend = rep["identifiability"]["recommend"]
    assert recommend and set(recommend) <= {"yaw_rate_sensor", "load_cells", "measured_phi", "accelerometer"}
    assert " and ".join(recommend) in c["text"]
