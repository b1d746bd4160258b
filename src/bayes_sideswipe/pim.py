"""Planar impact mechanics (PIM): rigid-body impulse-momentum in the plane.

Brach's PIM as used by Brach, Brach & Pongetti ("Calculation of Collision
Parameters"; "Definition of a Sideswipe Collision"): two rigid bodies, or one
body and a fixed barrier, exchange an impulse at an impact centre C on a
common crush surface. Three conditions close the problem:

* restitution on the relative normal velocity at C: ``U_n = -e u_n``;
* the impulse ratio ``mu = P_t / P_n``;
* ``mu0``, the critical impulse ratio for which the relative tangential
  velocity at C is zero at separation. ``mu/mu0 < 1`` is a *sideswipe*:
  sliding continues through the whole contact.

Conventions (stated once, used everywhere)
-----------------------------------------
* Global frame: x along vehicle 1's pre-impact heading in the IIHS tests,
  y to its left, yaw angles and yaw rates counter-clockwise positive seen from
  above. SI units, angles in radians.
* Each body's impact centre is at distance ``d`` from its CG, at angle ``phi``
  from its heading ``theta`` (counter-clockwise; ``phi > 0`` is the body's
  left side, where the IIHS small-overlap barrier engages; Fig. A-1).
* ``gamma`` (the paper's Γ) is the angle from the global x axis to the
  contact normal ``n``, which points from body 1 into body 2. The tangent is
  ``t = (sin Γ, -cos Γ)`` (``n`` turned clockwise by 90°). A barrier test with
  Eq. A5 gives Γ ≈ 75°: the crush surface runs nearly along the direction of
  travel. Γ = 0 is a head-on, full-width contact.
* ``u`` is the velocity of body 1's point C relative to body 2's; the bodies
  approach when ``u_n > 0``. The impulse *on body 2* is ``P_n n + P_t t``; body
  1 receives the opposite. ``mu0`` and ``mu`` carry signs (for a point mass
  ``mu0 = r / (1 + e)`` with ``r = u_t / u_n``); ``mu/mu0`` is always >= 0.
* A fixed barrier has zero inverse mass and inertia, exactly; its velocity
  stays zero, and its kinetic energy, ΔV and departure angle are reported as 0.
* ΔV is post minus pre. Event data recorders report ΔV in the vehicle's own
  pre-impact frame: ``delta_v_long`` along its heading, ``delta_v_lat`` to its
  left. The paper's Appendix 2 prints *reductions* (``v0 - V``) and
  magnitudes; :mod:`bayes_sideswipe.database` converts.

Extension point
---------------
Physical effects missing from rigid-body PIM (tire-ground impulse, a moment
impulse at the contact, a marker offset, ...) are composed in without editing
this module. An effect is any object with a ``name``, a ``stage`` and a pure
function ``apply(state, params)``:

* ``"impulse"``: ``apply(contact, params)`` with a :class:`Contact` returns an
  :class:`ExtraImpulse` added to the contact impulse;
* ``"motion"``: ``apply(post, params)`` with a :class:`PostMotion` returns a
  modified :class:`PostMotion` (e.g. motion between separation and the
  measurement window);
* ``"measurement"``: how an instrument sees the result (e.g. a video marker
  that is not at the CG). Which instrument saw what is not physics, so these
  are applied by :func:`bayes_sideswipe.instruments.predict`, not here;
  :func:`impact` refuses them.

Stages run in that order; within a stage, in the order given. Everything
is a pure function of arrays, so ``jax.jit``, ``jax.vmap`` and ``jax.grad``
work through the composition. Built-in effects: :mod:`bayes_sideswipe.effects`.
"""

from typing import NamedTuple

import jax

jax.config.update("jax_enable_x64", True)  # the physics is float64 throughout

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from .errors import InputError  # noqa: E402

STAGES = ("impulse", "motion", "measurement")


