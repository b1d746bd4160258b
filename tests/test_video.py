"""Video analysis (paper, "Video Analysis", Figs. 2-8): velocities from tracked points.

Truth comes from :func:`bayes_sideswipe.video.synthesize_track`: a known
pre-impact speed, a smooth 0.1 s contact transient, then uniform motion, seen
by a 500 fps camera at 100 px/m with 0.5 px tracking noise (IIHS-like).
"""

import argparse
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from bayes_sideswipe import video
from bayes_sideswipe.errors import RecordError
from bayes_sideswipe.records import SCHEMA_VERSION
from bayes_sideswipe.records import read_test_records, validate_records

DEG = math.pi / 180
FT = 0.3048
# CF11002 (paper, Video Analysis text and Table 2): |V_x| = 6.13 m/s, forward (Appendix 2:
# dVx = 58.60 - 20.11 ft/s); |V_y| = 3.25 m/s, pushed to the car's right (-y here);
# Omega = 102.75 deg/s, counter-clockwise; v0 = 58.60 ft/s (Table 2, Appendix 2).
CF11002 = dict(v0=58.60 * FT, vx_post=6.13, vy_post=-3.25, omega_post=102.75 * DEG)


def synth(seed=0, **kw):
    args = {**CF11002, **{k: kw.pop(k) for k in list(kw) if k in CF11002}}
    return video.synthesize_track(args["v0"], args["vx_post"], args["vy_post"], args["omega_post"], seed=seed, **kw)


def options_of(track, **kw):
    return {**track.attrs["options"], **kw}


def z_scores(a, truth):
    return np.array([(a.vx_post - truth["vx_post"]) / a.sigma_vx,
                     (a.vy_post - truth["vy_post"]) / a.sigma_vy,
                     (a.omega_post - truth["omega_post"]) / a.sigma_omega])


def write_csv(tmp_path, df, name="track.csv"):
    path = tmp_path / name
    df.to_csv(path, index=False)
    return path


def error_of(fn, *args, **kw):
    with pytest.raises(RecordError) as info:
        fn(*args, **kw)
    return str(info.value)


# --------------------------------------------------------------------------
# recovery of known velocities


@pytest.mark.parametrize("travel, image_y", [("right", "down"), ("left", "down"), ("up", "down"),
                                             ("down", "up"), (30.0, "down"), (-135.0, "up")])
def test_recovers_known_velocities_within_3_se_in_any_image_orientation(travel, image_y):
    track = synth(seed=3, travel=travel, image_y=image_y)
    a = video.analyse_track(track, options_of(track))
    assert np.all(np.abs(z_scores(a, CF11002)) < 3)
    # nominal precision at 500 fps, 0.5 px, 100 px/m: a few mm/s and ~0.15 deg/s
    assert a.sigma_vx < 0.01 and a.sigma_vy < 0.01 and a.sigma_omega < 0.3 * DEG
    assert a.travel_angle == pytest.approx(math.radians(video.TRAVEL_DIRECTIONS.get(travel, travel)))


def test_auto_travel_direction_is_estimated_and_its_error_propagated():
    track = synth(seed=5, travel=17.0)
    a = video.analyse_track(track, options_of(track, travel="auto"))
    fixed = video.analyse_track(track, options_of(track, travel=17.0))
    assert abs(a.travel_angle - 17 * DEG) < 3 * a.sigma_travel_angle
    # only 6 frames up to contact: the direction is uncertain, and that shows in V_y
    assert a.sigma_travel_angle > 0.005
    assert a.sigma_vy > 5 * fixed.sigma_vy
    assert abs(a.sigma_vy - math.hypot(fixed.sigma_vy, a.vx_post * a.sigma_travel_angle)) < 1e-3
    assert a.sigma_omega == pytest.approx(fixed.sigma_omega)  # a rotation does not change yaw rates
    assert np.all(np.abs(z_scores(a, CF11002)) < 3)


