"""Posterior pre-impact speeds: a numpyro model with the JAX PIM as likelihood.

Unknowns: every vehicle speed the case marks unknown, and the collision
parameters ``e``, ``mu/mu0`` and ``Γ_test``. Their prior is a mixture over the
case's prior groups (one group, or sideswipe and non-sideswipe when the case
leaves the question open), each a product of truncated marginals fitted to the
IIHS tests (:mod:`bayes_sideswipe.priors`). The evidence items are
independent Normal measurements of PIM outputs (angles compared on the circle).

Γ_test is measured in the striking vehicle's own frame, toward its engaged
side; the case frame uses ``Γ = heading_1 + sign(phi_1) * Γ_test``.

Also here: the paper's least-squares point estimate for the same case
("Example Reconstruction", Eq. 7), so both can be printed side by side.
"""

import contextlib
import functools
import math
import re
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp
from jax.scipy.stats import norm as jnorm
from scipy import stats
from scipy.special import betaln

from . import _jaxcache, pim, trajectory
from .priors import MU_NS_LOW, mu_ns_b_from_mean  # noqa: F401  (mu_ns_b_from_mean re-exported)

SIDESWIPE_GROUPS = ("barrier_sideswipe", "vehicle_sideswipe")
PRIOR_SIDESWIPE_WEIGHT = 0.5
"""Prior probability of the sideswipe group in an open (``*_any``) case: neutral,
so that the evidence, not the analyst, decides (the paper's Discussion)."""

ANGLE_KINDS = ("departure_angle",)


UNCERTAIN_INPUTS = ("mass", "radius_of_gyration", "heading", "d", "phi")
"""Vehicle inputs a case may give with a standard uncertainty (schema 1.2)."""


@dataclass(frozen=True)
class Component:
    """One prior group, truncated to the case's bounds."""

    name: str
    weight: float
    e: tuple  # Beta (a, b)
    mu_frac: tuple  # Beta (a, b)
    gamma: tuple  # Normal (mean, sd), rad
    log_norm: float  # log of the truncated mass of e and Γ inside the bounds
    log_norm_mu: float  # same for mu/mu0
    mu_ns_b: float = 1.0  # non-sideswipe: u = (1 - mu/mu0) / (1 - MU_NS_LOW) ~ Beta(1, mu_ns_b)
    discrepancy: tuple = ()  # ((evidence kind, absolute sd SI, relative sd), ...): PIM's miss on crash tests

    @property
    def sideswipe(self):
        return self.name in SIDESWIPE_GROUPS


def prior_components(priors, collision):
    """The case's mixture components from a loaded prior file (plain floats)."""
    from .priors import group_density_params

    group = collision.prior_group
    if group.endswith("_any"):
        config = group[: -len("_any")]
        names = [(f"{config}_sideswipe", PRIOR_SIDESWIPE_WEIGHT), (f"{config}_non_sideswipe", 1 - PRIOR_SIDESWIPE_WEIGHT)]
    else:
        names = [(group, 1.0)]
    out = []
    for name, weight in names:
        p = group_density_params(priors, name)
        (elo, ehi), (mlo, mhi), (glo, ghi) = collision.e_bounds, collision.mu_frac_bounds, collision.gamma_bounds
        mass = ((stats.beta.cdf(ehi, *p["e"]) - stats.beta.cdf(elo, *p["e"]))
                * (stats.norm.cdf(ghi, *p["gamma"]) - stats.norm.cdf(glo, *p["gamma"])))
        mass_mu = stats.beta.cdf(mhi, *p["mu_frac"]) - stats.beta.cdf(mlo, *p["mu_frac"])
        a, b = p["mu_frac"]
        disc = discrepancy_of(priors, name) if collision.discrepancy == "priors" else ()
        out.append(Component(name, weight, tuple(p["e"]), tuple(p["mu_frac"]), tuple(p["gamma"]),
                             float(np.log(mass)), float(np.log(mass_mu)), mu_ns_b_from_mean(a / (a + b)), disc))
    return tuple(out)


DISCREPANCY_FILE = "discrepancy-iihs-barrier-v1.yaml"
"""The shipped discrepancy estimate (``bayes-sideswipe validate --write-discrepancy``), used when a prior
file carries none of its own."""


@functools.lru_cache(maxsize=1)
def shipped_discrepancy():
    """The package's discrepancy section (:data:`DISCREPANCY_FILE`), or ``{}`` if it is absent."""
    from importlib import resources

    import yaml

    f = resources.files("bayes_sideswipe").joinpath("data", DISCREPANCY_FILE)
    return yaml.safe_load(f.read_text("utf-8")) if f.is_file() else {}


def discrepancy_section(priors):
    """The discrepancy section in force: the prior file's own, else the shipped estimate."""
    return (priors or {}).get("discrepancy") or shipped_discrepancy()


def discrepancy_of(priors, group):
    """``((kind, absolute, relative), ...)`` for a group (:func:`discrepancy_section`), or ().

    A vehicle group borrows the barrier group of the same kind (sideswipe or
    not): the vehicle-to-vehicle tests print no masses, so no estimate of
    their own can be made (the file's note says so).
    """
    groups = discrepancy_section(priors).get("groups", {})
    entry = groups.get(group) or groups.get(group.replace("vehicle_", "barrier_"))
    if not entry:
        return ()
    return tuple((kind, float(v.get("absolute", 0.0)), float(v.get("relative", 0.0))) for kind, v in entry.items())


def site_name(vehicle):
    """numpyro site of a vehicle's unknown speed, e.g. ``speed_pickup``."""
    return "speed_" + _slug(vehicle.name)


def _slug(name):
    return re.sub(r"\W+", "_", name).strip("_").lower()


def input_site(vehicle, name):
    """Site of a vehicle's uncertain input, e.g. ``radius_of_gyration_fusion``."""
    return _input_site(vehicle.name, name)


def _input_site(vehicle_name, name):
    return f"{name}_{_slug(vehicle_name)}"


def _wrap(angle):
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


def effect_site(effect, param):
    """numpyro site of a sampled effect parameter, e.g. ``effect_tire_impulse_tau``."""
    return re.sub(r"\W+", "_", f"effect_{effect.name}_{param.name}")


def _load_effects(names):
    from .effects import load_effects_once

    return load_effects_once(tuple(names))


def case_effects(case):
    """The case's effects and, per effect, each parameter's setting.

    Returns ``(effects, settings)``; ``settings[i][name]`` is ``("fixed", value)``,
    ``("normal", mean, sd)`` (truncated to the parameter's bounds) or
    ``("prior", None)`` (the effect's own prior).
    """
    specs = case.collision.effects
    effects = _load_effects(tuple(x.effect for x in specs)) if specs else ()
    settings = []
    for effect, spec in zip(effects, specs):
        fixed, normal = dict(spec.fixed), {n: (m, sd) for n, m, sd in spec.normal}
        settings.append({p.name: ("fixed", fixed[p.name]) if p.name in fixed else
                         ("normal", *normal[p.name]) if p.name in normal else ("prior", None) for p in effect.params})
    return effects, settings


def effect_sites(case):
    """Sites of the sampled (not fixed) effect parameters."""
    effects, settings = case_effects(case)
    return [effect_site(x, p) for x, st in zip(effects, settings) for p in x.params if st[p.name][0] != "fixed"]


def effect_prior(param, setting):
    import numpyro.distributions as dist

    if setting[0] == "normal":
        return dist.TruncatedNormal(setting[1], setting[2], low=param.low, high=param.high)
    return param.prior


# --------------------------------------------------------------------------
# The case as a static shape and array data


@dataclass(frozen=True)
class Shape:
    """What a compiled sampler depends on; every number of a case is in :func:`case_data` instead.

    Two cases with equal shapes share one compiled sampler (issue: compile
    once per case shape): configuration, vehicle names (site names), which
    speeds are unknown, which inputs are uncertain, the evidence kinds, the
    prior groups, the effects and how their parameters are set, and the
    sampler settings.
    """

    configuration: str
    vehicles: tuple  # names
    unknown: tuple  # bool per vehicle
    uncertain: tuple  # per vehicle: the UNCERTAIN_INPUTS that are sampled
    evidence: tuple  # (kind, vehicle index) per item
    sideswipe: tuple  # bool per prior component
    effects: tuple  # effect names (built-in or file), in order
    effect_settings: tuple  # per effect: ((param, "fixed" | "normal" | "prior"), ...)
    sampler: tuple  # (chains, warmup, draws, chain_method, target_accept)


def scene_vehicles(shape):
    """Indices of the vehicles with scene evidence: they get a trajectory and a drag-factor latent."""
    from .case import SCENE_KINDS

    return tuple(sorted({v for kind, v in shape.evidence if kind in SCENE_KINDS}))


def drag_site(name):
    """numpyro site of a vehicle's drag factor (post-impact friction), e.g. ``drag_pickup``."""
    return "drag_" + _slug(name)


