"""Synthetic barrier-test databases (and head-on vehicle-to-vehicle tests) whose truth may include a hidden effect.

Used to prove the model-criticism loop (:mod:`bayes_sideswipe.check`): the
generator knows an effect the fitting code is not told about, and the check
must find it. Spread of vehicles, geometry and parameters follows the IIHS
small-overlap tests (Appendix 2): test speed 64.4 km/h, test masses of
sedans to pickups, radius of gyration about 1.45 m, phi 20-40 deg, Γ and the
group's ``e``, ``mu/mu0`` from the shipped priors (non-sideswipe ``mu/mu0``
in [0.97, 1] as the fitting model has it). Noise is of realistic size
(:data:`NOISE`). ``nuisance="off"`` generates away from those assumptions
(:data:`NUISANCES`): data the fitting model did not make.

Instrumentation levels (:data:`LEVELS`): ``"video"`` (the paper's: video
kinematics only; ``phi`` is a nominal value to within 3 deg, not a
measurement), ``"full"`` (video, yaw-rate sensor, load cells, measured
``phi``, accelerometer) and ``"mixed"`` (video and a measured ``phi`` on
every test, load cells on most of them, with the 3 % accuracy of issue 11's
independently generated databases: :data:`PARTIAL`, :data:`LEVEL_NOISE`).
"""

import math

import numpy as np

from .errors import InputError

NOISE = {
    "video_vx": 0.2, "video_vy": 0.2, "video_omega": math.radians(3.0),  # m/s, m/s, rad/s
    "gyro_omega": math.radians(1.0),
    "impulse": 0.01,  # fraction of the impulse magnitude (load cells, ~1 %)
    "phi_measured": math.radians(2.0),
    "accel_dv": 0.2,
}
NOMINAL_PHI_SD = math.radians(3.0)  # "video" level: phi known to about this from the crush geometry
LEVELS = {
    "video": ("video",),
    "full": ("video", "yaw_rate_sensor", "load_cells", "measured_phi", "accelerometer"),
    "mixed": ("video", "load_cells", "measured_phi"),
}
PARTIAL = {"mixed": {"load_cells": 0.8}}  # level -> instrument -> share of the tests that carry it
LEVEL_NOISE = {"mixed": {"impulse": 0.03}}  # level -> NOISE entries it replaces
ACCEL_LOCATION = (-0.3, 0.05)  # m, body frame


def _draw_test(rng, groups):
    g = "sideswipe" if rng.random() < 0.6 else "non_sideswipe"
    pe, pm, pg = groups[g]["e"], groups[g]["mu_frac"], groups[g]["gamma"]
    mass = rng.uniform(1150.0, 2600.0)
    k = rng.normal(1.45, 0.08)
    return {
        "group": g,
        "mass": mass, "yaw_inertia": k**2 * mass,
        "v0": 17.9 + rng.normal(0.0, 0.15),
        "d": rng.uniform(1.9, 2.6), "phi": math.radians(rng.uniform(20.0, 40.0)),
        "gamma": rng.normal(*pg),
        "e": float(np.clip(rng.beta(*pe), 0.0, 0.6)),
        "mu_frac": float(np.clip(rng.beta(*pm), 0.05, 1.0)) if g == "sideswipe" else _mu_near_one(rng.beta(*pm), pm),
    }


def _mu_near_one(x, ab):
    """The fitting model's non-sideswipe mu/mu0 (``1 - 0.03 u``, ``u ~ Beta(1, b)``; inference.model), from
    a draw ``x`` of the group's Beta(ab) by its quantile: the random stream is the same as when this was 1."""
    from scipy import stats

    from .priors import MU_NS_LOW, mu_ns_b_from_mean

    u = stats.beta(1.0, mu_ns_b_from_mean(ab[0] / (ab[0] + ab[1]))).ppf(stats.beta(*ab).cdf(x))
    return float(1.0 - (1.0 - MU_NS_LOW) * u)


