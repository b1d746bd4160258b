"""One call from a validated case to a criticised posterior: :func:`reconstruct`.

load case → priors → NUTS → diagnostics, evidence checks, prior sensitivity,
least squares → :class:`Reconstruction` (with a JSON-ready ``summary``).
Writing files is :mod:`bayes_sideswipe.report`'s job.
"""

from dataclasses import dataclass

import numpy as np

from . import __version__, criticism, inference, validated
from .units import MS_TO_KMH, MS_TO_MPH, RAD_TO_DEG

CI_PROBS = (0.90, 0.95)


@dataclass
class Reconstruction:
    case: object
    priors: dict
    components: tuple
    datatree: object
    diagnostics: criticism.Diagnostics
    least_squares: inference.LeastSquares
    prior_checks: tuple
    posterior_checks: tuple
    sensitivity: tuple
    prior_draws: dict  # site -> prior draws (for prior-vs-posterior figures)
    summary: dict

    @property
    def trustworthy(self):
        return not self.summary["problems"]


def sample_prior(case, components, n, seed):
    """Draws of the unknowns and of the evidence from the prior predictive.

    Inadmissible draws (no physical PIM solution) are dropped, as the model's
    zero density does.
    """
    rng = np.random.default_rng(seed)
    draws, pred, ok, which = inference.prior_draws(case, components, n, rng, seed)
    data = inference.case_data(case, components)
    # Measurement noise and the drawn group's model discrepancy (inference.total_sigma).
    sigma = np.asarray(inference.total_sigma(data, pred, which))
    evidence = pred + rng.normal(size=pred.shape) * sigma
    keep = np.asarray(ok)
    return {k: v[keep] for k, v in draws.items()}, evidence[keep]


def _interval_summary(x, scale=1.0):
    x = np.asarray(x) * scale
    out = {"median": float(np.median(x))}
    for p in CI_PROBS:
        lo, hi = np.quantile(x, [(1 - p) / 2, (1 + p) / 2])
        out[f"eti{int(p * 100)}"] = [float(lo), float(hi)]
    return out


def reconstruct(case, *, priors=None, progress=True, prior_draws=4000):
    """Posterior of the case's unknown speeds, criticised. See the module docstring."""
    from .priors import load_priors

    c = case.collision
    priors = priors if priors is not None else load_priors(c.priors_file, c.priors_version)
    components = inference.prior_components(priors, c)
    mcmc = inference.run_nuts(case, components, progress=progress)
    dt = inference.to_datatree(mcmc, case, components)
    sites = inference.unknown_sites(case, components)
    diag = criticism.diagnostics(dt, sites)

    labels = inference.evidence_labels(case)
    observed = np.array([item.value for item in case.evidence])
    prior_samples, prior_evidence = sample_prior(case, components, prior_draws, case.sampler.seed + 2)
    prior_checks = criticism.prior_predictive_conflict(labels, observed, prior_evidence)
    ppc = np.asarray(dt["posterior_predictive"]["evidence"]).reshape(-1, len(labels))
    post_checks = criticism.posterior_predictive_check(labels, observed, ppc)

    post = {s: np.asarray(dt["posterior"][s]).ravel() for s in sites + ["p_sideswipe"]}
    # The mu/mu0 a draw actually uses: its own value under a sideswipe group,
    # mu_ns under a non-sideswipe one (the other, a pseudo-prior value, is unused).
    group = np.asarray(dt["posterior"]["group"]).ravel()
    sideswipe = np.array([comp.sideswipe for comp in components])[group]
    post["mu_frac"] = np.where(sideswipe, post.get("mu_frac", 1.0), post.get("mu_ns", 1.0))
    log_prior = np.asarray(dt["posterior"]["log_prior"]).ravel()
    log_lik = np.asarray(dt["posterior"]["log_lik_marginal"]).ravel()
    sensitivity = tuple(s for site in sites if site.startswith("speed_")
                        for s in criticism.power_scaling(post[site], log_prior, log_lik, name=site))

    lsq = inference.least_squares(case, seed=case.sampler.seed)
    summary = _summary(case, priors, components, diag, prior_checks, post_checks, sensitivity, lsq, post, prior_samples)
    summary["variance_shares"] = _variance_shares(post, sites)
    summary["inputs"] = _inputs(case)
    disc = inference.discrepancy_section(priors) if c.discrepancy == "priors" else {}
    summary["discrepancy"] = {"on": any(comp.discrepancy for comp in components),
                              "source": disc.get("source", "none") if disc else "none (collision.discrepancy: none)",
                              "groups": {comp.name: {k: {"absolute": a, "relative": r} for k, a, r in comp.discrepancy}
                                         for comp in components}}
    medians = {name: s["kmh"]["median"] for name, s in summary["speeds"].items()}
    summary["validation"] = validated.status(case, medians, summary["discrepancy"]["on"])
    return Reconstruction(case, priors, components, dt, diag, lsq, prior_checks, post_checks, sensitivity,
                          prior_samples, summary)


def discrepancy_text(channels):
    """One group's discrepancy as text, e.g. ``delta_v_lat 0.399, yaw_rate 0.346 + 2.0 %`` (SI; summary layout)."""
    return ", ".join(f"{k} {c['absolute']:.3g}" + (f" + {100 * c['relative']:.1f} %" if c["relative"] else "")
                     for k, c in channels.items())


