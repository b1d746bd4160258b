"""Hierarchical (partially pooled) fit of the barrier-test priors with numpyro.

:mod:`bayes_sideswipe.priors` fits each group's Beta priors to the paper's
*point estimates* of ``e`` and ``mu/mu0`` by the method of moments. This
module instead lets each test's parameters be latent, informed by that test's
**measurements** (the post-impact ``V_x, V_y, Omega`` derived from Appendix 2's
printed ΔVx, ΔVy, Ω; see :mod:`bayes_sideswipe.database`) through planar
impact mechanics, and drawn from a population per group. The prior for a new
crash is the population's posterior predictive. See ``docs/hierarchical.md``.

Model (41 vehicle-to-barrier tests of Appendix 2 Part 1)
---------------------------------------------------------
For test ``i`` in group ``g`` (0 = sideswipe, 1 = non-sideswipe),
``mu_frac = mu/mu0``::

    e[i] = clip(m_e[g] + s_e[g] z[i], 0, 1),  z[i] ~ StudentT(4)   (censored; default from v3)
    m_e[g] = shared_e + tau_e * zg_e[g],  shared_e ~ N(0.10, 0.20), tau_e ~ HalfNormal(0.10)
    s_e[g] ~ HalfNormal(0.30)
    mu_frac[i] ~ (1 - w) Beta(m[g] c[g], (1 - m[g]) c[g]) + w Uniform(0, 1)        (sideswipe groups)
    mu_frac[i] = 1 - 0.03 u[i],  u[i] ~ Beta(1, b[g]),  log b[g] ~ N(log 2, 1)       (non-sideswipe; from v4)
    logit m[g] = shared + tau * zg[g]   (group means partially pooled)
    shared ~ N(logit 0.9, 1.5), tau ~ HalfNormal(1), log c[g] ~ N(log 8, 1.5), zg[g] ~ N(0, 1), w ~ Beta(1, 19)
    k[i] ~ TruncatedNormal(1.4 m, 0.12 m, [1.0, 1.9])   (radius of gyration)
    (V_x, V_y, Omega)[i] ~ Normal(PIM(v0, d, phi, Gamma, e, mu_frac, k), sigma)
    sigma = (0.3 m/s, 0.3 m/s, 5 deg/s)  (cases/cf11002.yaml's video sigmas)

(v2, ``e_population="beta"``: e has the same Beta population as mu_frac with
``shared_e ~ N(logit 0.12, 1.5)``.)

Choices, stated:

* ``e`` is **censored**: 13 of the 41 tests have e = 0 in Appendix 2, so the
  population has a point mass at 0 (probability ``P(raw < 0)``) and a smooth
  density above. Non-centred (``z[i]``), so a test at e = 0 does not tie its
  latent to the population scale: the Beta population of v2 made a funnel
  there (R-hat 1.09 for its concentration at 4 x (500 + 1000) draws, where
  the censored one gives at most 1.005; docs/hierarchical.md). Student-t(4) ``z`` is
  the robust population of e (CF11006, e = 0.555, sits in its tail).

* ``d``, ``phi`` and ``Gamma`` are **fixed at the printed values** (the
  paper's fitted phi and its Eq. A2/A5 d and Gamma). With three measurements
  per test, letting phi float as well as e, mu/mu0 and k would leave a
  ridge (phi and k trade off in Omega); the prior on k already carries the
  missing-inertia uncertainty.
* Non-sideswipe ``mu_frac`` is **near, not at, 1** (default from v4,
  ``ns_mu="near_one"``): on the paper's 97 % support [0.97, 1] as
  ``1 - 0.03 u``, ``u ~ Beta(1, b)``, the law
  :func:`bayes_sideswipe.inference.model` samples for a non-sideswipe
  crash. Non-centred: ``u = 1 - (1 - v)^(1/b)`` of a Uniform latent ``v``.
  v2 and v3 (``ns_mu="beta"``) gave the group a Beta on [0, 1] like the
  sideswipe one; its fitted b < 1 put a pole at mu/mu0 = 1, and a test at
  0.974 (CEN1205) traded its mu/mu0 against its radius of gyration across
  that pole: the default update with hand-written tests failed the gate
  (R-hat 1.021, ESS 125; issue 15). The group's ``mu_mean``/``mu_conc``
  are then the mean and Beta concentration this law implies, and the prior
  file's Beta is fitted to its predictive draws by moments.
* Populations are Beta on the natural scale (mean/concentration), not
  logit-normal: many tests sit at e = 0, which a logit scale turns into a
  huge spread (a tried logit-Student-t model gave a sideswipe e predictive
  95 % interval up to 0.87).
* Outliers: the robust population of mu_frac (and of e in v2) is a Beta
  contaminated by a Uniform(0, 1) with weight ``w`` (a heavy-tailed
  population in the sense that matters on [0, 1]); it keeps an outlier in
  without letting it drag the Beta. The predictive for a new test is the
  Beta alone (for the censored e: the Student-t population, tails included).
  ``outlier_rule="3sigma"`` reproduces the paper's rule (drop tests whose
  printed e is more than 3 sd from the mean of all barrier tests: CF11006
  alone), with either population; ``robust=False`` drops the contamination.
* The prior for ``Gamma`` is not part of the model (it is fixed per test): it
  stays the Normal of the group's printed Γ values, as in
  :mod:`bayes_sideswipe.priors`. The vehicle-to-vehicle groups have no
  measured post-impact velocities in Appendix 2 and are copied from the
  method-of-moments fit (:func:`bayes_sideswipe.priors.fit_group_priors`).

Added tests (``priors update``, :mod:`bayes_sideswipe.prior_update`)
--------------------------------------------------------------------
:func:`prepare_tests` adds them: barrier tests with ``d, phi, Gamma`` and
measured ``Vx, Vy, Omega`` join the likelihood above; a test known only by
its fitted ``e, mu_frac`` (every vehicle-to-vehicle test) enters as
``(e, mu_frac)_reported ~ Normal((e_i, mu_i), FITTED_SD)`` about latent
``e_i, mu_i`` drawn from its group's population. With any vehicle test the
two vehicle groups (and the 9 Part 2 tests, by their printed values) join the
model: four groups pooled to one shared mean. Without added tests the model,
its draws and the written file are exactly those of v2.
:func:`influence` gives each test's leave-its-population-factor-out shift of
its group's predictive means (PSIS).

Everything runs in float64; draws are bit-for-bit reproducible for a seed
and sampler settings (``chain_method="sequential"``).
"""

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from ._io import write_text_atomic
from .errors import RecordError
from .priors import MU_NS_LOW, near_one_moments

GROUP_NAMES = ("sideswipe", "non_sideswipe")
VEHICLE_GROUP_NAMES = ("vehicle_sideswipe", "vehicle_non_sideswipe")
FIT_GROUPS = GROUP_NAMES + VEHICLE_GROUP_NAMES  # model group index = position here
PRIOR_GROUPS = {"sideswipe": "barrier_sideswipe", "non_sideswipe": "barrier_non_sideswipe",
                "vehicle_sideswipe": "vehicle_sideswipe", "vehicle_non_sideswipe": "vehicle_non_sideswipe"}