NUISANCES = ("model", "off")
"""``"model"``: the fitting model's own assumptions (:func:`_draw_test`). ``"off"``: deliberately
away from them (:func:`_draw_test_off`, issue 11): non-sideswipe mu/mu0 below 1, e and mu/mu0 spread
unlike the priors, the recorded d off the true one by centimetres, the stated sigmas wrong by up to
±20 % per channel, and one outlier test."""
OFF_D_SD = 0.03  # m: recorded d minus the true d
OFF_SIGMA_RANGE = (0.8, 1.2)  # true noise sd / stated sigma, per channel and database
OFF_OUTLIER_SIGMAS = 6.0  # one test, one video channel


def _draw_test_off(rng, groups):
    """A test whose nuisance the fitting model does not assume (see :data:`NUISANCES`)."""
    g = "sideswipe" if rng.random() < 0.6 else "non_sideswipe"
    mass = rng.uniform(1150.0, 2600.0)
    k = rng.normal(1.45, 0.12)
    mean_g, sd_g = groups[g]["gamma"]
    return {
        "group": g,
        "mass": mass, "yaw_inertia": k**2 * mass,
        "v0": 17.9 + rng.normal(0.0, 0.15),
        "d": rng.uniform(1.9, 2.6), "phi": math.radians(rng.uniform(20.0, 40.0)),
        "gamma": rng.normal(mean_g, 1.5 * sd_g),
        # Flat, not the priors' Betas; non-sideswipe tests below mu = mu0, as 6 of the paper's 16 are.
        "e": rng.uniform(0.0, 0.4) if g == "sideswipe" else rng.uniform(0.0, 0.3),
        "mu_frac": rng.uniform(0.6, 0.97) if g == "sideswipe" else rng.uniform(0.975, 1.0),
    }


def _scale_noise(noise, scale):
    """Off-model: each channel's standard-normal noise times its database's true/stated sigma factor."""
    noise[:3] *= scale["video"]
    noise[3] *= scale["gyro"]
    noise[4:6] *= scale["impulse"]
    noise[6] *= scale["phi"]
    noise[7:] *= scale["accel"]


def _observe(row, ch, phi, noise, noise_sd, have):
    """Fill ``row``'s measured columns from the true channels ``ch``, standard noise ``noise`` (9 draws) and
    the instruments ``have``; ``phi`` is the true impact-centre angle."""
    row["vx_post"] = ch["video_vx"] + noise_sd["video_vx"] * noise[0]
    row["vy_post"] = ch["video_vy"] + noise_sd["video_vy"] * noise[1]
    row["omega_post"] = ch["video_omega"] + noise_sd["video_omega"] * noise[2]
    row.update(sigma_vx=noise_sd["video_vx"], sigma_vy=noise_sd["video_vy"], sigma_omega=noise_sd["video_omega"])
    if "yaw_rate_sensor" in have:
        row.update(gyro_omega=ch["gyro_omega"] + noise_sd["gyro_omega"] * noise[3],
                   sigma_gyro_omega=noise_sd["gyro_omega"])
    if "load_cells" in have:
        s = noise_sd["impulse"] * math.hypot(ch["impulse_x"], ch["impulse_y"])
        row.update(impulse_x=ch["impulse_x"] + s * noise[4], impulse_y=ch["impulse_y"] + s * noise[5],
                   sigma_impulse=s)
    if "measured_phi" in have:
        row.update(phi=phi + noise_sd["phi_measured"] * noise[6], sigma_phi=noise_sd["phi_measured"])
    else:
        row["phi"] = phi + NOMINAL_PHI_SD * noise[6]
    if "accelerometer" in have:
        row.update(accel_x=ACCEL_LOCATION[0], accel_y=ACCEL_LOCATION[1], sigma_accel_dv=noise_sd["accel_dv"],
                   accel_dvx=ch["accel_dvx"] + noise_sd["accel_dv"] * noise[7],
                   accel_dvy=ch["accel_dvy"] + noise_sd["accel_dv"] * noise[8])