@pytest.mark.slow
@pytest.mark.parametrize("subsample", ["all", "paper"])
def test_standard_errors_are_honest_across_noise_seeds(subsample):
    """z = (estimate - truth) / SE over many seeds: mean 0 and sd 1 within sampling error."""
    n_seeds = 200 if subsample == "all" else 300
    z, refused = [], 0
    for seed in range(1000, 1000 + n_seeds):
        track = synth(seed=seed)
        try:
            z.append(z_scores(video.analyse_track(track, options_of(track, subsample=subsample)), CF11002))
        except RecordError as exc:  # the rule found no window: the user is told to give window_start
            assert "no stable post-impact window" in str(exc)
            refused += 1
    # now and then a noise pattern shared by all candidate windows (they all end at the last
    # frame) keeps the tests failing (about 0.5 % of tracks, 1 % with the paper's subsampling)
    assert refused <= 0.02 * n_seeds
    z = np.array(z)
    n = len(z)
    mean, sd = z.mean(axis=0), z.std(axis=0, ddof=1)
    # sampling error of the mean 1/sqrt(n), of the sd 1/sqrt(2n); 3.5 sigma bands
    assert np.all(np.abs(mean) < 3.5 / math.sqrt(n)), mean
    assert np.all(np.abs(sd - 1) < 3.5 / math.sqrt(2 * n)), sd


def test_pre_impact_speed_from_the_frames_up_to_contact():
    track = synth(seed=2)
    a = video.analyse_track(track, options_of(track))
    assert abs(a.v0_measured - CF11002["v0"]) < 3 * a.sigma_v0_measured
    assert a.v0 == a.v0_measured
    given = video.analyse_track(track, options_of(track, v0="40 mph"))
    assert given.v0 == pytest.approx(40 * 0.44704) and given.v0_measured == a.v0_measured


def test_departure_angle_is_the_direction_of_the_post_impact_velocity():
    track = synth(seed=4)
    a = video.analyse_track(track, options_of(track))
    truth = math.atan2(CF11002["vy_post"], CF11002["vx_post"])  # -27.9 deg: to the right
    assert a.departure_angle == pytest.approx(math.atan2(a.vy_post, a.vx_post))
    assert abs(a.departure_angle - truth) < 3 * a.sigma_departure_angle
    assert -29 * DEG < a.departure_angle < -27 * DEG


def test_signs_from_a_hand_made_pixel_track():
    """Image rows grow downward. The car drives to screen-right; after contact its CG drifts
    to larger rows (down on screen = the car's right) and its nose turns up on screen
    (counter-clockwise seen from above): vx > 0, vy < 0, omega > 0 in the package frame."""
    fps, mpp = 500.0, 0.01
    frames = np.arange(1, 121)
    t = (frames - 6) / fps
    post = t > 0
    col = 100 + np.where(post, 10.0 * t, 20.0 * t) / mpp  # 20 m/s, then 10 m/s
    row = 300 + np.where(post, 2.0 * t, 0.0) / mpp  # then 2 m/s down the screen
    psi = np.where(post, 1.5 * t, 0.0)  # 1.5 rad/s CCW on screen
    # noise-free except a tiny deterministic wiggle, to keep the tests' statistics defined
    wiggle = 0.3 * np.sin(frames * 2.39996)
    df = pd.DataFrame({"frame": frames, "cg_x": col + wiggle, "cg_y": row - wiggle,
                       "roof1_x": col + 100 * np.cos(psi), "roof1_y": row - 100 * np.sin(psi) + wiggle,
                       "roof2_x": col - 100 * np.cos(psi), "roof2_y": row + 100 * np.sin(psi)})
    a = video.analyse_track(df, dict(contact_frame=6, metres_per_pixel=mpp, travel="right", window_start=0.01))
    assert a.vx_post == pytest.approx(10.0, abs=0.02)
    assert a.vy_post == pytest.approx(-2.0, abs=0.02)
    assert a.omega_post == pytest.approx(1.5, abs=0.01)
    assert a.v0_measured == pytest.approx(20.0, abs=0.2)


def test_scale_from_two_points_61_cm_apart_matches_the_known_scale():
    track = synth(seed=6)
    known = video.analyse_track(track, options_of(track))
    pts = [[412.0, 233.5], [473.0, 233.5]]  # 61 px = 61 cm at 100 px/m
    by_points = video.analyse_track(track, options_of(track, metres_per_pixel=None, scale_points=pts))
    assert by_points.metres_per_pixel == pytest.approx(0.01)
    assert by_points.vx_post == pytest.approx(known.vx_post)
    with_error = video.analyse_track(track, options_of(track, metres_per_pixel=None, scale_points=pts,
                                                       scale_sigma_px=0.5))
    rel = math.sqrt(2) * 0.5 / 61  # 1.2 %: the scale dominates at this noise level
    assert with_error.sigma_vx == pytest.approx(math.hypot(known.sigma_vx, rel * known.vx_post))
    assert with_error.sigma_omega == known.sigma_omega