SIGMA = (0.3, 0.3, math.radians(5.0))  # vx (m/s), vy (m/s), omega (rad/s)
FITTED_SD = (0.03, 0.02)  # sd of a reported fitted e and mu_frac about the test's latent value (see docs)
MEASURED_COLUMNS = ("v0", "d", "phi", "gamma", "vx_post", "vy_post", "omega_post")
K_PRIOR = (1.4, 0.12, 1.0, 1.9)  # loc, scale, low, high (m)
HIER_NAME = "iihs-hierarchical"
# Hyperpriors: logit of the shared mean ~ N(loc, sd); tau ~ HalfNormal(sd); log concentration ~ N(loc, sd).
E_HYPER = (math.log(0.12 / 0.88), 1.5, 1.0, math.log(8.0), 1.5)
MU_HYPER = (math.log(0.9 / 0.1), 1.5, 1.0, math.log(8.0), 1.5)
W_PRIOR = (1.0, 19.0)  # contamination weight ~ Beta(1, 19): prior mean 5 %
# Near-one non-sideswipe mu_frac (default from v4): log b ~ N(log 2, 1), b of u ~ Beta(1, b); mean u = 1/(1+b).
NS_LOG_B_PRIOR = (math.log(2.0), 1.0)
NS_MU_MODELS = ("near_one", "beta")
# Censored population for e (default from v3): raw e ~ StudentT(nu, m[g], s[g]) (Normal if not robust), e = clip(raw, 0, 1).
E_CENSORED_HYPER = (0.10, 0.20, 0.10, 0.30)  # shared mean ~ N(loc, sd); tau ~ HalfNormal(sd); scale ~ HalfNormal(sd)
E_CENSORED_NU = 4.0
E_POPULATIONS = ("censored", "beta")
MU_SITES = ("mu_shared", "mu_tau", "mu_mean", "mu_conc")


def population_sites(settings):
    """Population-level sites reported in the diagnostics (they depend on the e and mu_frac populations)."""
    e = ("e_shared", "e_tau", "e_mean") + (("e_conc",) if settings.e_population == "beta" else ("e_scale",))
    robust = (("e_w", "mu_w") if settings.e_population == "beta" else ("mu_w",)) if settings.robust else ()
    return e + MU_SITES + (("mu_ns_b",) if settings.ns_mu == "near_one" else ()) + robust


@dataclass(frozen=True)
class Settings:
    """Sampler and model settings (all go into the provenance)."""

    seed: int = 0
    chains: int = 4
    warmup: int = 500
    draws: int = 1000
    target_accept: float = 0.8
    dense_mass: bool = False
    chain_method: str = "sequential"
    robust: bool = True
    outlier_rule: str = "none"  # "none" or "3sigma"
    n_predictive: int = 20000
    fitted_sd_e: float = FITTED_SD[0]  # used only by tests entering through fitted e, mu_frac
    fitted_sd_mu_frac: float = FITTED_SD[1]
    e_population: str = "censored"  # or "beta" (v2); see :func:`model`
    ns_mu: str = "near_one"  # non-sideswipe mu_frac: "near_one" (from v4) or "beta" (v2, v3); see :func:`model`


# The settings v2 (iihs-hierarchical-v2.yaml) was fitted with; its regeneration test uses them.
V2_SETTINGS = Settings(warmup=1000, draws=2000, target_accept=0.9, e_population="beta", ns_mu="beta")
V3_SETTINGS = Settings(ns_mu="beta")  # and iihs-hierarchical-v3.yaml's


def three_sigma_outliers(df):
    """Test IDs whose printed ``e`` is more than 3 sd (ddof=1) from the mean of all rows (paper's rule)."""
    import numpy as np

    e = np.asarray(df["e"], dtype=float)
    mean, sd = e.mean(), e.std(ddof=1)
    return [str(t) for t, v in zip(df["test_id"], e) if abs(v - mean) > 3 * sd]


def select_tests(df, outlier_rule="none"):
    """Rows used by the fit (all barrier tests, or without the 3σ outliers); returns (rows, excluded)."""
    if outlier_rule not in ("none", "3sigma"):
        raise RecordError(f"outlier_rule must be 'none' or '3sigma', got {outlier_rule!r}")
    excluded = three_sigma_outliers(df) if outlier_rule == "3sigma" else []
    rows = df[~df["test_id"].isin(excluded)].reset_index(drop=True)
    bad = sorted(set(rows["group"]) - set(GROUP_NAMES))
    if bad:
        raise RecordError(f"barrier tests: unknown group(s) {bad}; expected {GROUP_NAMES}")
    return rows, excluded


def _where(source, index, row, column):
    return f"{source}, data row {index + 1} (test_id {row['test_id']!r}), column {column!r}"


def _finite(row, column):
    value = row.get(column)
    return value is not None and isinstance(value, (int, float)) and math.isfinite(value)


def split_added_tests(records, source="<added tests>"):
    """Sort added test records (SI, :func:`bayes_sideswipe.records.read_test_records`) by how they enter.

    * a barrier row with ``d, phi, gamma`` and post-impact ``Vx, Vy, Omega``
      (given, or filled from the reported ΔVx, ΔVy, Ω) enters through its
      measurements, like the Appendix 2 Part 1 tests;
    * otherwise a row with fitted ``e`` and ``mu_frac`` enters through those
      values, each with sd :data:`FITTED_SD` about the test's latent value
      (how every vehicle-to-vehicle row enters: one value per test, vehicles
      a and b must agree);
    * anything else is refused. ``group`` is required (the population).

    Returns ``(measured, fitted)`` DataFrames (``fitted`` has ``fit_group``, the
    index in :data:`FIT_GROUPS`). Every problem is collected; the error names
    the file, the data row and the column.
    """
    import pandas as pd

    problems, measured, fitted, seen = [], [], [], {}
    for index, row in records.reset_index(drop=True).iterrows():
        row = row.to_dict()
        config, group = row.get("configuration"), row.get("group")
        if group not in GROUP_NAMES:
            problems.append(f"{_where(source, index, row, 'group')}: missing; expected 'sideswipe' or "
                            "'non_sideswipe' (the population the test joins)")
            continue
        if config == "barrier":
            if row["test_id"] in seen:
                problems.append(f"{_where(source, index, row, 'test_id')}: barrier test also in data row "
                                f"{seen[row['test_id']] + 1}; expected one row per barrier test")
                continue
            seen[row["test_id"]] = index
            if all(_finite(row, c) for c in MEASURED_COLUMNS):
                measured.append(row)
                continue
            if _finite(row, "e") and _finite(row, "mu_frac"):
                fitted.append({**row, "fit_group": FIT_GROUPS.index(group)})
                continue
            missing = [c for c in MEASURED_COLUMNS if not _finite(row, c)]
            problems.append(f"{_where(source, index, row, missing[0])}: missing {', '.join(missing)}; expected "
                            "d, phi, gamma and post-impact Vx, Vy, Omega (or dvx/dvy_reported, omega) for the "
                            "measurement likelihood, or fitted e and mu_frac")
            continue
        # vehicle-to-vehicle: fitted parameters, one value per test
        missing = [c for c in ("e", "mu_frac") if not _finite(row, c)]
        if missing:
            problems.append(f"{_where(source, index, row, missing[0])}: missing; a vehicle-to-vehicle test "
                            "enters through its fitted e and mu_frac (expected both)")
            continue
        if row["test_id"] in seen:
            first = next((r for r in fitted if r["test_id"] == row["test_id"] and r["configuration"] == "vehicle"),
                         None)
            if first is None:
                problems.append(f"{_where(source, index, row, 'test_id')}: also a barrier test in data row "
                                f"{seen[row['test_id']] + 1}; expected one configuration per test")
                continue
            for column in ("e", "mu_frac", "group"):
                if first[column] != row[column]:
                    problems.append(f"{_where(source, index, row, column)}: {row[column]!r} differs from vehicle "
                                    f"{first['vehicle_label']!r} ({first[column]!r}); a test has one value")
            continue
        seen[row["test_id"]] = index
        fitted.append({**row, "fit_group": FIT_GROUPS.index("vehicle_" + group)})
    if problems:
        raise RecordError(f"{source}: {len(problems)} problem(s) in added tests:\n  - " + "\n  - ".join(problems))
    columns = list(records.columns)
    return (pd.DataFrame(measured, columns=columns).reset_index(drop=True),
            pd.DataFrame(fitted, columns=columns + ["fit_group"]).reset_index(drop=True))