def scene_data(case):
    """The post-impact numbers of :func:`case_data` (``data["scene"]``): per vehicle and per evidence item."""
    from .surfaces import ROLLING_RESISTANCE, WHEELS

    f = functools.partial(np.asarray, dtype=np.float64)
    per = []
    for v in case.vehicles:
        p = v.post_impact
        geom = (p.front, p.rear, p.track) if p else (1.4, 1.4, 1.6)  # unused: no scene evidence on this vehicle
        xy, load = trajectory.axle_geometry(*geom)
        per.append((np.asarray(xy), np.asarray(load), [w[1] for w in p.wheels] if p else [0.0] * 4,
                    [w[2] for w in p.wheels] if p else [0.0] * 4, p.rolling_resistance if p else ROLLING_RESISTANCE,
                    p.friction if p else (0.7, 0.8)))
    wheel = [[1.0 * ((WHEELS.index(e.wheel) + 1 if e.wheel else 0) == k) for k in range(5)] for e in case.evidence]
    return {
        "wheel_xy": f([x[0] for x in per]), "load": f([x[1] for x in per]), "brake": f([x[2] for x in per]),
        "steer": f([x[3] for x in per]), "rolling": f([x[4] for x in per]), "friction": f([x[5] for x in per]),
        "origin": f(case.impact_point),
        "point": f([e.point or (0.0, 0.0) for e in case.evidence]).reshape(-1, 2),
        "track": f(wheel).reshape(-1, 5),  # one-hot: CG path, then the tracks of trajectory.WHEELS
    }


def scene_paths(shape, data, res, values):
    """``{vehicle index: (trajectory.Vehicle, trajectory.Path)}`` from separation to rest for the scene vehicles.

    The start is PIM's post-impact state (after any motion-stage effect); the
    CG starts where it was at impact, the impact centre lying at ``origin``.
    """
    inp = vehicle_inputs(shape, data, values)
    sc = data["scene"]
    out = {}
    for i in scene_vehicles(shape):
        body = (res.body1, res.body2)[i]
        angle = inp["heading"][i] + inp["phi"][i]
        start = sc["origin"] - inp["d"][i] * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
        lo, hi = sc["friction"][i][0], sc["friction"][i][1]
        mu = values.get(drag_site(shape.vehicles[i]), 0.5 * (lo + hi))  # the prior's mean when not sampled
        m, k = inp["mass"][i], inp["radius_of_gyration"][i]
        veh = trajectory.Vehicle(m, k * k * m, sc["wheel_xy"][i], sc["load"][i], sc["brake"][i], sc["steer"][i],
                                 mu, sc["rolling"][i])
        out[i] = (veh, trajectory.simulate(veh, trajectory.State(start, inp["heading"][i], body.velocity,
                                                                 body.yaw_rate)))
    return out


def _scene_value(kind, veh, path, obs, point, track):
    if kind in ("rest_x", "rest_y"):
        return path.position[-1, 0 if kind == "rest_x" else 1]
    if kind == "rest_heading":
        return obs + _wrap(path.heading[-1] - obs)
    if kind == "travel_distance":
        return path.distance
    tracks = jnp.concatenate([path.position[None], trajectory.wheel_paths(veh, path)])  # (5, n, 2)
    near = trajectory.closest_point(jnp.einsum("k,kni->ni", track, tracks), point)
    return near[0 if kind == "path_x" else 1]


def case_shape(case, components):
    effects, settings = case_effects(case)
    return Shape(
        configuration=case.configuration,
        vehicles=tuple(v.name for v in case.vehicles),
        unknown=tuple(v.speed.known is None for v in case.vehicles),
        uncertain=tuple(tuple(n for n in UNCERTAIN_INPUTS if dict(v.uncertainty).get(n, 0.0) > 0)
                        for v in case.vehicles),
        evidence=tuple((item.kind, item.vehicle) for item in case.evidence),
        sideswipe=tuple(c.sideswipe for c in components),
        effects=tuple(x.effect for x in case.collision.effects),
        effect_settings=tuple(tuple((p.name, st[p.name][0]) for p in x.params) for x, st in zip(effects, settings)),
        sampler=(case.sampler.chains, case.sampler.warmup, case.sampler.draws, case.sampler.chain_method,
                 case.sampler.target_accept),
    )


def case_data(case, components=()):
    """Every number of the case (and of its prior components) as float64 arrays (a pytree)."""
    f = functools.partial(np.asarray, dtype=np.float64)
    vs = case.vehicles
    effects, settings = case_effects(case)
    eff = {}
    for x, st in zip(effects, settings):
        for p in x.params:
            s = st[p.name]
            eff[effect_site(x, p)] = f(s[1] if s[0] == "fixed" else s[1:] if s[0] == "normal" else float(p.prior.mean))
    c = case.collision
    return component_data(components) | {
        "mass": f([v.mass for v in vs]),
        "k": f([np.sqrt(v.inertia / v.mass) for v in vs]),
        "heading": f([v.heading for v in vs]),
        "travel": f([v.travel_angle for v in vs]),
        "d": f([v.d for v in vs]),
        "phi": f([v.phi for v in vs]),
        "sd": {n: f([dict(v.uncertainty).get(n, 0.0) for v in vs]) for n in UNCERTAIN_INPUTS},
        "speed_known": f([v.speed.known if v.speed.known is not None else 0.0 for v in vs]),
        "speed_lo": f([v.speed.prior_low for v in vs]),
        "speed_hi": f([v.speed.prior_high for v in vs]),
        "obs": f([item.value for item in case.evidence]),
        "sigma": f([item.sigma for item in case.evidence]),
        "disc_abs": f([[{k: a for k, a, _ in x.discrepancy}.get(item.kind, 0.0) for item in case.evidence]
                       for x in components or ()]).reshape(-1, len(case.evidence)),
        "disc_rel": f([[{k: r for k, _, r in x.discrepancy}.get(item.kind, 0.0) for item in case.evidence]
                       for x in components or ()]).reshape(-1, len(case.evidence)),
        "e_bounds": f(c.e_bounds),
        "mu_bounds": f(c.mu_frac_bounds),
        "gamma_bounds": f(c.gamma_bounds),
        "gamma_ref": f(_logit_reference([x.gamma for x in components or ()], c.gamma_bounds,
                                        [x.weight for x in components or ()])),
        # The sideswipe Beta by its moments (a Normal of the same mean and sd is close enough for a scale).
        "mu_ref": f(_logit_reference([_beta_mean_sd(*x.mu_frac) for x in components or () if x.sideswipe],
                                     c.mu_frac_bounds)),
        "effects": eff,
        "scene": scene_data(case),
    }


def _beta_mean_sd(a, b):
    return a / (a + b), math.sqrt(a * b / ((a + b) ** 2 * (a + b + 1)))


def _logit_reference(mean_sd, bounds, weights=None):
    """``(c, w)``: the prior's centre and sd in logit units of ``bounds``.

    ``mean_sd``: per prior group, a Normal's (mean, sd), each truncated to
    ``bounds`` as the model has it (a group far outside the bounds thus
    contributes its mass near the edge, not its untruncated mean); groups
    mix with ``weights``. The sampler then moves ``z`` with
    ``x = lo + (hi - lo) sigmoid(c + w z)``: one unit of ``z`` is about one
    prior sd, so an early leapfrog leap cannot throw a chain into the far
    logit tail, where the sigmoid saturates in float64 and the chain sticks
    (seen in validate: Γ at 90°, R-hat 1.55).
    """
    lo, hi = bounds
    if not mean_sd:
        return (0.0, 1.0)
    weights = np.ones(len(mean_sd)) if weights is None else np.asarray(weights, dtype=float)
    weights = weights / weights.sum()
    moments = []
    for m, sd in mean_sd:
        t = stats.truncnorm((lo - m) / sd, (hi - m) / sd, loc=m, scale=sd)
        moments.append((float(t.mean()), float(t.var())))
    mean = sum(w * m for w, (m, _) in zip(weights, moments))
    var = sum(w * (v + (m - mean) ** 2) for w, (m, v) in zip(weights, moments))
    p = float(np.clip((mean - lo) / (hi - lo), 1e-3, 1 - 1e-3))
    w = math.sqrt(var) / ((hi - lo) * p * (1 - p))
    return (math.log(p / (1 - p)), float(np.clip(w, 1e-3, 3.0)))


def _scaled_interval(name, bounds, ref):
    """A latent on ``bounds`` sampled as ``z`` on the prior's scale (see :func:`_logit_reference`), uniform base density."""
    import numpyro
    import numpyro.distributions as dist
    from numpyro.distributions import constraints

    lo, hi = bounds[0], bounds[1]
    z = numpyro.sample(f"{name}_z", dist.ImproperUniform(constraints.real, (), ()))
    u = ref[0] + ref[1] * z
    # log |dx/dz|: the uniform base on [lo, hi] seen from z.
    numpyro.factor(f"{name}_jacobian", jax.nn.log_sigmoid(u) + jax.nn.log_sigmoid(-u) + jnp.log(ref[1]))
    return numpyro.deterministic(name, lo + (hi - lo) * jax.nn.sigmoid(u))


def component_data(components):
    """The prior components' numbers as arrays (see :func:`case_data`)."""
    f = functools.partial(np.asarray, dtype=np.float64)
    comps = components or ()
    ss = [x for x in comps if x.sideswipe]
    ns = [x for x in comps if not x.sideswipe]
    comp_e = f([x.e for x in comps]).reshape(-1, 2)
    ss_mu = f(ss[0].mu_frac if ss else (1.0, 1.0))
    return {
        "comp_logw": f([np.log(x.weight) for x in comps]),
        "comp_e": comp_e,
        "comp_e_log_beta": betaln(comp_e[:, 0], comp_e[:, 1]),  # see distributions.beta_logpdf
        "comp_gamma": f([x.gamma for x in comps]).reshape(-1, 2),
        "comp_log_norm": f([x.log_norm for x in comps]),
        "ss_mu": ss_mu,
        "ss_mu_log_beta": betaln(ss_mu[0], ss_mu[1]),
        "ss_log_norm_mu": f(ss[0].log_norm_mu if ss else 0.0),
        "ns_mu_b": f(ns[0].mu_ns_b if ns else 1.0),
    }


