"""What each instrument of a crash test measures, predicted by PIM (pure JAX).

A barrier test record (schema 1.1, docs/test-records.md) may carry, besides
the paper's video kinematics, load cells, a yaw-rate sensor, an onboard
accelerometer and a measured impact centre. :func:`predict` maps one test's
parameters to every *channel*; :func:`records_to_arrays` turns records into
fixed-shape arrays with a 0/1 mask of the channels each test carries, so one
compiled likelihood serves any mix of instrumentation. A vehicle-to-vehicle
test is two rows of those arrays, one per vehicle, each with its own channels
(no load cells: there is no barrier to carry them); :func:`predict_pair` maps
the pair's parameters to both.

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
import pandas as pd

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


def _own_frame(v, heading):
    """A global-frame vector in the frame of a vehicle heading ``heading`` (x ahead, y left)."""
    c, s = jnp.cos(heading), jnp.sin(heading)
    return jnp.stack([v[0] * c + v[1] * s, -v[0] * s + v[1] * c])


def _vehicle_body(test, phi, k):
    """One vehicle of a vehicle-to-vehicle test as a :class:`pim.Body` (global frame: the test's, in which
    the record's ``heading`` is measured; the record's velocities are in the vehicle's own frame)."""
    inertia = jnp.where(test["has_inertia"], test["inertia"], k**2 * test["mass"])
    h = test["heading"]
    c, s = jnp.cos(h), jnp.sin(h)
    velocity = jnp.stack([test["v0"] * c - test["vy0"] * s, test["v0"] * s + test["vy0"] * c])
    return pim.Body(test["mass"], inertia, velocity, test["omega0"], h, crush_line_d(test, phi), phi)


def _vehicle_channels(test, change, impulse, phi):
    """The channels of one vehicle of a pair, in its own pre-impact frame (``impulse``: on it, global).

    :func:`predict` builds a barrier test's channels itself, without the rotation by the heading (0 there):
    sharing this would move the barrier checks' numbers in the last digits.
    """
    h = test["heading"]
    v, dv, p = _own_frame(change.velocity, h), _own_frame(change.delta_v, h), _own_frame(impulse, h)
    w = change.delta_yaw_rate
    return {"video_vx": v[0], "video_vy": v[1], "video_omega": change.yaw_rate, "gyro_omega": change.yaw_rate,
            "impulse_x": p[0], "impulse_y": p[1], "phi_measured": phi,
            "accel_dvx": dv[0] - w * test["accel_y"], "accel_dvy": dv[1] + w * test["accel_x"]}


def predict_pair(test_a, test_b, e, mu_frac, phi_a, phi_b, k_a, k_b, effects=(), effect_params=()):
    """Every channel of both vehicles of a vehicle-to-vehicle test: ``(channels_a, channels_b)``; pure.

    One impact of two bodies (``e``, ``mu/mu0`` and the crush surface Γ of
    vehicle a's row are the test's), each vehicle's channels in its own
    pre-impact frame as in a barrier test. ``impulse_x/y`` is the contact
    impulse on the vehicle (no instrument measures it between two cars). A
    measurement-stage effect sees the vehicle whose channels it changes as
    ``result.body1`` (the result's bodies swapped for vehicle b).
    """
    physical = [(x, p) for x, p in zip(effects, effect_params) if x.stage != "measurement"]
    result = pim.impact(_vehicle_body(test_a, phi_a, k_a), _vehicle_body(test_b, phi_b, k_b),
                        pim.Collision(e, test_a["gamma"], mu_frac=mu_frac),
                        effects=tuple(x for x, _ in physical), effect_params=tuple(p for _, p in physical))
    g = test_a["gamma"]
    on_b = (result.normal_impulse * jnp.stack([jnp.cos(g), jnp.sin(g)])
            + result.tangential_impulse * jnp.stack([jnp.sin(g), -jnp.cos(g)]))
    ch_a = _vehicle_channels(test_a, result.body1, -on_b, phi_a)
    ch_b = _vehicle_channels(test_b, result.body2, on_b, phi_b)
    seen_from_b = result._replace(body1=result.body2, body2=result.body1)
    for x, p in zip(effects, effect_params):
        if x.stage == "measurement":
            ch_a = x.apply(Measured(result, ch_a), p)
            ch_b = x.apply(Measured(seen_from_b, ch_b), p)
    return ch_a, ch_b


def predict_pair_vector(test_a, test_b, e, mu_frac, phi_a, phi_b, k_a, k_b, effects=(), effect_params=()):
    """:func:`predict_pair` as a (2, channels) array in :data:`CHANNELS` order."""
    chs = predict_pair(test_a, test_b, e, mu_frac, phi_a, phi_b, k_a, k_b, effects, effect_params)
    return jnp.stack([jnp.stack([ch[c] for c in CHANNELS]) for ch in chs])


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


def _pair_rows(df, source):
    """``(pairs, skipped)``: the vehicle-to-vehicle tests of ``df`` as two-row frames (vehicle a, then b), in
    file order, and the ids of those the check cannot model (a vehicle without its mass: the impulse divides
    between the two by mass; the paper's Part 2 prints none)."""
    veh = df[df["configuration"] == "vehicle"]
    out, skipped, problems = [], [], []
    for test_id, rows in veh.groupby("test_id", sort=False):
        labels = [str(x) for x in rows["vehicle_label"]] if "vehicle_label" in rows else ["a"] * len(rows)
        if len(rows) != 2:
            problems.append(f"test {test_id}: {len(rows)} vehicle row(s) (labels {labels}); a vehicle-to-vehicle "
                            "test needs exactly two, one per vehicle")
            continue
        rows = rows.iloc[np.argsort(labels, kind="stable")]
        if not np.isfinite(_col(rows, "mass")).all():
            skipped.append(f"{test_id} (vehicle-to-vehicle, a vehicle without its mass)")
            continue
        where = f"test {test_id} (vehicle-to-vehicle)"
        gamma = _col(rows, "gamma")
        if np.isfinite(gamma).all() and abs(gamma[0] - gamma[1]) > 1e-9:
            problems.append(f"{where}: column 'gamma' differs between the vehicles ({gamma[0]:.6g} and "
                            f"{gamma[1]:.6g} rad); the crush surface is common: give one value")
        if np.isfinite(_col(rows, "impulse_x")).any() or np.isfinite(_col(rows, "impulse_y")).any():
            problems.append(f"{where}: columns 'impulse_x'/'impulse_y' are barrier load cells; there is no barrier")
        groups = rows["group"] if "group" in rows else pd.Series([None, None])
        if groups.isna().any():
            problems.append(f"{where}: column 'group' is required for both vehicles (the per-test group "
                            "mixture is built for barrier tests only)")
        elif groups.nunique() != 1:
            problems.append(f"{where}: column 'group' differs between the vehicles; a test has one group")
        out.append(rows)
    if problems:
        raise RecordError(f"{source}: " + f"\n{source}: ".join(problems))
    return out, skipped


def records_to_arrays(df, *, source="<tests>"):
    """Fixed-shape float64 arrays for the barrier and vehicle-to-vehicle tests of a records DataFrame (SI).

    Returns a dict of arrays with a leading *row* axis; ``obs``, ``sigma`` and
    ``mask`` have shape (n_rows, len(CHANNELS)). A barrier test is one row;
    a vehicle-to-vehicle test two (vehicle a, then b; ``test_id`` "ID/a",
    "ID/b"), after every barrier row; ``n_pairs`` counts them. Missing video
    sigmas take :data:`DEFAULT_VIDEO_SIGMA`. Barrier tests without mass use
    unit mass (every kinematic channel is then mass-free; load cells require
    the mass); a pair without both masses is skipped (listed in ``skipped``).
    """
    pairs, unmodelled = _pair_rows(df, source)
    barrier = df[df["configuration"] == "barrier"]
    n_barrier = len(barrier)
    rows = (pd.concat([barrier] + pairs) if pairs else barrier).reset_index(drop=True)
    if len(rows) == 0:
        raise RecordError(f"{source}: no barrier tests (configuration 'barrier') and no vehicle-to-vehicle tests "
                          "(two 'vehicle' rows): nothing the check models")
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
    pair_row = np.arange(n) >= n_barrier
    labels = rows["vehicle_label"] if "vehicle_label" in rows else ["a"] * n
    out = {
        "test_id": [f"{t}/{lab}" if p else str(t) for t, lab, p in zip(rows["test_id"], labels, pair_row)],
        "heading": np.nan_to_num(_col(rows, "heading")), "n_pairs": len(pairs),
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
    # A pair is kept whole when either vehicle carries a measurement (the other's then informs it).
    both = keep[n_barrier:].reshape(-1, 2).any(axis=1)
    keep[n_barrier:] = np.repeat(both, 2)
    out["n_pairs"] = int(both.sum())
    out["skipped"] = [t for t, k in zip(out["test_id"], keep) if not k] + unmodelled
    if not keep.any():
        raise RecordError(f"{source}: no test carries a measurement the check can use "
                          f"(expected at least one of {', '.join(CHANNELS)})")
    if not keep.all():
        for key, value in list(out.items()):
            if key == "rows":
                out[key] = value[keep].reset_index(drop=True)
            elif key not in ("skipped", "n_pairs"):
                out[key] = [v for v, k in zip(value, keep) if k] if isinstance(value, list) else value[keep]
    return out


NUMERIC = ("v0", "vy0", "omega0", "mass", "inertia", "has_inertia", "d", "gamma", "accel_x", "accel_y",
           "d_from_geometry", "overall_width", "overlap_length", "a_p", "heading")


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
        if instrument == "load_cells":  # between two vehicles there is no barrier to carry them
            new &= barrier_rows(arrays)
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


def barrier_rows(arrays):
    """Which rows of :func:`records_to_arrays`' arrays are barrier tests (the rest: vehicle-to-vehicle pairs)."""
    n = len(arrays["mask"])
    return np.arange(n) < n - 2 * arrays.get("n_pairs", 0)


def present_instruments(arrays):
    """Instruments carried by every test / by some tests (load cells: every barrier test)."""
    m = arrays["mask"] > 0

    def rows(k):
        return m[barrier_rows(arrays)] if k == "load_cells" else m

    every = [k for k, cs in INSTRUMENTS.items() if all(rows(k)[:, CHANNELS.index(c)].all() for c in cs)]
    some = [k for k, cs in INSTRUMENTS.items() if any(m[:, CHANNELS.index(c)].any() for c in cs)]
    return every, some