def test_metric_coordinates_default_to_y_up():
    track = synth(seed=7, image_y="up")
    metric = track.copy()
    metric.iloc[:, 1:] = metric.iloc[:, 1:] * 0.01
    a = video.analyse_track(metric, dict(contact_frame=6, units="m"))
    assert np.all(np.abs(z_scores(a, CF11002)) < 3)


# --------------------------------------------------------------------------
# the paper's CF11002 numbers


@pytest.mark.parametrize("subsample", ["all", "paper"])
def test_cf11002_values_round_trip(subsample):
    """V_x = 6.13 m/s forward, V_y = 3.25 m/s to the right, Omega = 102.75 deg/s (paper, Video
    Analysis and Table 2) through a 500 fps track made from them, as every frame or the paper's
    frames 1, 6, 11, 21, ..."""
    track = synth(seed=11, n_frames=260)
    a = video.analyse_track(track, options_of(track, subsample=subsample, test_id="CF11002"))
    assert np.all(np.abs(z_scores(a, CF11002)) < 3)
    record = video.to_record(a)
    row = record.iloc[0]
    tol = 0.02 if subsample == "all" else 0.06
    assert row["vx_post"] == pytest.approx(6.13, abs=tol)
    assert row["vy_post"] == pytest.approx(-3.25, abs=tol)
    assert row["omega_post"] / DEG == pytest.approx(102.75, abs=0.5 if subsample == "all" else 2.0)
    assert row["test_id"] == "CF11002" and row["heading"] == 0 and row["vy0"] == 0 and row["omega0"] == 0
    # the same quantities as the shipped Appendix 2 row (paper's rounding: 3.25 vs 10.69 ft/s)
    from bayes_sideswipe.database import load_cf11002

    paper = load_cf11002()
    for key in ("vx_post", "vy_post"):
        assert row[key] == pytest.approx(paper[key], abs=3 * row["sigma_" + key[:2]] + 0.01)
    assert row["omega_post"] == pytest.approx(paper["omega_post"], abs=3 * row["sigma_omega"])


# --------------------------------------------------------------------------
# the stabilisation window


@pytest.mark.parametrize("transient", [0.05, 0.1, 0.15])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_window_starts_after_the_transient(transient, seed):
    track = synth(seed=seed, transient=transient, n_frames=300)
    a = video.analyse_track(track, options_of(track))
    assert a.window_start_time >= transient
    assert a.window_start_time < transient + 0.1  # and does not throw away most of the data
    assert a.window_tests[-1].passed and not any(w.passed for w in a.window_tests[:-1])
    # the rule: start at (1 + margin) times the first passing candidate
    t_pass = a.window_tests[-1].start_time
    assert a.window_start_time == pytest.approx(1.5 * t_pass, abs=1 / 500 + 1e-12)
    assert a.track["in_window"].sum() == a.window_n


def test_without_margin_the_window_starts_inside_the_transient_and_is_biased():
    """Why window_margin: a smooth transient's tail passes the tests but biases the slopes."""
    inside, z = [], []
    for seed in range(20):
        track = synth(seed=seed)
        a = video.analyse_track(track, options_of(track, window_margin=0))
        inside.append(a.window_start_time < 0.1)
        z.append(z_scores(a, CF11002)[0])
    assert np.mean(inside) > 0.8
    assert np.mean(z) > 0.3  # V_x too high (the car had not finished slowing down)


def test_window_tests_hold_their_level_on_pure_noise():
    """On straight lines plus noise each test rejects at about its nominal rate."""
    rng = np.random.default_rng(0)
    for n, reps in ((20, 600), (150, 300)):
        t = np.sort(rng.uniform(0, 0.3, n))
        p = np.array([video._window_pvalues(t, 3 + 5 * t + rng.normal(0, 0.01, n)) for _ in range(reps)])
        rate = (p < 0.1).mean(axis=0)
        # curvature and scatter at 10 % (binomial sd ~1.2-1.7 %); start is Bonferroni, so at most 10 %
        assert np.all(np.abs(rate[:2] - 0.1) < 0.05), rate
        assert 0.02 < rate[2] < 0.12, rate


def test_forced_window_start():
    track = synth(seed=8)
    a = video.analyse_track(track, options_of(track, window_start=0.15))
    assert a.window_start_time == pytest.approx(0.15) and a.window_tests == ()
    assert np.all(np.abs(z_scores(a, CF11002)) < 3)