def nominal_inputs(data):
    """The case's values of :data:`UNCERTAIN_INPUTS`, per vehicle, from :func:`case_data`."""
    return {"mass": data["mass"], "radius_of_gyration": data["k"], "heading": data["heading"],
            "d": data["d"], "phi": data["phi"]}


def vehicle_inputs(shape, data, values):
    """Per-vehicle mass, k, heading, d, phi: nominal, or nominal + sd * z for the sampled ones."""
    out = nominal_inputs(data)
    for i, names in enumerate(shape.uncertain):
        for n in names:
            site = _input_site(shape.vehicles[i], n)
            if site in values:
                out[n] = jnp.asarray(out[n]).at[i].set(values[site])
    return out


def _effect_values(shape, data, values):
    effects = _load_effects(shape.effects) if shape.effects else ()
    params = []
    for x, st in zip(effects, shape.effect_settings):
        kinds = dict(st)
        p = {}
        for prm in x.params:
            site = effect_site(x, prm)
            if site in values:
                p[prm.name] = values[site]
            else:
                v = jnp.asarray(data["effects"][site])
                p[prm.name] = v[0] if kinds[prm.name] == "normal" else v  # the mean of a Normal setting
        params.append(p)
    return effects, tuple(params)


def physics(shape, data, speeds, e, mu_frac, gamma_test, values=None):
    """PIM result for a case given as (shape, data), speeds in m/s (pure)."""
    values = values or {}
    inp = vehicle_inputs(shape, data, values)
    bodies = []
    for i in range(len(shape.vehicles)):
        direction = inp["heading"][i] + data["travel"][i]
        k = inp["radius_of_gyration"][i]
        bodies.append(pim.Body(inp["mass"][i], k * k * inp["mass"][i],
                               jnp.stack([speeds[i] * jnp.cos(direction), speeds[i] * jnp.sin(direction)]),
                               0.0, inp["heading"][i], inp["d"][i], inp["phi"][i]))
    other = bodies[1] if len(bodies) == 2 else pim.Barrier()
    # The engaged side is the nominal phi's: an uncertain phi does not flip the Γ frame.
    gamma = inp["heading"][0] + jnp.sign(data["phi"][0]) * gamma_test
    effects, params = _effect_values(shape, data, values)
    return pim.impact(bodies[0], other, pim.Collision(e, gamma, mu_frac=mu_frac), effects=effects,
                      effect_params=params)


def predict(shape, data, speeds, e, mu_frac, gamma_test, values=None, observed=None):
    """Model value of every evidence item (angles aligned to ``observed``) and admissibility."""
    res = physics(shape, data, speeds, e, mu_frac, gamma_test, values)
    bodies = (res.body1, res.body2)
    observed = data["obs"] if observed is None else observed
    paths = scene_paths(shape, data, res, values or {})
    out = []
    for j, (kind, vehicle) in enumerate(shape.evidence):
        b, obs = bodies[vehicle], observed[j]
        if vehicle in paths and kind not in ("speed", "delta_v_long", "delta_v_lat", "delta_v", "departure_angle",
                                             "post_speed", "yaw_rate"):
            out.append(_scene_value(kind, *paths[vehicle], obs, data["scene"]["point"][j],
                                    data["scene"]["track"][j]))
            continue
        value = {
            "speed": lambda: speeds[vehicle],
            "delta_v_long": lambda: b.delta_v_long,
            "delta_v_lat": lambda: b.delta_v_lat,
            "delta_v": lambda: b.delta_v_mag,
            "departure_angle": lambda: obs + _wrap(b.departure_angle - obs),
            "post_speed": lambda: jnp.sqrt(jnp.sum(b.velocity**2)),
            "yaw_rate": lambda: b.yaw_rate,
        }[kind]()
        out.append(jnp.asarray(value, dtype=jnp.float64))
    admissible = (res.normal_impulse > 0) & (res.energy_loss >= 0) & (res.u_n > 0)
    return jnp.stack(out), admissible


_predict_jit = jax.jit(predict, static_argnums=0)
"""The model's :func:`predict`, jitted: numpyro evaluates the model eagerly (finding each chain's start,
tracing it); one compiled call per shape there replaces op-by-op dispatch through PIM and the trajectory
(hundreds of small compiles, 20-40 s per run of a scene case). Inside the compiled sampler it is a nested
call; the draws differ from the unjitted form's in the digits, not in distribution (README, Performance)."""


def total_sigma(data, pred, group=0):
    """Measurement sd and the group's model discrepancy in quadrature: ``sqrt(sigma^2 + a^2 + (r pred)^2)``.

    ``group``: a component index, or an array of them (one per row of ``pred``).

    ``a`` (absolute) and ``r`` (relative) per item come from the prior file's
    discrepancy estimate (:mod:`bayes_sideswipe.discrepancy`): how far rigid-body
    PIM misses real crash tests, beyond the instruments' own error.
    """
    if data["disc_abs"].shape[0] == 0:
        return data["sigma"]
    a, r = data["disc_abs"][group], data["disc_rel"][group]
    return jnp.sqrt(data["sigma"] ** 2 + a**2 + (r * pred) ** 2)


def simulate(case, speeds, e, mu_frac, gamma_test, values=None):
    """PIM outputs for the case with given speeds (m/s, one per vehicle) and parameters (pure).

    ``values``: sampled effect parameters or uncertain inputs by site; the
    case's fixed values, nominal inputs, else the prior means fill the rest.
    """
    return physics(case_shape(case, ()), case_data(case), speeds, e, mu_frac, gamma_test, values)


def predict_evidence(case, speeds, e, mu_frac, gamma_test, observed=None, values=None):
    """Model value of every evidence item, in case order (angles aligned to ``observed``).

    Also returns whether the impact is admissible (compressive, dissipative).
    """
    return predict(case_shape(case, ()), case_data(case), speeds, e, mu_frac, gamma_test, values, observed)


def speeds_from(case, values):
    """All vehicle speeds, filling unknowns from ``values`` (a dict by site name)."""
    return [values[site_name(v)] if v.speed.known is None else jnp.asarray(v.speed.known) for v in case.vehicles]


def observed_values(case):
    return jnp.array([item.value for item in case.evidence])


def component_log_densities(components, e, mu_frac, gamma):
    """:func:`_component_log_prior` for a tuple of :class:`Component` (plain use, outside the model)."""
    return _component_log_prior(tuple(c.sideswipe for c in components), component_data(components), e, mu_frac, gamma)


def _component_log_prior(sideswipe, data, e, mu_frac, gamma):
    """``log w_g + log p_g(e, Γ) + log p(mu/mu0)`` per component (the last axis).

    ``mu/mu0`` has the sideswipe group's density in every component: its own
    prior there, a pseudo-prior where the group uses the non-sideswipe latent
    (see :func:`model`).
    """
    from .distributions import beta_logpdf

    log_mu = ((beta_logpdf(mu_frac, *data["ss_mu"], data["ss_mu_log_beta"]) - data["ss_log_norm_mu"])
              if any(sideswipe) else 0.0)
    return jnp.stack([
        data["comp_logw"][g] - data["comp_log_norm"][g] + beta_logpdf(e, *data["comp_e"][g], data["comp_e_log_beta"][g])
        + jnorm.logpdf(gamma, *data["comp_gamma"][g]) + log_mu
        for g in range(len(sideswipe))
    ], axis=-1)