def generate(n=40, *, effects=(), effect_params=(), level="full", seed=0, priors=None, nuisance="model", pairs=0):
    """A records DataFrame (schema 1.1, SI, validated) and the truth.

    ``nuisance``: ``"model"`` or ``"off"`` (:data:`NUISANCES`). ``pairs``:
    vehicle-to-vehicle tests after the ``n`` barrier tests (:func:`_pair_rows`;
    a random stream of their own, so the barrier tests are those of ``pairs=0``).

    ``effects``/``effect_params``: the hidden truth (effect objects of
    :mod:`bayes_sideswipe.effects` and one parameter dict each). Returns
    ``(records, truth)``; ``truth`` holds the per-test parameters, the
    effects' names and parameters, and ``phi_prior_sd`` (how well ``phi`` is
    known when it is not measured).
    """
    import jax.numpy as jnp
    import pandas as pd

    from . import instruments as I
    from .priors import group_density_params, load_priors
    from .records import validate_records

    if level not in LEVELS:
        raise InputError(f"instrumentation level {level!r}: expected one of {sorted(LEVELS)}")
    if nuisance not in NUISANCES:
        raise InputError(f"nuisance {nuisance!r}: expected one of {list(NUISANCES)}")
    off = nuisance == "off"
    if n < 0 or pairs < 0 or n + pairs < 1:
        raise InputError(f"n (barrier tests) and pairs (vehicle-to-vehicle tests) must be >= 0, not both 0; "
                         f"got {n} and {pairs}")
    priors = priors or load_priors(version=1)
    groups = {g: group_density_params(priors, f"barrier_{g}") for g in ("sideswipe", "non_sideswipe")}
    rng = np.random.default_rng([seed, 5])
    have = LEVELS[level]
    noise_sd = {**NOISE, **LEVEL_NOISE.get(level, {})}
    # Which tests carry a partial instrument: a stream of its own, so a level sees the same tests and
    # noise draws as "full" with the same seed (the same physical database, other instruments).
    carries = np.random.default_rng([seed, 6])
    # Off-model: each channel's true noise is its stated sigma times a factor the fit is not told.
    scale = {k: (rng.uniform(*OFF_SIGMA_RANGE) if off else 1.0) for k in ("video", "gyro", "impulse", "phi", "accel")}
    outlier = int(rng.integers(n)) if off and n else -1
    rows, truth_rows = [], []
    while len(rows) < n:
        t = (_draw_test_off if off else _draw_test)(rng, groups)
        test = {"mass": t["mass"], "inertia": t["yaw_inertia"], "has_inertia": True, "v0": t["v0"], "vy0": 0.0,
                "omega0": 0.0, "d": t["d"], "gamma": t["gamma"],
                "accel_x": ACCEL_LOCATION[0], "accel_y": ACCEL_LOCATION[1]}
        test = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in test.items()}
        ch = I.predict(test, t["e"], t["mu_frac"], t["phi"], 0.0, effects, effect_params)
        ch = {k: float(v) for k, v in ch.items()}
        base = I.predict(test, t["e"], t["mu_frac"], t["phi"], 0.0)
        # Stay inside rigid-body PIM's admissible region (compressive impulse, energy lost, vehicle moving on).
        p_n = -(float(base["impulse_x"]) * math.cos(t["gamma"]) + float(base["impulse_y"]) * math.sin(t["gamma"]))
        if not (p_n > 0 and ch["video_vx"] > 1.0 and all(map(math.isfinite, ch.values()))):
            continue
        i = len(rows) + 1
        row = {"test_id": f"SYN{seed:03d}-{i:03d}", "configuration": "barrier", "vehicle_type": "synthetic",
               "barrier_type": "synthetic", "group": t["group"], "source": f"bayes_sideswipe.synthetic seed {seed}",
               "mass": t["mass"], "yaw_inertia": t["yaw_inertia"], "v0": t["v0"], "d": t["d"], "gamma": t["gamma"]}
        noise = rng.normal(size=9)
        if off:
            row["d"] = t["d"] + OFF_D_SD * rng.normal()
            _scale_noise(noise, scale)
            if len(rows) == outlier:
                noise[int(rng.integers(3))] += OFF_OUTLIER_SIGMAS
        share = PARTIAL.get(level, {})
        present = {k: k in have and (k not in share or carries.random() < share[k]) for k in share}
        _observe(row, ch, t["phi"], noise, noise_sd, [k for k in have if present.get(k, True)])
        rows.append(row)
        truth_rows.append({"test_id": row["test_id"], **{k: t[k] for k in ("group", "e", "mu_frac", "phi", "d")},
                           "outlier": len(rows) - 1 == outlier})
    if pairs:
        more, more_truth = _pair_rows(pairs, effects, effect_params, level, seed, off, groups, noise_sd, scale)
        rows, truth_rows = rows + more, truth_rows + more_truth
    records = validate_records(pd.DataFrame(rows), source=f"synthetic database (seed {seed}, level {level})")
    truth = {
        "tests": pd.DataFrame(truth_rows),
        "effects": {x.name: {k: float(v) for k, v in p.items()} for x, p in zip(effects, effect_params)},
        "level": level,
        "phi_prior_sd": 0.0 if "measured_phi" in have else NOMINAL_PHI_SD,
        "nuisance": nuisance,
        "sigma_scale": scale,
    }
    return records, truth