def test_forced_window_start_too_late():
    track = synth(seed=8)
    msg = error_of(video.analyse_track, track, options_of(track, window_start=0.48))
    assert "option 'window_start': 0.48 s leaves 5 frames; expected at least min_window_points = 8" in msg


def test_no_stable_window_is_an_error_that_says_what_to_do():
    track = synth(seed=9, transient=2.0, n_frames=200)  # still braking at the last frame
    msg = error_of(video.analyse_track, track, options_of(track))
    assert "no stable post-impact window" in msg and "window_start" in msg
    assert "times that leaves 0 frames" in msg
    track = synth(seed=9, n_frames=200)
    msg = error_of(video.analyse_track, track, options_of(track, min_window_points=180))
    assert "no candidate window passes (last candidate: from frame 21, 180 frames, p-values curvature" in msg


# --------------------------------------------------------------------------
# the paper's frame subsampling


def test_paper_subsampling_keeps_frames_1_6_11_then_every_tenth():
    frames = np.arange(1, 62)
    assert list(frames[video.paper_frames(frames)]) == [1, 6, 11, 21, 31, 41, 51, 61]
    frames = np.arange(101, 142)  # counted from the first frame of the trimmed video
    assert list(frames[video.paper_frames(frames)]) == [101, 106, 111, 121, 131, 141]


def test_subsampled_analysis_uses_only_those_frames():
    track = synth(seed=10, n_frames=241)
    a = video.analyse_track(track, options_of(track, subsample="paper"))
    used = list(a.track.loc[a.track["used"], "frame"])
    assert used[:6] == [1, 6, 11, 21, 31, 41] and used[-1] == 241 and len(used) == 26
    assert a.track.loc[~a.track["used"], "x"].isna().all()
    assert set(a.track.loc[a.track["in_window"], "frame"]) <= set(used)


# --------------------------------------------------------------------------
# bad input: errors name the file, the row, the column, what was expected


def test_missing_and_unknown_columns(tmp_path):
    track = synth(seed=0, n_frames=60).drop(columns=["roof2_y"]).rename(columns={"cg_x": "cgx"})
    msg = error_of(video.read_track, write_csv(tmp_path, track, "bad_columns.csv"))
    assert "bad_columns.csv" in msg
    assert "column 'cgx': unknown column; did you mean 'cg_x'" in msg
    assert "column 'roof2_y': required column is missing" in msg and "expected the columns frame" in msg


def test_nan_and_text_cells_name_row_frame_and_column(tmp_path):
    track = synth(seed=0, n_frames=60)
    track = track.astype(object)
    track.loc[2, "cg_y"] = "nan"
    track.loc[4, "roof1_x"] = "12,3x"
    track.loc[6, "frame"] = 7.5
    path = tmp_path / "bad_cells.csv"
    track.to_csv(path, index=False)
    msg = error_of(video.read_track, path)
    assert "3 problems" in msg
    assert f"{path}, data row 3 (frame 3), column 'cg_y': got 'nan'; expected a finite coordinate" in msg
    assert "data row 5 (frame 5), column 'roof1_x'" in msg
    assert "data row 7 (frame 7.5), column 'frame': got '7.5'; expected an integer frame number" in msg


def test_empty_cell_and_frames_out_of_order(tmp_path):
    text = ("frame,cg_x,cg_y,roof1_x,roof1_y,roof2_x,roof2_y\n"
            "1,0,0,1,0,-1,0\n"
            "3,1,,2,0,0,0\n"
            "2,2,0,3,0,1,0\n")
    path = tmp_path / "order.csv"
    path.write_text(text)
    msg = error_of(video.read_track, path)
    assert "data row 2 (frame 3), column 'cg_y': got 'an empty cell'" in msg
    assert "data row 3 (frame 2), column 'frame': follows frame 3; expected frames in increasing order" in msg


def test_coincident_roof_points(tmp_path):
    track = synth(seed=0, n_frames=60)
    track.loc[9, ["roof2_x", "roof2_y"]] = track.loc[9, ["roof1_x", "roof1_y"]].to_numpy()
    msg = error_of(video.read_track, write_csv(tmp_path, track, "roof.csv"))
    assert "roof.csv, data row 10 (frame 10), columns 'roof1_x'" in msg and "the two roof points coincide" in msg


