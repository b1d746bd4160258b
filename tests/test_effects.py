"""Built-in effects, user effect files and the instrument channels (fast, no sampling)."""

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayes_sideswipe import effects as E
from bayes_sideswipe import instruments as I
from bayes_sideswipe import pim, synthetic
from bayes_sideswipe.errors import InputError, RecordError
from bayes_sideswipe.records import validate_records

USER = Path(__file__).resolve().parents[1] / "examples" / "effects" / "gyro_bias.py"


def one_test(**change):
    t = {"mass": 1600.0, "inertia": 1.45**2 * 1600.0, "has_inertia": True, "v0": 17.9, "vy0": 0.0, "omega0": 0.0,
         "d": 2.2, "gamma": math.radians(74.0), "accel_x": -0.3, "accel_y": 0.05}
    t.update(change)
    return {k: jnp.asarray(v, dtype=jnp.float64) for k, v in t.items()}


def channels(effects=(), params=(), **change):
    return {k: float(v) for k, v in I.predict(one_test(**change), 0.1, 0.85, math.radians(30.0), 0.0,
                                              effects, params).items()}


def test_rigid_body_channels_are_consistent():
    """Load cells see m ΔV; the accelerometer at the CG sees ΔV; gyro and video see the same Ω."""
    ch = channels()
    m = 1600.0
    assert ch["impulse_x"] == pytest.approx(m * (ch["video_vx"] - 17.9), rel=1e-10)
    assert ch["impulse_y"] == pytest.approx(m * ch["video_vy"], rel=1e-10)
    assert ch["gyro_omega"] == ch["video_omega"]
    at_cg = channels(accel_x=0.0, accel_y=0.0)
    assert at_cg["accel_dvx"] == pytest.approx(ch["video_vx"] - 17.9, rel=1e-12)
    # Off the CG the sensor sees the rotation: ΔV + ΔΩ z x r.
    assert ch["accel_dvy"] - at_cg["accel_dvy"] == pytest.approx(ch["video_omega"] * -0.3, rel=1e-10)


def test_tire_impulse_slows_the_vehicle_and_bypasses_the_load_cells():
    (tire,) = E.load_effects(["tire_impulse"])
    base, out = channels(), channels((tire,), ({"tau": 0.7},))
    assert out["video_vx"] - base["video_vx"] == pytest.approx(-0.7, rel=1e-10)  # along -x, the pre-impact velocity
    assert out["video_vy"] == pytest.approx(base["video_vy"], abs=1e-12)
    assert out["impulse_x"] == pytest.approx(base["impulse_x"], rel=1e-12)  # not through the contact
    assert out["video_omega"] == pytest.approx(base["video_omega"], rel=1e-12)


def test_contact_moment_changes_only_the_yaw_rate():
    (moment,) = E.load_effects(["contact_moment"])
    base, out = channels(), channels((moment,), ({"lam": 0.1},))
    res = pim.impact(pim.Body(1600.0, 1.45**2 * 1600.0, jnp.array([17.9, 0.0]), 0.0, 0.0, 2.2, math.radians(30.0)),
                     pim.Barrier(), pim.Collision(0.1, math.radians(74.0), mu_frac=0.85))
    expected = 0.1 * float(res.normal_impulse) / (1.45**2 * 1600.0)
    assert out["video_omega"] - base["video_omega"] == pytest.approx(expected, rel=1e-10)
    for c in ("video_vx", "video_vy", "impulse_x", "impulse_y"):
        assert out[c] == pytest.approx(base[c], rel=1e-12), c


def test_marker_offset_changes_only_the_video_velocities():
    (marker,) = E.load_effects(["marker_offset"])
    base, out = channels(), channels((marker,), ({"dx": 0.3, "dy": 0.2},))
    w = base["video_omega"]
    assert out["video_vx"] - base["video_vx"] == pytest.approx(-w * 0.2, rel=1e-10)
    assert out["video_vy"] - base["video_vy"] == pytest.approx(w * 0.3, rel=1e-10)
    for c in ("video_omega", "gyro_omega", "impulse_x", "accel_dvx", "accel_dvy"):
        assert out[c] == base[c], c


def test_effects_vanish_at_their_null_and_are_differentiable():
    fx = E.load_effects(["tire_impulse", "contact_moment", "marker_offset", str(USER)])
    base = channels()
    at_null = channels(fx, E.null_params(fx))
    for c in I.CHANNELS:
        assert at_null[c] == pytest.approx(base[c], rel=1e-12, abs=1e-12), c
    f = lambda tau: I.predict_vector(one_test(), 0.1, 0.85, 0.5, 0.0, fx[:1], ({"tau": tau},))  # noqa: E731
    assert np.all(np.isfinite(np.asarray(jax.jacfwd(f)(0.0))))