def model(shape, data):
    """numpyro model of a case given as (:class:`Shape`, :func:`case_data`); the prior mixture marginalised.

    All numbers enter through ``data`` (traced, ``jit_model_args``), so every
    case of one shape shares one compiled sampler.

    Non-sideswipe groups use their own latent ``mu_ns`` in [0.97, 1] (the
    paper's 97 % rule; ``u = (1 - mu_ns) / 0.03 ~ Beta(1, b)``), the
    sideswipe group ``mu_frac``. Each latent keeps its prior under the other
    group as a pseudo-prior (Carlin & Chib 1995), which keeps the marginal
    density smooth: no mode glued to ``mu/mu0 = 1`` for NUTS to hop to.
    Uncertain vehicle inputs are ``nominal + sd z`` with ``z ~ Normal(0, 1)``
    (non-centred). Deterministic sites: ``p_sideswipe`` (the responsibility
    of the sideswipe group), ``log_lik`` (per group and item), ``pred``.
    """
    import numpyro
    import numpyro.distributions as dist

    from .distributions import Beta

    values = {}
    speeds = []
    for i, name in enumerate(shape.vehicles):
        if shape.unknown[i]:
            site = "speed_" + _slug(name)
            values[site] = numpyro.sample(site, dist.Uniform(data["speed_lo"][i], data["speed_hi"][i]))
            speeds.append(values[site])
        else:
            speeds.append(data["speed_known"][i])
    e = numpyro.sample("e", dist.Uniform(*data["e_bounds"]))
    gamma = _scaled_interval("gamma", data["gamma_bounds"], data["gamma_ref"])
    mu_frac = _scaled_interval("mu_frac", data["mu_bounds"], data["mu_ref"]) if any(shape.sideswipe) else 1.0
    if not all(shape.sideswipe):
        u = numpyro.sample("mu_ns_u", Beta(1.0, data["ns_mu_b"]))
        mu_ns = numpyro.deterministic("mu_ns", 1.0 - (1.0 - MU_NS_LOW) * u)
    nominal = nominal_inputs(data)
    for i, names in enumerate(shape.uncertain):
        for n in names:
            site = _input_site(shape.vehicles[i], n)
            z = numpyro.sample(f"{site}_z", dist.Normal(0.0, 1.0))
            values[site] = numpyro.deterministic(site, nominal[n][i] + data["sd"][n][i] * z)
    effects = _load_effects(shape.effects) if shape.effects else ()
    for x, st in zip(effects, shape.effect_settings):
        kinds = dict(st)
        for p in x.params:
            site = effect_site(x, p)
            if kinds[p.name] == "normal":
                mean_sd = data["effects"][site]
                values[site] = numpyro.sample(site, effect_prior(p, ("normal", mean_sd[0], mean_sd[1])))
            elif kinds[p.name] == "prior":
                values[site] = numpyro.sample(site, p.prior)
    for i in scene_vehicles(shape):  # post-impact drag factor, uniform over its surface's range
        site = drag_site(shape.vehicles[i])
        values[site] = numpyro.sample(site, dist.Uniform(*data["scene"]["friction"][i]))
    obs = data["obs"]
    log_prior = _component_log_prior(shape.sideswipe, data, e, mu_frac, gamma)
    preds, log_liks = [], []
    for g, ss in enumerate(shape.sideswipe):
        pred, admissible = _predict_jit(shape, data, speeds, e, mu_frac if ss else mu_ns, gamma, values, obs)
        preds.append(pred)
        # Outside PIM's admissible set there is no physical solution: zero density.
        log_liks.append(jnp.where(admissible, dist.Normal(pred, total_sigma(data, pred, g)).log_prob(obs), -jnp.inf))
    log_lik = jnp.stack(log_liks)  # (group, item)
    joint = log_prior + log_lik.sum(-1)
    # The uniforms' constant density cancels in every ratio we report.
    numpyro.factor("joint", logsumexp(joint))
    is_ss = jnp.array(shape.sideswipe)
    numpyro.deterministic("p_sideswipe", jnp.exp(logsumexp(jnp.where(is_ss, joint, -jnp.inf)) - logsumexp(joint)))
    numpyro.deterministic("group_log_weight", joint - logsumexp(joint))
    # log p(θ) and the group-marginal log L(θ): their sum is the log posterior,
    # so power-scaling either one is a reweighting of the draws.
    numpyro.deterministic("log_prior", logsumexp(log_prior))
    numpyro.deterministic("log_lik_marginal", logsumexp(joint) - logsumexp(log_prior))
    numpyro.deterministic("log_lik", log_lik)
    numpyro.deterministic("pred", jnp.stack(preds))


def _samples_mu_frac(components):
    return any(comp.sideswipe for comp in components)


def input_sites(case):
    """Sites of the sampled vehicle inputs (their values, not the latent z)."""
    return [input_site(v, n) for v in case.vehicles for n in UNCERTAIN_INPUTS if dict(v.uncertainty).get(n, 0.0) > 0]


def unknown_sites(case, components=None):
    sites = [site_name(v) for v in case.vehicles if v.speed.known is None] + ["e", "gamma"]
    sites += ["mu_frac"] if components is None or _samples_mu_frac(components) else []
    sites += ["mu_ns"] if components is not None and not all(c.sideswipe for c in components) else []
    return sites + effect_sites(case) + input_sites(case) + drag_sites(case)


def drag_sites(case):
    """Sites of the drag factors (vehicles with scene evidence)."""
    from .case import SCENE_KINDS

    scene = sorted({item.vehicle for item in case.evidence if item.kind in SCENE_KINDS})
    return [drag_site(case.vehicles[i].name) for i in scene]


def enable_compilation_cache():
    """Persist XLA compilations in the user cache folder (never in the repo).

    numpyro recompiles on every ``mcmc.run``; with the cache a warm run skips
    almost all of that (../shared/STACK.md: 18 s of 19 s was compiling).
    """
    import os
    from pathlib import Path

    import platformdirs

    # BAYES_SIDESWIPE_CACHE_DIR overrides the folder (benchmarks use an empty one for cold runs).
    folder = Path(os.environ.get("BAYES_SIDESWIPE_CACHE_DIR") or platformdirs.user_cache_path("bayes-sideswipe") / "jax")
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # Whole entries renamed into place, no lock, no eviction scan (_jaxcache): JAX's own cache either
    # lets a process read a partial entry another is still writing (seen with `sweep --workers 2` beside
    # the test suite: the reader aborts) or, with a size limit, lists the whole folder before each write.
    _jaxcache.install(folder)
    return folder


INIT_RADIUS = 2.0
"""Chains start at independent uniform draws in (-r, r) of the unconstrained space."""

_SAMPLERS = {}
"""One NUTS sampler per case :class:`Shape` in this process (compiled on its first run)."""


def build_mcmc(case, components, *, progress=True):
    """The NUTS sampler for the case's shape: shared by every case of that shape in this process.

    ``jit_model_args`` makes :func:`case_data` a traced argument, so a case
    that differs only in its numbers (vehicles, evidence, priors, seed)
    reruns the compiled sampler. A dense mass matrix, because ``mu/mu0`` and
    ``Γ`` trade off along a ridge.
    """
    import numpyro
    from numpyro.infer import MCMC, NUTS, init_to_uniform

    numpyro.enable_x64()
    folder = enable_compilation_cache()
    shape = case_shape(case, components)
    mcmc = _SAMPLERS.get(shape)
    if mcmc is None:
        chains, warmup, draws, chain_method, target_accept = shape.sampler
        # Chains start at independent uniform draws in the unconstrained space
        # (numpyro's default), so that R-hat can see a chain stuck elsewhere.
        kernel = NUTS(functools.partial(model, shape), target_accept_prob=target_accept, dense_mass=True,
                      init_strategy=init_to_uniform(radius=INIT_RADIUS),
                      # A trajectory is a long scan: reverse mode through it costs ~15 forward passes, forward
                      # mode one per latent (a handful), so forward mode is faster when the case has one.
                      forward_mode_differentiation=bool(scene_vehicles(shape)))
        # numpyro's loop without a progress bar, always: with vectorized chains the bar's loop is another
        # compiled loop (other draws for the same seed) whose host callbacks keep it out of the persistent
        # cache, so every process compiled it again (17-25 s for the pickup case, issue 12); numpyro also
        # drops the bar by itself where CI or PYTEST_XDIST_WORKER is set, so the numbers depended on the
        # environment. run_mcmc prints a line instead of the bar.
        mcmc = MCMC(kernel, num_warmup=warmup, num_samples=draws, num_chains=chains,
                    chain_method=chain_method, progress_bar=False, jit_model_args=True)
        mcmc.compiled = False
        mcmc.shape, mcmc.cache_folder = shape, folder  # run_compiled_loop keeps its loop under these
        _SAMPLERS[shape] = mcmc
    mcmc.show_progress = progress
    return mcmc


def _kept(thinning):
    """A progress line's note on a thinned run."""
    return f", one in {thinning} kept" if thinning > 1 else ""


@contextlib.contextmanager
def _progress_lines(mcmc, show_progress, lines, what=None):
    """Around a run: "compiling ..." on a sampler's first run, and with ``lines`` a line before and one after.

    ``lines`` is for runs without numpyro's bar (build_mcmc's samplers); the
    sampler is marked compiled afterwards. ``what``: the first line's text
    (default: chains, warm-up and draws, and how many a thinned run keeps).
    """
    import sys
    import time

    def say(text):
        print(text, file=sys.stderr, flush=True)

    if show_progress and not getattr(mcmc, "compiled", True):
        say("compiling the sampler for this case shape (once per shape and process; "
            "the persistent cache shortens later runs) ...")
    lines = lines and show_progress
    if lines:
        say(what or f"sampling {mcmc.num_chains} chains x ({mcmc.num_warmup} warm-up + {mcmc.num_samples} draws"
                    f"{_kept(mcmc.thinning)}) ...")
    t0 = time.perf_counter()
    yield
    if lines:
        say(f"sampled in {time.perf_counter() - t0:.1f} s")
    mcmc.compiled = True


def run_mcmc(mcmc, *args, show_progress=True, phase="run", **kwargs):
    """``mcmc.run(*args, **kwargs)`` (``phase="warmup"``: ``mcmc.warmup``), with numpyro's progress bar shown or hidden.

    The bar is hidden by sending stderr (where tqdm writes) to /dev/null, so
    the progress-bar code path, and hence the draws, stay the same either way.
    A sampler without a bar (build_mcmc's) gets a line before and after instead.
    """
    import os

    with _progress_lines(mcmc, show_progress, lines=not mcmc.progress_bar), open(os.devnull, "w") as sink, \
            (contextlib.nullcontext() if show_progress else contextlib.redirect_stderr(sink)):
        getattr(mcmc, phase)(*args, **kwargs)


def run_nuts(case, components, *, progress=True, mcmc=None):
    """Sample the posterior with NUTS; returns the numpyro ``MCMC`` object.

    The sampler comes from :func:`build_mcmc` (one per case shape); its draws
    are read before the next run of the same shape overwrites them.
    """
    mcmc = mcmc or build_mcmc(case, components, progress=progress)
    data = case_data(case, components)
    init = None
    if scene_vehicles(case_shape(case, components)):
        init, cov = laplace_start(mcmc, data, case.sampler.seed)
        # numpyro reads the kernel's initial inverse mass matrix at each run's init (not compiled in), so
        # setting it per case keeps one compiled sampler per shape; the block is all sites (dense_mass=True).
        mcmc.sampler._inverse_mass_matrix = {tuple(sorted(init)): cov}
    key, show = jax.random.PRNGKey(case.sampler.seed), getattr(mcmc, "show_progress", progress)
    if mcmc.chain_method == "vectorized" and mcmc.num_chains > 1:
        run_compiled_loop(mcmc, key, data, init, show_progress=show)
    else:
        run_mcmc(mcmc, key, data, init_params=init, show_progress=show, extra_fields=SAMPLE_FIELDS[1:])
    return mcmc


