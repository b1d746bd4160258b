"""Vehicle-to-vehicle tests in ``check`` (issue 11, item 4): the pair's channels, records, and the item Hessian."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from bayes_sideswipe import check as C
from bayes_sideswipe import effects as E
from bayes_sideswipe import instruments as I
from bayes_sideswipe import pim, synthetic
from bayes_sideswipe.errors import RecordError


def vehicle(heading, **change):
    t = {"mass": 1600.0, "inertia": 1.45**2 * 1600.0, "has_inertia": True, "v0": 15.6, "vy0": 0.0, "omega0": 0.0,
         "d": 2.2, "gamma": math.radians(76.0), "heading": heading, "accel_x": -0.3, "accel_y": 0.05}
    t.update(change)
    return {k: jnp.asarray(v, dtype=jnp.float64) for k, v in t.items()}


def pair(a=None, b=None, effects=(), params=(), phi=(0.5, 0.55)):
    a, b = vehicle(0.0, **(a or {})), vehicle(math.pi, **(b or {}))
    chs = I.predict_pair(a, b, 0.05, 0.85, *phi, 0.0, 0.0, effects, params)
    return a, b, [{k: float(v) for k, v in ch.items()} for ch in chs]


def to_global(v, heading):
    c, s = math.cos(heading), math.sin(heading)
    return np.array([v[0] * c - v[1] * s, v[0] * s + v[1] * c])


def test_pair_channels_are_pims_two_body_solution_in_each_vehicles_frame():
    a, b, (ca, cb) = pair(b={"mass": 2100.0, "inertia": 1.5**2 * 2100.0})
    ref = pim.impact(I._vehicle_body(a, 0.5, 0.0), I._vehicle_body(b, 0.55, 0.0),
                     pim.Collision(0.05, math.radians(76.0), mu_frac=0.85))
    for ch, body, h in ((ca, ref.body1, 0.0), (cb, ref.body2, math.pi)):
        np.testing.assert_allclose(to_global([ch["video_vx"], ch["video_vy"]], h), np.asarray(body.velocity),
                                   rtol=1e-12, atol=1e-12)
        assert ch["video_omega"] == ch["gyro_omega"] == pytest.approx(float(body.yaw_rate), rel=1e-12)
    # Linear momentum: m_a ΔV_a + m_b ΔV_b = 0 (global frame), and each vehicle's impulse is m ΔV.
    pre_a, pre_b = np.array([15.6, 0.0]), np.array([-15.6, 0.0])
    post_a = to_global([ca["video_vx"], ca["video_vy"]], 0.0)
    post_b = to_global([cb["video_vx"], cb["video_vy"]], math.pi)
    np.testing.assert_allclose(1600.0 * (post_a - pre_a) + 2100.0 * (post_b - pre_b), 0.0, atol=1e-9)
    np.testing.assert_allclose(to_global([cb["impulse_x"], cb["impulse_y"]], math.pi), 2100.0 * (post_b - pre_b),
                               rtol=1e-10)
    # An accelerometer at the CG reads ΔV in the vehicle's own frame.
    _, _, (_, at_cg) = pair(b={"mass": 2100.0, "inertia": 1.5**2 * 2100.0, "accel_x": 0.0, "accel_y": 0.0})
    np.testing.assert_allclose([at_cg["accel_dvx"], at_cg["accel_dvy"]], [cb["video_vx"] - 15.6, cb["video_vy"]],
                               rtol=1e-12)


@pytest.mark.parametrize("name, params", [((), ()), (("tire_impulse",), ({"tau": 1.0},)),
                                           (("marker_offset",), ({"dx": 0.3, "dy": 0.2},))])
def test_identical_vehicles_head_on_see_the_same_in_their_own_frames(name, params):
    """Two identical vehicles meeting head-on, each at phi: the scene turned by 180 deg about the impact
    centre swaps them, so each vehicle's own-frame channels are the other's (a frame error breaks this)."""
    effects = E.load_effects(list(name))
    _, _, (ca, cb) = pair(effects=effects, params=params, phi=(0.5, 0.5))
    for k in I.CHANNELS:
        assert ca[k] == pytest.approx(cb[k], rel=1e-10, abs=1e-9), k
    if name:  # the effect changes what both vehicles show
        _, _, (base, _) = pair(phi=(0.5, 0.5))
        assert any(abs(base[k] - ca[k]) > 1e-3 for k in I.CHANNELS)


def test_a_contact_moment_turns_the_two_vehicles_opposite_ways():
    """The couple is +lam P_n on vehicle a and -lam P_n on b (action and reaction): no longer symmetric."""
    _, _, (base, _) = pair(phi=(0.5, 0.5))
    _, _, (ca, cb) = pair(effects=E.load_effects(["contact_moment"]), params=({"lam": 0.1},), phi=(0.5, 0.5))
    turn = ca["video_omega"] - base["video_omega"]
    assert turn > 0.05 and cb["video_omega"] - base["video_omega"] == pytest.approx(-turn, rel=1e-10)
    assert ca["video_vx"] == pytest.approx(base["video_vx"], rel=1e-12)  # the linear momenta are not changed


def test_pairs_become_two_rows_after_the_barrier_tests():
    records, truth = synthetic.generate(3, seed=4, pairs=2)
    arrays = I.records_to_arrays(records)
    assert arrays["n_pairs"] == 2
    assert arrays["test_id"] == ["SYN004-001", "SYN004-002", "SYN004-003", "SYN004-P01/a", "SYN004-P01/b",
                                 "SYN004-P02/a", "SYN004-P02/b"]
    assert list(truth["tests"].test_id) == arrays["test_id"]
    np.testing.assert_allclose(arrays["heading"], [0, 0, 0, 0, math.pi, 0, math.pi])
    j = [I.CHANNELS.index(c) for c in ("impulse_x", "impulse_y")]
    assert arrays["mask"][:3, j].all() and not arrays["mask"][3:, j].any()  # no load cells between two cars
    data, _ = C.prepare(records, C.Settings())
    np.testing.assert_array_equal(data["pairs"], [[3, 4], [5, 6]])
    # "what if every test had load cells" adds them to the barrier tests only
    assert not I.with_instrument(arrays, "load_cells")["mask"][3:, j].any()
    # a vehicle-b row takes vehicle a's e and mu/mu0
    x = np.arange(7.0)
    np.testing.assert_array_equal(C.share_pairs(x, data["pairs"]), [0, 1, 2, 3, 3, 5, 5])


@pytest.mark.parametrize("change, match", [
    (lambda r: r.drop(index=r.index[-1]), r"test SYN004-P02: 1 vehicle row\(s\).*needs exactly two"),
    (lambda r: r.assign(gamma=r.gamma + np.where(r.vehicle_label == "b", 0.1, 0.0)),
     r"test SYN004-P01 \(vehicle-to-vehicle\): column 'gamma' differs between the vehicles"),
    (lambda r: r.assign(group=np.where(r.vehicle_label == "b", None, r.group)),
     r"column 'group' is required for both vehicles"),
    (lambda r: r.assign(impulse_x=np.where(r.configuration == "vehicle", 1.0, r.impulse_x),
                        impulse_y=np.where(r.configuration == "vehicle", 1.0, r.impulse_y),
                        sigma_impulse=np.where(r.configuration == "vehicle", 1.0, r.sigma_impulse)),
     r"'impulse_x'/'impulse_y' are barrier load cells; there is no barrier"),
])
def test_bad_vehicle_to_vehicle_records_are_refused_by_name(change, match):
    records, _ = synthetic.generate(3, seed=4, pairs=2)
    with pytest.raises(RecordError, match=match):
        I.records_to_arrays(change(records.copy()), source="pairs.csv")


def test_a_pair_without_masses_is_skipped_and_said_so():
    """The paper's Part 2 prints no masses: such a test cannot be modelled, and the check says it left it out."""
    records, _ = synthetic.generate(3, seed=4, pairs=2)
    records = records.assign(mass=np.where(records.test_id == "SYN004-P01", np.nan, records.mass))
    arrays = I.records_to_arrays(records)
    assert arrays["n_pairs"] == 1 and arrays["test_id"][3:] == ["SYN004-P02/a", "SYN004-P02/b"]
    assert arrays["skipped"] == ["SYN004-P01 (vehicle-to-vehicle, a vehicle without its mass)"]