class Body(NamedTuple):
    """A rigid vehicle in the plane, just before contact (SI units)."""

    mass: jax.Array  # kg
    inertia: jax.Array  # yaw moment of inertia, kg m^2
    velocity: jax.Array  # CG velocity, shape (..., 2), m/s, global frame
    yaw_rate: jax.Array  # rad/s
    heading: jax.Array  # theta, rad from global x
    d: jax.Array  # CG to impact centre, m
    phi: jax.Array  # angle of d from the heading, rad


class Barrier(NamedTuple):
    """A fixed barrier: zero inverse mass and inertia (not a heavy stand-in)."""


class Collision(NamedTuple):
    """Contact parameters. Give exactly one of ``mu_frac`` and ``mu``."""

    restitution: jax.Array  # e, 0..1
    gamma: jax.Array  # Γ, rad, global x to the contact normal
    mu_frac: jax.Array | None = None  # mu / mu0, the paper's parameterisation
    mu: jax.Array | None = None  # absolute impulse ratio P_t / P_n


class Contact(NamedTuple):
    """Everything known at the start of contact; what impulse effects see."""

    normal: jax.Array  # n, (..., 2)
    tangent: jax.Array  # t, (..., 2)
    r1: jax.Array  # CG1 -> C, global frame
    r2: jax.Array  # CG2 -> C (zeros for a barrier)
    inv_mass1: jax.Array
    inv_inertia1: jax.Array
    inv_mass2: jax.Array
    inv_inertia2: jax.Array
    u_n: jax.Array  # relative normal velocity at C before (approach > 0)
    u_t: jax.Array  # relative tangential velocity at C before
    normal_impulse: jax.Array  # P_n of the rigid-body solution
    tangential_impulse: jax.Array  # P_t of the rigid-body solution
    velocity1: jax.Array  # pre-impact CG velocities (zeros for a barrier)
    velocity2: jax.Array


class ExtraImpulse(NamedTuple):
    """Impulse added by an effect: linear (global frame, N s) and angular (N m s)."""

    linear1: jax.Array
    angular1: jax.Array
    linear2: jax.Array
    angular2: jax.Array


class PostMotion(NamedTuple):
    """Post-impact CG velocities and yaw rates of both bodies."""

    velocity1: jax.Array
    yaw_rate1: jax.Array
    velocity2: jax.Array
    yaw_rate2: jax.Array


class BodyChange(NamedTuple):
    """One body's post-impact state and change, in global and own frames."""

    velocity: jax.Array  # post-impact CG velocity, global frame
    yaw_rate: jax.Array
    delta_v: jax.Array  # post minus pre, global frame
    delta_v_mag: jax.Array
    delta_v_long: jax.Array  # along the body's pre-impact heading (EDR longitudinal)
    delta_v_lat: jax.Array  # to the body's left (EDR lateral)
    delta_yaw_rate: jax.Array
    departure_angle: jax.Array  # direction of the post-impact CG velocity, global
    energy_loss: jax.Array  # this body's kinetic energy before minus after, J


class ImpactResult(NamedTuple):
    """Output of :func:`impact` (SI units)."""

    body1: BodyChange
    body2: BodyChange
    normal_impulse: jax.Array  # P_n on body 2 (body 1 gets -P_n), N s
    tangential_impulse: jax.Array  # P_t on body 2, N s
    mu: jax.Array  # P_t / P_n
    mu0: jax.Array  # critical impulse ratio
    mu_frac: jax.Array  # mu / mu0
    u_n: jax.Array  # relative normal velocity at C, before
    u_t: jax.Array  # relative tangential velocity at C, before
    u_n_post: jax.Array
    u_t_post: jax.Array
    energy_loss: jax.Array  # total kinetic energy lost, J
    sideswipe: jax.Array  # mu/mu0 < 1: sliding has not ended at separation