def base_vehicle_tests():
    """The 9 Appendix 2 Part 2 tests, one row per test, as fitted-parameter rows (``fit_group`` set)."""
    from .database import load_vehicle_tests

    rows = load_vehicle_tests().drop_duplicates("test_id", keep="first").reset_index(drop=True)
    rows["fit_group"] = [FIT_GROUPS.index("vehicle_" + g) for g in rows["group"]]
    return rows


def prepare_tests(df=None, added=None, outlier_rule="none"):
    """Tests of a fit: ``(rows, fitted, excluded, n_groups)``.

    ``rows``: the Appendix 2 Part 1 barrier tests (:func:`select_tests`) plus
    added barrier tests with measurements; ``fitted``: added tests known by
    fitted e, mu_frac (None if there are none). If any added test is
    vehicle-to-vehicle, the two vehicle groups join the model (4 groups) and
    the 9 Part 2 tests enter through their printed e and mu/mu0; otherwise the
    model has the two barrier groups (as v2) and the vehicle priors stay the
    method-of-moments ones. The 3σ rule applies to the Part 1 tests only.
    """
    import pandas as pd

    from .database import load_barrier_tests

    if df is None:
        df = load_barrier_tests()
    rows, excluded = select_tests(df, outlier_rule)
    if added is None or not len(added):
        return rows, None, excluded, 2
    measured, fitted = split_added_tests(added, "added tests")
    if len(measured):
        rows = pd.concat([rows, measured[rows.columns]], ignore_index=True)
    n_groups = 4 if (fitted["fit_group"] >= 2).any() else 2
    if n_groups == 4:
        fitted = pd.concat([base_vehicle_tests()[fitted.columns], fitted], ignore_index=True)
    return rows, (fitted if len(fitted) else None), excluded, n_groups


def simulate_barrier_tests(n, seed, *, e=(0.13, 8.0), mu_frac=(0.70, 30.0), group="sideswipe", prefix="SYN"):
    """``n`` synthetic barrier tests as test-record rows (dicts of SI strings), for checks and benchmarks.

    ``e`` and ``mu_frac`` ~ Beta(mean, concentration); k ~ N(1.4, 0.12) m
    clipped to [1.0, 1.9]; geometry (v0, d, phi, Gamma) of a random Appendix 2
    Part 1 test of ``group``; ``Vx, Vy, Omega`` from :func:`post_velocity`
    plus Normal noise of the model's :data:`SIGMA`. NumPy RNG seeded by ``seed``.
    """
    import jax
    import numpy as np
    import numpyro

    from .database import load_barrier_tests

    numpyro.enable_x64()
    rng = np.random.default_rng(seed)
    base = load_barrier_tests()
    base = base[(base["group"] == group) & ~base["outlier"].astype(bool)].reset_index(drop=True)
    geo = base.iloc[rng.integers(0, len(base), n)]
    e_i = rng.beta(e[0] * e[1], (1 - e[0]) * e[1], n)
    mu_i = rng.beta(mu_frac[0] * mu_frac[1], (1 - mu_frac[0]) * mu_frac[1], n)
    k = np.clip(rng.normal(1.4, 0.12, n), 1.0, 1.9)
    cols = [np.asarray(geo[c], dtype=np.float64) for c in ("v0", "d", "phi", "gamma")]
    out = np.asarray(jax.vmap(post_velocity)(*cols, e_i, mu_i, k)) + rng.normal(size=(n, 3)) * np.asarray(SIGMA)
    return [{"test_id": f"{prefix}{seed}-{i:03d}", "vehicle_label": "a", "configuration": "barrier", "group": group,
             **{c: repr(float(v[i])) for c, v in zip(("v0", "d", "phi", "gamma"), cols)},
             "vx_post": repr(float(out[i, 0])), "vy_post": repr(float(out[i, 1])), "omega_post": repr(float(out[i, 2]))}
            for i in range(n)]


def model_data(rows, fitted=None, *, n_groups=2, fitted_sd=FITTED_SD):
    """Plain float64 arrays the model takes.

    ``rows``: barrier tests entering through their measured ``Vx, Vy, Omega``.
    ``fitted``: tests entering through reported fitted ``e, mu_frac`` only
    (column ``fit_group``, the index in :data:`FIT_GROUPS`); None = none.
    """
    import numpy as np

    arr = {c: np.asarray(rows[c], dtype=np.float64) for c in MEASURED_COLUMNS}
    for c, v in arr.items():
        if not np.all(np.isfinite(v)):
            bad = list(rows["test_id"][~np.isfinite(v)])
            raise RecordError(f"barrier tests: column {c!r} missing or non-finite for {bad}")
    data = {
        "v0": arr["v0"], "d": arr["d"], "phi": arr["phi"], "gamma": arr["gamma"],
        "group": np.asarray([GROUP_NAMES.index(g) for g in rows["group"]], dtype=np.int32),
        "obs": np.stack([arr["vx_post"], arr["vy_post"], arr["omega_post"]], axis=-1),
    }
    if n_groups != 2:
        data["n_groups"] = int(n_groups)
    if fitted is not None and len(fitted):
        values = np.stack([np.asarray(fitted["e"], dtype=np.float64),
                           np.asarray(fitted["mu_frac"], dtype=np.float64)], axis=-1)
        if not np.all(np.isfinite(values)):
            raise RecordError(f"fitted-parameter tests: e or mu_frac missing for {list(fitted['test_id'])}")
        data["fit_group"] = np.asarray(fitted["fit_group"], dtype=np.int32)
        data["fit_obs"] = values
        data["fit_sd"] = np.asarray(fitted_sd, dtype=np.float64)
    return data