def test_too_few_frames_after_contact(tmp_path):
    track = synth(seed=0, n_frames=12)
    path = write_csv(tmp_path, track, "short.csv")
    msg = error_of(video.analyse_video, path, options_of(track))
    assert f"{path}, column 'frame': 6 analysed frames after contact frame 6" in msg
    assert "expected at least min_window_points = 8" in msg
    track = synth(seed=0, n_frames=80)
    msg = error_of(video.analyse_video, write_csv(tmp_path, track, "sub.csv"), options_of(track, subsample="paper"))
    assert "after subsampling" in msg


def test_contact_frame_outside_the_track_and_too_few_frames_before(tmp_path):
    track = synth(seed=0, n_frames=100)
    path = write_csv(tmp_path, track, "t.csv")
    assert "contact_frame 500 is outside the frames 1..100" in error_of(
        video.analyse_video, path, options_of(track, contact_frame=500))
    msg = error_of(video.analyse_video, path, options_of(track, contact_frame=1))
    assert "1 analysed frame(s) up to contact frame 1" in msg and "give v0" in msg
    a = video.analyse_video(path, options_of(track, contact_frame=1, v0=17.9))  # v0 given: fine
    assert a.v0 == 17.9 and math.isnan(a.v0_measured)


def test_bad_options_name_the_key_and_what_was_expected(tmp_path):
    msg = error_of(video.VideoOptions, contact_frame=6, metres_per_pixel=0.01, scale_points=[[1, 2], [1, 2]])
    assert "key 'scale_points': the two points (1.0, 2.0) coincide" in msg
    msg = error_of(video.VideoOptions, contact_frame=6)
    assert "pixel coordinates need a scale" in msg
    path = tmp_path / "opts.yaml"
    path.write_text("contact_frame: 6\nfsp: 500\nunits: inch\ntravel: sideways\nmetres_per_pixel: -1\n")
    msg = error_of(video.load_options, path)
    assert f"{path}, key 'fsp': unknown option; did you mean 'fps'" in msg
    assert "key 'units': got 'inch'; expected one of px, m" in msg
    assert "key 'travel': got 'sideways'" in msg
    assert "key 'metres_per_pixel': got -1; expected a positive number" in msg
    path.write_text("contact_frame: [6\n")
    assert f"{path}: cannot read video options" in error_of(video.load_options, path)
    path.write_text("contact_frame: 6\nmetres_per_pixel: 0.01\nscale_distance: 2 kg\n")
    assert "key 'scale_distance'" in error_of(video.load_options, path)


def test_options_file_and_overrides(tmp_path):
    path = tmp_path / "opts.yaml"
    path.write_text("contact_frame: 6\nscale_points: [[0, 0], [61, 0]]\nscale_distance: 61 cm\n"
                    "subsample: paper\nv0: 40 mph\n")
    o = video.load_options(path, subsample="all", fps=None)
    assert o.subsample == "all" and o.fps == 500 and o.v0 == pytest.approx(17.8816)
    assert o.scale_distance == pytest.approx(0.61) and o.scale_points == ((0.0, 0.0), (61.0, 0.0))


# --------------------------------------------------------------------------
# the test record


def test_record_is_a_valid_one_row_test_record_written_atomically(tmp_path):
    track = synth(seed=12)
    src = write_csv(tmp_path, track, "CF-synth.csv")
    a = video.analyse_video(src, options_of(track, test_id="CF-synth"))
    record = video.to_record(a)
    assert len(record) == 1 and record.attrs["schema_version"] == SCHEMA_VERSION
    validate_records(record)  # straight into a prior update
    out = tmp_path / "records" / "cf.csv"
    out.parent.mkdir()
    out.write_text("old content")
    assert video.write_record(record, out) == out
    back = read_test_records(out)
    assert back.loc[0, "vx_post"] == pytest.approx(a.vx_post) and back.loc[0, "sigma_omega"] == pytest.approx(a.sigma_omega)
    assert "CF-synth.csv sha256 " + a.sha256[:16] in back.loc[0, "source"]
    assert [p.name for p in out.parent.iterdir()] == ["cf.csv"]  # no temporary file left


def test_noise_free_track_gives_a_record_without_zero_sigmas():
    track = synth(noise_px=0.0)
    a = video.analyse_track(track, options_of(track, window_start=0.1))
    assert a.vx_post == pytest.approx(6.13, abs=1e-9)
    record = video.to_record(a)
    assert record.loc[0, "vx_post"] == pytest.approx(6.13)


# --------------------------------------------------------------------------
# figures (Figs. 5-8)


