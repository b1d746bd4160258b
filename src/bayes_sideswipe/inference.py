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

import functools
import re
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp
from jax.scipy.stats import beta as jbeta
from jax.scipy.stats import norm as jnorm
from scipy import stats

from . import pim

SIDESWIPE_GROUPS = ("barrier_sideswipe", "vehicle_sideswipe")
PRIOR_SIDESWIPE_WEIGHT = 0.5
"""Prior probability of the sideswipe group in an open (``*_any``) case: neutral,
so that the evidence, not the analyst, decides (the paper's Discussion)."""

ANGLE_KINDS = ("departure_angle",)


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
        out.append(Component(name, weight, tuple(p["e"]), tuple(p["mu_frac"]), tuple(p["gamma"]),
                             float(np.log(mass)), float(np.log(mass_mu))))
    return tuple(out)


def component_log_densities(components, e, mu_frac, gamma):
    """``log w_g + log p_g(e, Γ) + log p(mu/mu0)`` per component, stacked on the last axis.

    ``mu/mu0`` has the sideswipe group's density in every component: its own
    prior there, a pseudo-prior where the group fixes ``mu = mu0`` (see
    :func:`model`).
    """
    ss = [c for c in components if c.sideswipe]
    log_mu = jbeta.logpdf(mu_frac, *ss[0].mu_frac) - ss[0].log_norm_mu if ss else 0.0
    return jnp.stack([
        np.log(c.weight) - c.log_norm + jbeta.logpdf(e, *c.e) + jnorm.logpdf(gamma, *c.gamma) + log_mu
        for c in components
    ], axis=-1)


def site_name(vehicle):
    """numpyro site of a vehicle's unknown speed, e.g. ``speed_pickup``."""
    return "speed_" + re.sub(r"\W+", "_", vehicle.name).strip("_").lower()


def _wrap(angle):
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


def effect_site(effect, param):
    """numpyro site of a sampled effect parameter, e.g. ``effect_tire_impulse_tau``."""
    return re.sub(r"\W+", "_", f"effect_{effect.name}_{param.name}")


@functools.lru_cache(maxsize=32)
def _load_case_effects(specs):
    from .effects import load_effects

    return load_effects([x.effect for x in specs])


def case_effects(case):
    """The case's effects and, per effect, each parameter's setting.

    Returns ``(effects, settings)``; ``settings[i][name]`` is ``("fixed", value)``,
    ``("normal", mean, sd)`` (truncated to the parameter's bounds) or
    ``("prior", None)`` (the effect's own prior).
    """
    specs = case.collision.effects
    effects = _load_case_effects(specs) if specs else ()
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


def _prior_mean(param, setting):
    if setting[0] == "fixed":
        return setting[1]
    if setting[0] == "normal":
        return setting[1]
    return float(param.prior.mean)


def effect_params(case, values=None):
    """Per-effect parameter dicts for PIM: sampled values from ``values`` (by site), else fixed / prior mean."""
    effects, settings = case_effects(case)
    values = values or {}
    out = []
    for x, st in zip(effects, settings):
        out.append({p.name: values[effect_site(x, p)] if effect_site(x, p) in values else
                    jnp.asarray(_prior_mean(p, st[p.name]), dtype=jnp.float64) for p in x.params})
    return effects, tuple(out)


def simulate(case, speeds, e, mu_frac, gamma_test, values=None):
    """PIM outputs for the case with given speeds (m/s, one per vehicle) and parameters (pure).

    ``values``: sampled effect parameters by site (:func:`effect_site`); the
    case's fixed values, else the prior means, fill the rest.
    """
    bodies = []
    for v, speed in zip(case.vehicles, speeds):
        direction = v.heading + v.travel_angle
        bodies.append(pim.Body(v.mass, v.inertia, jnp.stack([speed * jnp.cos(direction), speed * jnp.sin(direction)]),
                               0.0, v.heading, v.d, v.phi))
    other = bodies[1] if len(bodies) == 2 else pim.Barrier()
    v1 = case.vehicles[0]
    gamma = v1.heading + np.sign(v1.phi) * gamma_test
    effects, params = effect_params(case, values)
    return pim.impact(bodies[0], other, pim.Collision(e, gamma, mu_frac=mu_frac), effects=effects, effect_params=params)