def post_velocity(v0, d, phi, gamma, e, mu_frac, k):
    """Post-impact ``(V_x, V_y, Omega)`` of a barrier test, unit mass, radius of gyration ``k`` (pure)."""
    import jax.numpy as jnp

    from . import pim

    body = pim.Body(1.0, k**2, jnp.stack([v0, 0.0 * v0]), 0.0, 0.0, d, phi)
    out = pim.impact(body, pim.Barrier(), pim.Collision(e, gamma, mu_frac=mu_frac)).body1
    return jnp.stack([out.velocity[0], out.velocity[1], out.yaw_rate])


def population_log_density(x, mean, conc, w):
    """log of ``(1 - w) Beta(x; mean*conc, (1-mean)*conc) + w Uniform(0, 1)`` (``w = 0``: the Beta alone)."""
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    from .distributions import Beta

    beta = Beta(mean * conc, (1.0 - mean) * conc).log_prob(x)
    if w is None:
        return beta
    return logsumexp(jnp.stack([jnp.log1p(-w) + beta, jnp.log(w) + 0.0 * x]), axis=0)


def _beta_population(q, hyper, g, gf, n, n_fitted, n_groups, robust, near_one=None):
    """Per-test ``q`` (and ``q`` of fitted-only tests) from a (contaminated) Beta population, centred.

    ``near_one`` (mu_frac only): a boolean per group; those groups' tests are
    ``1 - (1 - MU_NS_LOW) u``, ``u ~ Beta(1, b[g])``, non-centred through the
    inverse CDF of a Uniform latent (see :func:`_near_one`), and their
    ``mean``/``conc`` are the ones that law implies.
    """
    import jax
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    from .distributions import Beta

    loc0, shared_sd, tau_sd, conc_loc, conc_sd = hyper
    shared = numpyro.sample(f"{q}_shared", dist.Normal(loc0, shared_sd))
    tau = numpyro.sample(f"{q}_tau", dist.HalfNormal(tau_sd))
    zg = numpyro.sample(f"{q}_zg", dist.Normal(0.0, 1.0).expand([n_groups]).to_event(1))
    mean = jax.nn.sigmoid(shared + tau * zg)
    log_conc = numpyro.sample(f"{q}_log_conc", dist.Normal(conc_loc, conc_sd).expand([n_groups]).to_event(1))
    conc = jnp.exp(log_conc)
    b = None
    if near_one is not None:
        near_one = jnp.asarray(near_one)
        log_b = numpyro.sample(f"{q}_ns_log_b", dist.Normal(*NS_LOG_B_PRIOR).expand([n_groups]).to_event(1))
        b = numpyro.deterministic(f"{q}_ns_b", jnp.exp(log_b))
        ns_mean, ns_conc = _near_one_moments(b)
        mean, conc = jnp.where(near_one, ns_mean, mean), jnp.where(near_one, ns_conc, conc)
    mean = numpyro.deterministic(f"{q}_mean", mean)
    conc = numpyro.deterministic(f"{q}_conc", conc)
    w = numpyro.sample(f"{q}_w", Beta(*W_PRIOR)) if robust else None

    def per_test(site, factor, plate, size, groups):
        with numpyro.plate(plate, size):
            if b is None:
                x = numpyro.sample(site, dist.Uniform(0.0, 1.0))  # density via the factor below
                numpyro.factor(factor, population_log_density(x, mean[groups], conc[groups], w))
                return x
            v = numpyro.sample(f"{site}_v", dist.Uniform(0.0, 1.0))
            ns = near_one[groups]
            # Beta population where sideswipe; where near one the Uniform latent's own density is the prior.
            numpyro.factor(factor, jnp.where(ns, 0.0, population_log_density(v, mean[groups], conc[groups], w)))
            return numpyro.deterministic(site, jnp.where(ns, _near_one(v, b[groups]), v))

    x = per_test(f"{q}_test", f"{q}_population", "tests", n, g)
    xf = (per_test(f"{q}_fitted", f"{q}_population_fitted", "fitted_tests", n_fitted, gf)  # known by fitted e, mu
          if n_fitted else None)
    return x, xf


def _near_one(v, b):
    """``1 - (1 - MU_NS_LOW) u`` with ``u = F^-1(v)`` of Beta(1, b): ``u = 1 - (1 - v)^(1/b)`` (pure)."""
    import jax.numpy as jnp

    return 1.0 - (1.0 - MU_NS_LOW) * -jnp.expm1(jnp.log1p(-v) / b)


def _near_one_moments(b):
    """Mean and Beta concentration ``m (1 - m) / var - 1`` of ``1 - (1 - MU_NS_LOW) u``, u ~ Beta(1, b)."""
    mean, var = near_one_moments(b)
    return mean, mean * (1.0 - mean) / var - 1.0


def _censored_population(g, gf, n, n_fitted, n_groups, robust):
    """Per-test ``e`` from a censored (Student-t or Normal) population, non-centred.

    ``raw = m[g] + s[g] z``, ``e = clip(raw, 0, 1)``: a point mass at ``e = 0``
    (13 of the 41 barrier tests have e = 0 in Appendix 2) and a smooth density
    above it. Non-centred, so a test pinned at 0 does not couple its latent to
    the population scale (the funnel that made the Beta population mix slowly).
    """
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    loc0, shared_sd, tau_sd, scale_sd = E_CENSORED_HYPER
    shared = numpyro.sample("e_shared", dist.Normal(loc0, shared_sd))
    tau = numpyro.sample("e_tau", dist.HalfNormal(tau_sd))
    zg = numpyro.sample("e_zg", dist.Normal(0.0, 1.0).expand([n_groups]).to_event(1))
    mean = numpyro.deterministic("e_mean", shared + tau * zg)
    scale = numpyro.sample("e_scale", dist.HalfNormal(scale_sd).expand([n_groups]).to_event(1))
    z_dist = dist.StudentT(E_CENSORED_NU) if robust else dist.Normal(0.0, 1.0)
    with numpyro.plate("tests", n):
        z = numpyro.sample("e_z", z_dist)
    x = numpyro.deterministic("e_test", jnp.clip(mean[g] + scale[g] * z, 0.0, 1.0))
    xf = None
    if n_fitted:
        with numpyro.plate("fitted_tests", n_fitted):
            zf = numpyro.sample("e_zf", z_dist)
        xf = numpyro.deterministic("e_fitted", jnp.clip(mean[gf] + scale[gf] * zf, 0.0, 1.0))
    return x, xf


