"""What each instrument of a crash test measures, predicted by PIM (pure JAX).

A barrier test record (schema 1.1, docs/test-records.md) may carry, besides
the paper's video kinematics, load cells, a yaw-rate sensor, an onboard
accelerometer and a measured impact centre. :func:`predict` maps one test's
parameters to every *channel*; :func:`records_to_arrays` turns records into
fixed-shape arrays with a 0/1 mask of the channels each test carries, so one
compiled likelihood serves any mix of instrumentation.

Channels, all in the vehicle's own pre-impact frame (x ahead, y left), SI:

=============  ==============================================================
video_vx/vy    post-impact CG velocity from the overhead video (paper, Figs. 5-8)
video_omega    post-impact yaw rate from the video
gyro_omega     post-impact yaw rate from an onboard yaw-rate sensor
impulse_x/y    contact impulse on the vehicle from barrier load cells (-P of PIM)
phi_measured   impact-centre angle phi measured from the crush profile
accel_dvx/dvy  ΔV integrated by an accelerometer at (accel_x, accel_y):
               ΔV_CG + ΔΩ z × r_sensor
=============  ==============================================================

Measurement-stage effects (:mod:`bayes_sideswipe.effects`) act on the channel
dict, since only the instrument knows what it sees (a marker offset changes
the video velocities, not the load cells).
"""

import math
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from . import geometry, pim
from .errors import InputError, RecordError

CHANNELS = ("video_vx", "video_vy", "video_omega", "gyro_omega", "impulse_x", "impulse_y",
            "phi_measured", "accel_dvx", "accel_dvy")
UNITS = {"video_vx": "m/s", "video_vy": "m/s", "video_omega": "rad/s", "gyro_omega": "rad/s",
         "impulse_x": "N s", "impulse_y": "N s", "phi_measured": "rad", "accel_dvx": "m/s", "accel_dvy": "m/s"}
INSTRUMENTS = {  # instrument -> its channels (what "add this measurement" means)
    "video": ("video_vx", "video_vy", "video_omega"),
    "yaw_rate_sensor": ("gyro_omega",),
    "load_cells": ("impulse_x", "impulse_y"),
    "measured_phi": ("phi_measured",),
    "accelerometer": ("accel_dvx", "accel_dvy"),
}
# Video sigmas when a record gives none: the hierarchical fit's (cases/cf11002.yaml) values.
DEFAULT_VIDEO_SIGMA = (0.3, 0.3, math.radians(5.0))
# Typical accuracies, used only to evaluate "what if this were measured" (docs/criticism.md).
TYPICAL_SIGMA = {"video_vx": 0.2, "video_vy": 0.2, "video_omega": math.radians(3.0),
                 "gyro_omega": math.radians(1.0), "impulse_x": 300.0, "impulse_y": 300.0,
                 "phi_measured": math.radians(2.0), "accel_dvx": 0.2, "accel_dvy": 0.2}
TYPICAL_ACCEL_LOCATION = (-0.3, 0.0)  # m: an airbag control module near the tunnel, behind the CG


class Measured(NamedTuple):
    """What measurement-stage effects see: the physics' result and the channel dict."""

    result: Any  # pim.ImpactResult
    channels: dict


def predict(test, e, mu_frac, phi, k, effects=(), effect_params=()):
    """Every channel of one barrier test (dict of scalars); pure, vmap/grad-able.

    ``test`` holds one test's arrays (:func:`records_to_arrays`, unbatched); the
    yaw inertia is the record's when known, else ``k**2 * mass``; ``d`` is
    the record's, or on the crush line at ``phi`` (Eq. A2) when the record
    gives the crush geometry instead (``d_from_geometry``).
    """
    inertia = jnp.where(test["has_inertia"], test["inertia"], k**2 * test["mass"])
    body = pim.Body(test["mass"], inertia, jnp.stack([test["v0"], test["vy0"]]), test["omega0"], 0.0,
                    crush_line_d(test, phi), phi)
    physical = [(x, p) for x, p in zip(effects, effect_params) if x.stage != "measurement"]
    result = pim.impact(body, pim.Barrier(), pim.Collision(e, test["gamma"], mu_frac=mu_frac),
                        effects=tuple(x for x, _ in physical), effect_params=tuple(p for _, p in physical))
    b = result.body1
    g = test["gamma"]
    n, t = jnp.stack([jnp.cos(g), jnp.sin(g)]), jnp.stack([jnp.sin(g), -jnp.cos(g)])
    impulse = -(result.normal_impulse * n + result.tangential_impulse * t)  # on the vehicle
    ax, ay = test["accel_x"], test["accel_y"]
    channels = {
        "video_vx": b.velocity[0], "video_vy": b.velocity[1], "video_omega": b.yaw_rate,
        "gyro_omega": b.yaw_rate, "impulse_x": impulse[0], "impulse_y": impulse[1], "phi_measured": phi,
        "accel_dvx": b.delta_v[0] - b.delta_yaw_rate * ay, "accel_dvy": b.delta_v[1] + b.delta_yaw_rate * ax,
    }
    for x, p in zip(effects, effect_params):
        if x.stage == "measurement":
            channels = x.apply(Measured(result, channels), p)
    return channels


