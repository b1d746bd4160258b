"""Post-impact trajectory model (issue 14): analytic limits, energy, gradients, scene evidence in a case."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayes_sideswipe import trajectory as tr

MU = 0.7
M, K = 1500.0, 1.5  # kg, radius of gyration m
XY, LOAD = tr.axle_geometry(1.3, 1.5, 1.6)
simulate = jax.jit(tr.simulate)  # one compilation for every test here (inputs of the same shapes)


def vehicle(brake, steer=0.0, mu=MU):
    f = functools.partial(jnp.asarray, dtype=jnp.float64)
    return tr.Vehicle(f(M), f(M * K * K), XY, LOAD, jnp.broadcast_to(f(brake), (4,)), jnp.broadcast_to(f(steer), (4,)),
                      f(mu), f(tr.ROLLING_RESISTANCE))


def straight(v0):
    return tr.State(jnp.zeros(2), jnp.zeros(()), jnp.array([v0, 0.0]), jnp.zeros(()))


@pytest.mark.parametrize("v0", [5.0, 20.0, 40.0])
def test_locked_wheels_stop_after_v2_over_2_mu_g_in_v_over_mu_g(v0):
    path = simulate(vehicle(1.0), straight(v0))
    distance, time = v0**2 / (2 * MU * tr.G), v0 / (MU * tr.G)
    # Second-order scheme with step fraction h = 0.05: the discretisation error is 0.25-0.4 % (about h^2).
    assert float(path.position[-1, 0]) == pytest.approx(distance, rel=5e-3)
    assert abs(float(path.position[-1, 1])) < 1e-9 and abs(float(path.heading[-1])) < 1e-9  # no rotation
    assert float(path.speed[-1]) < 1e-6  # at rest within the fixed number of steps
    # Time to stop: when the speed falls below the regularisation scale (1 cm/s).
    stop = float(path.time[np.argmax(np.asarray(path.speed) < tr.SLIP_SCALE)])
    assert stop == pytest.approx(time, rel=1e-2)


def test_free_rolling_goes_further_by_the_ratio_of_decelerations():
    for v0 in (10.0, 30.0):
        locked = simulate(vehicle(1.0), straight(v0)).position[-1, 0]
        rolling = simulate(vehicle(0.0), straight(v0)).position[-1, 0]
        assert float(rolling / locked) == pytest.approx(MU / tr.ROLLING_RESISTANCE, rel=1e-3)
        assert float(rolling) == pytest.approx(v0**2 / (2 * tr.ROLLING_RESISTANCE * tr.G), rel=5e-3)


def test_energy_dissipated_equals_the_friction_work():
    """A spinning, sliding body with mixed wheels: kinetic energy lost = work of the tire forces on the ground."""
    veh = vehicle(0.0)._replace(brake=jnp.array([0.6, 0.0, 1.0, 0.0]), steer=jnp.array([0.2, 0.0, 0.0, 0.0]))
    path = simulate(veh, tr.State(jnp.array([1.0, -2.0]), jnp.asarray(0.3), jnp.array([15.0, 5.0]), jnp.asarray(2.0)))
    lost = float(path.kinetic_energy[0] - path.kinetic_energy[-1])
    assert lost == pytest.approx(0.5 * M * (15.0**2 + 5.0**2) + 0.5 * M * K * K * 2.0**2, rel=1e-9)  # all of it
    # The work is summed from each tire's force and its actual ground displacement, not from the energy.
    assert -float(path.friction_work) == pytest.approx(lost, rel=2e-3)
    assert np.all(np.diff(np.asarray(path.kinetic_energy)) <= 1e-9)  # friction only dissipates


def test_grad_of_rest_position_matches_finite_differences():
    def rest(p):
        veh = tr.Vehicle(M, M * K * K, XY, LOAD, jnp.array([0.5, 0.0, 0.0, 0.0]), jnp.array([0.15, 0.0, 0.0, 0.0]),
                         p[3], tr.ROLLING_RESISTANCE)
        path = tr.simulate(veh, tr.State(jnp.zeros(2), 0.4, p[:2], p[2]))
        return jnp.concatenate([path.position[-1], path.heading[-1:]])

    p0 = jnp.array([12.0, -3.0, 1.5, 0.65])  # vx, vy (m/s), yaw rate (rad/s), friction
    jac = np.asarray(jax.jit(jax.jacfwd(rest))(p0))
    rev = np.asarray(jax.jit(jax.jacrev(rest))(p0))
    rest = jax.jit(rest)
    np.testing.assert_allclose(rev, jac, rtol=1e-9, atol=1e-12)
    step = 1e-5
    for j in range(4):
        e = jnp.zeros(4).at[j].set(step)
        fd = (np.asarray(rest(p0 + e)) - np.asarray(rest(p0 - e))) / (2 * step)
        np.testing.assert_allclose(jac[:, j], fd, rtol=1e-5, atol=1e-6 * np.abs(jac).max())
    assert np.all(np.isfinite(jac)) and np.abs(jac).min() > 1e-3  # every input moves every output


def test_vmap_over_initial_states():
    f = jax.jit(jax.vmap(lambda v: tr.simulate(vehicle(1.0), straight(v)).position[-1, 0]))
    v = jnp.array([5.0, 10.0, 20.0])
    np.testing.assert_allclose(np.asarray(f(v)), v**2 / (2 * MU * tr.G), rtol=5e-3)


def test_closest_point_on_a_track():
    track = jnp.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    np.testing.assert_allclose(np.asarray(tr.closest_point(track, jnp.array([4.0, 1.0]))), [4.0, 0.0])
    np.testing.assert_allclose(np.asarray(tr.closest_point(track, jnp.array([12.0, 7.0]))), [10.0, 7.0])
    np.testing.assert_allclose(np.asarray(tr.closest_point(track, jnp.array([-3.0, -1.0]))), [0.0, 0.0])


# --------------------------------------------------------------------------
# scene evidence in a case file

CASE = "tests/data/barrier_rest.yaml"


def test_rest_position_becomes_two_items_with_documented_sigma():
    from bayes_sideswipe.case import load_case, resolve

    case = load_case(CASE)
    kinds = [(e.kind, e.value, e.sigma) for e in case.evidence]
    assert kinds[1:3] == [("rest_x", 4.0, 0.5), ("rest_y", -2.4, 0.5)]
    assert kinds[3] == ("rest_heading", pytest.approx(math.radians(110)), pytest.approx(math.radians(5)))
    assert "this project's default" in case.evidence[3].sigma_source
    p = case.vehicles[0].post_impact
    assert p.friction == (0.55, 0.88) and "Baker" in p.friction_source
    assert p.wheels[0] == ("damaged", 0.6, pytest.approx(math.radians(10))) and p.wheels[1] == ("rolling", 0.0, 0.0)
    assert resolve(case)["vehicles"][0]["post_impact"]["wheels"]["left_front"]["brake"] == 0.6


def _bad(tmp_path, old, new):
    from bayes_sideswipe.case import load_case
    from bayes_sideswipe.errors import RecordError

    text = open(CASE).read()
    assert old in text
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(old, new))
    with pytest.raises(RecordError) as err:
        load_case(path)
    return str(err.value), str(path)


@pytest.mark.parametrize("old, new, key, expected", [
    ("surface: dry_asphalt", "surface: dry_ashpalt", "vehicles[0].post_impact.surface", "'dry_asphalt'"),
    ("{state: damaged, drag: 0.6, steer: \"10 deg\"}", "{state: steer_locked}", "vehicles[0].post_impact.wheels.left_front",
     "steer: '<angle>'"),
    ("{state: damaged, drag: 0.6,", "{state: damaged, drag: 1.6,", "vehicles[0].post_impact.wheels.left_front.drag",
     "a fraction in (0, 1)"),
    ('value: {x: "4.0 m", y: "-2.4 m"}', 'value: "4.0 m"', "evidence[1].value", "a point {x: '<length>'"),
    ('schema_version: "1.2"', 'schema_version: "1.1"', "schema_version", "'1.2'"),
    ("    post_impact:\n      surface: dry_asphalt\n      axles", "    post_impactx:\n      surface: dry_asphalt\n      axles",
     "vehicles[0].post_impactx", "one of the keys"),
    ('track: "1.58 m"', 'track: "1.58 kg"', "vehicles[0].post_impact.axles.track", "a length"),
])
def test_bad_scene_input_names_file_key_and_expectation(tmp_path, old, new, key, expected):
    message, path = _bad(tmp_path, old, new)
    line = next(ln for ln in message.splitlines() if f"{path}: {key}:" in ln)
    assert expected in line.split("; expected", 1)[1], line


def test_scene_evidence_needs_post_impact(tmp_path):
    text = open(CASE).read()
    start, end = text.index("    post_impact:"), text.index("collision:")
    path = tmp_path / "no_post.yaml"
    path.write_text(text[:start] + text[end:])
    from bayes_sideswipe.case import load_case
    from bayes_sideswipe.errors import RecordError

    with pytest.raises(RecordError) as err:
        load_case(path)
    assert f"{path}: evidence[1]: rest_position evidence for 'fusion', which has no post_impact" in str(err.value)
    assert f"{path}: evidence[2]: rest_heading evidence" in str(err.value)


def test_predict_runs_the_trajectory_from_pim_separation():
    """The rest items equal trajectory.simulate started at PIM's post-impact state (CG at impact, origin at C)."""
    from bayes_sideswipe import inference
    from bayes_sideswipe.case import load_case

    case = load_case(CASE)
    args = ([17.86], 0.0, 0.85, math.radians(74.63))
    pred, ok = inference.predict_evidence(case, *args, values={"drag_fusion": 0.7})
    assert bool(ok)
    v = case.vehicles[0]
    res = inference.simulate(case, *args)
    xy, load = tr.axle_geometry(v.post_impact.front, v.post_impact.rear, v.post_impact.track)
    veh = tr.Vehicle(v.mass, v.inertia, xy, load, jnp.array([0.6, 0, 0, 0.0]), jnp.array([math.radians(10), 0, 0, 0]),
                     0.7, tr.ROLLING_RESISTANCE)
    start = -v.d * jnp.array([math.cos(v.heading + v.phi), math.sin(v.heading + v.phi)])
    path = tr.simulate(veh, tr.State(start, v.heading, res.body1.velocity, res.body1.yaw_rate))
    np.testing.assert_allclose(np.asarray(pred[1:3]), np.asarray(path.position[-1]), rtol=1e-12)
    assert float(pred[0]) == pytest.approx(float(res.body1.yaw_rate))
    # A higher drag factor stops the car sooner: the rest point moves toward the start.
    far, _ = inference.predict_evidence(case, *args, values={"drag_fusion": 0.55})
    assert np.linalg.norm(np.asarray(far[1:3]) - start) > np.linalg.norm(np.asarray(pred[1:3]) - start) + 0.1