def test_item_hessian_with_pairs_is_the_full_hessian():
    """The Laplace start's Hessian, assembled from probes (inference.item_hessian), equals the dense one
    when the vehicles of a pair interact; their cross terms are not small, so probing all rows at once would not."""
    import numpyro

    from bayes_sideswipe import inference

    numpyro.enable_x64()
    records, _ = synthetic.generate(3, level="full", seed=2, pairs=2)
    data, _ = C.prepare(records, C.Settings())
    n = data["obs"].shape[0]
    mcmc = C._sampler((), C.Settings(chains=1, warmup=10, draws=10), n, False, C.n_pairs(data))
    dim, _, value_and_grad, _ = inference._laplace_functions(mcmc, data)
    x = np.random.default_rng(0).normal(size=dim) * 0.3
    full = inference.gradient_differences(value_and_grad, x, np.eye(dim), data)
    # the probes' products from this very matrix, so the assembly alone is tested (test_check_sampler.py
    # tests the differences against AD)
    hess, index = inference.item_hessian(mcmc, data, x, n, data["pairs"], lambda _x, probes, _d: probes @ full.T)
    np.testing.assert_allclose(hess, full, rtol=0, atol=1e-9 * np.abs(full).max())
    # the two vehicles' parameters do interact: probing all rows at once (no pairs) would mix these terms in
    a, b = data["pairs"][0]
    per_row = [v for v in index.values() if len(v) == n]
    cross = max(np.abs(full[np.ix_(p[[a]], q[[b]])]).max() for p in per_row for q in per_row)
    assert cross > 1e-3 * np.abs(full).max()