PAIR_V0 = 15.6  # m/s: each vehicle of the IIHS vehicle-to-vehicle tests (Appendix 2 Part 2, 50.9-58.7 ft/s)


def _pair_rows(n, effects, effect_params, level, seed, off, groups, noise_sd, scale):
    """``n`` vehicle-to-vehicle tests as record rows (two each) and truth rows (one per vehicle).

    As the IIHS tests: collinear head-on (vehicle b heading 180 deg), each
    vehicle's left front corner engaged; vehicles, d, phi as the barrier tests'
    (:func:`_draw_test` or, off model, :func:`_draw_test_off`), the test's
    group, e, mu/mu0 and Γ those of vehicle a's draw. No load cells.
    """
    import jax.numpy as jnp

    from . import instruments as I
    from .errors import InputError

    rng = np.random.default_rng([seed, 7])
    have = [k for k in LEVELS[level] if k != "load_cells"]
    draw = _draw_test_off if off else _draw_test
    rows, truth_rows = [], []
    while len(rows) < 2 * n:
        ta, tb = draw(rng, groups), draw(rng, groups)
        tests = []
        for t, heading in ((ta, 0.0), (tb, math.pi)):
            test = {"mass": t["mass"], "inertia": t["yaw_inertia"], "has_inertia": True,
                    "v0": PAIR_V0 + rng.normal(0.0, 0.15), "vy0": 0.0, "omega0": 0.0, "d": t["d"],
                    "gamma": ta["gamma"], "heading": heading,
                    "accel_x": ACCEL_LOCATION[0], "accel_y": ACCEL_LOCATION[1]}
            tests.append({k: jnp.asarray(v, dtype=jnp.float64) for k, v in test.items()})
        try:
            chs = I.predict_pair(*tests, ta["e"], ta["mu_frac"], ta["phi"], tb["phi"], 0.0, 0.0, effects, effect_params)
            I.predict_pair(*tests, ta["e"], ta["mu_frac"], ta["phi"], tb["phi"], 0.0, 0.0)  # rigid-body PIM admits it
        except InputError:
            continue
        chs = [{k: float(v) for k, v in ch.items()} for ch in chs]
        if not all(math.isfinite(v) for ch in chs for v in ch.values()):
            continue
        test_id = f"SYN{seed:03d}-P{len(rows) // 2 + 1:02d}"
        for label, t, test, ch in zip("ab", (ta, tb), tests, chs):
            row = {"test_id": test_id, "vehicle_label": label, "configuration": "vehicle", "vehicle_type": "synthetic",
                   "group": ta["group"], "source": f"bayes_sideswipe.synthetic seed {seed}", "mass": t["mass"],
                   "yaw_inertia": t["yaw_inertia"], "v0": float(test["v0"]), "heading": float(test["heading"]),
                   "d": t["d"], "gamma": ta["gamma"]}
            noise = rng.normal(size=9)
            if off:
                row["d"] = t["d"] + OFF_D_SD * rng.normal()
                _scale_noise(noise, scale)
            _observe(row, ch, t["phi"], noise, noise_sd, have)
            rows.append(row)
            truth_rows.append({"test_id": f"{test_id}/{label}", "group": ta["group"], "e": ta["e"],
                               "mu_frac": ta["mu_frac"], "phi": t["phi"], "d": t["d"], "outlier": False})
    return rows, truth_rows