def model(data, robust=True, e_population="censored", ns_mu="near_one"):
    """numpyro model (see the module docstring)."""
    import jax
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    n = data["v0"].shape[0]
    g = data["group"]
    n_groups = data.get("n_groups", 2)
    gf = data.get("fit_group")
    n_fitted = 0 if gf is None else gf.shape[0]
    per_test, per_fitted = {}, {}
    if e_population == "censored":
        per_test["e"], per_fitted["e"] = _censored_population(g, gf, n, n_fitted, n_groups, robust)
    else:
        per_test["e"], per_fitted["e"] = _beta_population("e", E_HYPER, g, gf, n, n_fitted, n_groups, robust)
    near_one = [name.endswith("non_sideswipe") for name in FIT_GROUPS[:n_groups]] if ns_mu == "near_one" else None
    per_test["mu"], per_fitted["mu"] = _beta_population("mu", MU_HYPER, g, gf, n, n_fitted, n_groups, robust,
                                                        near_one)
    e = numpyro.deterministic("e", per_test["e"])
    mu_frac = numpyro.deterministic("mu_frac", per_test["mu"])
    loc, sd, lo, hi = K_PRIOR
    with numpyro.plate("tests", n):
        k = numpyro.sample("k", dist.TruncatedNormal(loc, sd, low=lo, high=hi))
    pred = jax.vmap(post_velocity)(data["v0"], data["d"], data["phi"], data["gamma"], e, mu_frac, k)
    with numpyro.plate("component", 3, dim=-1), numpyro.plate("tests", n, dim=-2):
        numpyro.sample("obs", dist.Normal(pred, jnp.asarray(SIGMA)), obs=data["obs"])
    if "fit_obs" in data:
        latent = jnp.stack([per_fitted["e"], per_fitted["mu"]], axis=-1)
        with numpyro.plate("parameter", 2, dim=-1), numpyro.plate("fitted_tests", latent.shape[0], dim=-2):
            numpyro.sample("fit_obs", dist.Normal(latent, data["fit_sd"]), obs=data["fit_obs"])


def fit(df=None, settings=Settings(), *, added=None, progress=False):
    """Run NUTS; returns a dict with samples (by chain), diagnostics, predictive draws and provenance.

    ``df``: the Part 1 barrier tests (default: the shipped table); ``added``:
    test records added by ``priors update`` (see :func:`prepare_tests`).
    """
    import functools

    import jax
    import numpy as np
    import numpyro
    from numpyro.diagnostics import summary
    from numpyro.infer import MCMC, NUTS

    from .database import load_barrier_tests
    from .inference import enable_compilation_cache, run_mcmc, run_sequential_loop

    numpyro.enable_x64()
    enable_compilation_cache()
    if df is None:
        df = load_barrier_tests()
    rows, fitted, excluded, n_groups = prepare_tests(df, added, settings.outlier_rule)
    data = model_data(rows, fitted, n_groups=n_groups, fitted_sd=(settings.fitted_sd_e, settings.fitted_sd_mu_frac))
    if settings.e_population not in E_POPULATIONS:
        raise RecordError(f"e_population: expected one of {E_POPULATIONS}, got {settings.e_population!r}")
    if settings.ns_mu not in NS_MU_MODELS:
        raise RecordError(f"ns_mu: expected one of {NS_MU_MODELS}, got {settings.ns_mu!r}")
    kernel = NUTS(functools.partial(model, robust=settings.robust, e_population=settings.e_population,
                                    ns_mu=settings.ns_mu),
                  target_accept_prob=settings.target_accept,
                  dense_mass=settings.dense_mass)
    # Sequential chains (the default) run one compiled loop for all chains (run_sequential_loop, issue 12), numpyro's
    # loop without a bar bit for bit; that one draws what its progress-bar loop draws (the v3 pin test passed both
    # ways). Other chain methods keep numpyro's bar, hidden by run_mcmc when not wanted.
    sequential = settings.chain_method == "sequential"
    mcmc = MCMC(kernel, num_warmup=settings.warmup, num_samples=settings.draws, num_chains=settings.chains,
                chain_method=settings.chain_method, progress_bar=not sequential)
    run = run_sequential_loop if sequential else run_mcmc
    run(mcmc, jax.random.PRNGKey(settings.seed), data, show_progress=progress, extra_fields=("diverging",))
    samples = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    diverging = int(np.asarray(mcmc.get_extra_fields()["diverging"]).sum())
    pop_sites = population_sites(settings)
    # Diagnostics of the quantities, not of the censored e's latent z: for a test at e = 0, z wanders in the
    # Student-t tail below the threshold (R-hat 1.03, ESS 200) without changing e (R-hat 1.005, ESS 1400).
    per_test_sites = ("e", "mu_frac", "k") + (("e_fitted", "mu_fitted") if fitted is not None else ())
    summ = summary({k: samples[k] for k in pop_sites + per_test_sites}, group_by_chain=True)
    # A censored e that is 0 in every draw of every chain has no R-hat (NaN); it is not a mixing failure.
    constant = {k: np.all(samples[k] == samples[k].reshape(-1, *samples[k].shape[2:])[0], axis=(0, 1))
                for k in ("e", "e_fitted") if k in summ}
    checked = {k: {stat: np.atleast_1d(summ[k][stat])[~constant[k].ravel()] if k in constant
                   else np.atleast_1d(summ[k][stat]) for stat in ("r_hat", "n_eff")} for k in summ}
    diagnostics = {
        "divergences": diverging,
        "population": {k: {"r_hat": _vec(summ[k]["r_hat"]), "ess": _vec(summ[k]["n_eff"])} for k in pop_sites},
        "max_r_hat": float(max(np.max(v["r_hat"]) for v in checked.values() if v["r_hat"].size)),
        "min_ess": float(min(np.min(v["n_eff"]) for v in checked.values() if v["n_eff"].size)),
    }
    if any(np.any(w) for w in constant.values()):
        diagnostics["constant_e_tests"] = int(sum(np.sum(w) for w in constant.values()))
    result = {
        "settings": settings,
        "tests": [str(t) for t in rows["test_id"]],
        "groups": [str(g) for g in rows["group"]],
        "excluded": excluded,
        "rows": rows,
        "samples": samples,
        "diagnostics": diagnostics,
        "predictive": predictive(samples, settings),
    }
    if fitted is not None:
        result["fitted"] = fitted
        result["tests"] += [str(t) for t in fitted["test_id"]]
        result["groups"] += [FIT_GROUPS[i] for i in fitted["fit_group"]]
    return result


def diagnostics_problems(diagnostics, *, max_r_hat=1.01, min_ess=400):
    """What is wrong with a fit's diagnostics (empty list: reliable)."""
    d = diagnostics
    problems = []
    if d["max_r_hat"] > max_r_hat:
        problems.append(f"max R-hat {d['max_r_hat']:.4f} > {max_r_hat}")
    if d["divergences"] > 0:
        problems.append(f"{d['divergences']} divergent transitions")
    if d["min_ess"] < min_ess:
        problems.append(f"min ESS {d['min_ess']:.0f} < {min_ess}")
    return problems


def _vec(x):
    import numpy as np

    return [float(v) for v in np.atleast_1d(x)]


