"""Planar impact mechanics: paper regression (Table 2) and physics invariants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayes_sideswipe import pim
from bayes_sideswipe.errors import InputError
from bayes_sideswipe.units import FT

DEG = np.pi / 180


def cf11002_body(d=4.14 * FT, phi=29.0 * DEG):
    """Table 2, CF11002 inputs (ft/s value of v_x: Appendix 2 prints 58.60 ft/s)."""
    return pim.Body(1619.0, 3166.3, jnp.array([58.60 * FT, 0.0]), 0.0, 0.0, d, phi)


def test_cf11002_forward_reproduces_table2_and_appendix2():
    # Table 2 varied parameters: phi = 29.00°, e = 0.00, mu/mu0 = 85.18 %; Γ = 74.63°, d = 4.14 ft.
    res = pim.impact(cf11002_body(), pim.Barrier(), pim.Collision(0.0, 74.63 * DEG, mu_frac=0.8518))
    b = res.body1
    # Appendix 2, Part 1, row CF11002: ΔVx 38.49 ft/s, ΔVy 10.69 ft/s, Ω 102.75 deg/s, ΔV 40.00 ft/s.
    # The paper prints reductions (pre minus post) and the lateral magnitude.
    assert -b.delta_v[0] / FT == pytest.approx(38.49, rel=0.01)
    assert -b.delta_v[1] / FT == pytest.approx(10.69, rel=0.04)
    assert b.yaw_rate / DEG == pytest.approx(102.75, rel=0.01)
    assert b.delta_v_mag / FT == pytest.approx(40.00, rel=0.005)
    assert bool(res.sideswipe)
    assert float(res.mu_frac) == pytest.approx(0.8518)


def _random_pairs(n, seed=0):
    """Random valid two-vehicle configurations.

    Valid: the bodies approach at C, and the critical impulse (mu/mu0 = 1) is
    compressive and dissipative. Outside that set, rigid-body PIM itself has no
    physical solution (tensile impulse or Kane's energy paradox; see
    ``test_inadmissible_configuration_is_refused``).
    """
    rng = np.random.default_rng(seed)
    rows = []
    while len(rows) < n:
        m = rng.uniform(800, 3000, 2)
        k = rng.uniform(1.0, 1.8, 2)
        heading = rng.uniform(-np.pi, np.pi, 2)
        speed = rng.uniform(0, 35, 2)
        vel = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1) + rng.normal(0, 1, (2, 2))
        cfg = dict(m=m, inertia=k**2 * m, vel=vel, w=rng.normal(0, 0.5, 2), heading=heading,
                   d=rng.uniform(0.2, 2.5, 2), phi=rng.uniform(-np.pi, np.pi, 2),
                   gamma=rng.uniform(-np.pi, np.pi), e=rng.uniform(0, 1), f=rng.uniform(0.01, 1))
        b1, b2, col = _bodies(cfg)
        s1, s2 = pim._side(b1), pim._side(b2)
        n_hat = np.array([np.cos(cfg["gamma"]), np.sin(cfg["gamma"])])
        u = np.asarray(pim._contact_velocity(s1) - pim._contact_velocity(s2))
        if u @ n_hat > 0.5:
            crit = jax.jit(pim.impact)(b1, b2, col._replace(mu_frac=1.0))
            if crit.normal_impulse > 0 and crit.energy_loss >= 0:
                rows.append(cfg)
    return {key: np.stack([r[key] for r in rows]) for key in rows[0]}


def _bodies(c, i=(0, 1)):
    b1 = pim.Body(c["m"][..., i[0]], c["inertia"][..., i[0]], c["vel"][..., i[0], :], c["w"][..., i[0]],
                  c["heading"][..., i[0]], c["d"][..., i[0]], c["phi"][..., i[0]])
    b2 = pim.Body(c["m"][..., i[1]], c["inertia"][..., i[1]], c["vel"][..., i[1], :], c["w"][..., i[1]],
                  c["heading"][..., i[1]], c["d"][..., i[1]], c["phi"][..., i[1]])
    return b1, b2, pim.Collision(c["e"], c["gamma"], mu_frac=c["f"])


@pytest.fixture(scope="module")
def batch():
    cfg = _random_pairs(200)
    b1, b2, col = _bodies(cfg)
    return cfg, b1, b2, col, jax.jit(jax.vmap(pim.impact))(b1, b2, col)


def _positions(b1, b2):
    """CG positions with C at the origin, so both bodies' impact centres coincide."""
    r1, r2 = pim._side(b1).r, pim._side(b2).r
    return -np.asarray(r1), -np.asarray(r2)