def write_csv(records, path):
    """Write records as a test-record CSV (SI, only the columns in use), atomically; returns the path."""
    from ._io import write_text_atomic

    used = [c for c in records.columns if records[c].notna().any()]
    out = records[used].copy()
    if "heading" in out:  # exactly: 180 deg rounded to 10 digits (3.141592654) is outside the schema's range
        out["heading"] = [repr(float(v)) if v == v else "" for v in out["heading"]]
    return write_text_atomic(path, out.to_csv(index=False, float_format="%.10g"))


def parse_effect_assignments(specs):
    """``["tire_impulse:tau=1.0", "marker_offset:dx=0.3,dy=0.2", "my.py:bias=0.1"]`` -> (effects, params)."""
    from .effects import load_effects

    effects, params = [], []
    for spec in specs:
        name, _, assign = spec.rpartition(":") if "=" in spec else (spec, "", "")
        (effect,) = load_effects([name])
        values = {}
        for item in filter(None, assign.split(",")):
            key, _, val = item.partition("=")
            known = [p.name for p in effect.params]
            if key not in known:
                raise InputError(f"effect {effect.name!r}: unknown parameter {key!r}; expected one of {known}")
            try:
                values[key] = float(val)
            except ValueError:
                raise InputError(f"effect {effect.name!r}: parameter {key!r} = {val!r} is not a number") from None
        missing = [p.name for p in effect.params if p.name not in values]
        if missing:
            raise InputError(f"effect {effect.name!r}: give a value for {missing} (e.g. {effect.name}:{missing[0]}=...)")
        effects.append(effect)
        params.append(values)
    return tuple(effects), tuple(params)


def add_cli_arguments(p):
    p.add_argument("--out", required=True, help="CSV file to write (test-record schema 1.1)")
    p.add_argument("--n", type=int, default=40, help="number of barrier tests (default 40)")
    p.add_argument("--pairs", type=int, default=0,
                   help="number of vehicle-to-vehicle tests (head-on, two rows each; default 0)")
    p.add_argument("--level", choices=sorted(LEVELS), default="full", help="instrumentation (default full)")
    p.add_argument("--hidden", action="append", default=[],
                   help="hidden effect with its true size, e.g. tire_impulse:tau=1.0 (repeatable; default none)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--nuisance", choices=NUISANCES, default="model",
                   help="model: the fitting model's own nuisance; off: deliberately away from it (issue 11)")
    p.set_defaults(func=run_cli)
    return p


def run_cli(args):
    effects, params = parse_effect_assignments(args.hidden)
    records, truth = generate(args.n, effects=effects, effect_params=params, level=args.level, seed=args.seed,
                             nuisance=args.nuisance, pairs=args.pairs)
    write_csv(records, args.out)
    hidden = ", ".join(f"{k} {v}" for k, v in truth["effects"].items()) or "none"
    tests = f"{args.n} barrier" + (f" and {args.pairs} vehicle-to-vehicle" if args.pairs else "")
    print(f"{args.out}: {tests} synthetic tests, instrumentation {args.level}, hidden effect: {hidden}"
          + (f"; check with --phi-prior-sd {math.degrees(truth['phi_prior_sd']):g}" if truth["phi_prior_sd"] else ""))
    return 0