def predictive(samples, settings):
    """Posterior-predictive ``e`` and ``mu_frac`` of a NEW test of each group (NumPy RNG seeded by ``seed``).

    Each draw takes a group mean and concentration from a random posterior
    draw and a value from that group's Beta (near-one non-sideswipe groups:
    ``1 - (1 - MU_NS_LOW) u``, u ~ Beta(1, b) of that draw). The robust model's uniform
    contamination component is what absorbs outlying tests (CF11006); a new
    test is drawn from the population proper, not from the contamination.
    """
    import numpy as np

    rng = np.random.default_rng([settings.seed, 20261213])
    censored = settings.e_population == "censored"
    keys = ("e_mean", "e_scale" if censored else "e_conc", "mu_mean", "mu_conc")
    flat = {k: samples[k].reshape((-1,) + samples[k].shape[2:]) for k in keys}
    n_post = flat["e_mean"].shape[0]
    n = settings.n_predictive
    out = {}
    for gi, name in enumerate(FIT_GROUPS[:flat["e_mean"].shape[-1]]):
        idx = rng.integers(0, n_post, n)
        draw = {}
        for q, key in (("e", "e"), ("mu", "mu_frac")):
            if q == "e" and censored:
                z = rng.standard_t(E_CENSORED_NU, n) if settings.robust else rng.standard_normal(n)
                draw[key] = np.clip(flat["e_mean"][idx, gi] + flat["e_scale"][idx, gi] * z, 0.0, 1.0)
                continue
            if q == "mu" and "mu_ns_b" in samples and name.endswith("non_sideswipe"):
                b = samples["mu_ns_b"].reshape(-1, samples["mu_ns_b"].shape[-1])[idx, gi]
                draw[key] = 1.0 - (1.0 - MU_NS_LOW) * rng.beta(1.0, b)
                continue
            m, c = flat[f"{q}_mean"][idx, gi], flat[f"{q}_conc"][idx, gi]
            draw[key] = rng.beta(m * c, (1.0 - m) * c)
        out[name] = draw
    return out


def per_test_summary(result):
    """Posterior mean of e, mu_frac and k per test, beside the paper's point values (DataFrame)."""
    import pandas as pd

    s = result["samples"]
    rows = result["rows"]
    return pd.DataFrame({
        "test_id": result["tests"], "group": result["groups"],
        "e_paper": rows["e"].to_numpy(), "e_post": s["e"].mean(axis=(0, 1)),
        "mu_frac_paper": rows["mu_frac"].to_numpy(), "mu_frac_post": s["mu_frac"].mean(axis=(0, 1)),
        "k_post": s["k"].mean(axis=(0, 1)),
    })


# --------------------------------------------------------------------------
# influence of each test (leave its population factor out, PSIS)


def _population_log_density_np(x, mean, conc, w):
    """NumPy twin of :func:`population_log_density` (draws along axis 0)."""
    import numpy as np
    from scipy import stats

    beta = stats.beta.logpdf(x, mean * conc, (1.0 - mean) * conc)
    return beta if w is None else np.logaddexp(np.log1p(-w) + beta, np.log(w))


def _near_one_log_density_np(x, b):
    """log density of ``x = 1 - (1 - MU_NS_LOW) u``, u ~ Beta(1, b) (draws along axis 0)."""
    import numpy as np
    from scipy import stats

    width = 1.0 - MU_NS_LOW
    return stats.beta.logpdf(np.clip((1.0 - x) / width, 0.0, 1.0 - 1e-12), 1.0, b) - np.log(width)


def _censored_log_density_np(x, mean, scale, robust):
    """log density of a censored e (point masses at 0 and 1, density between; draws along axis 0)."""
    import numpy as np
    from scipy import stats

    d = stats.t(E_CENSORED_NU) if robust else stats.norm()
    z0, z1, z = (0.0 - mean) / scale, (1.0 - mean) / scale, (x - mean) / scale
    return np.where(x <= 0.0, d.logcdf(z0), np.where(x >= 1.0, d.logsf(z1), d.logpdf(z) - np.log(scale)))


def influence(result, *, top=10):
    """Which tests moved each group's prior most: ``{prior group: [{test, e_mean_shift, ...}]}``.

    Removing test *i*'s population factor ``p(e_i | θ) p(mu_i | θ)`` (for a
    censored e: the probability of e = 0 where e_i = 0, the density above) from the
    joint posterior leaves its latent values tied to its own measurements only,
    so the population posterior becomes the one without test *i*. Importance
    weights ``1 / p(e_i, mu_i | θ)`` per draw, Pareto-smoothed (PSIS, Vehtari
    et al. 2024; ``arviz_stats``), give that leave-one-test-out posterior;
    ``e_mean_shift`` = (mean of the group's predictive e with all tests) -
    (without test *i*), i.e. how far test *i* moved it (mean of a new test's e
    is the posterior mean of the group mean ``m_e``); likewise ``mu_frac``.
    ``pareto_k`` > 0.7 marks a shift the weights cannot estimate reliably.
    Sorted by the larger of the two shifts in units of the predictive sd;
    the ``top`` first per group.
    """
    import numpy as np
    from arviz_stats.base.array import array_stats

    from .priors import _r

    s = {k: v.reshape((-1,) + v.shape[2:]) for k, v in result["samples"].items()}
    censored = result["settings"].e_population == "censored"
    robust = result["settings"].robust
    latent = [("e_test", "mu_test", result["rows"]["test_id"], [GROUP_NAMES.index(g) for g in result["rows"]["group"]])]
    if result.get("fitted") is not None:
        latent.append(("e_fitted", "mu_fitted", result["fitted"]["test_id"], list(result["fitted"]["fit_group"])))
    out = {}
    for e_site, mu_site, ids, groups in latent:
        for j, (test, g) in enumerate(zip(ids, groups)):
            log_p = ((_censored_log_density_np(s[e_site][:, j], s["e_mean"][:, g], s["e_scale"][:, g], robust)
                      if censored else
                      _population_log_density_np(s[e_site][:, j], s["e_mean"][:, g], s["e_conc"][:, g],
                                                 s["e_w"] if robust else None))
                     + (_near_one_log_density_np(s[mu_site][:, j], s["mu_ns_b"][:, g])
                        if "mu_ns_b" in s and FIT_GROUPS[g].endswith("non_sideswipe") else
                        _population_log_density_np(s[mu_site][:, j], s["mu_mean"][:, g], s["mu_conc"][:, g],
                                                   s["mu_w"] if robust else None)))
            log_w, k_hat = array_stats.psislw(-log_p, r_eff=1.0)
            w = np.exp(log_w - np.max(log_w))
            w /= w.sum()
            row = {"test": str(test), "g": g}
            for q, key in (("e", "e_mean_shift"), ("mu", "mu_frac_mean_shift")):
                m = s[f"{q}_mean"][:, g]
                row[key] = float(np.mean(m) - np.sum(w * m))
            row["pareto_k"] = float(k_hat)
            out.setdefault(PRIOR_GROUPS[FIT_GROUPS[g]], []).append(row)
    for group, rows in out.items():
        name = FIT_GROUPS[rows[0]["g"]]
        sd = {q: float(np.std(result["predictive"][name][q])) for q in ("e", "mu_frac")}
        rows.sort(key=lambda r: -max(abs(r["e_mean_shift"]) / sd["e"], abs(r["mu_frac_mean_shift"]) / sd["mu_frac"]))
        out[group] = [{"test": r["test"], "e_mean_shift": _r(r["e_mean_shift"]),
                       "mu_frac_mean_shift": _r(r["mu_frac_mean_shift"]), "pareto_k": _r(r["pareto_k"])}
                      for r in rows[:top]]
    return out


# --------------------------------------------------------------------------
# prior file