def test_linear_momentum_conserved(batch):
    _, b1, b2, _, res = batch
    before = b1.mass[:, None] * b1.velocity + b2.mass[:, None] * b2.velocity
    after = b1.mass[:, None] * res.body1.velocity + b2.mass[:, None] * res.body2.velocity
    np.testing.assert_allclose(after, before, rtol=1e-10, atol=1e-8)


def test_angular_momentum_about_fixed_point_conserved(batch):
    _, b1, b2, _, res = batch
    p1, p2 = _positions(b1, b2)
    # About a fixed point away from C, to exercise the moment arms too.
    origin = np.array([3.0, -7.0])

    def ang(p, m, v, inertia, w):
        return m * pim._cross(p - origin, v) + inertia * w

    before = ang(p1, b1.mass, b1.velocity, b1.inertia, b1.yaw_rate) + ang(p2, b2.mass, b2.velocity, b2.inertia, b2.yaw_rate)
    after = (ang(p1, b1.mass, res.body1.velocity, b1.inertia, res.body1.yaw_rate)
             + ang(p2, b2.mass, res.body2.velocity, b2.inertia, res.body2.yaw_rate))
    np.testing.assert_allclose(after, before, rtol=1e-10, atol=1e-6)


def test_energy_loss_nonnegative_and_split_per_body(batch):
    _, _, _, _, res = batch
    assert np.all(np.asarray(res.energy_loss) >= -1e-8)
    np.testing.assert_allclose(res.energy_loss, res.body1.energy_loss + res.body2.energy_loss, rtol=1e-12)


def test_restitution_on_relative_normal_velocity(batch):
    _, _, _, col, res = batch
    np.testing.assert_allclose(res.u_n_post, -col.restitution * res.u_n, rtol=1e-9, atol=1e-9)


def test_critical_ratio_ends_sliding():
    cfg = _random_pairs(50, seed=1)
    cfg["f"] = np.ones_like(cfg["f"])
    res = jax.vmap(pim.impact)(*_bodies(cfg))
    np.testing.assert_allclose(res.u_t_post, 0.0, atol=1e-9)
    assert not np.any(np.asarray(res.sideswipe))


def test_sideswipe_flag_means_sliding_continues(batch):
    cfg, _, _, _, res = batch
    sliding = np.abs(np.asarray(res.u_t_post)) > 1e-9
    np.testing.assert_array_equal(np.asarray(res.sideswipe), cfg["f"] < 1)
    np.testing.assert_array_equal(sliding, cfg["f"] < 1)


def test_barrier_equals_limit_of_heavy_body():
    cfg = _random_pairs(30, seed=2)
    b1, b2, col = _bodies(cfg)
    heavy = b2._replace(mass=np.full_like(b2.mass, 1e13), inertia=np.full_like(b2.inertia, 1e15),
                        velocity=np.zeros_like(b2.velocity), yaw_rate=np.zeros_like(b2.yaw_rate))
    fixed = jax.vmap(pim.impact, in_axes=(0, None, 0))(b1, pim.Barrier(), col)
    limit = jax.vmap(pim.impact)(b1, heavy, col)
    for a, b in zip(fixed.body1, limit.body1):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(fixed.mu0, limit.mu0, rtol=1e-6)
    np.testing.assert_allclose(fixed.normal_impulse, limit.normal_impulse, rtol=1e-6)
    np.testing.assert_allclose(fixed.body2.velocity, 0.0)
    np.testing.assert_allclose(fixed.body2.energy_loss, 0.0)


def test_relabelling_bodies_mirrors_result(batch):
    cfg, b1, b2, col, res = batch
    swapped = jax.vmap(pim.impact)(b2, b1, col._replace(gamma=col.gamma + np.pi))
    for a, b in zip(swapped.body1, res.body2):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    for a, b in zip(swapped.body2, res.body1):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    for name in ("normal_impulse", "tangential_impulse", "mu0", "mu_frac", "energy_loss", "u_n", "u_t"):
        np.testing.assert_allclose(getattr(swapped, name), getattr(res, name), rtol=1e-9, atol=1e-9)


def test_reflection_in_x_axis_mirrors_result(batch):
    cfg, b1, b2, col, res = batch

    def reflect(b):
        v = np.asarray(b.velocity) * np.array([1.0, -1.0])
        return b._replace(velocity=v, yaw_rate=-b.yaw_rate, heading=-b.heading, phi=-b.phi)

    mir = jax.vmap(pim.impact)(reflect(b1), reflect(b2), col._replace(gamma=-col.gamma))
    np.testing.assert_allclose(mir.body1.velocity, np.asarray(res.body1.velocity) * [1, -1], atol=1e-9)
    np.testing.assert_allclose(mir.body1.yaw_rate, -res.body1.yaw_rate, atol=1e-9)
    np.testing.assert_allclose(mir.mu0, -res.mu0, rtol=1e-9)
    np.testing.assert_allclose(mir.energy_loss, res.energy_loss, rtol=1e-9)