SAMPLE_FIELDS = ("z", "diverging", "energy", "num_steps")
"""What a reconstruction keeps of each NUTS state (numpyro's field names)."""


def run_compiled_loop(mcmc, rng_key, data, init_params=None, *, show_progress=True):
    """``mcmc.run(rng_key, data, init_params=...)`` for vectorized chains: a compiled chain start, then one compiled
    loop, each compiled once per sampler and saved across processes.

    numpyro's ``MCMC.run`` starts the chains eagerly, op by op (about 3 s of
    a warm first case in a process: hundreds of small programs looked up in
    the cache), and rebuilds its loop's jitted body at every run. Here the
    start is numpyro's own kernel init (the same uniform draws, step size and
    mass matrix) traced into one program, :func:`_start_program`, and one
    loop applies numpyro's vectorized NUTS kernel ``num_warmup`` times and
    then collects ``num_samples`` states, :func:`_loop_program`; both are
    saved by ``_jaxcache.exported``, so every process and every case of a
    shape run the same two programs and a case's numbers do not depend on
    what ran before it. The start agrees with numpyro's eager one to rounding
    and, from numpyro's start, the loop draws ``MCMC.run``'s chains bit for
    bit (tests/test_reconstruct.py). The results are stored where
    ``MCMC.run`` stores them (private attributes: numpyro has no setter), so
    ``get_samples`` and arviz's ``from_numpyro`` read them as usual.
    """
    with _progress_lines(mcmc, show_progress, lines=True):
        init_params = jax.tree.map(lambda x: jax.lax.convert_element_type(x, jnp.result_type(x)), init_params)
        args = (jax.random.split(rng_key, mcmc.num_chains), data, init_params,  # keys as MCMC.run's
                mcmc.sampler._inverse_mass_matrix)  # a Laplace-started case's, else None
        state = _checked_start(mcmc, args, range(mcmc.num_chains))
        if getattr(mcmc, "compiled_loop", None) is None:
            mcmc.compiled_loop = _loop_program(mcmc, args, state)
        states, last = mcmc.compiled_loop(state, data)
        mcmc._args, mcmc._kwargs = (data,), {}
        mcmc._states = {f: jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), v)  # (chain, draw, ...) as MCMC.run
                        for f, v in zip(SAMPLE_FIELDS, states)}
        mcmc._states_flat, mcmc._last_state = None, last


def _chain_start(mcmc, keys, data, init_params, inverse_mass_matrix):
    """numpyro's kernel init (``MCMC.run``'s; over the chains for a key per chain, else one chain's) on a copy of
    the kernel, which keeps the init's functions (the transition, the constraining map) as ``mcmc.started_kernel``."""
    import copy

    kernel = copy.copy(mcmc.sampler)  # init sets attributes: the shared kernel stays as built
    kernel._inverse_mass_matrix = inverse_mass_matrix  # an argument of the program, not a constant in it
    state = kernel.init(keys, mcmc.num_warmup, init_params, model_args=(data,), model_kwargs={})
    mcmc.started_kernel = kernel
    return state


START_COMPILER_OPTIONS = {"xla_backend_optimization_level": 0}
"""XLA options of the chains' start program: it runs once per case, so LLVM's optimisation passes cost more
than they save (the pickup case's start compiled in 5.7 s instead of 10.9 s and ran in 2 ms instead of 1 ms,
measured beside a sweep). Its gradients and energies round differently from the optimised program's (1e-14
relative; the positions are the same), so the chains are the same in distribution, not in bits;
tests/test_reconstruct.py holds the start to numpyro's eager one at 1e-9."""


def _start_program(mcmc, args):
    """:func:`_chain_start` compiled: one program per sampler and argument structure, saved as the loop is."""
    programs = mcmc.__dict__.setdefault("start_programs", {})
    key = jax.tree.structure(args)
    if key not in programs:
        fn = functools.partial(_chain_start, mcmc)
        programs[key] = (_exported(mcmc, "nuts-start", lambda: fn, args, compiler_options=START_COMPILER_OPTIONS)
                         or jax.jit(fn, compiler_options=START_COMPILER_OPTIONS))
    return programs[key]


def _checked_start(mcmc, args, chains):
    """The states :func:`_start_program` gives for ``args`` (the chains numbered ``chains``), refused where one
    has no finite log density: numpyro's eager start raises there; traced, it returns its last try."""
    state = _start_program(mcmc, args)(*args)
    bad = ~np.isfinite(np.atleast_1d(np.asarray(state.potential_energy)))
    if bad.any():
        raise RuntimeError(f"no valid start for chain(s) {[list(chains)[i] for i in np.flatnonzero(bad)]}: the log "
                           "density is not finite at any of numpyro's tries; check the case's priors and evidence")
    return state


def _started_kernel(mcmc, start_args):
    """The kernel of the start's trace (its transition and constraining map), traced abstractly
    (``jax.eval_shape``) where the start was loaded from a saved program."""
    if getattr(mcmc, "started_kernel", None) is None:
        jax.eval_shape(functools.partial(_chain_start, mcmc), *start_args)
    return mcmc.started_kernel


def _exported(mcmc, name, make, args, *, compiler_options=None):
    """:func:`_shape_exported` for a build_mcmc sampler (its shape and cache folder)."""
    return _shape_exported(name, make, args, getattr(mcmc, "shape", None), getattr(mcmc, "cache_folder", None),
                           compiler_options=compiler_options)


def _shape_exported(name, make, args, shape, folder, *, key=None, compiler_options=None):
    """``_jaxcache.exported`` keyed by a case shape (or ``key``, which holds it); None where there is no shape
    or a user's effect file is traced into it (not part of the package, so not in the saved program's key):
    then the caller jits in every process."""
    from .effects import BUILTIN

    if shape is None or not all(effect in BUILTIN for effect in shape.effects):
        return None
    return _jaxcache.exported(name, make, args, shape if key is None else key, folder,
                              compiler_options=compiler_options)