def _beta_from_draws(draws, printed):
    """Beta by the moments of the predictive draws; min/max: the range of the group's test values.

    The range is widened to contain the predictive mean where partial pooling
    moves the mean outside it (a group of very few tests, e.g. 3 vehicle
    non-sideswipe tests at mu/mu0 0.966-1 pulled toward the shared mean).
    """
    import numpy as np

    from .priors import _r

    m, v = float(np.mean(draws)), float(np.var(draws))
    common = m * (1 - m) / v - 1
    lo, hi = min(float(np.min(printed)), _r(m)), max(float(np.max(printed)), _r(m))
    return {"distribution": "beta", "a": _r(m * common), "b": _r((1 - m) * common), "mean": _r(m),
            "sd": _r(math.sqrt(v)), "min": _r(lo), "max": _r(hi)}


def _group_values(result, name, q):
    """Per-test values of ``q`` in group ``name``: printed where given, else the test's posterior mean."""
    import numpy as np

    column = {"e": "e", "mu_frac": "mu_frac"}[q]
    values = []
    rows = result["rows"]
    post = result["samples"]["e" if q == "e" else "mu_frac"].mean(axis=(0, 1))
    for j, (printed, g) in enumerate(zip(rows[column], rows["group"])):
        if g == name:
            values.append(printed if np.isfinite(printed) else post[j])
    fitted = result.get("fitted")
    if fitted is not None:
        idx = FIT_GROUPS.index(name)
        values += [float(v) for v, g in zip(fitted[column], fitted["fit_group"]) if g == idx]
    return np.asarray(values, dtype=float)


def fit_method_text(settings):
    pop = "Beta + Uniform(0,1) contamination (robust)" if settings.robust else "Beta"
    if settings.e_population == "censored":
        t = f"Student-t({E_CENSORED_NU:g})" if settings.robust else "Normal"
        pops = (f"(e: censored {t} population per group, e = clip(raw, 0, 1), a point mass at e = 0, group means "
                f"partially pooled, non-centred; mu_frac: {pop} population per group, mean/concentration, logit "
                "group means partially pooled)")
        if settings.ns_mu == "near_one":
            pops = pops[:-1] + (f"; non-sideswipe groups: mu_frac = 1 - {1 - MU_NS_LOW:.2f} u, u ~ Beta(1, b[g]), "
                                f"log b ~ N(log 2, 1), non-centred by the inverse CDF of a Uniform latent)")
    else:
        pops = (f"({pop} population per group, mean/concentration; logit group means partially pooled to a shared "
                "mean)")
    return (
        "barrier groups: hierarchical numpyro model (bayes_sideswipe.hierarchical): per-test latent e, mu_frac "
        f"{pops} and radius of gyration k ~ TruncNormal(loc, sd, low, high) = {K_PRIOR} m; d, phi, Gamma fixed at "
        "the printed values; likelihood of measured Vx, Vy, Omega through PIM with sd 0.3 m/s, 0.3 m/s, "
        f"5 deg/s; outlier rule {settings.outlier_rule}; NUTS {settings.chains} chains x ({settings.warmup} "
        f"warmup + {settings.draws} draws), target_accept {settings.target_accept}, dense_mass "
        f"{settings.dense_mass}, {settings.chain_method}, "
        f"float64, seed {settings.seed}; e, mu_frac: Beta by the moments of {settings.n_predictive} "
        "posterior-predictive draws for a new test (min/max: the group's printed test values); gamma: Normal of "
        "the printed values; vehicle groups: method of moments as in v1"
    )


def prior_document(result, *, version=2, created="2026-12-13", package_version=None, database_sha256=None,
                   extras=None):
    """A prior-file mapping (the layout of :mod:`bayes_sideswipe.priors`, validated by it).

    ``extras`` (written by ``priors update``): optional provenance keys
    ``previous_version``, ``added_tests``, ``settings``, ``diagnostics``, and
    ``influence`` ({prior group: rows of :func:`influence`}) stored per group.
    Without extras, the document is exactly the v2 layout.
    """
    import numpy as np

    from . import priors as P
    from .database import database_hash, load_barrier_tests, load_vehicle_tests

    if package_version is None:
        from . import __version__ as package_version
    if database_sha256 is None:
        database_sha256 = database_hash()
    extras = dict(extras or {})
    influence_rows = extras.pop("influence", {})
    settings = result["settings"]
    base = P.fit_group_priors(load_barrier_tests(), load_vehicle_tests(), exclude_outliers=True)
    rows, fitted = result["rows"], result.get("fitted")
    n_groups = result["samples"]["e_mean"].shape[-1]
    groups = {}
    for gi, name in enumerate(FIT_GROUPS[:n_groups]):
        sel = rows[rows["group"] == name] if name in GROUP_NAMES else rows.iloc[:0]
        fsel = fitted[fitted["fit_group"] == gi] if fitted is not None else None
        tests = [str(t) for t in sel["test_id"]] + ([str(t) for t in fsel["test_id"]] if fsel is not None else [])
        gamma = np.concatenate([np.asarray(sel["gamma"], dtype=float),
                                np.asarray(fsel["gamma"], dtype=float) if fsel is not None else []])
        draws = result["predictive"][name]
        group = {
            "n": len(tests),
            "tests": tests,
            "e": _beta_from_draws(draws["e"], _group_values(result, name, "e")),
            "mu_frac": _beta_from_draws(draws["mu_frac"], _group_values(result, name, "mu_frac")),
            "gamma": P._normal_deg(gamma[np.isfinite(gamma)], f"{PRIOR_GROUPS[name]}.gamma"),
        }
        if "warning" in base["groups"][PRIOR_GROUPS[name]]:
            group["warning"] = base["groups"][PRIOR_GROUPS[name]]["warning"]
        groups[PRIOR_GROUPS[name]] = group
    for name in P.GROUPS:
        groups.setdefault(name, base["groups"][name])
        if name in influence_rows:
            groups[name]["influence"] = influence_rows[name]
    excluded = list(result["excluded"])
    rule = (P.OUTLIER_RULE if excluded else
            ("none: all barrier tests kept; the robust population's Uniform contamination absorbs outliers (CF11006)"
             if settings.robust else P.NO_OUTLIER_RULE))
    method = fit_method_text(settings)
    if fitted is not None:
        method += (f"; tests known only by fitted e, mu_frac enter through Normal(latent, sd {settings.fitted_sd_e}, "
                   f"{settings.fitted_sd_mu_frac}) on those values")
        if n_groups == 4:
            method += ("; vehicle groups: in the hierarchical model (Part 2 tests and added vehicle tests through "
                       "their fitted e, mu_frac)")
    document = {
        "prior_version": int(version), "name": f"{HIER_NAME}-v{version}", "created": str(created),
        "package_version": str(package_version), "database_sha256": str(database_sha256), "source": P.SOURCE,
        "fit_method": method, "gamma_frame": P.GAMMA_FRAME, "outlier_rule": rule,
        "excluded_tests": excluded, **extras, "groups": {g: groups[g] for g in P.GROUPS},
    }
    P._validate(document, "<hierarchical prior document>")
    return document