@pytest.mark.slow
def test_a_hidden_tire_impulse_is_found_in_vehicle_to_vehicle_tests_alone():
    """8 synthetic head-on vehicle-to-vehicle tests, fully instrumented, a tire-ground impulse tau = 1.0 m/s
    hidden: the base model fails, the impulse ranks first, its fit is kept, and its 90 % interval covers 1."""
    candidates = E.load_effects(["tire_impulse", "contact_moment", "marker_offset"])
    records, truth = synthetic.generate(0, level="full", seed=1, pairs=8, effects=candidates[:1],
                                        effect_params=({"tau": 1.0},))
    rep = C.run_check(records, candidates, C.Settings(max_effects=1, phi_prior_sd=truth["phi_prior_sd"]))
    assert rep["vehicle_to_vehicle_tests"] == 8 and len(rep["tests"]) == 16
    assert rep["base"]["fails"] and not rep["base_diagnostics"]
    step = rep["steps"][0]
    assert step["ranking"][0]["effect"] == "tire_impulse" and step["effect"] == "tire_impulse" and step["accepted"]
    assert not step["diagnostics"]
    assert step["elpd_diff"] > 2 * step["elpd_diff_se"]
    lo, hi = step["effect_sizes"]["tire_impulse.tau"]["eti90"]
    print("flagged", rep["base"]["flagged"], "LM", [(r["effect"], round(r["lm"], 1)) for r in step["ranking"]],
          "ELPD", step["elpd_diff"], "+-", step["elpd_diff_se"], "tau", step["effect_sizes"]["tire_impulse.tau"])
    assert lo <= 1.0 <= hi
    assert rep["conclusion"]["named"] == "tire_impulse"