def predict_evidence(case, speeds, e, mu_frac, gamma_test, observed=None, values=None):
    """Model value of every evidence item, in case order (angles aligned to ``observed``).

    Also returns whether the impact is admissible (compressive, dissipative).
    ``values``: sampled effect parameters by site (see :func:`simulate`).
    """
    res = simulate(case, speeds, e, mu_frac, gamma_test, values)
    bodies = (res.body1, res.body2)
    observed = observed_values(case) if observed is None else observed
    out = []
    for item, obs in zip(case.evidence, observed):
        b = bodies[item.vehicle]
        value = {
            "speed": lambda: speeds[item.vehicle],
            "delta_v_long": lambda: b.delta_v_long,
            "delta_v_lat": lambda: b.delta_v_lat,
            "delta_v": lambda: b.delta_v_mag,
            "departure_angle": lambda: obs + _wrap(b.departure_angle - obs),
            "post_speed": lambda: jnp.sqrt(jnp.sum(b.velocity**2)),
            "yaw_rate": lambda: b.yaw_rate,
        }[item.kind]()
        out.append(jnp.asarray(value, dtype=jnp.float64))
    admissible = (res.normal_impulse > 0) & (res.energy_loss >= 0) & (res.u_n > 0)
    return jnp.stack(out), admissible


def speeds_from(case, values):
    """All vehicle speeds, filling unknowns from ``values`` (a dict by site name)."""
    return [values[site_name(v)] if v.speed.known is None else jnp.asarray(v.speed.known) for v in case.vehicles]


def observed_values(case):
    return jnp.array([item.value for item in case.evidence])


def model(case, components, observed):
    """numpyro model of a case (the prior mixture marginalised analytically).

    ``observed`` holds the evidence values (a traced argument, so that cases
    differing only in their measurements share one compilation).

    Non-sideswipe groups are taken at their definition, ``mu = mu0`` (sliding
    ends; Appendix 2's 97-100 % are that value within fit precision), so
    ``mu_frac`` is used only by the sideswipe group. Under the other group it
    keeps the sideswipe prior as a pseudo-prior (Carlin & Chib 1995), which
    makes the marginal density smooth: no mode glued to the ``mu/mu0 = 1``
    boundary for NUTS to hop to. Deterministic sites: ``p_sideswipe`` (the
    responsibility of the sideswipe group, whose posterior mean is
    P(sideswipe | evidence)), ``log_lik`` (per group and item) and ``pred``.
    """
    import numpyro
    import numpyro.distributions as dist

    values = {}
    for v in case.vehicles:
        if v.speed.known is None:
            values[site_name(v)] = numpyro.sample(site_name(v), dist.Uniform(v.speed.prior_low, v.speed.prior_high))
    c = case.collision
    e = numpyro.sample("e", dist.Uniform(*c.e_bounds))
    gamma = numpyro.sample("gamma", dist.Uniform(*c.gamma_bounds))
    mu_frac = numpyro.sample("mu_frac", dist.Uniform(*c.mu_frac_bounds)) if _samples_mu_frac(components) else 1.0
    effects, settings = case_effects(case)
    for x, st in zip(effects, settings):
        for p in x.params:
            if st[p.name][0] != "fixed":
                values[effect_site(x, p)] = numpyro.sample(effect_site(x, p), effect_prior(p, st[p.name]))
    speeds = speeds_from(case, values)
    obs = observed
    sigma = np.array([item.sigma for item in case.evidence])
    log_prior = component_log_densities(components, e, mu_frac, gamma)
    preds, log_liks = [], []
    for comp in components:
        pred, admissible = predict_evidence(case, speeds, e, mu_frac if comp.sideswipe else 1.0, gamma, obs, values)
        preds.append(pred)
        # Outside PIM's admissible set there is no physical solution: zero density.
        log_liks.append(jnp.where(admissible, dist.Normal(pred, sigma).log_prob(obs), -jnp.inf))
    log_lik = jnp.stack(log_liks)  # (group, item)
    joint = log_prior + log_lik.sum(-1)
    # The uniforms' constant density cancels in every ratio we report.
    numpyro.factor("joint", logsumexp(joint))
    is_ss = jnp.array([comp.sideswipe for comp in components])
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


def unknown_sites(case, components=None):
    sites = [site_name(v) for v in case.vehicles if v.speed.known is None] + ["e", "gamma"]
    return sites + (["mu_frac"] if components is None or _samples_mu_frac(components) else []) + effect_sites(case)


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
    return folder


