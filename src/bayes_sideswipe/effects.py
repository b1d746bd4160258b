"""Physical effects missing from rigid-body PIM, as composable extensions.

An effect is any object with

* ``name``: a short identifier (used on the command line and in reports);
* ``stage``: ``"impulse"``, ``"motion"`` or ``"measurement"``
  (:data:`bayes_sideswipe.pim.STAGES`);
* ``params``: a tuple of :class:`Param` — each with a prior (a numpyro
  distribution), bounds, the *null* value at which the effect vanishes, a
  unit and a sentence of documentation;
* ``apply(state, p)``: a pure JAX function; ``p`` maps parameter names to
  arrays. ``state`` is a :class:`~bayes_sideswipe.pim.Contact` (impulse
  stage: return an :class:`~bayes_sideswipe.pim.ExtraImpulse`), a
  :class:`~bayes_sideswipe.pim.PostMotion` (motion stage: return a new one)
  or a :class:`~bayes_sideswipe.instruments.Measured` (measurement stage:
  return a new channel dict).

The core (:func:`bayes_sideswipe.pim.impact`,
:func:`bayes_sideswipe.instruments.predict`) composes whatever effects it is
given and knows none of them by name. Three are built in (:data:`BUILTIN`);
users write their own in a small Python file that defines ``EFFECT`` (or a
list ``EFFECTS``) and select it by path: ``--effects my_effect.py`` (see the
README, "Writing an effect").
"""

import functools
import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax.numpy as jnp

from . import pim
from .errors import InputError


@dataclass(frozen=True)
class Param:
    """One parameter of an effect (SI units)."""

    name: str
    unit: str
    prior: Any  # a numpyro distribution
    null: float  # the value at which the effect vanishes
    low: float
    high: float
    doc: str = ""


