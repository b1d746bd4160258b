"""Is the posterior trustworthy? Diagnostics gate, evidence checks, prior sensitivity.

* :func:`diagnostics`: R-hat, bulk and tail ESS, divergences, E-BFMI, with a
  pass/fail gate (thresholds after Vehtari et al. 2021 and Betancourt 2017).
* :func:`prior_predictive_conflict`: where each evidence item falls in its
  prior predictive distribution; a tail value means prior and data disagree.
* :func:`posterior_predictive_check`: each item beside its posterior
  predictive interval, with a two-sided p-value; an item the fitted model
  cannot reproduce means the evidence is inconsistent with the model.
* :func:`power_scaling`: how the speed intervals move when the prior or the
  likelihood is raised to a power alpha (importance reweighting of the
  posterior draws; Kallioinen et al. 2023).
"""

from dataclasses import dataclass, field

import numpy as np

RHAT_MAX = 1.01
ESS_MIN = 400  # bulk and tail, whole run (100 per chain for 4 chains)
EBFMI_MIN = 0.3
CONFLICT_P = 0.01  # two-sided tail probability below which evidence is flagged


@dataclass(frozen=True)
class Diagnostics:
    rhat: dict
    ess_bulk: dict
    ess_tail: dict
    divergences: int
    ebfmi: tuple  # per chain
    failures: tuple = field(default=())

    @property
    def passed(self):
        return not self.failures


def diagnostics(dt, var_names):
    """Compute the convergence diagnostics of ``var_names`` and the gate's verdict."""
    # arviz's statistics package alone (what arviz re-exports as az.rhat, az.ess, az.bfmi): importing arviz
    # itself also imports its plotting package, 0.5 s of a reconstruction's wall time (issue 12).
    import arviz_stats as az

    post = dt["posterior"].to_dataset()[list(var_names)]
    rhat = {v: float(az.rhat(post[v])) for v in var_names}
    ess_bulk = {v: float(az.ess(post[v], method="bulk")) for v in var_names}
    ess_tail = {v: float(az.ess(post[v], method="tail")) for v in var_names}
    stats = dt["sample_stats"].to_dataset()
    divergences = int(np.asarray(stats["diverging"]).sum())
    ebfmi = tuple(float(x) for x in np.atleast_1d(np.asarray(az.bfmi(dt)["energy"])))  # per chain
    failures = []
    for v in var_names:
        if not rhat[v] <= RHAT_MAX:
            failures.append(f"R-hat of {v} is {rhat[v]:.3f} (> {RHAT_MAX})")
        if not ess_bulk[v] >= ESS_MIN:
            failures.append(f"bulk ESS of {v} is {ess_bulk[v]:.0f} (< {ESS_MIN})")
        if not ess_tail[v] >= ESS_MIN:
            failures.append(f"tail ESS of {v} is {ess_tail[v]:.0f} (< {ESS_MIN})")
    if divergences:
        failures.append(f"{divergences} divergent transitions")
    if any(not b >= EBFMI_MIN for b in ebfmi):
        failures.append(f"E-BFMI {min(ebfmi):.2f} (< {EBFMI_MIN}) in at least one chain")
    return Diagnostics(rhat, ess_bulk, ess_tail, divergences, ebfmi, tuple(failures))


def _two_sided(draws, observed):
    below = np.mean(draws <= observed)
    above = np.mean(draws >= observed)
    return float(min(1.0, 2 * min(below, above)))


@dataclass(frozen=True)
class EvidenceCheck:
    label: str
    observed: float
    interval: tuple  # central 90 % predictive interval
    p_value: float  # two-sided tail probability of the observation

    @property
    def conflict(self):
        return self.p_value < CONFLICT_P


def prior_predictive_conflict(labels, observed, prior_predictive):
    """``prior_predictive``: draws of shape (n_draws, n_items)."""
    return tuple(
        EvidenceCheck(label, float(obs), tuple(np.quantile(draws, [0.05, 0.95])), _two_sided(draws, obs))
        for label, obs, draws in zip(labels, observed, np.asarray(prior_predictive).T)
    )


def posterior_predictive_check(labels, observed, posterior_predictive):
    """Same as the prior check, with posterior predictive draws (n_draws, n_items)."""
    return prior_predictive_conflict(labels, observed, posterior_predictive)


def weighted_quantiles(x, w, qs):
    order = np.argsort(x)
    x, w = x[order], w[order]
    cdf = (np.cumsum(w) - 0.5 * w) / np.sum(w)
    return np.interp(qs, cdf, x)


MIN_WEIGHT_ESS = 0.1  # fraction of draws; below it a reweighted interval is not trusted


@dataclass(frozen=True)
class Sensitivity:
    quantity: str
    component: str  # "prior" or "likelihood"
    alpha: float
    median: float
    interval90: tuple
    ess_fraction: float  # effective sample size of the weights / number of draws


def power_scaling(draws, log_prior, log_lik, *, name, alphas=(0.8, 1.25)):
    """Reweight posterior draws by ``p^(alpha - 1)`` of the prior or the likelihood.

    ``draws``, ``log_prior`` and ``log_lik`` are flat arrays over all posterior
    draws. A large shift means the interval depends on that component's
    strength; a small weight ESS (below ``MIN_WEIGHT_ESS``) means the
    reweighted estimate is itself unreliable, and the summary says so. The
    alphas 0.8 and 1.25 follow the power-scaling literature's moderate
    perturbations (Kallioinen et al. 2023).
    """
    out = [Sensitivity(name, "base", 1.0, float(np.median(draws)),
                       tuple(np.quantile(draws, [0.05, 0.95])), 1.0)]
    for component, logp in (("prior", log_prior), ("likelihood", log_lik)):
        for alpha in alphas:
            logw = (alpha - 1.0) * np.asarray(logp)
            w = np.exp(logw - logw.max())
            ess = float(w.sum() ** 2 / np.sum(w**2)) / len(w)
            q = weighted_quantiles(np.asarray(draws), w, [0.5, 0.05, 0.95])
            out.append(Sensitivity(name, component, alpha, float(q[0]), (float(q[1]), float(q[2])), ess))
    return tuple(out)