def test_user_effect_file_loads_without_editing_the_package():
    (bias,) = E.load_effects([str(USER)])
    assert bias.name == "gyro_bias" and bias.stage == "measurement"
    out = channels((bias,), ({"bias": 0.05},))
    assert out["gyro_omega"] - channels()["gyro_omega"] == pytest.approx(0.05)


@pytest.mark.parametrize("text, match", [
    ("x = 1\n", "defines neither EFFECT nor EFFECTS"),
    ("raise RuntimeError('boom')\n", "importing it failed: RuntimeError: boom"),
    ("class X:\n    name = 'x'\n    stage = 'later'\n    params = ()\nEFFECT = X()\n", "stage"),
])
def test_bad_effect_files_are_refused_clearly(tmp_path, text, match):
    path = tmp_path / "mine.py"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        E.load_effects([str(path)])
    assert str(path) in str(info.value)


def test_unknown_or_repeated_effects_are_refused():
    with pytest.raises(InputError, match="unknown effect 'tyre'"):
        E.load_effects(["tyre"])
    with pytest.raises(InputError, match="selected twice"):
        E.load_effects(["tire_impulse", "tire_impulse"])


def test_incomplete_instrument_is_refused_with_row_and_columns():
    row = {"test_id": "T1", "configuration": "barrier", "v0": 17.9, "vx_post": 6.0, "vy_post": -3.0,
           "omega_post": 1.8, "impulse_x": -20000.0}
    import pandas as pd

    with pytest.raises(RecordError, match=r"data row 1 \(test_id 'T1'\).*instrument 'load_cells' is incomplete"):
        validate_records(pd.DataFrame([row]), source="my.csv")


def test_synthetic_records_validate_and_round_trip(tmp_path):
    from bayes_sideswipe.records import read_test_records

    (tire,) = E.load_effects(["tire_impulse"])
    records, truth = synthetic.generate(6, effects=(tire,), effect_params=({"tau": 1.0},), seed=3)
    path = synthetic.write_csv(records, tmp_path / "syn.csv")
    back = read_test_records(path)
    assert list(back["test_id"]) == list(records["test_id"])
    np.testing.assert_allclose(back["impulse_x"], records["impulse_x"], rtol=1e-9)
    arrays = I.records_to_arrays(back)
    assert arrays["mask"].sum(axis=0).tolist() == [6.0] * len(I.CHANNELS)
    assert truth["effects"] == {"tire_impulse": {"tau": 1.0}}
    video, _ = synthetic.generate(4, level="video", seed=3)
    assert I.present_instruments(I.records_to_arrays(video))[0] == ["video"]


def test_check_cli_refuses_bad_input_before_fitting(tmp_path, capsys):
    from bayes_sideswipe.cli import main

    bad = tmp_path / "bad.csv"
    bad.write_text("test_id,configuration,v0\nT1,barrier,17.9\n")
    assert main(["check", "--tests", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "post-impact measurements" in err
    assert main(["check", "--effects", "tyre", "--out", str(tmp_path / "o")]) == 2
    assert "unknown effect 'tyre'" in capsys.readouterr().err
    assert main(["synthetic", "--out", str(tmp_path / "s.csv"), "--hidden", "tire_impulse:tua=1"]) == 2
    assert "unknown parameter 'tua'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "s.csv").exists()


def test_measured_d_becomes_latent_and_fitted_d_stays_fixed():
    from bayes_sideswipe import check as C

    records, _ = synthetic.generate(3, seed=4)
    records = records.copy()
    records.loc[0, "sigma_d"] = 0.05
    data, _ = C.prepare(records)
    np.testing.assert_array_equal(data["d_sd"], [0.05, 0.0, 0.0])
    np.testing.assert_array_equal(data["d_nom"], records["d"])
    assert np.all(data["phi_sd"] == C.PHI_MEASURED_PRIOR_SD)  # full level: phi measured


def test_rows_with_fitted_parameters_only_are_skipped_by_the_check():
    import pandas as pd

    records, _ = synthetic.generate(3, seed=4)
    extra = pd.DataFrame([{"test_id": "FIT1", "configuration": "barrier", "v0": 17.9, "e": 0.1, "mu_frac": 0.9,
                           "d": 2.0, "phi": 0.5, "gamma": 1.3, "group": "sideswipe"}])
    both = validate_records(pd.concat([records, extra], ignore_index=True), source="mixed")
    arrays = I.records_to_arrays(both)
    assert arrays["skipped"] == ["FIT1"] and len(arrays["test_id"]) == 3 and arrays["obs"].shape[0] == 3
    with pytest.raises(RecordError, match="no test carries a measurement"):
        I.records_to_arrays(validate_records(extra, source="only"))