def _safe_unit(v):
    sq = jnp.sum(v * v, axis=-1, keepdims=True)
    pos = sq > 0
    return jnp.where(pos, v / jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _mass(inv_mass):
    """1 / inv_mass, and 0 for a fixed barrier (inv_mass = 0)."""
    pos = inv_mass > 0
    return jnp.where(pos, 1.0 / jnp.where(pos, inv_mass, 1.0), 0.0)


class TireGroundImpulse:
    """Tire-ground friction impulse during the contact duration.

    Rigid-body PIM neglects external forces during contact because the
    contact is short (about 0.1 s; the paper's Introduction and Brach's PIM
    assumptions). A sliding or braked tire set still exerts about
    ``mu_g m g`` against each vehicle's motion, i.e. an impulse
    ``-m tau v_hat`` with ``tau = mu_g g dt`` (m/s): 0.7 * 9.81 m/s^2 * 0.1 s
    = 0.69 m/s. It acts on the vehicle, not through the contact, so barrier
    load cells do not see it; it changes the post-impact velocities.
    """

    name = "tire_impulse"
    stage = "impulse"

    def __init__(self):
        import numpyro.distributions as dist

        self.params = (Param("tau", "m/s", dist.HalfNormal(1.0), 0.0, 0.0, 5.0,
                             "tire-ground impulse per unit mass, mu_g g dt, against each body's pre-impact velocity"),)

    def apply(self, contact, p):
        tau = p["tau"]
        lin1 = -tau * _mass(contact.inv_mass1)[..., None] * _safe_unit(contact.velocity1)
        lin2 = -tau * _mass(contact.inv_mass2)[..., None] * _safe_unit(contact.velocity2)
        zero = 0.0 * tau
        return pim.ExtraImpulse(lin1, zero, lin2, zero)


class ContactMoment:
    """A moment impulse (couple) at the contact, proportional to the normal impulse.

    PIM's point impulse transmits no moment about the impact centre. Snagging
    structures (wheel, A-pillar) and a distributed crush surface can transmit
    one ("rotational restitution" in the impact-mechanics literature; see
    e.g. Brach, *Mechanical Impact Dynamics*, 1991). Here it is ``M = lam P_n``
    counter-clockwise on body 1 and ``-M`` on body 2; ``lam`` is an effective
    lever arm in metres. It changes the yaw rates, not the linear momenta or
    the load-cell impulse.
    """

    name = "contact_moment"
    stage = "impulse"

    def __init__(self):
        import numpyro.distributions as dist

        self.params = (Param("lam", "m", dist.Normal(0.0, 0.5), 0.0, -2.0, 2.0,
                             "moment impulse per unit normal impulse (counter-clockwise on body 1)"),)

    def apply(self, contact, p):
        moment = p["lam"] * contact.normal_impulse
        zero2 = jnp.zeros_like(contact.normal)
        return pim.ExtraImpulse(zero2, moment, zero2, -moment)


class MarkerOffset:
    """Offset between the tracked video marker and the true CG.

    The paper's video analysis tracks a CG marker placed from the vehicle's
    CG data (Video Analysis section); if the marker sits ``r = (dx, dy)``
    (body frame) from the CG, the tracked point moves at ``V + Omega z x r``.
    Only the video velocity channels see it; the yaw rate, load cells and
    accelerometers do not. First order: ``r`` is turned by the pre-impact
    heading (the measurement window is short).
    """

    name = "marker_offset"
    stage = "measurement"

    def __init__(self):
        import numpyro.distributions as dist

        self.params = (
            Param("dx", "m", dist.Normal(0.0, 0.3), 0.0, -1.5, 1.5, "marker ahead of the CG (body frame)"),
            Param("dy", "m", dist.Normal(0.0, 0.3), 0.0, -1.5, 1.5, "marker left of the CG (body frame)"),
        )

    def apply(self, measured, p):
        ch = dict(measured.channels)
        omega = measured.result.body1.yaw_rate
        # Channels are in the body's own pre-impact frame, where r = (dx, dy) and z x r = (-dy, dx).
        ch["video_vx"] = ch["video_vx"] - omega * p["dy"]
        ch["video_vy"] = ch["video_vy"] + omega * p["dx"]
        return ch


BUILTIN = {cls.name: cls for cls in (TireGroundImpulse, ContactMoment, MarkerOffset)}
"""Built-in effects by name (classes; :func:`load_effects` instantiates them)."""


def _check_effect(effect, where):
    problems = []
    if not isinstance(getattr(effect, "name", None), str) or not effect.name:
        problems.append("'name' must be a non-empty string")
    if getattr(effect, "stage", None) not in pim.STAGES:
        problems.append(f"'stage' must be one of {pim.STAGES}, got {getattr(effect, 'stage', None)!r}")
    params = getattr(effect, "params", None)
    if not isinstance(params, tuple) or not params or not all(isinstance(p, Param) for p in params):
        problems.append("'params' must be a non-empty tuple of bayes_sideswipe.effects.Param")
    else:
        for p in params:
            if not (p.low <= p.null <= p.high) or not all(map(math.isfinite, (p.low, p.null, p.high))):
                problems.append(f"parameter {p.name!r}: need finite low <= null <= high, got {p.low}, {p.null}, {p.high}")
    if not callable(getattr(effect, "apply", None)):
        problems.append("'apply(state, params)' must be callable")
    if problems:
        raise InputError(f"{where}: not a valid effect: " + "; ".join(problems))
    return effect


def _load_file(spec):
    path_text, _, attr = spec.partition(":")
    path = Path(path_text).expanduser()
    if not path.is_file():
        raise InputError(f"effect {spec!r}: {path} is not a file (expected a built-in name "
                         f"{sorted(BUILTIN)} or a Python file defining EFFECT or EFFECTS)")
    module_spec = importlib.util.spec_from_file_location(f"bayes_sideswipe_user_effect_{path.stem}", path)
    module = importlib.util.module_from_spec(module_spec)
    try:
        module_spec.loader.exec_module(module)
    except Exception as exc:  # the user's file: report where it failed
        raise InputError(f"effect file {path}: importing it failed: {type(exc).__name__}: {exc}") from exc
    if attr:
        if not hasattr(module, attr):
            raise InputError(f"effect file {path}: defines no {attr!r}")
        found = getattr(module, attr)
    elif hasattr(module, "EFFECTS"):
        found = module.EFFECTS
    elif hasattr(module, "EFFECT"):
        found = module.EFFECT
    else:
        raise InputError(f"effect file {path}: defines neither EFFECT nor EFFECTS")
    found = list(found) if isinstance(found, (list, tuple)) else [found]
    return [_check_effect(e, f"effect file {path}") for e in found]


def load_effects(specs):
    """Effects from names of built-ins and/or Python file paths (``file.py`` or ``file.py:NAME``)."""
    out = []
    for spec in specs:
        spec = str(spec).strip()
        if spec in BUILTIN:
            out.append(BUILTIN[spec]())
        elif spec.endswith(".py") or ".py:" in spec or "/" in spec:
            out.extend(_load_file(spec))
        else:
            raise InputError(f"unknown effect {spec!r}: expected one of {sorted(BUILTIN)} or a path to a .py file")
    names = [e.name for e in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"effects selected twice: {dup}")
    return tuple(out)


@functools.lru_cache(maxsize=32)
def load_effects_once(specs):
    """:func:`load_effects` of a tuple of specs, cached for the process: the same objects every call, so
    samplers compiled for them (``inference``, ``check``, keyed by the effect objects) are reused."""
    return load_effects(list(specs))


def null_params(effects):
    """Each effect's parameters at their null values (the effect switched off)."""
    return tuple({p.name: jnp.asarray(p.null, dtype=jnp.float64) for p in e.params} for e in effects)