def _perp(v):
    """z × v: v turned counter-clockwise by 90°."""
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def _cross(a, b):
    """z-component of a × b for planar vectors."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _dot(a, b):
    return jnp.sum(a * b, axis=-1)


def _safe_norm(v):
    # The plain norm has a NaN gradient at 0 (e.g. a body that does not move).
    sq = _dot(v, v)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


class _Side(NamedTuple):
    mass: jax.Array  # 0 for a barrier: used only for kinetic energy
    inertia: jax.Array
    inv_mass: jax.Array
    inv_inertia: jax.Array
    velocity: jax.Array
    yaw_rate: jax.Array
    heading: jax.Array
    r: jax.Array


def _side(body):
    if isinstance(body, Barrier):
        zero = jnp.zeros(())
        return _Side(zero, zero, zero, zero, jnp.zeros(2), zero, zero, jnp.zeros(2))
    body = Body(*(jnp.asarray(x, dtype=jnp.float64) for x in body))
    angle = body.heading + body.phi
    r = body.d[..., None] * jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)
    return _Side(body.mass, body.inertia, 1.0 / body.mass, 1.0 / body.inertia,
                 body.velocity, body.yaw_rate, body.heading, r)


def _contact_velocity(s):
    return s.velocity + s.yaw_rate[..., None] * _perp(s.r)


def _compliance(s, a, b):
    """a·K_s·b, where K_s maps an impulse at C to the velocity change of C."""
    return s.inv_mass * _dot(a, b) + s.inv_inertia * _dot(_perp(s.r), a) * _dot(_perp(s.r), b)


def _contact(s1, s2, collision):
    gamma = jnp.asarray(collision.gamma, dtype=jnp.float64)
    e = jnp.asarray(collision.restitution, dtype=jnp.float64)
    n = jnp.stack([jnp.cos(gamma), jnp.sin(gamma)], axis=-1)
    t = jnp.stack([jnp.sin(gamma), -jnp.cos(gamma)], axis=-1)
    u = _contact_velocity(s1) - _contact_velocity(s2)
    u_n, u_t = _dot(u, n), _dot(u, t)
    k_nn = _compliance(s1, n, n) + _compliance(s2, n, n)
    k_nt = _compliance(s1, n, t) + _compliance(s2, n, t)
    k_tt = _compliance(s1, t, t) + _compliance(s2, t, t)
    # Critical ratio: the mu that makes U_t = 0 (derivation in docs/physics.md).
    r = u_t / u_n
    mu0 = (r * k_nn - (1 + e) * k_nt) / ((1 + e) * k_tt - r * k_nt)
    if collision.mu is not None:
        mu = jnp.asarray(collision.mu, dtype=jnp.float64)
        mu_frac = mu / mu0
    else:
        mu_frac = jnp.asarray(collision.mu_frac, dtype=jnp.float64)
        mu = mu_frac * mu0
    p_n = (1 + e) * u_n / (k_nn + mu * k_nt)
    contact = Contact(n, t, s1.r, s2.r, s1.inv_mass, s1.inv_inertia, s2.inv_mass,
                      s2.inv_inertia, u_n, u_t, p_n, mu * p_n, s1.velocity, s2.velocity)
    return contact, mu, mu0, mu_frac


def _post_motion(s1, s2, contact, extras):
    impulse = (contact.normal_impulse[..., None] * contact.normal
               + contact.tangential_impulse[..., None] * contact.tangent)  # on body 2
    lin1, ang1 = -impulse, -_cross(contact.r1, impulse)
    lin2, ang2 = impulse, _cross(contact.r2, impulse)
    for x in extras:
        lin1, ang1 = lin1 + x.linear1, ang1 + x.angular1
        lin2, ang2 = lin2 + x.linear2, ang2 + x.angular2
    return PostMotion(
        s1.velocity + s1.inv_mass[..., None] * lin1, s1.yaw_rate + s1.inv_inertia * ang1,
        s2.velocity + s2.inv_mass[..., None] * lin2, s2.yaw_rate + s2.inv_inertia * ang2,
    )


def _kinetic(s, v, w):
    return 0.5 * s.mass * _dot(v, v) + 0.5 * s.inertia * w**2


def _body_change(s, velocity, yaw_rate, fixed):
    if fixed:
        zero = jnp.zeros(())
        return BodyChange(velocity, yaw_rate, jnp.zeros(2), zero, zero, zero, zero, zero, zero)
    dv = velocity - s.velocity
    c, sn = jnp.cos(s.heading), jnp.sin(s.heading)
    return BodyChange(
        velocity=velocity,
        yaw_rate=yaw_rate,
        delta_v=dv,
        delta_v_mag=_safe_norm(dv),
        delta_v_long=dv[..., 0] * c + dv[..., 1] * sn,
        delta_v_lat=-dv[..., 0] * sn + dv[..., 1] * c,
        delta_yaw_rate=yaw_rate - s.yaw_rate,
        departure_angle=jnp.arctan2(velocity[..., 1], velocity[..., 0]),
        energy_loss=_kinetic(s, s.velocity, s.yaw_rate) - _kinetic(s, velocity, yaw_rate),
    )


def _split_effects(effects, effect_params):
    if len(effect_params) != len(effects):
        raise ValueError(f"{len(effects)} effects but {len(effect_params)} parameter sets")
    staged = {stage: [] for stage in STAGES}
    for effect, params in zip(effects, effect_params):
        if effect.stage not in staged:
            raise ValueError(f"effect {effect.name!r}: stage {effect.stage!r} is not one of {STAGES}")
        staged[effect.stage].append((effect, params))
    if staged["measurement"]:
        names = [e.name for e, _ in staged["measurement"]]
        raise ValueError(f"measurement-stage effects {names} act on what an instrument sees: "
                         "pass them to bayes_sideswipe.instruments.predict, not pim.impact")
    return staged


def impact(body1, body2, collision, effects=(), effect_params=()):
    """Solve one planar impact (pure; jit/vmap/grad-able).

    ``body1`` is a :class:`Body`; ``body2`` a :class:`Body` or
    :class:`Barrier`; ``collision`` a :class:`Collision`. ``effects`` is a
    sequence of effect objects (see the module docstring) with one parameter
    pytree each in ``effect_params``. Inputs are validated when they are
    concrete (not traced); inside ``jit``/``vmap`` the caller keeps them valid.
    """
    concrete = not _is_traced((body1, body2, collision, effect_params))
    if concrete:
        check_inputs(body1, body2, collision)
    staged = _split_effects(effects, effect_params)
    s1, s2 = _side(body1), _side(body2)
    contact, mu, mu0, mu_frac = _contact(s1, s2, collision)
    extras = [effect.apply(contact, p) for effect, p in staged["impulse"]]
    post = _post_motion(s1, s2, contact, extras)
    for effect, p in staged["motion"]:
        post = effect.apply(post, p)
    u_post = ((post.velocity1 + post.yaw_rate1[..., None] * _perp(s1.r))
              - (post.velocity2 + post.yaw_rate2[..., None] * _perp(s2.r)))
    b1 = _body_change(s1, post.velocity1, post.yaw_rate1, fixed=False)
    b2 = _body_change(s2, post.velocity2, post.yaw_rate2, fixed=isinstance(body2, Barrier))
    result = ImpactResult(
        body1=b1,
        body2=b2,
        normal_impulse=contact.normal_impulse,
        tangential_impulse=contact.tangential_impulse,
        mu=mu,
        mu0=mu0,
        mu_frac=mu_frac,
        u_n=contact.u_n,
        u_t=contact.u_t,
        u_n_post=_dot(u_post, contact.normal),
        u_t_post=_dot(u_post, contact.tangent),
        energy_loss=b1.energy_loss + b2.energy_loss,
        # Sliding ends exactly at mu/mu0 = 1; allow for float round-off there.
        sideswipe=mu_frac < 1.0 - 1e-12,
    )
    if concrete:
        _check_admissible(result)
    return result


def _check_admissible(result):
    # Rigid-body PIM with kinematic restitution can give a tensile normal
    # impulse, or create energy when e is near 1 and rotation couples the
    # normal and tangential directions strongly (Kane's paradox; Brach 1984,
    # ASME J. Appl. Mech. 51). Such inputs are outside the model, not a result.
    _require(np.asarray(result.normal_impulse) > 0,
             f"the normal impulse P_n = {np.asarray(result.normal_impulse)!r} N s is not compressive: "
             "mu/mu0 and the geometry are outside planar impact mechanics' admissible range")
    scale = np.abs(np.asarray(result.body1.energy_loss)) + np.abs(np.asarray(result.body2.energy_loss)) + 1.0
    _require(np.asarray(result.energy_loss) >= -1e-9 * scale,
             f"the impact would create kinetic energy (energy loss {np.asarray(result.energy_loss)!r} J): "
             "restitution e is too high for this geometry (Kane's paradox of kinematic restitution)")


def _is_traced(tree):
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _require(ok, message):
    if not np.all(ok):
        raise InputError(message)


def check_inputs(body1, body2, collision):
    """Raise :class:`InputError` naming the first invalid quantity (eager, NumPy)."""
    bodies = [("body1", body1)] + ([] if isinstance(body2, Barrier) else [("body2", body2)])
    for label, body in bodies:
        for field in body._fields:
            _require(np.isfinite(np.asarray(getattr(body, field), dtype=float)),
                     f"{label}.{field} must be finite, got {getattr(body, field)!r}")
        _require(np.asarray(body.mass) > 0, f"{label}.mass must be > 0 kg, got {body.mass!r}")
        _require(np.asarray(body.inertia) > 0, f"{label}.inertia must be > 0 kg m^2, got {body.inertia!r}")
        _require(np.asarray(body.d) >= 0, f"{label}.d must be >= 0 m, got {body.d!r}")
        _require(np.shape(body.velocity)[-1:] == (2,),
                 f"{label}.velocity must have a last axis of length 2, got shape {np.shape(body.velocity)}")
    e = np.asarray(collision.restitution, dtype=float)
    _require(np.isfinite(e) & (e >= 0) & (e <= 1), f"restitution e must be in [0, 1], got {collision.restitution!r}")
    _require(np.isfinite(np.asarray(collision.gamma, dtype=float)), f"gamma must be finite, got {collision.gamma!r}")
    if (collision.mu is None) == (collision.mu_frac is None):
        raise InputError("give exactly one of mu_frac (mu/mu0) and mu (absolute impulse ratio)")
    if collision.mu_frac is not None:
        f = np.asarray(collision.mu_frac, dtype=float)
        _require(np.isfinite(f) & (f > 0) & (f <= 1), f"mu_frac (mu/mu0) must be in (0, 1], got {collision.mu_frac!r}")
    else:
        _require(np.isfinite(np.asarray(collision.mu, dtype=float)), f"mu must be finite, got {collision.mu!r}")
    s1, s2 = _side(body1), _side(body2)
    gamma = jnp.asarray(collision.gamma, dtype=jnp.float64)
    n = jnp.stack([jnp.cos(gamma), jnp.sin(gamma)], axis=-1)
    u_n = np.asarray(_dot(_contact_velocity(s1) - _contact_velocity(s2), n))
    _require(u_n > 0, "the bodies are not approaching at the impact centre: relative normal "
             f"velocity u_n = {u_n!r} m/s must be > 0 (check headings, velocities and gamma)")
    if collision.mu is not None:
        _, _, mu0, mu_frac = _contact(s1, s2, collision)
        _require((np.asarray(mu_frac) >= 0) & (np.asarray(mu_frac) <= 1),
                 f"mu = {collision.mu!r} is outside [0, mu0] with mu0 = {np.asarray(mu0)!r}")