def _settings_record(result):
    """Settings as written: the fitted-parameter sds only where some test entered through them, the e
    population unless it is v2's Beta (v2 has neither), the non-sideswipe mu_frac model unless v2/v3's Beta."""
    record = asdict(result["settings"])
    if record["e_population"] == "beta":  # v2 predates the choice
        record.pop("e_population")
    if record["ns_mu"] == "beta":  # v2 and v3 predate it
        record.pop("ns_mu")
    if result.get("fitted") is None:
        record.pop("fitted_sd_e")
        record.pop("fitted_sd_mu_frac")
    return record


def _header(document, result):
    import numpy as np

    d = result["diagnostics"]
    lines = [
        f"{document['name']}: hierarchical (partially pooled) priors for e, mu/mu0 and Gamma",
        "",
        "Barrier groups: posterior predictive of a NEW test from a numpyro model of the",
        "  Appendix 2 Part 1 barrier tests (bayes_sideswipe.hierarchical; docs/hierarchical.md);",
        "  each test's e, mu_frac and radius of gyration are latent, informed by its measured",
        "  Vx, Vy, Omega through PIM. Vehicle groups: copied from the v1 method-of-moments fit.",
        f"Settings: {json.dumps(_settings_record(result), sort_keys=True)}",
        f"Diagnostics: max R-hat {d['max_r_hat']:.4f}, min ESS {d['min_ess']:.0f}, "
        f"divergences {d['divergences']}",
        f"Database sha256: {document['database_sha256']}",
        f"Tests ({len(result['tests'])}): {', '.join(result['tests'])}",
        "Posterior-predictive central 95% for a new test:",
    ]
    if "added_tests" in document:
        lines[4:6] = [
            "  each test's e, mu_frac and radius of gyration are latent, informed by its measured",
            "  Vx, Vy, Omega through PIM (or by its reported fitted e, mu_frac; see fit_method).",
            f"Update of v{document.get('previous_version')}: {len(document['added_tests'])} tests added to the database "
            "(priors/database/added_tests.csv):",
            "  " + ", ".join(document["added_tests"]),
        ]
    for name in FIT_GROUPS[:result["samples"]["e_mean"].shape[-1]]:
        for q in ("e", "mu_frac"):
            lo, hi = np.quantile(result["predictive"][name][q], [0.025, 0.975])
            lines.append(f"  {PRIOR_GROUPS[name]}.{q}: [{lo:.3f}, {hi:.3f}]")
    regenerate = ("bayes-sideswipe priors update --tests NEW.csv (writes the next version; never edit by hand)."
                  if "added_tests" in document else
                  "python -m bayes_sideswipe.hierarchical fit --output FILE (never edit by hand).")
    lines += ["", f"Regenerate: {regenerate}"]
    return "".join(f"# {line}".rstrip() + "\n" for line in lines) + "\n"


def prior_file_text(result, **kwargs):
    """(text, document) of the hierarchical prior file (see :func:`prior_document` for ``kwargs``)."""
    import yaml

    from . import priors as P

    document = prior_document(result, **kwargs)
    text = _header(document, result) + yaml.dump(document, Dumper=P._Dumper, sort_keys=False, allow_unicode=False,
                                                 width=100)
    return text, document


def write_prior_file(result, path, **kwargs):
    """Write the hierarchical prior file atomically (temporary file, then :func:`os.replace`)."""
    from . import priors as P

    path = Path(path)
    text, _ = prior_file_text(result, **kwargs)
    write_text_atomic(path, text)
    P.load_priors(path)  # round trip through the shared validator
    return path


def draws_digest(result):
    """sha256 of all posterior draws (bytes, sorted site names): equal digests = bit-for-bit equal fits."""
    h = hashlib.sha256()
    for key in sorted(result["samples"]):
        h.update(key.encode())
        h.update(result["samples"][key].tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------
# command line (for a ``priors`` subcommand; cli.py wires it)


def add_cli_arguments(parser):
    """Add ``fit`` to an ``argparse`` parser (``update``, ``show``, ``diff``: :mod:`bayes_sideswipe.prior_update`)."""
    sub = parser.add_subparsers(dest="priors_command", required=True)
    add_fit_parser(sub)
    return parser


def add_fit_parser(sub):
    """The ``fit`` subparser on an ``add_subparsers`` object."""
    f = sub.add_parser("fit", help="hierarchical fit of the barrier-test priors (NUTS)")
    f.add_argument("--output", required=True, help="prior file to write (atomically)")
    f.add_argument("--version", type=int, default=None,
                   help="prior_version written into the file (default: the file name's vN, else one above the folder's highest)")
    f.add_argument("--created", default="2026-12-13", help="date written into the file")
    d = Settings()
    f.add_argument("--seed", type=int, default=d.seed)
    f.add_argument("--chains", type=int, default=d.chains)
    f.add_argument("--warmup", type=int, default=d.warmup)
    f.add_argument("--draws", type=int, default=d.draws)
    f.add_argument("--target-accept", type=float, default=d.target_accept)
    f.add_argument("--e-population", choices=E_POPULATIONS, default=d.e_population,
                   help="population of e: censored Student-t with a point mass at 0 (default) or Beta (v2)")
    f.add_argument("--ns-mu", choices=NS_MU_MODELS, default=d.ns_mu,
                   help="non-sideswipe mu/mu0: 1 - 0.03 u, u ~ Beta(1, b) (near_one, default from v4) or a Beta on "
                        "[0, 1] (beta: regenerates v2 and v3)")
    f.add_argument("--outlier-rule", choices=("none", "3sigma"), default="none")
    f.add_argument("--no-robust", action="store_true", help="plain Beta population (no contamination component)")
    f.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    return f


def run_cli(args):
    """Run the parsed ``priors`` command; returns an exit status."""
    import sys

    if args.priors_command != "fit":
        print(f"error: unknown priors command {args.priors_command!r}", file=sys.stderr)
        return 2
    out = Path(args.output)
    if out.exists() and not args.overwrite:
        print(f"error: {out} exists; a new fit is a new version (or pass --overwrite)", file=sys.stderr)
        return 2
    settings = Settings(seed=args.seed, chains=args.chains, warmup=args.warmup, draws=args.draws,
                        target_accept=args.target_accept, e_population=args.e_population, ns_mu=args.ns_mu,
                        robust=not args.no_robust, outlier_rule=args.outlier_rule)
    version = args.version
    if version is None:  # the version the file name claims, else one above the folder's highest
        from .priors import _FILE_RE, versions_in

        named = _FILE_RE.match(out.name)
        version = int(named["version"]) if named else max(versions_in(out.parent), default=0) + 1
    try:
        result = fit(settings=settings)
        write_prior_file(result, out, version=version, created=args.created)
    except RecordError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    d = result["diagnostics"]
    print(f"{out}: max R-hat {d['max_r_hat']:.4f}, min ESS {d['min_ess']:.0f}, divergences {d['divergences']}")
    return 0


def _main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(prog="python -m bayes_sideswipe.hierarchical", description=__doc__.splitlines()[0])
    add_cli_arguments(parser)
    return run_cli(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(_main())