def test_point_mass_limit_closed_form():
    cfg = _random_pairs(40, seed=3)
    cfg["d"] = np.zeros_like(cfg["d"])
    b1, b2, col = _bodies(cfg)
    res = jax.vmap(pim.impact)(b1, b2, col)
    r = np.asarray(res.u_t) / np.asarray(res.u_n)
    np.testing.assert_allclose(res.mu0, r / (1 + col.restitution), rtol=1e-10)
    # Closed forms, Eqs. 3 and 4 of the DOE section (reduced mass). The text of Eq. 4 prints
    # "(1+e)" as the first term in the bracket; energy balance gives (1-e), used here.
    mbar = b1.mass * b2.mass / (b1.mass + b2.mass)
    mu = np.asarray(res.mu)
    dv1 = mbar / b1.mass * np.asarray(res.u_n) * (1 + col.restitution) * np.sqrt(1 + mu**2)
    np.testing.assert_allclose(res.body1.delta_v_mag, dv1, rtol=1e-10)
    e = col.restitution
    t_l = 0.5 * mbar * np.asarray(res.u_n) ** 2 * (1 + e) * ((1 - e) + 2 * mu * r - (1 + e) * mu**2)
    np.testing.assert_allclose(res.energy_loss, t_l, rtol=1e-8)


def test_absolute_mu_matches_fraction(batch):
    cfg, b1, b2, col, res = batch
    alt = jax.vmap(pim.impact)(b1, b2, pim.Collision(col.restitution, col.gamma, mu=np.asarray(res.mu)))
    np.testing.assert_allclose(alt.body1.velocity, res.body1.velocity, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(alt.mu_frac, cfg["f"], rtol=1e-10)


def test_edr_frame_components():
    b = cf11002_body()._replace(heading=0.3, velocity=jnp.array([17.86 * np.cos(0.3), 17.86 * np.sin(0.3)]))
    res = pim.impact(b, pim.Barrier(), pim.Collision(0.1, 0.3 + 74.6 * DEG, mu_frac=0.85)).body1
    c, s = np.cos(0.3), np.sin(0.3)
    dv = np.asarray(res.delta_v)
    assert float(res.delta_v_long) == pytest.approx(dv[0] * c + dv[1] * s)
    assert float(res.delta_v_lat) == pytest.approx(-dv[0] * s + dv[1] * c)
    assert float(res.departure_angle) == pytest.approx(np.arctan2(*np.asarray(res.velocity)[::-1]))


CONTINUOUS = ["m1", "I1", "vx1", "vy1", "w1", "th1", "d1", "phi1",
              "m2", "I2", "vx2", "vy2", "w2", "th2", "d2", "phi2", "e", "gamma", "f"]


def _scalar_outputs(x):
    b1 = pim.Body(x[0], x[1], x[2:4], x[4], x[5], x[6], x[7])
    b2 = pim.Body(x[8], x[9], x[10:12], x[12], x[13], x[14], x[15])
    r = pim.impact(b1, b2, pim.Collision(x[16], x[17], mu_frac=x[18]))
    return jnp.stack([r.body1.velocity[0], r.body1.velocity[1], r.body1.yaw_rate, r.body2.yaw_rate,
                      r.body1.delta_v_mag, r.body2.departure_angle, r.energy_loss, r.mu0, r.normal_impulse])


def test_gradient_matches_central_differences():
    x = np.array([1619.0, 3166.3, 17.9, 0.4, 0.1, 0.05, 1.26, 0.5,
                  1750.0, 3300.0, -16.0, 0.3, -0.05, np.pi + 0.02, 1.7, 0.45, 0.12, 1.3, 0.85])
    jac = np.asarray(jax.jacfwd(_scalar_outputs)(jnp.asarray(x)))
    jac_rev = np.asarray(jax.jacrev(_scalar_outputs)(jnp.asarray(x)))
    np.testing.assert_allclose(jac, jac_rev, rtol=1e-9, atol=1e-12)
    f = jax.jit(_scalar_outputs)
    for i, name in enumerate(CONTINUOUS):
        h = 1e-6 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        fd = (np.asarray(f(jnp.asarray(xp))) - np.asarray(f(jnp.asarray(xm)))) / (2 * h)
        np.testing.assert_allclose(jac[:, i], fd, rtol=1e-5, atol=1e-6 * np.abs(np.asarray(f(jnp.asarray(x)))).max(),
                                   err_msg=f"d/d{name}")


def test_barrier_gradients_are_finite():
    g = jax.grad(lambda p: pim.impact(cf11002_body(phi=p[0]), pim.Barrier(),
                                      pim.Collision(p[1], p[2], mu_frac=p[3])).energy_loss)
    assert np.all(np.isfinite(np.asarray(g(jnp.array([0.5, 0.0, 1.3, 0.85])))))


def test_effects_compose_without_editing_core():
    """A toy impulse-stage and motion-stage effect, defined here, not in the package."""

    class Push:
        name, stage = "push", "impulse"

        def apply(self, contact, p):
            return pim.ExtraImpulse(jnp.array([p, 0.0]), 0.0, jnp.zeros(2), 0.0)

    class Scale:
        name, stage = "scale", "motion"

        def apply(self, post, p):
            return post._replace(yaw_rate1=p * post.yaw_rate1)

    col = pim.Collision(0.0, 74.63 * DEG, mu_frac=0.85)
    base = pim.impact(cf11002_body(), pim.Barrier(), col)
    out = pim.impact(cf11002_body(), pim.Barrier(), col, effects=(Push(), Scale()), effect_params=(1619.0, 2.0))
    assert float(out.body1.velocity[0]) == pytest.approx(float(base.body1.velocity[0]) + 1.0)
    assert float(out.body1.yaw_rate) == pytest.approx(2 * float(base.body1.yaw_rate))
    grad = jax.grad(lambda p: pim.impact(cf11002_body(), pim.Barrier(), col, (Push(), Scale()), (p, 2.0)).body1.velocity[0])
    assert float(grad(0.0)) == pytest.approx(1 / 1619.0)


def test_measurement_effects_are_refused_by_the_physics():
    class Marker:
        name, stage = "marker", "measurement"

        def apply(self, measured, p):
            return measured

    col = pim.Collision(0.0, 74.63 * DEG, mu_frac=0.85)
    with pytest.raises(ValueError, match="instruments.predict"):
        pim.impact(cf11002_body(), pim.Barrier(), col, effects=(Marker(),), effect_params=(0.0,))


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(mass=0.0), "body1.mass"),
        (dict(mass=-5.0), "body1.mass"),
        (dict(inertia=0.0), "body1.inertia"),
        (dict(d=np.nan), "body1.d"),
        (dict(velocity=jnp.array([-5.0, 0.0])), "not approaching"),
    ],
)
def test_bad_body_input_is_named(change, match):
    with pytest.raises(InputError, match=match):
        pim.impact(cf11002_body()._replace(**change), pim.Barrier(), pim.Collision(0.1, 1.3, mu_frac=0.8))