def _inputs(case):
    """Every vehicle input with its standard uncertainty (0 = taken as exact) and where it came from."""
    units = {"mass": "kg", "radius_of_gyration": "m", "heading": "rad", "d": "m", "phi": "rad"}
    out = {}
    for v in case.vehicles:
        sd = dict(v.uncertainty)
        nominal = {"mass": v.mass, "radius_of_gyration": float(np.sqrt(v.inertia / v.mass)), "heading": v.heading,
                   "d": v.d, "phi": v.phi}
        out[v.name] = {"values": {n: {"value": float(x), "sd": float(sd.get(n, 0.0)), "unit": units[n]}
                                  for n, x in nominal.items()},
                       "inertia_source": v.inertia_source, "assumptions": v.assumptions}
    return out


def _variance_shares(post, sites):
    """Which uncertain input sets the width of each speed posterior (issue: DOE, part 4)."""
    from .doe import posterior_variance_shares

    out = {}
    for site in (s for s in sites if s.startswith("speed_")):
        others = tuple(s for s in sites if s != site)
        vs = posterior_variance_shares({k: post[k] for k in (site,) + others}, speed=site, parameters=others)
        out[site] = {"shares": vs.shares, "joint": vs.joint, "dominant": vs.dominant}
    return out


def _summary(case, priors, components, diag, prior_checks, post_checks, sensitivity, lsq, post, prior_samples):
    problems = list(diag.failures)
    problems += [f"evidence {ch.label} = {ch.observed:.4g} lies outside what the fitted model reproduces "
                 f"(posterior predictive p = {ch.p_value:.3g})" for ch in post_checks if ch.conflict]
    warnings = [f"prior-data conflict: {ch.label} = {ch.observed:.4g} sits in the tail of its prior predictive "
                f"(p = {ch.p_value:.3g}, 90 % prior predictive {ch.interval[0]:.4g} to {ch.interval[1]:.4g})"
                for ch in prior_checks if ch.conflict]
    speeds = {}
    for v in case.vehicles:
        if v.speed.known is None:
            site = inference.site_name(v)
            lsq_v = lsq.values[site]
            speeds[v.name] = {
                "site": site,
                "kmh": _interval_summary(post[site], MS_TO_KMH),
                "mph": _interval_summary(post[site], MS_TO_MPH),
                "prior_kmh": [v.speed.prior_low * MS_TO_KMH, v.speed.prior_high * MS_TO_KMH],
                "least_squares_kmh": lsq_v * MS_TO_KMH,
                "least_squares_range_kmh": [x * MS_TO_KMH for x in lsq.speed_ranges[site]],
            }
    params = {}
    for name, scale in (("e", 1.0), ("mu_frac", 1.0), ("gamma", RAD_TO_DEG)):
        params[name] = {"posterior": _interval_summary(post[name], scale),
                        "prior": _interval_summary(prior_samples[name], scale),
                        "least_squares": lsq.values[name] * scale,
                        "unit": "deg" if name == "gamma" else ""}
    effects = {site: {"posterior": _interval_summary(post[site]), "prior": _interval_summary(prior_samples[site])}
               for site in inference.effect_sites(case)}
    open_group = len(components) > 1
    sens = [{"vehicle": s.quantity, "component": s.component, "alpha": s.alpha,
             "median_kmh": s.median * MS_TO_KMH, "eti90_kmh": [x * MS_TO_KMH for x in s.interval90],
             "weight_ess_fraction": s.ess_fraction} for s in sensitivity]
    return {
        "package_version": __version__,
        "case": {"name": case.name, "path": case.path, "sha256": case.sha256},
        "priors": {"name": priors.get("name"), "version": priors.get("prior_version"),
                   "groups": [{"name": comp.name, "weight": comp.weight} for comp in components]},
        "sampler": {"chains": case.sampler.chains, "warmup": case.sampler.warmup, "draws": case.sampler.draws,
                    "seed": case.sampler.seed, "chain_method": case.sampler.chain_method,
                    "target_accept": case.sampler.target_accept},
        "speeds": speeds,
        "collision": params,
        "effects": {"selected": [x.name for x in inference.case_effects(case)[0]], "parameters": effects,
                    "fixed": {f"{x.name}.{n}": v for x, spec in zip(inference.case_effects(case)[0], case.collision.effects)
                              for n, v in spec.fixed}},
        "p_sideswipe": float(np.mean(post["p_sideswipe"])) if open_group else None,
        "p_mu_frac_below_0.97": float(np.mean(post["mu_frac"] < 0.97)),
        "evidence": [{"label": pc.label, "observed": pc.observed, "sigma": item.sigma, "sigma_source": item.sigma_source,
                      "posterior_predictive_90": list(pc.interval), "posterior_p": pc.p_value,
                      "prior_predictive_90": list(pr.interval), "prior_p": pr.p_value}
                     for pc, pr, item in zip(post_checks, prior_checks, case.evidence)],
        "least_squares": {"q": lsq.q, "n_starts": lsq.n_starts, "n_at_minimum": lsq.n_at_minimum,
                          "values": lsq.values, "residuals": list(lsq.residuals)},
        "diagnostics": {"passed": diag.passed, "rhat": diag.rhat, "ess_bulk": diag.ess_bulk, "ess_tail": diag.ess_tail,
                        "divergences": diag.divergences, "ebfmi": list(diag.ebfmi),
                        "thresholds": {"rhat_max": criticism.RHAT_MAX, "ess_min": criticism.ESS_MIN,
                                       "ebfmi_min": criticism.EBFMI_MIN}},
        "sensitivity": sens,
        "warnings": warnings,
        "problems": problems,
        "trustworthy": not problems,
    }