def test_figures_have_content_and_are_saved(tmp_path):
    track = synth(seed=13)
    a = video.analyse_track(track, options_of(track, test_id="CF11002"))
    figs = video.plot_video(a, save_dir=tmp_path / "figs", prefix="CF11002_")
    assert set(figs) == {"path", "vx", "vy", "omega"}
    for name, (value, factor, unit) in {"vx": (a.vx_post, 1, "[m/s]"), "vy": (a.vy_post, 1, "[m/s]"),
                                        "omega": (a.omega_post, 1 / DEG, "[deg/s]")}.items():
        ax = figs[name].axes[0]
        assert ax.get_xlabel() == "time after contact [s]" and ax.get_ylabel().endswith(unit)
        spans = [p for p in ax.patches if p.get_label().startswith("stable window")]
        assert len(spans) == 1
        x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
        assert x0 == pytest.approx(a.window_start_time) and x1 == pytest.approx(a.track["t"].max())
        fit = [ln for ln in ax.lines if ln.get_label().startswith("fit:")][0]
        assert np.allclose(fit.get_ydata(), value * factor)
        points = [ln for ln in ax.lines if ln.get_label() == "finite differences"][0]
        assert len(points.get_xdata()) == len(a.differences) > 100
    ax = figs["path"].axes[0]
    assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()
    labels = {t.get_text() for t in ax.texts}
    assert {"1", "6"} <= labels and len(labels) >= 10  # frame numbers, contact frame among them
    assert any(ln.get_label().startswith("departure angle -27.9") for ln in ax.lines)
    for name in figs:
        png = tmp_path / "figs" / f"CF11002_{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert len(list((tmp_path / "figs").iterdir())) == 4


def test_differences_use_the_paper_spacing_by_default():
    track = synth(seed=14)
    d = video.analyse_track(track, options_of(track)).differences
    assert np.allclose(np.diff(d["t"]), 0.002)  # overlapping 10-frame (0.02 s) differences
    late = d[d["t"] > 0.15]
    assert abs(late["vx"].mean() - 6.13) < 0.1 and late["vx"].std() < 0.5


# --------------------------------------------------------------------------
# command line


def parser():
    p = argparse.ArgumentParser(prog="bayes-sideswipe")
    sub = p.add_subparsers(dest="command", required=True)
    video.main_args(sub.add_parser("video"))
    return p


def test_cli_writes_record_and_figures(tmp_path, capsys):
    track = synth(seed=15)
    src = write_csv(tmp_path, track)
    opts = tmp_path / "video.yaml"
    opts.write_text("fps: 500\ncontact_frame: 6\nmetres_per_pixel: 0.01\nimage_y: down\ntravel: right\n")
    args = parser().parse_args(["video", str(src), "--options", str(opts), "--test-id", "CF11002",
                                "--v0", "58.60 ft/s", "--out", str(tmp_path / "rec.csv"),
                                "--plots", str(tmp_path / "plots")])
    assert args.func is video.run_cli
    assert video.run_cli(args) == 0
    out = capsys.readouterr().out
    assert "vx_post" in out and "stable window: frames" in out and "departure angle" in out
    rec = read_test_records(tmp_path / "rec.csv")
    assert rec.loc[0, "test_id"] == "CF11002" and rec.loc[0, "v0"] == pytest.approx(58.60 * FT)
    assert abs(rec.loc[0, "vy_post"] + 3.25) < 3 * rec.loc[0, "sigma_vy"]
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "CF11002_omega.png", "CF11002_path.png", "CF11002_vx.png", "CF11002_vy.png"]


def test_cli_scale_points_and_bad_input_exit_2(tmp_path, capsys):
    track = synth(seed=16)
    src = write_csv(tmp_path, track)
    args = parser().parse_args(["video", str(src), "--contact-frame", "6", "--scale-points", "0", "0", "61", "0",
                                "--subsample", "paper"])
    assert video.run_cli(args) == 0
    assert "scale 100.00 px/m" in capsys.readouterr().out
    args = parser().parse_args(["video", str(src), "--contact-frame", "6", "--scale-points", "5", "5", "5", "5"])
    assert video.run_cli(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "key 'scale_points'" in err and "coincide" in err


def test_importing_video_pays_for_no_plotting_or_jax():
    code = ("import sys, argparse; from bayes_sideswipe import video; video.main_args(argparse.ArgumentParser()); "
            "print(any(m in sys.modules for m in ('matplotlib', 'jax', 'scipy', 'pandas')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