def predict_vector(test, e, mu_frac, phi, k, effects=(), effect_params=()):
    """:func:`predict` as an array in :data:`CHANNELS` order."""
    ch = predict(test, e, mu_frac, phi, k, effects, effect_params)
    return jnp.stack([ch[c] for c in CHANNELS])


def crush_line_d(test, phi):
    """The test's d: Eq. A2 at ``phi`` where ``test["d_from_geometry"]``, else ``test["d"]`` (also for a
    hand-built test dict without the geometry keys)."""
    if "d_from_geometry" not in test:
        return test["d"]
    geo = test["d_from_geometry"]
    safe = jnp.where(geo, phi, jnp.pi / 4)  # no inf (nor its NaN gradient) in the branch not taken
    on_line = geometry.crush_line_distance(safe, test["overall_width"], test["overlap_length"], test["a_p"])
    return jnp.where(geo, on_line, test["d"])


def _crush_geometry(rows, source):
    """d (Eq. A2 at the record's phi) and Gamma (Eq. A5) where a record gives the crush geometry but not them.

    Returns ``(d, gamma, d_from_geometry, (O_W, O_L, A_p))``; the geometry is
    a harmless placeholder where absent (never used there).
    """
    ow = _col(rows, "overall_width")
    ol = _col(rows, "overlap_length")
    ol = np.where(np.isfinite(ol), ol, _col(rows, "overlap") * ow)
    ap = geometry.windshield_distance(_col(rows, "windshield_base"), _col(rows, "windshield_top"))
    has = np.isfinite(ow) & np.isfinite(ol) & np.isfinite(ap)
    d, gamma, phi = _col(rows, "d"), _col(rows, "gamma"), _col(rows, "phi")
    from_geo = has & ~np.isfinite(d)
    placeholder = (np.where(has, ow, 1.0), np.where(has, ol, 0.5), np.where(has, ap, 1.0))
    gamma = np.where(has & ~np.isfinite(gamma), np.asarray(geometry.crush_angle(*placeholder[1:])), gamma)
    for i in np.flatnonzero(from_geo & np.isfinite(phi)):
        try:
            d[i] = float(geometry.impact_centre_distance(phi[i], ow[i], ol[i], ap[i]))
        except InputError as err:
            raise RecordError(f"{source}: test {rows['test_id'][i]}: d from the crush geometry (Eq. A2): {err}") from None
    return d, gamma, from_geo, placeholder


def _col(df, name, default=np.nan):
    return np.asarray(df[name], dtype=float) if name in df else np.full(len(df), default)