@pytest.mark.slow
def test_simulation_based_calibration_rest_position_case_reduced():
    """Reduced SBC of a rest-position case (the full one: python bench/sbc.py --case tests/data/barrier_rest.yaml).

    One compiled sampler and one compiled Laplace start for all 10 simulations; one chain each (the ranks
    need draws, not R-hat; two chains took 249 s in a loaded suite run, 511 s when the start was compiled
    per simulation). Warm-up 100, not 150: the chains start from the Laplace approximation with its
    covariance as mass, and 150 draws keep the ranks (alone: 174 -> 153 s; issue 12)."""
    import dataclasses

    from bayes_sideswipe.calibration import simulate_and_reconstruct
    from bayes_sideswipe.case import load_case

    case = load_case(CASE)
    n = 10
    one_chain = dataclasses.replace(case.sampler, chains=1, warmup=100, draws=150)
    cal = simulate_and_reconstruct(case, n, seed=5, sampler=one_chain)
    cov = cal.coverage()
    # Binomial(10, p): each bound is crossed with probability < 0.2 % by a calibrated sampler.
    assert 1 <= cov[0.5] * n <= 9, cov
    assert cov[0.9] * n >= 6, cov
    assert cal.rank_uniformity_p() > 0.001


def test_laplace_start_gives_chain_starts_in_the_posterior_bulk_and_a_positive_mass_matrix():
    """Scene cases start NUTS from the Laplace approximation (inference.laplace_start; issue 14)."""
    from jax.flatten_util import ravel_pytree
    from numpyro.infer import init_to_uniform
    from numpyro.infer.util import initialize_model
    from scipy.stats import chi2

    from bayes_sideswipe import inference
    from bayes_sideswipe.case import load_case
    from bayes_sideswipe.priors import load_priors

    case = load_case(CASE)
    comps = inference.prior_components(load_priors(version=case.collision.priors_version), case.collision)
    mcmc = inference.build_mcmc(case, comps, progress=False)
    data = inference.case_data(case, comps)
    init, cov = inference.laplace_start(mcmc, data, seed=0)
    chains = case.sampler.chains
    assert {np.shape(v)[0] for v in init.values()} == {chains}
    cov = np.asarray(cov)
    d = cov.shape[0]
    np.testing.assert_allclose(cov, cov.T, rtol=1e-12, atol=1e-14)
    assert np.linalg.eigvalsh(cov).min() > 0
    info = initialize_model(jax.random.PRNGKey(1), mcmc.sampler.model, model_args=(data,),
                            init_strategy=init_to_uniform(radius=inference.INIT_RADIUS))
    flat, unravel = ravel_pytree(info.param_info.z)
    assert len(flat) == d
    potential = jax.jit(lambda x: info.potential_fn(unravel(x)))
    starts = np.array([float(potential(ravel_pytree({k: v[c] for k, v in init.items()})[0])) for c in range(chains)])
    uniform = float(potential(flat))
    # The starts are Laplace draws widened LAPLACE_SPREAD times: their potential lies within the chi-square
    # bulk of that Gaussian above the mode (a quadratic approximation), far below a uniform start's.
    mode = min(starts)  # an upper bound of the mode's potential
    bound = 0.5 * inference.LAPLACE_SPREAD**2 * chi2(d).ppf(0.999)
    assert np.all(np.isfinite(starts)) and np.all(starts - mode <= bound), (starts, bound)
    assert uniform > starts.max(), (uniform, starts)