def build_mcmc(case, components, *, progress=True):
    """The NUTS sampler for a case, compiled as a function of the evidence values.

    ``jit_model_args`` makes the evidence a traced argument, so one sampler
    reruns on new measurements of the same case without recompiling
    (simulation-based calibration relies on this). A dense mass matrix,
    because ``mu/mu0`` and ``Γ`` trade off along a ridge.
    """
    import functools

    import numpyro
    from numpyro.infer import MCMC, NUTS, init_to_uniform

    numpyro.enable_x64()
    enable_compilation_cache()
    s = case.sampler
    # Chains start at independent uniform draws in the unconstrained space
    # (numpyro's default), so that R-hat can see a chain stuck elsewhere.
    kernel = NUTS(functools.partial(model, case, components), target_accept_prob=s.target_accept, dense_mass=True,
                  init_strategy=init_to_uniform(radius=2.0))
    # numpyro's progress-bar and no-progress-bar loops are compiled
    # differently and give different draws for the same seed; always run the
    # progress-bar loop and only hide the bar, so the display cannot change
    # the numbers.
    mcmc = MCMC(kernel, num_warmup=s.warmup, num_samples=s.draws, num_chains=s.chains,
                chain_method=s.chain_method, progress_bar=True, jit_model_args=True)
    mcmc.show_progress = progress
    return mcmc


def run_mcmc(mcmc, *args, show_progress=True, **kwargs):
    """``mcmc.run(*args, **kwargs)``, with numpyro's progress bar shown or hidden.

    The bar is hidden by sending stderr (where tqdm writes) to /dev/null, so
    the progress-bar code path, and hence the draws, stay the same either way.
    """
    import contextlib
    import os

    with open(os.devnull, "w") as sink, (contextlib.nullcontext() if show_progress
                                         else contextlib.redirect_stderr(sink)):
        mcmc.run(*args, **kwargs)


def run_nuts(case, components, *, progress=True, mcmc=None):
    """Sample the posterior with NUTS; returns the numpyro ``MCMC`` object.

    Pass ``mcmc`` from :func:`build_mcmc` to reuse its compilation for a case
    that differs only in evidence values and seed.
    """
    mcmc = mcmc or build_mcmc(case, components, progress=progress)
    run_mcmc(mcmc, jax.random.PRNGKey(case.sampler.seed), observed_values(case),
             show_progress=getattr(mcmc, "show_progress", progress),
             extra_fields=("diverging", "energy", "num_steps"))
    return mcmc


def to_datatree(mcmc, case, components):
    """arviz DataTree: posterior, sample stats, observed data, posterior predictive, log likelihood.

    The posterior predictive draws the group of each draw from its posterior
    responsibility, then the evidence around that group's prediction; the
    log likelihood is the pointwise one under that drawn group.
    """
    import arviz as az
    import xarray as xr

    s = case.sampler
    names = evidence_labels(case)
    post = mcmc.get_samples(group_by_chain=True)
    dt = az.from_numpyro(mcmc)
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

    # Effect parameters stay at their fixed values or prior means: the paper's method has none.
    sites = [s for s in unknown_sites(case) if s not in effect_sites(case)]
    c = case.collision
    box = dict(bounds or {"e": c.e_bounds, "mu_frac": c.mu_frac_bounds, "gamma": c.gamma_bounds})
    for v in case.vehicles:
        if v.speed.known is None:
            box[site_name(v)] = (v.speed.prior_low, v.speed.prior_high)
    lo = np.array([box[s][0] for s in sites], dtype=float)
    hi = np.array([box[s][1] for s in sites], dtype=float)
    obs = jnp.array([item.value for item in case.evidence])
    sigma = jnp.array([item.sigma for item in case.evidence])

    def q(x):
        values = dict(zip(sites, x))
        pred, ok = predict_evidence(case, speeds_from(case, values), values["e"], values["mu_frac"], values["gamma"])
        return jnp.where(ok, jnp.sum(((pred - obs) / sigma) ** 2), 1e12)

    q_and_grad = jax.jit(jax.value_and_grad(q))

    def fun(x):
        v, g = q_and_grad(jnp.asarray(x))
        return float(v), np.nan_to_num(np.asarray(g, dtype=float))

    rng = np.random.default_rng(seed)
    margin = 1e-6 * (hi - lo)
    results = []
    for _ in range(n_starts):
        x0 = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo))
        r = minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo + margin, hi - margin)))
        results.append(r)
    best = min(results, key=lambda r: r.fun)
    tol = max(1e-6, 1e-3 * best.fun)
    at_min = [r for r in results if r.fun <= best.fun + tol]
    values = dict(zip(sites, (float(v) for v in best.x)))
    pred, _ = predict_evidence(case, speeds_from(case, values), values["e"], values["mu_frac"], values["gamma"])
    ranges = {s: (float(min(r.x[i] for r in at_min)), float(max(r.x[i] for r in at_min)))
              for i, s in enumerate(sites) if s.startswith("speed_")}
    return LeastSquares(values, float(best.fun), tuple(float(v) for v in np.asarray(obs - pred)), ranges,
                        n_starts, len(at_min))