def records_to_arrays(df, *, source="<tests>"):
    """Fixed-shape float64 arrays for the barrier tests of a records DataFrame (SI).

    Returns a dict of arrays with a leading test axis; ``obs``, ``sigma`` and
    ``mask`` have shape (n_tests, len(CHANNELS)). Missing video sigmas take
    :data:`DEFAULT_VIDEO_SIGMA`. Tests without mass use unit mass (every
    kinematic channel is then mass-free; load cells require the mass).
    """
    rows = df[df["configuration"] == "barrier"].reset_index(drop=True)
    if len(rows) == 0:
        raise RecordError(f"{source}: no barrier tests (configuration 'barrier'); the check models barrier tests")
    n = len(rows)
    d, gamma, d_from_geometry, (ow, ol, ap) = _crush_geometry(rows, source)
    for col, values in (("d", d), ("phi", _col(rows, "phi")), ("gamma", gamma)):
        bad = [str(t) for t, v in zip(rows["test_id"], values) if not np.isfinite(v)]
        if bad:
            also = ("" if col == "phi" else "; or give the crush geometry (overall_width, overlap or overlap_length, "
                    "windshield_base, windshield_top), from which Eq. A2 and A5 give it")
            raise RecordError(f"{source}: column {col!r} is required by the check (impact centre and crush "
                              f"surface) but missing for {bad}{also}")
    mass = _col(rows, "mass")
    inertia = _col(rows, "yaw_inertia")
    has_mass = np.isfinite(mass)
    obs = np.zeros((n, len(CHANNELS)))
    sigma = np.ones((n, len(CHANNELS)))
    mask = np.zeros((n, len(CHANNELS)))

    def put(channel, values, sigmas):
        j = CHANNELS.index(channel)
        ok = np.isfinite(values) & np.isfinite(sigmas)
        obs[ok, j], sigma[ok, j], mask[ok, j] = values[ok], sigmas[ok], 1.0

    vs = DEFAULT_VIDEO_SIGMA
    put("video_vx", _col(rows, "vx_post"), np.where(np.isfinite(_col(rows, "sigma_vx")), _col(rows, "sigma_vx"), vs[0]))
    put("video_vy", _col(rows, "vy_post"), np.where(np.isfinite(_col(rows, "sigma_vy")), _col(rows, "sigma_vy"), vs[1]))
    put("video_omega", _col(rows, "omega_post"),
        np.where(np.isfinite(_col(rows, "sigma_omega")), _col(rows, "sigma_omega"), vs[2]))
    put("gyro_omega", _col(rows, "gyro_omega"), _col(rows, "sigma_gyro_omega"))
    put("impulse_x", _col(rows, "impulse_x"), _col(rows, "sigma_impulse"))
    put("impulse_y", _col(rows, "impulse_y"), _col(rows, "sigma_impulse"))
    put("phi_measured", np.where(np.isfinite(_col(rows, "sigma_phi")), _col(rows, "phi"), np.nan), _col(rows, "sigma_phi"))
    put("accel_dvx", _col(rows, "accel_dvx"), _col(rows, "sigma_accel_dv"))
    put("accel_dvy", _col(rows, "accel_dvy"), _col(rows, "sigma_accel_dv"))
    out = {
        "test_id": [str(t) for t in rows["test_id"]],
        "v0": _col(rows, "v0"), "vy0": np.nan_to_num(_col(rows, "vy0")), "omega0": np.nan_to_num(_col(rows, "omega0")),
        "mass": np.where(has_mass, mass, 1.0),
        "inertia": np.where(np.isfinite(inertia) & has_mass, inertia, 1.0),
        "has_inertia": np.isfinite(inertia) & has_mass,
        "d": d, "sigma_d": _col(rows, "sigma_d"), "phi": _col(rows, "phi"), "gamma": gamma,
        "d_from_geometry": d_from_geometry, "overall_width": ow, "overlap_length": ol, "a_p": ap,
        "phi_measured": mask[:, CHANNELS.index("phi_measured")] > 0,
        "accel_x": np.nan_to_num(_col(rows, "accel_x")), "accel_y": np.nan_to_num(_col(rows, "accel_y")),
        "obs": obs, "sigma": sigma, "mask": mask,
        "group": [g if isinstance(g, str) else "" for g in (rows["group"] if "group" in rows else [None] * n)],
        "rows": rows,
    }
    keep = mask.any(axis=1)  # rows with fitted parameters only carry nothing to check
    out["skipped"] = [t for t, k in zip(out["test_id"], keep) if not k]
    if not keep.any():
        raise RecordError(f"{source}: no barrier test carries a measurement the check can use "
                          f"(expected at least one of {', '.join(CHANNELS)})")
    if not keep.all():
        for key, value in list(out.items()):
            if key == "rows":
                out[key] = value[keep].reset_index(drop=True)
            elif key != "skipped":
                out[key] = [v for v, k in zip(value, keep) if k] if isinstance(value, list) else value[keep]
    return out


NUMERIC = ("v0", "vy0", "omega0", "mass", "inertia", "has_inertia", "d", "gamma", "accel_x", "accel_y",
           "d_from_geometry", "overall_width", "overlap_length", "a_p")


def physics_arrays(arrays):
    """The per-test inputs :func:`predict` needs, as a dict of jnp arrays (leading test axis)."""
    return {k: jnp.asarray(arrays[k]) for k in NUMERIC}


def with_instrument(arrays, instrument, truth_channels=None):
    """A copy of ``arrays`` as if every test also carried ``instrument`` (typical sigma, no values).

    Used only to evaluate identifiability ("what would this measurement
    separate"); the observed values of added channels are set to
    ``truth_channels`` if given, else left at 0 with the mask on.
    """
    out = dict(arrays)
    obs, sigma, mask = arrays["obs"].copy(), arrays["sigma"].copy(), arrays["mask"].copy()
    for c in INSTRUMENTS[instrument]:
        j = CHANNELS.index(c)
        new = mask[:, j] == 0
        sigma[new, j] = TYPICAL_SIGMA[c] * (arrays["mass"][new] / 1500.0 if c.startswith("impulse") else 1.0)
        mask[new, j] = 1.0
        if truth_channels is not None:
            obs[new, j] = truth_channels[new, j]
    if instrument == "accelerometer":
        had = arrays["mask"][:, CHANNELS.index("accel_dvx")] > 0
        out["accel_x"] = np.where(had, arrays["accel_x"], TYPICAL_ACCEL_LOCATION[0])
        out["accel_y"] = np.where(had, arrays["accel_y"], TYPICAL_ACCEL_LOCATION[1])
    out["obs"], out["sigma"], out["mask"] = obs, sigma, mask
    return out


def present_instruments(arrays):
    """Instruments carried by every test / by some tests."""
    m = arrays["mask"] > 0
    every = [k for k, cs in INSTRUMENTS.items() if all(m[:, CHANNELS.index(c)].all() for c in cs)]
    some = [k for k, cs in INSTRUMENTS.items() if any(m[:, CHANNELS.index(c)].any() for c in cs)]
    return every, some