def run_sequential_loop(mcmc, rng_key, data, init_params=None, *, warmup=False, extra_fields=(), show_progress=True,
                        compiled_start=False):
    """``mcmc.run(rng_key, data, init_params=...)`` for chains run one after another, with one compiled loop per sampler.

    ``warmup=True``: ``mcmc.warmup(..., collect_warmup=True)`` instead (a
    pilot run, as ``check``'s confirming fits take). numpyro's loop without a
    bar takes its body as a fresh jit wrapper, a static argument, at every
    call, so each chain traced, lowered and loaded the loop again (12 times in
    a ``check`` of the IIHS tests), and its trip count is static, so a pilot
    warm-up compiled a second loop beside the run's (issue 12). Here the trip
    count, the first collected transition and the thinning are arguments of
    one jitted loop kept on the sampler (its buffer as long as the longer of
    the two collections), so every chain and both phases share one
    compilation. Chain by chain as numpyro's sequential ``MCMC.run``: the same
    keys, kernel init, transitions, collection and thinning, so the draws are
    its loop's bit for bit (tests/test_check_sampler.py); results are stored
    where ``MCMC.run`` stores them (see :func:`run_compiled_loop`).

    ``compiled_start=True`` (``check``): each chain starts from numpyro's
    kernel init traced into one program per sampler (:func:`_start_program`),
    not eagerly: an eager start traced the model and its gradient inside
    numpyro's search loop at every chain (12 starts, about half of a warm
    ``check`` of the IIHS tests). The start agrees with the eager one to
    rounding, so the chains are other draws of the same posterior. The
    hierarchical fit keeps the eager start: its shipped priors pin its bits.
    """
    from numpyro.util import is_prng_key

    if mcmc.post_warmup_state is not None:
        raise ValueError("run_sequential_loop warms up at every run: set post_warmup_state to None first")
    kernel, thin = mcmc.sampler, mcmc.thinning
    lower, upper = (0, mcmc.num_warmup) if warmup else (mcmc.num_warmup, mcmc.num_warmup + mcmc.num_samples)
    size, start = (upper - lower) // thin, lower + (upper - lower) % thin  # as numpyro's fori_collect
    fields = tuple(dict.fromkeys((mcmc._sample_field, *mcmc._default_fields, *extra_fields)))
    mcmc._args, mcmc._kwargs = (data,), {}  # where numpyro keeps them (a sampler without jit_model_args closes over them)
    loop = _sequential_loop(mcmc, fields, max(mcmc.num_warmup, mcmc.num_samples) // thin, data)
    chains = mcmc.num_chains
    keys = jax.random.split(rng_key, chains) if chains > 1 and is_prng_key(rng_key) else rng_key
    runs = []
    what = f"pilot warm-up: {chains} chains x {mcmc.num_warmup}{_kept(thin)} ..." if warmup else None  # else the default
    with _progress_lines(mcmc, show_progress, lines=True, what=what):
        for c in range(chains):
            pick = (lambda x: x[c]) if chains > 1 else (lambda x: x)
            chain_init = None if init_params is None else jax.tree.map(pick, init_params)
            if compiled_start:
                state = _compiled_chain_start(mcmc, pick(keys), data, chain_init, chain=c)
            else:
                state = kernel.init(pick(keys), mcmc.num_warmup, chain_init, model_args=(data,), model_kwargs={})
            collected, last = loop(state, data, upper, start, thin)
            runs.append((jax.tree.map(lambda x: x[:size], collected), last))
    if chains > 1:  # as numpyro's _laxmap
        states, last = jax.tree.map(lambda *xs: jnp.stack(xs), *runs)
    else:
        states, last = jax.tree.map(lambda x: x[jnp.newaxis], runs[0][0]), runs[0][1]
    mcmc._states, mcmc._states_flat, mcmc._last_state = dict(zip(fields, states)), None, last
    if warmup:
        mcmc.post_warmup_state = last


def _compiled_chain_start(mcmc, key, data, init_params, chain=0):
    """One chain's start by :func:`_checked_start`; the sampler's own kernel, never initialised eagerly, takes
    the traced init's transition and constraining map for numpyro's loop functions (read when the loop is traced)."""
    args = (key, data, init_params, mcmc.sampler._inverse_mass_matrix)
    state = _checked_start(mcmc, args, [chain])
    kernel = mcmc.sampler
    if kernel._sample_fn is None:
        started = _started_kernel(mcmc, args)
        kernel._sample_fn, kernel._postprocess_fn = started._sample_fn, started._postprocess_fn
    return state


def _sequential_loop(mcmc, fields, buffer, data):
    """:func:`run_sequential_loop`'s jitted loop for these collected ``fields`` (one per sampler, fields and, for a
    sampler without ``jit_model_args``, data: numpyro's transition then closes over them).

    numpyro's ``fori_collect`` body: a transition, then the state's fields
    (the latent values constrained) written at ``(i - start) // thinning``
    once that is 0 or more.
    """
    from numpyro.infer.mcmc import _collect_and_postprocess
    from numpyro.util import cond, identity

    loops = mcmc.__dict__.setdefault("sequential_loops", {})
    if mcmc._jit_model_args:
        data = None  # one loop for all data
    key = (fields, id(data))
    if key not in loops or loops[key][1] is not data:  # the data kept with the loop: an id is not reused meanwhile
        sample_fn, postprocess_fn = mcmc._get_cached_fns()  # numpyro's (for this data unless jit_model_args)
        transform = _collect_and_postprocess(postprocess_fn, fields, ())

        def loop(state, traced_data, upper, start, thinning):
            # jit_model_args: numpyro's state carries the data as (data,), {}; else the transition closes over them
            val = (state, (traced_data,), {}) if mcmc._jit_model_args else (state,)

            def empty(x):  # numpyro's fori_collect map_fn
                nx = jnp.asarray(x)
                return jnp.zeros((buffer, *nx.shape), dtype=nx.dtype) * nx[None, ...]

            collection = jax.tree.map(empty, transform(val))

            def body(i, carry):
                val, collection = carry
                val = sample_fn(val)
                idx = (i - start) // thinning
                collection = jax.tree.map(lambda a, v: cond(idx >= 0, a, lambda x: x.at[idx].set(v), a, identity),
                                          collection, transform(val))
                return val, collection

            val, collection = jax.lax.fori_loop(0, upper, body, (val, collection))
            return collection, val[0]

        loops[key] = jax.jit(loop), data
    return loops[key][0]


def _loop_program(mcmc, start_args, state):
    """The sampler's compiled loop (:func:`_warmup_and_draws`), saved as its start is.

    Tracing it needs an initialised kernel's transition and constraining map:
    those of the start's trace, or of an abstract trace of the start
    (``jax.eval_shape``) where the start was loaded from a file.
    """
    def make():
        kernel = _started_kernel(mcmc, start_args)
        return functools.partial(_warmup_and_draws, kernel._sample_fn, kernel.postprocess_fn, mcmc.num_warmup,
                                 mcmc.num_samples)

    args = (state, start_args[1])
    return _exported(mcmc, "nuts-loop", make, args) or jax.jit(make())


def _warmup_and_draws(step, postprocess_fn, num_warmup, num_samples, state, data):
    """``num_warmup`` NUTS transitions, then ``num_samples`` more collected as SAMPLE_FIELDS (draw, chain, ...).

    One loop over all transitions, as numpyro's ``fori_collect``: the kernel
    is traced once (a warm-up loop and a draw loop traced it twice, 4 s more).
    """
    args, kwargs = (data,), {}
    constrain = jax.vmap(postprocess_fn(args, kwargs))

    def collect(s):
        return (constrain(s.z),) + tuple(getattr(s, f) for f in SAMPLE_FIELDS[1:])

    def put(i, s, buffers):
        return jax.tree.map(lambda b, v: b.at[i].set(v), buffers, collect(s))

    def transition(i, carry):
        s, buffers = carry
        s = step(s, args, kwargs)
        j = i - num_warmup
        return s, jax.lax.cond(j >= 0, lambda b: put(j, s, b), lambda b: b, buffers)

    buffers = jax.tree.map(lambda x: jnp.zeros((num_samples,) + x.shape, x.dtype), jax.eval_shape(collect, state))
    last, states = jax.lax.fori_loop(0, num_warmup + num_samples, transition, (state, buffers))
    return states, last


LAPLACE_STARTS = 8
LAPLACE_SPREAD = 2.0
FD_STEP = 1e-4  # unconstrained units: see gradient_differences


def one_blas_thread():
    """Context: numpy's and scipy's BLAS/LAPACK on one thread, so a start's linear algebra gives the same bits
    in a dask worker (one thread, dask's default) as in the CLI. With more threads, an 8-test sweep's
    RMSE moved from 1.5814 to 1.6144 (tests/test_batch.py)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def laplace_start(mcmc, data, seed):
    """Chain starts and an initial (dense) inverse mass matrix from the posterior's Laplace approximation.

    For cases with scene evidence (issue 14): a rest position 0.5 m apart over
    30 m of travel makes the posterior ~100 times narrower in some directions
    of the unconstrained space than in others (condition number ~2e4 for
    ``cases/pickup_crossover_rest.yaml``), so NUTS's early warm-up, with a unit
    mass matrix, ran at the tree-depth limit (1023 leapfrog steps, 10 s per
    iteration). Here: L-BFGS on the potential from :data:`LAPLACE_STARTS`
    uniform starts (as the sampler's own), the inverse Hessian at the best
    mode as the initial mass matrix (warm-up still adapts it), and each chain
    started at an independent draw from the Laplace Gaussian widened
    :data:`LAPLACE_SPREAD` times, so that R-hat still sees a chain that finds
    another mode.
    """
    dim, unravel, value_and_grad, _ = _laplace_functions(mcmc, data)
    with one_blas_thread():
        best = laplace_mode(mcmc, data, seed)
        hess = gradient_differences(value_and_grad, best.x, np.eye(dim), data)
        return _gaussian_starts(best.x, hess, unravel, mcmc.num_chains, seed)


def _gaussian_starts(mode, hess, unravel, chains, seed):
    """``(init, cov)``: ``chains`` starts from the Laplace Gaussian at ``mode`` widened LAPLACE_SPREAD times."""
    w, v = np.linalg.eigh(0.5 * (hess + hess.T))
    # A flat or saddle direction gets the sd of the uniform starts' whole span (2 INIT_RADIUS), not infinity.
    w = np.maximum(w, 1.0 / (2 * INIT_RADIUS) ** 2)
    cov = (v / w) @ v.T
    rng = np.random.default_rng(seed)
    draws = mode + LAPLACE_SPREAD * rng.multivariate_normal(np.zeros(len(w)), cov, size=chains)
    # ravel_pytree flattens a dict in sorted key order, as numpyro orders the sites of a dense block.
    init = jax.vmap(unravel)(jnp.asarray(draws))
    if chains == 1:  # numpyro takes one chain's start without the chain axis
        init = jax.tree.map(lambda x: x[0], init)
    return init, jnp.asarray(cov)


def laplace_start_items(mcmc, data, seed, n, dense=(), pairs=None):
    """:func:`laplace_start` for ``n`` items that interact only through shared sites (``check``'s tests, issue 12).

    A site of shape ``(n,)`` inside a plate is per item; every other site is shared. The
    Hessian is assembled from one Hessian-vector product (:func:`gradient_differences`) per per-item
    site (probing it in all items at once: the items' blocks do not overlap) and
    one per shared scalar, instead of a ``dim``-square forward-over-forward
    Hessian (149 s for a 40-test check, against 3.4 s). One L-BFGS start, not
    :data:`LAPLACE_STARTS`: the chains still start apart (widened draws).
    Returns ``(init, inverse_mass)``, the latter a dict numpyro reads at a
    run's init: for each block of ``dense`` (site tuples, as ``dense_mass``)
    that block of the Laplace covariance, for the other sites its diagonal.
    ``pairs``: (m, 2) items that also interact with each other (see :func:`item_hessian`).
    """
    best = laplace_mode(mcmc, data, seed, starts=1)
    hess, index = item_hessian(mcmc, data, best.x, n, pairs)
    init, cov = _gaussian_starts(best.x, hess, _laplace_functions(mcmc, data)[1], mcmc.num_chains, seed)
    cov = np.asarray(cov)
    inverse_mass = {}
    for block in dense:
        ix = np.concatenate([index[k] for k in block])  # numpyro ravels a dense block in its own site order
        inverse_mass[tuple(block)] = jnp.asarray(cov[np.ix_(ix, ix)])
    rest = tuple(sorted(set(index) - {k for block in dense for k in block}))
    if rest:
        inverse_mass[rest] = jnp.asarray(np.diag(cov)[np.concatenate([index[k] for k in rest])])
    return init, inverse_mass


def item_hessian(mcmc, data, x, n, pairs=None, hvps=None):
    """``(hessian, index)`` of the potential at flat ``x`` for ``n`` items that interact only through shared sites.

    See :func:`laplace_start_items`; ``index``: site -> its positions in ``x`` (numpyro's sorted ravel order).
    ``pairs``: (m, 2) item indices that also interact with each other (``check``'s vehicle-to-vehicle
    tests): their second members are probed apart from the other items, so each probe still touches at
    most one item of every interacting group. ``hvps(x, probes, data)``: the Hessian times each probe;
    by default :func:`gradient_differences` of the compiled gradient the mode search already has.
    """
    dim, unravel, value_and_grad, _ = _laplace_functions(mcmc, data)
    hvps = hvps or functools.partial(gradient_differences, value_and_grad)
    positions = unravel(jnp.arange(dim, dtype=float))  # each site's positions in x, in the site's shape
    index = {k: np.asarray(v).astype(int).ravel() for k, v in positions.items()}
    # per item: inside a plate, one value per item (a shared vector of n values, such as check's 8
    # Bernstein logits in a database of 8 rows, has the shape but not the plate)
    plated = _plated_sites(mcmc.sampler.model, data)
    items = [k for k in sorted(index) if k in plated and np.shape(positions[k]) == (n,)]
    shared = np.setdiff1d(np.arange(dim), np.concatenate([index[k] for k in items]) if items else [])
    pairs = np.zeros((0, 2), int) if pairs is None else np.asarray(pairs, int)
    second = np.zeros(n, bool)
    second[pairs[:, 1]] = True
    partner = np.arange(n)
    partner[pairs[:, 0]], partner[pairs[:, 1]] = pairs[:, 1], pairs[:, 0]
    # Probe groups: every item but the pairs' second members, then (if any) those. Within a group no
    # two items interact; an item outside a group meets it only through its partner.
    groups = [~second] + ([second] if second.any() else [])
    probes = np.zeros((len(items) * len(groups) + len(shared), dim))
    for r, (g, k) in enumerate((g, k) for g in groups for k in items):
        probes[r, index[k][g]] = 1.0
    probes[len(items) * len(groups) + np.arange(len(shared)), shared] = 1.0
    hv = np.asarray(hvps(jnp.asarray(x), jnp.asarray(probes), data))
    hess = np.zeros((dim, dim))
    r = 0
    for g in groups:
        # item i's row of site q against site k of the group's item it meets (i itself, or its partner)
        touched = g | g[partner]
        met = np.where(g, np.arange(n), partner)[touched]
        for k in items:
            for q in items:
                hess[index[q][touched], index[k][met]] = hv[r, index[q][touched]]
            r += 1
    rest = len(items) * len(groups)
    hess[:, shared] = hv[rest:].T  # a shared probe's product is that column exactly
    hess[shared, :] = hv[rest:]
    return hess, index


def gradient_differences(value_and_grad, x, probes, data, h=FD_STEP):
    """The Hessian times each row of ``probes``: central differences of ``value_and_grad``'s gradient along
    it at steps ``h`` and ``h / 2``, Richardson-extrapolated (error of order ``h**4``).

    Why not forward-over-reverse AD (a jitted ``jvp`` of the gradient): that is one more program
    to compile per model shape (5-15 s for a 40-test check, 10-31 s for a rest-position case's
    forward-over-forward Hessian; 165 s of the test suite; issue 12) for a matrix that only sets
    the chains' starts and first mass. At the mode the products agree with AD to 4e-10 (a 40-test
    check) and 6e-11 (``tests/data/barrier_rest.yaml``) of the largest entry; that case's
    curvature changes fast, so a larger step is worse there (1e-6 at ``h = 1e-3``).
    """
    x = np.asarray(x, dtype=float)

    def grad(y):
        return np.asarray(value_and_grad(jnp.asarray(y), data)[1])

    def central(v, step):
        return (grad(x + step * v) - grad(x - step * v)) / (2 * step)

    return np.stack([(4 * central(v, h / 2) - central(v, h)) / 3 for v in np.asarray(probes, dtype=float)])


def laplace_mode(mcmc, data, seed, starts=LAPLACE_STARTS):
    """The best L-BFGS minimum of the potential (unconstrained, flat: ``scipy``'s result) from ``starts``
    uniform starts in (-INIT_RADIUS, INIT_RADIUS), as the sampler's own init_to_uniform."""
    from scipy.optimize import minimize

    dim, _, value_and_grad, _ = _laplace_functions(mcmc, data)
    keys = jax.random.split(jax.random.PRNGKey(seed + 7919), starts)

    def fun(x):
        v, g = value_and_grad(jnp.asarray(x), data)
        return float(v), np.nan_to_num(np.asarray(g, dtype=float))

    x0s = [np.asarray(jax.random.uniform(key, (dim,), minval=-INIT_RADIUS, maxval=INIT_RADIUS)) for key in keys]
    return min((minimize(fun, x0, jac=True, method="L-BFGS-B") for x0 in x0s),
               key=lambda r: r.fun if np.isfinite(r.fun) else np.inf)


def _latent_sites(model, data):
    from numpyro import handlers
    from numpyro.infer import init_to_uniform

    # values as numpyro's sampler init draws them (an ImproperUniform site cannot be sampled)
    trace = handlers.trace(handlers.substitute(handlers.seed(model, 0), substitute_fn=init_to_uniform(radius=INIT_RADIUS))
                           ).get_trace(data)
    return {k: s for k, s in trace.items() if s["type"] == "sample" and not s["is_observed"]}


def _plated_sites(model, data):
    """Names of the latent sites of ``model(data)`` inside a plate (from an abstract trace)."""
    names = set()

    def f(d):
        names.update(k for k, site in _latent_sites(model, d).items() if site["cond_indep_stack"])
        return 0.0

    jax.eval_shape(f, data)
    return names


def site_transforms(model, data):
    """``{site: bijection to its support}`` of the latent sample sites of ``model(data)``: the maps numpyro's
    samplers use between the unconstrained and the constrained space."""
    from numpyro.distributions.transforms import biject_to

    return {k: biject_to(s["fn"].support) for k, s in _latent_sites(model, data).items()}


def _unconstrained_layout(model, data):
    """Shapes of the unconstrained latent sites, from an abstract trace (numpyro's initialize_model compiled its
    init loop for this: 50-130 s on a cold cache)."""
    from numpyro.distributions.transforms import biject_to

    return jax.eval_shape(lambda d: {k: biject_to(s["fn"].support).inv(s["value"])
                                     for k, s in _latent_sites(model, d).items()}, data)


def _laplace_functions(mcmc, data):
    """``(dim, unravel, value_and_grad, potential)`` of the potential in ``(x, data)``, kept on the sampler.

    ``value_and_grad`` is jitted (the mode search's, and :func:`gradient_differences`' Hessian);
    ``potential(x, data)`` is not: the tests build their AD references from it.

    The data are an argument, not constants, so every case of the sampler's shape reuses one
    compilation (an SBC of a rest-position case compiled the optimiser's gradient and Hessian
    afresh for each simulation before).
    """
    fns = getattr(mcmc, "laplace_functions", None)
    if fns is None:
        from jax.flatten_util import ravel_pytree
        from numpyro.infer.util import potential_energy

        model = mcmc.sampler.model
        flat, unravel = ravel_pytree({k: jnp.zeros(v.shape, v.dtype) for k, v in _unconstrained_layout(model, data).items()})

        def potential(x, d):
            return potential_energy(model, (d,), {}, unravel(x))

        fns = (flat.shape[0], unravel, jax.jit(jax.value_and_grad(potential)), potential)
        mcmc.laplace_functions = fns
    return fns


def prior_draws(case, components, n, rng, seed=0):
    """Prior draws of every latent (group mixture, speeds, inputs, effects) and the noise-free evidence.

    Returns ``(draws, pred, admissible, group)``; ``rng`` is a numpy Generator
    (``seed`` keys the effect priors' JAX draws).
    """
    c = case.collision
    which = rng.choice(len(components), size=n, p=[comp.weight for comp in components])

    def truncated(dist_, lo, hi, size):
        u = rng.uniform(dist_.cdf(lo), dist_.cdf(hi), size)
        return dist_.ppf(u)

    draws = {k: np.empty(n) for k in ("e", "mu_frac", "gamma")}
    for g, comp in enumerate(components):
        idx = which == g
        k = int(idx.sum())
        draws["e"][idx] = truncated(stats.beta(*comp.e), *c.e_bounds, k)
        # Non-sideswipe groups use mu/mu0 in [0.97, 1] (model).
        draws["mu_frac"][idx] = (truncated(stats.beta(*comp.mu_frac), *c.mu_frac_bounds, k) if comp.sideswipe else
                                 1.0 - (1.0 - MU_NS_LOW) * rng.beta(1.0, comp.mu_ns_b, k))
        draws["gamma"][idx] = truncated(stats.norm(*comp.gamma), *c.gamma_bounds, k)
    for v in case.vehicles:
        if v.speed.known is None:
            draws[site_name(v)] = rng.uniform(v.speed.prior_low, v.speed.prior_high, n)
    nominal = nominal_inputs(case_data(case, components))
    for i, v in enumerate(case.vehicles):
        for name, sd in v.uncertainty:
            draws[input_site(v, name)] = nominal[name][i] + sd * rng.normal(size=n)
    effects, settings = case_effects(case)
    for i, (x, st) in enumerate(zip(effects, settings)):
        for j, p in enumerate(x.params):
            if st[p.name][0] != "fixed":
                key = jax.random.PRNGKey(seed * 1000 + 10 * i + j)
                draws[effect_site(x, p)] = np.asarray(effect_prior(p, st[p.name]).sample(key, (n,)))
    for i, v in enumerate(case.vehicles):  # post-impact drag factors (scene evidence)
        if drag_site(v.name) in drag_sites(case):
            draws[drag_site(v.name)] = rng.uniform(*v.post_impact.friction, n)
    pred, ok = predict_draws(case_shape(case, ()), case_data(case), {k: np.asarray(v) for k, v in draws.items()})
    return draws, np.asarray(pred), np.asarray(ok), which


def _speeds(shape, data, values):
    return [values["speed_" + _slug(name)] if unknown else data["speed_known"][i]
            for i, (name, unknown) in enumerate(zip(shape.vehicles, shape.unknown))]


@functools.partial(jax.jit, static_argnums=0)
def predict_draws(shape, data, draws):
    """:func:`predict` over a dict of draws (by site), vmapped; one compilation per shape and draw count."""
    def one(values):
        return predict(shape, data, _speeds(shape, data, values), values["e"], values["mu_frac"], values["gamma"],
                       values)

    return jax.vmap(one)(draws)


def to_datatree(mcmc, case, components):
    """arviz DataTree: posterior, sample stats, observed data, posterior predictive, log likelihood.

    The posterior predictive draws the group of each draw from its posterior
    responsibility, then the evidence around that group's prediction; the
    log likelihood is the pointwise one under that drawn group.
    """
    import xarray as xr

    s = case.sampler
    names = evidence_labels(case)
    post = mcmc.get_samples(group_by_chain=True)
    dt = _posterior_tree(mcmc)
    # Per-group internals stay out of the posterior group; what they say is
    # carried by the predictive and log-likelihood groups built below.
    internal = [k for k in ("pred", "log_lik", "group_log_weight") if k in dt["posterior"]]
    dt["posterior"] = dt["posterior"].to_dataset().drop_vars(internal)
    rng = np.random.default_rng(s.seed + 1)
    weights = np.exp(np.asarray(post["group_log_weight"]))  # (chain, draw, group)
    u = rng.uniform(size=weights.shape[:2])
    group = (np.cumsum(weights, axis=-1) < u[..., None]).sum(-1).clip(max=weights.shape[-1] - 1)
    pick = lambda a: np.take_along_axis(np.asarray(a), group[..., None, None], axis=2)[:, :, 0]  # noqa: E731
    pred, log_lik = pick(post["pred"]), pick(post["log_lik"])
    sigma = np.array([item.sigma for item in case.evidence])
    ppc = pred + rng.normal(size=pred.shape) * sigma
    coords = {"chain": np.arange(s.chains), "draw": np.arange(s.draws), "item": names}
    dims = ("chain", "draw", "item")
    dt["posterior_predictive"] = xr.Dataset({"evidence": (dims, ppc)}, coords=coords)
    dt["log_likelihood"] = xr.Dataset({"evidence": (dims, log_lik)}, coords=coords)
    dt["observed_data"] = xr.Dataset({"evidence": (("item",), np.array([i.value for i in case.evidence]))},
                                     coords={"item": names})
    dt["posterior"]["group"] = xr.DataArray(group, dims=("chain", "draw"),
                                            attrs={"names": ",".join(c.name for c in components)})
    return dt


def _posterior_tree(mcmc):
    """The posterior and sample-stats groups as arviz's ``from_numpyro`` builds them, without running the model.

    ``from_numpyro`` traces the model eagerly, op by op, to find its observed
    sites, and infers dims by tracing it again (1-2 s of a first case in a
    process, issue 12); the model has no plates and :func:`to_datatree`
    writes its own observed data, so neither is needed. Same names, dims and
    values as ``from_numpyro`` (tests/test_reconstruct.py).
    """
    import numpyro
    from arviz_base import dict_to_dataset
    from xarray import DataTree

    def dataset(data):
        return dict_to_dataset(data, inference_library=numpyro, dims={})

    stats = {}
    renamed = {"potential_energy": "lp", "adapt_state.step_size": "step_size", "num_steps": "n_steps",
               "accept_prob": "acceptance_rate"}  # arviz_base.io_numpyro's names
    for field, value in jax.device_get(mcmc.get_extra_fields(group_by_chain=True)).items():
        if isinstance(value, dict | tuple):
            continue
        stats[renamed.get(field, field)] = -value if field == "potential_energy" else value.copy()
        if field == "num_steps":
            stats["tree_depth"] = np.log2(value).astype(int) + 1
            stats["reached_max_tree_depth"] = stats["tree_depth"] >= mcmc.sampler._max_tree_depth
    return DataTree.from_dict({"posterior": dataset(jax.device_get(mcmc.get_samples(group_by_chain=True))),
                               "sample_stats": dataset(stats)})


def evidence_labels(case):
    return [f"{item.kind}[{case.vehicles[item.vehicle].name}]" for item in case.evidence]


@dataclass(frozen=True)
class LeastSquares:
    """The paper's point estimate (Eq. 7): minimiser of Q and how unique it is."""

    values: dict  # site -> value at the best minimum (SI)
    q: float  # Q at the best minimum, with w_i = 1 / sigma_i^2
    residuals: tuple  # measured minus model, per evidence item (SI)
    speed_ranges: dict  # site -> (min, max) over all starts reaching Q within tolerance of the best
    n_starts: int
    n_at_minimum: int


def _lsq_q(shape, sites, data, x):
    """Eq. 7's Q at ``x`` (values of ``sites``), ``1e12`` where the impact is inadmissible (pure)."""
    values = dict(zip(sites, x))
    pred, ok = predict(shape, data, _speeds(shape, data, values), values["e"], values["mu_frac"], values["gamma"])
    return jnp.where(ok, jnp.sum(((pred - data["obs"]) / data["sigma"]) ** 2), 1e12)


_LSQ = {}
"""One compiled ``(Q, dQ/dx)`` of :func:`least_squares` per case shape and site list in this process."""


def _lsq_objective(shape, sites, data, x):
    """``(data, x) -> (Q, gradient)``, compiled once per shape (issue 12: the case's numbers are arguments,
    so a further case of the shape, e.g. a validation fold, reuses it) and, for built-in effects, saved as
    an exported program so a later process does not trace it again (``_jaxcache.exported``)."""
    key = (shape, sites)
    if key not in _LSQ:
        folder = enable_compilation_cache()  # also when least squares runs alone, and for a user's effect

        def make():
            return jax.value_and_grad(functools.partial(_lsq_q, shape, sites), argnums=1)

        args = (data, jnp.asarray(x, dtype=jnp.float64))
        program = _shape_exported("least_squares", make, args, shape, folder, key=key)
        # jit around the loaded program too: L-BFGS-B calls it about 40 times per start, and an unjitted
        # exported call dispatches through Python each time (the pickup case's 24 starts: 7.5 s, jitted 2.0 s).
        _LSQ[key] = jax.jit(program or make())
    return _LSQ[key]


def least_squares(case, *, bounds=None, n_starts=24, seed=0):
    """Minimise ``Q = sum_i w_i (u_i - u_i^data)^2`` over the unknowns (paper, Eq. 7).

    Weights are ``1/sigma_i^2`` so quantities in different units are
    comparable (the paper used unit weights in its spreadsheet's units).
    ``bounds`` default to the case's (the paper's Solver constraints:
    0 <= e <= 0.5, 5 % <= mu/mu0 <= 100 %, 70° <= Γ <= 90°). With fewer
    evidence items than unknowns the minimum is not unique; the speed range
    over all multi-start minima that reach the best Q is reported, not hidden.
    """
    from scipy.optimize import minimize

    # Effect parameters and drag factors stay at their fixed values or prior means: the paper's method has none.
    sites = [s for s in unknown_sites(case) if s not in effect_sites(case) + drag_sites(case)]
    c = case.collision
    box = dict(bounds or {"e": c.e_bounds, "mu_frac": c.mu_frac_bounds, "gamma": c.gamma_bounds})
    for v in case.vehicles:
        if v.speed.known is None:
            box[site_name(v)] = (v.speed.prior_low, v.speed.prior_high)
    lo = np.array([box[s][0] for s in sites], dtype=float)
    hi = np.array([box[s][1] for s in sites], dtype=float)
    shape = case_shape(case, ())
    data = jax.tree.map(jnp.asarray, case_data(case))  # on the device once, not at every call
    q_and_grad = _lsq_objective(shape, tuple(sites), data, lo)

    def fun(x):
        v, g = q_and_grad(data, jnp.asarray(x))
        return float(v), np.nan_to_num(np.asarray(g, dtype=float))

    rng = np.random.default_rng(seed)
    margin = 1e-6 * (hi - lo)
    results = []
    # L-BFGS-B's few-dimensional BLAS calls on one thread: on 2 busy cores OpenBLAS's threads made its own
    # code (setulb) most of the fit's time (pickup case 1.6-4.1 s -> 0.5-0.6 s, the same minima).
    with one_blas_thread():
        for _ in range(n_starts):
            x0 = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo))
            results.append(minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo + margin, hi - margin))))
    best = min(results, key=lambda r: r.fun)
    tol = max(1e-6, 1e-3 * best.fun)
    at_min = [r for r in results if r.fun <= best.fun + tol]
    values = dict(zip(sites, (float(v) for v in best.x)))
    pred, _ = _predict_jit(shape, data, _speeds(shape, data, values), values["e"], values["mu_frac"], values["gamma"])
    ranges = {s: (float(min(r.x[i] for r in at_min)), float(max(r.x[i] for r in at_min)))
              for i, s in enumerate(sites) if s.startswith("speed_")}
    return LeastSquares(values, float(best.fun), tuple(float(v) for v in np.asarray(data["obs"] - pred)), ranges,
                        n_starts, len(at_min))