@pytest.mark.parametrize(
    "col, match",
    [
        (pim.Collision(-0.1, 1.3, mu_frac=0.8), "restitution"),
        (pim.Collision(1.2, 1.3, mu_frac=0.8), "restitution"),
        (pim.Collision(0.1, 1.3, mu_frac=0.0), "mu_frac"),
        (pim.Collision(0.1, 1.3, mu_frac=1.5), "mu_frac"),
        (pim.Collision(0.1, 1.3), "exactly one"),
        (pim.Collision(0.1, 1.3, mu_frac=0.5, mu=0.5), "exactly one"),
        (pim.Collision(0.1, 1.3, mu=-3.0), "outside"),
    ],
)
def test_bad_collision_input_is_named(col, match):
    with pytest.raises(InputError, match=match):
        pim.impact(cf11002_body(), pim.Barrier(), col)


def test_bad_second_body_is_named():
    b2 = cf11002_body()._replace(mass=-1.0, velocity=jnp.array([-10.0, 0.0]), heading=np.pi)
    with pytest.raises(InputError, match="body2.mass"):
        pim.impact(cf11002_body(), b2, pim.Collision(0.1, 0.0, mu_frac=0.8))


def test_inadmissible_configuration_is_refused():
    """e near 1 with strong rotational coupling: PIM would create energy; the boundary says so."""
    body1 = pim.Body(2038.6, 4756.7, jnp.array([-20.21, -15.95]), 0.5996, -2.4922, 1.3388, -1.1252)
    body2 = pim.Body(2490.5, 7313.5, jnp.array([5.6247, 16.593]), -0.7290, 1.2078, 1.8422, -0.9740)
    col = pim.Collision(0.98, -0.7378, mu_frac=1.0)
    traced = jax.jit(pim.impact)(body1, body2, col)  # no checks inside jit: the raw numbers
    assert float(traced.normal_impulse) <= 0 or float(traced.energy_loss) < 0
    with pytest.raises(InputError, match="energy|compressive"):
        pim.impact(body1, body2, col)
