"""Model criticism on crash tests: where PIM fails, which effect is missing, what to measure.

The test-level model (one set of latent parameters per barrier test, drawn
from the group priors of :mod:`bayes_sideswipe.priors`; effect parameters
shared by all tests) is fitted with NUTS to whatever each record carries
(:mod:`bayes_sideswipe.instruments`). A vehicle-to-vehicle test is two rows,
one per vehicle, with their own phi, k and d and the test's e and mu/mu0
(vehicle a's row carries them; see :func:`predictions`). Then, for each test
and channel: measured value, posterior-predictive interval, standardised
residual, posterior-predictive p-value and LOO-PIT (PSIS, leaving one *test* out).

Which effect is missing (:func:`score_tests`): for each candidate effect, a
score (Lagrange-multiplier) test by autodiff at the effect's null value, with
the per-test parameters profiled out by Gauss-Newton projection (Rao 1948;
Breusch & Pagan 1980): the statistic is ``U' I_eff^-1 U ~ chi2(q)`` and is also
the residual sum of squares one Gauss-Newton step with the effect would
remove. Confirming fit: the effect added, ELPD-LOO compared with its standard
error (Vehtari, Gelman & Gabry 2017).

Identifiability (:func:`identifiability`): each candidate's *efficient*
sensitivity (its Jacobian with the part the tests' own parameters can mimic
projected out) is its residual signature; two candidates whose signatures
have canonical correlation above :data:`SIMILAR` cannot be told apart, and
a candidate with almost no efficient sensitivity cannot be detected. The same
computation with an instrument added says which measurement would separate
them. See ``docs/criticism.md``.
"""

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from . import instruments as I
from .priors import MU_NS_LOW, mu_ns_b_from_mean, near_one_moments
from .errors import InputError

SIMILAR = 0.8  # canonical correlation above which two signatures cannot be told apart
DECISIVE = 10.0  # LM-statistic gap (about a log likelihood ratio of 5) for the top candidate to be named alone
NCP_DETECT = 17.1  # noncentrality giving 80 % power at alpha = 0.001 (chi2, 1 df): (3.29 + 0.84)^2
FLAG_P = 0.01  # a (test, channel) is flagged when its two-sided LOO-PIT p-value is below this
FAIL_P = 0.001  # the model fails when the flagged count is this improbable under the nominal rate
PHI_MEASURED_PRIOR_SD = math.radians(10.0)  # prior sd of phi around a measured value (the measurement decides)
K_PRIOR = (1.45, 0.12, 1.0, 1.9)  # radius of gyration (m) when a record has no inertia
POPULATION_SD = 1.0  # sd of the hyperpriors about the group priors (logit mean, log concentration, log b)
E_BASIS = 8  # Bernstein basis size of e_prior="bernstein" (Beta(j, E_BASIS + 1 - j), j = 1..E_BASIS; _bernstein_e)
E_BASIS_FLOOR = 0.05  # share of a uniform spread over the basis in the centre of its weights (no weight near 0)
TEST_SITES = ("e", "mu_frac", "mu_ns_u", "phi_z", "k", "d_z")  # the model's per-test sites (its plate)
CHANNEL_DF = 5.0  # degrees of freedom of channels="student" (sd = the stated sigma; see channel_scale)
# channels="outlier": each measured value is, with probability OUTLIER_P, a gross error of sd OUTLIER_SCALE
# times its stated sigma (a lost marker, a wrong frame), else Normal with its sigma (ContaminatedNormal)
OUTLIER_P = 0.05
OUTLIER_SCALE = 4.0
# discrepancy="scale": each channel's sigma times a learned factor s shared by the tests (true noise sd /
# stated sigma), s ~ LogNormal(0, NOISE_SCALE_SD): 95 % prior in [0.61, 1.63]
NOISE_SCALE_SD = 0.25


@dataclass(frozen=True)
class Settings:
    """Sampler and model settings of a check."""

    seed: int = 0
    chains: int = 4
    warmup: int = 500
    draws: int = 750  # 500 left R-hat of mu/mu0 at 1.010-1.011 in some databases
    target_accept: float = 0.9
    phi_prior_sd: float = 0.0  # rad; sd of phi around a record's non-measured phi (0: fixed, the paper's fitted phi)
    priors_version: int = 1
    max_effects: int = 2  # forward selection steps
    alpha: float = 0.01  # score-test level for a candidate to be tried
    population: str = "learned"  # per-test mu/mu0 priors: "learned" from the tests (see model), "bernstein"
    # (the sideswipe population a Bernstein mixture learned from them) or "fixed" (the group priors)
    e_prior: str = "bernstein"  # per-test e: "bernstein" (a Bernstein mixture population learned from the
    # tests, :func:`_bernstein_e`; the default since session 21), "weak" (Uniform(0, 1)), "group" (the group
    # prior's Beta) or "learned" (a Beta population learned from them, :func:`_learned_e`); see prepare
    channels: str = "normal"  # each measured value about its prediction: "normal" (sd sigma), "student"
    # (Student-t, CHANNEL_DF degrees of freedom, sd sigma: an outlying test costs less; channel_scale) or
    # "outlier" (Normal with sd sigma, or with probability OUTLIER_P a gross error; ContaminatedNormal)
    discrepancy: str = ""  # a learned extra sd added to each sigma in quadrature (model, with_tau): "" none,
    # "channel" one per channel shared by the tests, "group" one per channel and group (DISCREPANCIES);
    # or "scale": each channel's sigma times a learned factor shared by the tests (with_scale)


POPULATIONS = ("fixed", "learned", "bernstein")
E_PRIORS = ("weak", "group", "learned", "bernstein")
CHANNELS = ("normal", "student", "outlier")
DISCREPANCIES = ("", "channel", "group", "scale")
OPEN_GROUP = "open"  # the group label of a record without one (a per-test mixture; see prepare)


# --------------------------------------------------------------------------
# data


def prepare(records, settings=Settings(), *, source="<tests>"):
    """Arrays for the model: physics inputs, channels, group prior parameters, phi prior."""
    from .priors import group_density_params, load_priors

    arrays = I.records_to_arrays(records, source=source)
    priors = load_priors(version=settings.priors_version)
    ab = {g: group_density_params(priors, f"barrier_{g}") for g in ("sideswipe", "non_sideswipe")}
    n_group = {g: priors["groups"][f"barrier_{g}"]["n"] for g in ab}
    # A record without a group gets a per-test mixture over the two (issue 11): its mu/mu0 law is
    # sideswipe with the prior file's share of sideswipe barrier tests (24 of 40 in v1), else
    # non-sideswipe; the report gives each such test's P(sideswipe). Not silently "sideswipe".
    open_group = np.asarray([not g for g in arrays["group"]])
    arrays["group"] = [g or OPEN_GROUP for g in arrays["group"]]
    missing = f"{source}: column 'group' is missing for test(s) {[t for t, o in zip(arrays['test_id'], open_group) if o]}"
    if open_group.any() and settings.e_prior == "group":
        raise InputError(f"{missing}, and e_prior 'group' takes e's prior from the group: give their group, or use "
                         "e_prior 'bernstein' (the default)")
    unknown = sorted(set(arrays["group"]) - set(ab) - {OPEN_GROUP})
    if unknown:
        raise InputError(f"{source}: column 'group': unknown group(s) {unknown}; expected sideswipe or non_sideswipe")
    if settings.e_prior not in E_PRIORS:
        raise InputError(f"e_prior: expected one of {E_PRIORS}, got {settings.e_prior!r}")
    if settings.channels not in CHANNELS:
        raise InputError(f"channels: expected one of {CHANNELS}, got {settings.channels!r}")
    gidx = np.asarray([0 if g == "sideswipe" else 1 for g in arrays["group"]])
    table = {q: np.asarray([ab["sideswipe"][q], ab["non_sideswipe"][q]]) for q in ("e", "mu_frac")}
    # e's site is Uniform(0, 1) unless e_prior is "group" (issue 11): the group Betas, fitted to the paper's
    # tests, pulled each test's e on off-model databases whose e was spread otherwise, and a shared effect
    # absorbed the pull (a contact moment 0.090 [0.081, 0.101] for a truth of 0.1; with e Uniform(0, 1)
    # 0.112 [0.096, 0.131]). The default ("bernstein") adds a population factor whose shape is learned
    # (_bernstein_e): under video and load cells alone e is weakly identified per test, and a flat e
    # biased a shared effect's size; a learned Beta population mixed too slowly (docs/criticism.md).
    e_ab = table["e"][gidx] if settings.e_prior == "group" else np.ones((len(gidx), 2))
    # "learned": the site stays Uniform(0, 1) and a population factor (one Beta for both groups, whose e
    # priors nearly agree: means 0.137 and 0.107) is centred on the groups' tests pooled (_learned_e).
    n_s, n_ns = n_group["sideswipe"], n_group["non_sideswipe"]
    e_centre = (n_s * np.asarray(table["e"][0]) + n_ns * np.asarray(table["e"][1])) / (n_s + n_ns)
    phi_sd = np.where(arrays["phi_measured"], PHI_MEASURED_PRIOR_SD, settings.phi_prior_sd)
    model_data = {
        "phys": I.physics_arrays(arrays),
        "obs": arrays["obs"], "sigma": arrays["sigma"], "mask": arrays["mask"],
        # Non-sideswipe tests use mu/mu0 in [0.97, 1] (as inference.model: u = (1 - mu/mu0) / 0.03 ~
        # Beta(1, b)); 6 of the paper's 16 sit at 97.4-99.3 %, and forcing mu = mu0 made check name
        # spurious effects on data whose non-sideswipe tests were not exactly at 1 (issue 11). Each
        # test keeps both sites (the unused one a pseudo-prior), so every test has the same sites.
        "e_ab": e_ab, "e_centre": e_centre, "mu_ab": table["mu_frac"][np.zeros_like(gidx)],
        "ns_b": np.full(len(gidx), mu_ns_b_from_mean(table["mu_frac"][1][0] / table["mu_frac"][1].sum())),
        "sideswipe": gidx == 0, "open_group": open_group,
        "logit_p_sideswipe": np.full(len(gidx), math.log(n_group["sideswipe"] / n_group["non_sideswipe"])),
        "phi_nom": arrays["phi"], "phi_sd": phi_sd,
        # A measured d (sigma_d given) is latent around its measurement; otherwise the record's d is used.
        "d_nom": arrays["d"], "d_sd": np.nan_to_num(arrays["sigma_d"]),
        # Rows (vehicle a, vehicle b) of each vehicle-to-vehicle test, after the barrier rows; its shape is
        # static under jit, so it also tells the compiled functions how many pairs there are.
        "pairs": pair_index(len(arrays["test_id"]), arrays["n_pairs"]),
    }
    if settings.e_prior == "bernstein":  # only then: the other settings' data (and compiled fits) stay as they were
        model_data["e_basis_centre"] = bernstein_centre(*e_centre)
    if settings.population == "bernstein":
        model_data["mu_basis_centre"] = bernstein_centre(*model_data["mu_ab"][0])
    if settings.channels == "student":  # its presence switches every channel density (model, criticise, score tests)
        model_data["channel_df"] = np.asarray(CHANNEL_DF)
    if settings.channels == "outlier":  # likewise (model, criticise, score tests)
        model_data["channel_outlier"] = np.asarray([OUTLIER_P, OUTLIER_SCALE])
    if settings.discrepancy not in DISCREPANCIES:
        raise InputError(f"discrepancy: expected one of {DISCREPANCIES}, got {settings.discrepancy!r}")
    if settings.discrepancy == "group" and open_group.any():  # the likelihood would depend on the unknown group
        raise InputError(f"{missing}, and discrepancy 'group' takes each test's discrepancy from its group: give "
                         "their group, or use discrepancy 'channel'")
    if settings.discrepancy == "scale":  # its presence adds the noise_scale site (model; with_scale)
        measured = (np.asarray(arrays["mask"]) > 0).any(0)
        model_data["noise_scale_sd"] = np.full(measured.shape, NOISE_SCALE_SD)
        model_data["noise_scale_on"] = measured.astype(float)
    elif settings.discrepancy:  # its presence adds the tau site (model) and widens sigma wherever it is used
        rows = gidx if settings.discrepancy == "group" else None
        model_data["tau_scale"], model_data["tau_on"] = discrepancy_scale(arrays["sigma"], arrays["mask"], rows)
        if rows is not None:
            model_data["tau_rows"] = rows
    meta = {"arrays": arrays, "priors": f"{priors['name']} (v{priors['prior_version']})", "source": source}
    return model_data, meta


# --------------------------------------------------------------------------
# model


def pair_index(n_rows, n_pairs):
    """(n_pairs, 2) row indices of the vehicle-to-vehicle tests' vehicles a and b: the last ``2 n_pairs`` rows."""
    return np.arange(n_rows - 2 * n_pairs, n_rows).reshape(n_pairs, 2)


def pairs_of(data):
    """``data["pairs"]``, or no pairs for a data dict built without it (as before vehicle-to-vehicle tests)."""
    return data.get("pairs", np.zeros((0, 2), int))


def n_pairs(data):
    """How many vehicle-to-vehicle tests ``data`` has (static under jit: an array shape)."""
    return pairs_of(data).shape[0]


def share_pairs(x, pairs):
    """Per-row values (last axis) with each pair's vehicle-b row replaced by its vehicle-a row's: e and
    mu/mu0 belong to the test, and vehicle a's row carries them (the b row's sites are prior-only)."""
    if not len(pairs):
        return x
    x = np.array(x, copy=True)
    x[..., pairs[:, 1]] = x[..., pairs[:, 0]]
    return x


def _unpack(effects, flat):
    return tuple({p.name: flat[f"{x.name}.{p.name}"] for p in x.params} for x in effects)


def predictions(phys, e, mu_frac, phi, k, d, effects, effect_params, n_pairs=0):
    """(n_rows, n_channels) predictions; vmapped :func:`instruments.predict_vector` with the rows' ``d``.

    The last ``2 n_pairs`` rows are vehicle-to-vehicle tests (vehicle a, b):
    :func:`instruments.predict_pair_vector` with vehicle a's row's e and
    mu/mu0 for both. ``n_pairs`` is static (``data["pairs"].shape[0]``).
    """
    import jax
    import jax.numpy as jnp

    f = functools.partial(I.predict_vector, effects=effects)
    barrier = jax.vmap(lambda t, a, b, c, kk, dd: f(dict(t, d=dd), a, b, c, kk, effect_params=effect_params))
    if not n_pairs:
        return barrier(phys, e, mu_frac, phi, k, d)
    nb = e.shape[0] - 2 * n_pairs
    head = jax.tree_util.tree_map(lambda x: x[:nb], (phys, e, mu_frac, phi, k, d))
    a, b = (jax.tree_util.tree_map(lambda x: x[nb + j::2], (phys, phi, k, d)) for j in (0, 1))
    g = functools.partial(I.predict_pair_vector, effects=effects)
    pair = jax.vmap(lambda ta, tb, ee, mm, pa, pb, ka, kb, da, db: g(dict(ta, d=da), dict(tb, d=db), ee, mm, pa, pb,
                                                                     ka, kb, effect_params=effect_params))
    both = pair(a[0], b[0], e[nb::2], mu_frac[nb::2], a[1], b[1], a[2], b[2], a[3], b[3])  # (n_pairs, 2, C)
    return jnp.concatenate([barrier(*head), both.reshape(2 * n_pairs, -1)])


def local_params(z_phi, phi_nom, phi_sd):
    return phi_nom + phi_sd * z_phi


def sideswipe_used(samples, data):
    """Whether each test is a sideswipe in each draw: its group, or for an open-group test the
    group drawn from its posterior (``sideswipe_z``, :func:`fit`)."""
    z = samples.get("sideswipe_z")
    return data["sideswipe"][None] if z is None else np.where(data["open_group"][None], z, data["sideswipe"][None])


def mu_used(samples, data):
    """The mu/mu0 each test uses (flat draws): its ``mu_frac`` if sideswipe or open-group, ``1 - 0.03 u`` if
    non-sideswipe (a vehicle-to-vehicle test's vehicle-b row: vehicle a's)."""
    ns = 1.0 - (1.0 - MU_NS_LOW) * samples["mu_ns_u"] if "mu_ns_u" in samples else 1.0
    own = data["sideswipe"][None] | data["open_group"][None]  # an open-group test's mu_frac whatever its group (model)
    return share_pairs(np.where(own, samples["mu_frac"], ns), pairs_of(data))


def p_sideswipe(fit_, data, test_ids):
    """Posterior P(sideswipe) of each open-group test (``{test_id: p}``; empty when every group is given).

    The mean over draws of each draw's conditional P(sideswipe | mu/mu0) (Rao-Blackwellised: less Monte
    Carlo error than the share of drawn groups, the same expectation)."""
    if "sideswipe_p" not in fit_.samples:
        return {}
    p = fit_.samples["sideswipe_p"].reshape(-1, len(test_ids)).mean(0)
    return {t: float(q) for t, q, o in zip(test_ids, p, data["open_group"]) if o}


def model(data, effects=(), population="fixed", mixture=False, learn_e=None):
    """numpyro model: per-test e, mu/mu0, phi, k, d; shared effect parameters; masked Normal (or Student-t,
    :func:`channel_scale`) channels.

    Each test's e has ``data["e_ab"]``'s Beta (Uniform(0, 1) by default; :func:`prepare`). ``population="fixed"``: its
    mu/mu0 too (non-sideswipe ``1 - 0.03 u``, ``u ~ Beta(1, b)``);
    ``"learned"`` (the default of :class:`Settings`): from group populations
    learned from the tests (:func:`_learned_population`; ``"bernstein"``: the sideswipe one a Bernstein
    mixture). ``mixture``: some
    test has no group (``data["open_group"]``); its ``mu_frac`` is its mu/mu0 whatever its group, with the
    mixture of the two groups' laws as its density (:func:`_open_group_terms`), and ``group_log_odds``
    (its group's log-odds given that mu/mu0) is kept to draw its group. ``learn_e``: e's
    population is learned too: ``"learned"`` a Beta (:func:`_learned_e`), ``"bernstein"`` a Bernstein
    mixture (:func:`_bernstein_e`); the ``e_prior`` of the same name. With ``data["tau_scale"]``
    (``Settings.discrepancy``) a site ``tau`` (HalfNormal, per channel or per group and channel) widens
    every sigma in quadrature (:func:`with_tau`); with ``data["noise_scale_sd"]`` (``discrepancy="scale"``) a
    site ``noise_scale`` (LogNormal, per channel) multiplies every sigma (:func:`with_scale`).
    """
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    from .distributions import Beta

    flat = {f"{x.name}.{p.name}": numpyro.sample(f"{x.name}.{p.name}", p.prior) for x in effects for p in x.params}
    if "tau_scale" in data:  # Settings.discrepancy: an extra sd per channel (and group), shared by the tests
        data = with_tau(data, numpyro.sample("tau", dist.HalfNormal(data["tau_scale"])))
    if "noise_scale_sd" in data:  # discrepancy="scale": each channel's sigma times a factor shared by the tests
        data = with_scale(data, numpyro.sample("noise_scale", dist.LogNormal(0.0, data["noise_scale_sd"])))
    n = data["obs"].shape[0]
    loc, sd, lo, hi = K_PRIOR
    learned = population in ("learned", "bernstein")
    with numpyro.plate("tests", n):
        e = numpyro.sample("e", Beta(data["e_ab"][:, 0], data["e_ab"][:, 1]))
        if learned:  # densities: the population factor below
            mu, u = (numpyro.sample(site, dist.Uniform(0.0, 1.0)) for site in ("mu_frac", "mu_ns_u"))
        else:
            mu = numpyro.sample("mu_frac", Beta(data["mu_ab"][:, 0], data["mu_ab"][:, 1]))
            u = numpyro.sample("mu_ns_u", Beta(1.0, data["ns_b"]))
        z = numpyro.sample("phi_z", dist.Normal(0.0, 1.0))
        k = numpyro.sample("k", dist.TruncatedNormal(loc, sd, low=lo, high=hi))
        zd = numpyro.sample("d_z", dist.Normal(0.0, 1.0))
    if learned:
        lp, log_odds = _learned_population(data, mu, u)
        numpyro.factor("population", lp)
    elif mixture:  # the fixed group priors: an open test's mu_frac density is the mixture, not the sideswipe Beta
        lp_s = Beta(data["mu_ab"][:, 0], data["mu_ab"][:, 1]).log_prob(mu)
        lp_open, log_odds = _open_group_terms(data["logit_p_sideswipe"], lp_s, _near_one_logpdf(mu, data["ns_b"]))
        numpyro.factor("open_group", jnp.sum(jnp.where(data["open_group"], lp_open - lp_s, 0.0)))
    if learn_e:
        numpyro.factor("e_population", (_bernstein_e if learn_e == "bernstein" else _learned_e)(data, e))
    mu_ns = 1.0 - (1.0 - MU_NS_LOW) * u
    phi = local_params(z, data["phi_nom"], data["phi_sd"])
    d = local_params(zd, data["d_nom"], data["d_sd"])
    if mixture:
        numpyro.deterministic("group_log_odds", log_odds)
    numpyro.factor("loglik", _loglik_fn(effects)(data, e, mu, mu_ns, phi, k, d, flat))


@functools.lru_cache(maxsize=32)
def _loglik_fn(effects):
    """The model's log-likelihood (summed over tests and channels); jitted.

    numpyro evaluates the model eagerly to find each chain's start: one compiled call per shape there
    replaces op-by-op dispatch through the vmapped PIM (hundreds of small compiles, 15-20 s of a cold
    40-test fit; issue 12). Inside the compiled sampler it is a nested call.
    A sideswipe or open-group test uses ``mu``, a non-sideswipe one ``mu_ns`` (see model).
    """
    import jax
    import jax.numpy as jnp
    import numpyro.distributions as dist

    def f(data, e, mu, mu_ns, phi, k, d, flat):
        mu_frac = jnp.where(data["sideswipe"] | data["open_group"], mu, mu_ns)
        pred = predictions(data["phys"], e, mu_frac, phi, k, d, effects, _unpack(effects, flat), n_pairs(data))
        if "channel_df" in data:
            lp = dist.StudentT(data["channel_df"], pred, channel_scale(data)).log_prob(data["obs"])
        elif "channel_outlier" in data:
            law = ContaminatedNormal(*data["channel_outlier"], xp=jnp)
            lp = law.logpdf((data["obs"] - pred) / data["sigma"]) - jnp.log(data["sigma"])
        else:
            lp = dist.Normal(pred, data["sigma"]).log_prob(data["obs"])
        return jnp.sum(data["mask"] * lp)

    return jax.jit(f)


def _near_one_logpdf(mu, b):
    """log density of the non-sideswipe mu/mu0 ``1 - 0.03 u``, ``u ~ Beta(1, b)``, at ``mu`` (jax; -inf
    outside (0.97, 1), with finite gradients there)."""
    import jax.numpy as jnp

    from .distributions import Beta

    u = (1.0 - mu) / (1.0 - MU_NS_LOW)
    inside = (u > 0.0) & (u < 1.0)
    lp = Beta(1.0, b).log_prob(jnp.where(inside, u, 0.5)) - jnp.log(1.0 - MU_NS_LOW)
    return jnp.where(inside, lp, -jnp.inf)


def _open_group_terms(logit_p, lp_s, lp_ns):
    """An open-group test's mu/mu0 log density, the mixture of the groups' laws (``lp_s``, ``lp_ns`` at its
    mu/mu0; prior log-odds ``logit_p``), and its group's log-odds given that mu/mu0 (jax, per test).

    One mu/mu0 whatever the group, the group summed out (issue 11): with a mu/mu0 site per group, the
    unused one a pseudo-prior, the posterior of a test whose group was not clear-cut was a cross (one
    arm each group) that NUTS crossed only at its corner; check's gate failed at full length (R-hat of
    ``mu_ns_u`` 1.076, bulk ESS 49; 1.75 with the Bernstein e). Below 0.97 only a sideswipe is possible.
    """
    import jax
    import jax.numpy as jnp

    a = jax.nn.log_sigmoid(logit_p) + lp_s
    finite = jnp.isfinite(lp_ns)
    b = jax.nn.log_sigmoid(-logit_p) + jnp.where(finite, lp_ns, 0.0)
    return jnp.where(finite, jnp.logaddexp(a, b), a), jnp.where(finite, a - b, jnp.inf)


def discrepancy_scale(sigma, mask, rows=None):
    """Prior scales of the discrepancies tau (HalfNormal) and which of them act: (C,) per channel, or with
    ``rows`` (each row's group index, 0 sideswipe, 1 non-sideswipe) (2, C) per group and channel.

    A scale is the median stated sigma of the values it acts on: the prior median of tau is then 0.67 of
    a typical instrument sd, room for a misfit of the instruments' size that no effect explains (issue
    11: nuisance a little off the model). A channel (group) measured by no test has no tau (``on`` 0;
    its scale 1 keeps the prior proper): the instruments identifiability adds are judged at their stated
    sigma.
    """
    sigma, measured = np.asarray(sigma), np.asarray(mask) > 0
    groups = [np.ones(len(sigma), bool)] if rows is None else [np.asarray(rows) == g for g in (0, 1)]
    on = np.asarray([(measured & g[:, None]).any(0) for g in groups])
    scale = np.asarray([[np.median(sigma[measured[:, c] & g, c]) if on[k, c] else 1.0 for c in range(sigma.shape[1])]
                        for k, g in enumerate(groups)])
    return (scale[0], on[0].astype(float)) if rows is None else (scale, on.astype(float))


def with_tau(data, tau):
    """``data`` with each sigma widened by its discrepancy in quadrature, ``sqrt(sigma^2 + tau^2)``.

    ``tau``: one per channel (C,), or per group and channel (2, C) when ``data`` has ``tau_rows``; with a
    leading draw axis (S, ...) sigma becomes (S, n, C). numpy or jax.
    """
    t = data["tau_on"] * tau
    t = t[..., data["tau_rows"], :] if "tau_rows" in data else t[..., None, :]
    return dict(data, sigma=(data["sigma"] ** 2 + t**2) ** 0.5)


def with_scale(data, s):
    """``data`` with each measured channel's sigma times its noise scale ``s`` (C,), or (S, C) with a draw axis
    (sigma then (S, n, C)); a channel no test measures keeps its stated sigma. numpy or jax.

    ``discrepancy="scale"`` (issue 11): the sigmas a record states may be off by a factor per instrument
    (the off-model suite's true noise is 0.8-1.2 times the stated); unlike tau in quadrature, a factor
    near 1 has no boundary to mix at and leaves a small sigma small. Off by default: on the off-model
    controls it kept a spurious effect in 14 of 40 and failed the gate in 10 (docs/criticism.md, session 30).
    """
    s = 1.0 + data["noise_scale_on"] * (s - 1.0)
    return dict(data, sigma=data["sigma"] * s[..., None, :])


def with_discrepancy(data, draws):
    """``data`` with the sigmas of its learned discrepancy at ``draws`` (sites with or without a leading draw
    axis): :func:`with_tau` or :func:`with_scale`; ``data`` itself without one."""
    if "tau" in draws:
        return with_tau(data, draws["tau"])
    if "noise_scale" in draws:
        return with_scale(data, draws["noise_scale"])
    return data


def at_discrepancy(data, samples):
    """``data`` at the fit's median discrepancy (the score tests' sigma); ``data`` itself without one."""
    medians = {k: np.median(np.reshape(samples[k], (-1,) + np.shape(samples[k])[2:]), 0)
               for k in ("tau", "noise_scale") if k in samples}
    return with_discrepancy(data, medians)


GROUP_NAMES = ("sideswipe", "non_sideswipe")  # the rows of a per-group discrepancy (discrepancy_scale)


def discrepancy_summary(fit_, data):
    """Each measured channel's discrepancy tau (median, 90 % interval, prior scale; SI), or None without one;
    per group, keys ``"<group> <channel>"``; with ``discrepancy="scale"`` each channel's noise scale (median,
    90 % interval, prior sd of its log)."""
    if "noise_scale" in fit_.samples:
        s = np.asarray(fit_.samples["noise_scale"]).reshape(-1, len(I.CHANNELS))
        return {c: {**_median_eti90(s[:, j]), "prior_sd_log": float(data["noise_scale_sd"][j])}
                for j, c in enumerate(I.CHANNELS) if data["noise_scale_on"][j] > 0}
    if "tau" not in fit_.samples:
        return None
    tau = np.asarray(fit_.samples["tau"])
    tau = tau.reshape((-1,) + tau.shape[2:])
    scale, on = np.asarray(data["tau_scale"]), np.asarray(data["tau_on"])
    if "tau_rows" not in data:
        tau, scale, on = tau[:, None], scale[None], on[None]
    out = {}
    for g in range(on.shape[0]):
        for j, c in enumerate(I.CHANNELS):
            if on[g, j] > 0:
                t = tau[:, g, j]
                out[c if "tau_rows" not in data else f"{GROUP_NAMES[g]} {c}"] = {
                    **_median_eti90(t), "prior_scale": float(scale[g, j])}
    return out


def _median_eti90(draws):
    return {"median": float(np.median(draws)), "eti90": [float(q) for q in np.quantile(draws, [0.05, 0.95])]}


def channel_scale(data):
    """The channels' scale: sigma, or for Student-t channels the scale whose sd is sigma (``sqrt((nu-2)/nu)``).

    A measured value's stated sigma keeps its meaning (the sd of its error) under either law; the t's
    heavier tails let one outlying test (the off-model suite has one per database) pull the shared
    effect parameters less (issue 11: the marker offset's misses, docs/criticism.md).
    """
    if "channel_df" not in data:
        return data["sigma"]
    nu = data["channel_df"]
    return data["sigma"] * ((nu - 2.0) / nu) ** 0.5


class ContaminatedNormal:
    """The standardised channel law of ``channels="outlier"``: ``(1 - p) N(0, 1) + p N(0, kappa^2)``.

    A measured value is Normal about its prediction with its stated sigma, except that with probability
    ``p`` it is a gross error of sd ``kappa`` sigma (issue 11: one outlying value per off-model database
    pulled a shared effect's size off its truth). Unlike a Student-t the body is the Normal's: within 2
    sigma (p = 0.05, kappa = 4) the log densities differ by under 0.04, at 3 sigma by 0.59, at 6 sigma
    by 12.5. (p = 0.01, kappa = 10, tried first, made each test's parameters bimodal, fit or gross error,
    and the base fits failed the diagnostics gate: docs/criticism.md.) ``xp``: numpy (``cdf``, ``rvs``,
    :meth:`score`) or jax.numpy (``logpdf`` in the model).
    """

    def __init__(self, p, kappa, xp=np):
        self.p, self.kappa, self.xp = p, kappa, xp

    def _parts(self, x):
        xp, half_log_2pi = self.xp, 0.5 * math.log(2 * math.pi)
        body = xp.log1p(-self.p) - 0.5 * x**2 - half_log_2pi
        gross = xp.log(self.p) - xp.log(self.kappa) - 0.5 * (x / self.kappa) ** 2 - half_log_2pi
        return body, gross

    def logpdf(self, x):
        return self.xp.logaddexp(*self._parts(x))

    def cdf(self, x):
        from scipy.special import ndtr

        return (1 - self.p) * ndtr(x) + self.p * ndtr(x / self.kappa)

    def rvs(self, size, random_state):
        z = random_state.standard_normal(size)
        return z * np.where(random_state.uniform(size=size) < self.p, self.kappa, 1.0)

    def score(self, x):
        """``-d/dx log f(x)``: the location score per sigma, the gross component's share of x's pull removed."""
        from scipy.special import expit

        body, gross = self._parts(x)
        w = expit(body - gross)  # the body's share of the density at x
        return x * (w + (1 - w) / self.kappa**2)

    def information(self):
        """Fisher information of the location per sigma^-2, ``E[score^2]`` (quadrature)."""
        from scipy import integrate

        f = lambda x: self.score(np.asarray(x)) ** 2 * np.exp(self.logpdf(np.asarray(x)))  # noqa: E731
        return 2 * integrate.quad(f, 0, np.inf, limit=200)[0]


def _learned_population(data, mu, u):
    """log density of the tests' mu/mu0 under group populations learned from them (issue 11).

    e is not learned here (by default its Bernstein population is, :func:`_bernstein_e`; ``"learned"``:
    :func:`_learned_e`).
    The sideswipe mu/mu0 gets a Beta whose mean and concentration are learned
    (``population="bernstein"``: a Bernstein mixture, as e's), the non-sideswipe ``1 - 0.03 u``,
    ``u ~ Beta(1, b)``, a learned ``b``; centred on the group priors, sd
    :data:`POPULATION_SD` on the logit mean, log concentration and log b. Why:
    the fixed group priors biased a shared effect's size on databases whose
    mu/mu0 were spread unlike them (a contact moment's lam 0.081 [0.074,
    0.089] for a truth of 0.1, one off-model database; docs/criticism.md).
    Why not e as well: a learned e mean per group mixed slowly on the
    in-model suite (its logit mean at R-hat 1.013-1.025, bulk ESS 180-350;
    centred, non-centred and with a dense block alike; docs/criticism.md).
    With e at its group prior, off model, the contact moment's size was then
    covered in 3 of 10 databases (10 of 10 with e learned too): hence a weak e, then (session 21) the
    Bernstein e population. (Session 18: a learned Beta e still failed the diagnostics gate in 6 of 10
    contact-moment fits under the mixed instrumentation.)
    Each test keeps both mu sites; the one its group does not use is
    Uniform(0, 1) with no factor. An open-group test's ``mu_frac`` has the groups' mixture
    (:func:`_open_group_terms`) and its ``mu_ns_u`` no factor. Returns the summed log density and each
    test's group log-odds given its mu/mu0 (meaningful for open-group tests).
    """
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    if "mu_basis_centre" in data:  # population="bernstein": the sideswipe law a Bernstein mixture (as _bernstein_e)
        shape = (numpyro.sample("mu_basis_logit", dist.Normal(data["mu_basis_centre"], POPULATION_SD).to_event(1)),)
    else:
        shape = _beta_hyperparameters("pop", *data["mu_ab"][0])  # about the sideswipe group prior
    log_b = numpyro.sample("mu_ns_log_b", dist.Normal(jnp.log(data["ns_b"][0]), POPULATION_SD))
    lp, log_odds = _population_density_fn()(data["open_group"], data["sideswipe"], data["logit_p_sideswipe"],
                                            shape, log_b, mu, u)
    if n_pairs(data):  # a vehicle-to-vehicle test is one member of its population: its vehicle-b row is left out
        lp = lp[_population_rows(data)]
    return jnp.sum(lp), log_odds


def _beta_hyperparameters(prefix, a0, b0):
    """The sites ``{prefix}_logit_mean`` and ``{prefix}_log_conc`` of a learned Beta population, centred on
    Beta(a0, b0), sd :data:`POPULATION_SD` each (:func:`_beta_mean_conc` turns them into the Beta)."""
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    return (numpyro.sample(f"{prefix}_logit_mean", dist.Normal(jnp.log(a0 / b0), POPULATION_SD)),
            numpyro.sample(f"{prefix}_log_conc", dist.Normal(jnp.log(a0 + b0), POPULATION_SD)))


def _beta_mean_conc(logit_m, log_c):
    """The Beta of logit mean ``logit_m`` and log concentration ``log_c``."""
    import jax
    import jax.numpy as jnp

    from .distributions import Beta

    m, c = jax.nn.sigmoid(logit_m), jnp.exp(log_c)
    return Beta(m * c, (1.0 - m) * c)


def _population_rows(data):
    """The rows that are members of a population: every row but a vehicle-to-vehicle test's vehicle b
    (a pair is one test; its b row's e and mu/mu0 are prior-only). numpy: static under jit."""
    n = data["obs"].shape[0]
    return np.setdiff1d(np.arange(n), pair_index(n, n_pairs(data))[:, 1])


def _learned_e(data, e):
    """log density of the tests' e under a Beta population learned from them (``e_prior="learned"``).

    Why: with video and load cells only, e is weakly identified per test and a shared effect's size
    leans on its prior. Under issue 11's mixed instrumentation a marker offset's dx came out
    0.413 [0.374, 0.454] m for a truth of 0.35 with e Uniform(0, 1), 0.367 [0.333, 0.403] with e at
    the group prior the data were drawn from (in-model database, seed 100). A learned population
    needs no such knowledge. Mean and concentration centred on the pooled group priors
    (``data["e_centre"]``), sd :data:`POPULATION_SD` on the logit mean and log concentration.
    Not the default: it mixes slowly (in-model mixed databases, marker offset: size covered in 9 of 10
    against 5 with weak e, but the diagnostics gate passed in 1 of 10; docs/criticism.md).
    """
    logit_m, log_c = _beta_hyperparameters("e_pop", *data["e_centre"])
    if n_pairs(data):
        e = e[_population_rows(data)]
    return _e_density_fn()(logit_m, log_c, e)


@functools.lru_cache(maxsize=1)
def _e_density_fn():
    """:func:`_learned_e`'s density, jitted (why: :func:`_loglik_fn`)."""
    import jax
    import jax.numpy as jnp

    def f(logit_m, log_c, e):
        return jnp.sum(_beta_mean_conc(logit_m, log_c).log_prob(e))

    return jax.jit(f)


def bernstein_centre(a0, b0, n_basis=E_BASIS, floor=E_BASIS_FLOOR):
    """Log weights of the Bernstein basis that approximate Beta(a0, b0): the Beta's mass on each
    1/n_basis of [0, 1] (Petrone 1999's Bernstein polynomial prior), with ``floor`` of it spread evenly
    so that no component's weight sits at log 0 (a tail component must still be reachable)."""
    from scipy import stats

    w = np.diff(stats.beta(a0, b0).cdf(np.linspace(0.0, 1.0, n_basis + 1)))
    return np.log((1.0 - floor) * w / w.sum() + floor / n_basis)


def _bernstein_e(data, e):
    """log density of the tests' e under a Bernstein mixture population learned from them
    (``e_prior="bernstein"``): f(e) = sum_j w_j Beta(e; j, J + 1 - j), J = :data:`E_BASIS`, w = softmax of
    logits ``e_basis_logit`` ~ Normal(:func:`bernstein_centre` of the pooled group priors,
    :data:`POPULATION_SD`).

    Why (issue 11): at the mixed instrumentation a shared effect's size follows the shape assumed for e's
    population (docs/criticism.md, sessions 18-19): Uniform(0, 1) biases it, the learned Beta covered but
    did not mix, because its a = mean x concentration went to about 0.2 and the density spiked at e = 0.
    This family takes the data's shape (a spike near 0, a uniform spread) with a bounded density
    (at most J) and logits whose posterior is near Gaussian.
    """
    import numpyro
    import numpyro.distributions as dist

    logits = numpyro.sample("e_basis_logit", dist.Normal(data["e_basis_centre"], POPULATION_SD).to_event(1))
    if n_pairs(data):
        e = e[_population_rows(data)]
    return _bernstein_density_fn()(logits, e)


def bernstein_moments(logits):
    """Mean and variance of the Bernstein mixture of weights softmax(``logits``) (numpy; :func:`_bernstein_e`)."""
    w = np.exp(logits - np.max(logits))
    w = w / w.sum()
    a, b = _bernstein_basis(len(w))
    m_j = a / (a + b)
    second = m_j * (a + 1) / (a + b + 1)  # E[e^2] of each component
    mean = float(w @ m_j)
    return mean, float(w @ second - mean**2)


def _bernstein_basis(n_basis):
    """(a, b) of the Bernstein basis Beta(j, n_basis + 1 - j), j = 1..n_basis (numpy floats)."""
    j = np.arange(1.0, n_basis + 1.0)
    return j, n_basis + 1.0 - j


@functools.lru_cache(maxsize=1)
def _bernstein_density_fn():
    """:func:`_bernstein_e`'s density, jitted (why: :func:`_loglik_fn`)."""
    import jax
    import jax.numpy as jnp

    def f(logits, e):
        return jnp.sum(bernstein_logpdf(logits, e))

    return jax.jit(f)


def bernstein_logpdf(logits, x):
    """log density at each ``x`` of the Bernstein mixture of weights softmax(``logits``) (jax; traceable)."""
    import jax
    from scipy.special import betaln

    from .distributions import beta_logpdf

    a, b = _bernstein_basis(logits.shape[-1])  # numpy: the basis is fixed, its log B(a, b) on the host
    comp = beta_logpdf(x[:, None], a, b, betaln(a, b))  # (tests, basis)
    return jax.nn.logsumexp(jax.nn.log_softmax(logits) + comp, -1)


@functools.lru_cache(maxsize=1)
def _population_density_fn():
    """:func:`_learned_population`'s density per test and group log-odds, jitted (why: :func:`_loglik_fn`); the sideswipe law from
    ``shape``: (logit mean, log concentration) of a Beta, or (Bernstein logits,) (a static pytree length)."""
    import jax
    import jax.numpy as jnp

    from .distributions import Beta

    def f(open_group, sideswipe, logit_p, shape, log_b, mu, u):  # per test: (log density, group log-odds)
        lp_s = _beta_mean_conc(*shape).log_prob(mu) if len(shape) == 2 else bernstein_logpdf(shape[0], mu)
        b = jnp.exp(log_b)
        lp_open, log_odds = _open_group_terms(logit_p, lp_s, _near_one_logpdf(mu, b))
        return jnp.where(open_group, lp_open, jnp.where(sideswipe, lp_s, Beta(1.0, b).log_prob(u))), log_odds

    return jax.jit(f)


def population_ab(samples, data):
    """Per-test Beta (a, b) of e and mu/mu0 and the non-sideswipe b: the group priors, or, where the
    mu/mu0 (or e) population was learned, its posterior medians."""
    n = len(data["sideswipe"])

    def tiled(m, c):  # Beta(mean m, concentration c) for every test
        return np.tile([m * c, (1.0 - m) * c], (n, 1))

    def beta_ab(logit_mean, log_conc):
        return tiled(1.0 / (1.0 + np.exp(-np.median(samples[logit_mean]))), np.exp(np.median(samples[log_conc])))

    if "e_pop_logit_mean" in samples:
        e_ab = beta_ab("e_pop_logit_mean", "e_pop_log_conc")
    elif "e_basis_logit" in samples:  # the Beta of the Bernstein population's moments at the median logits
        e_ab = tiled(*_moment_beta(samples["e_basis_logit"]))
    else:
        e_ab = data["e_ab"]
    if "mu_ns_log_b" not in samples:
        return e_ab, data["mu_ab"], data["ns_b"]
    if "mu_basis_logit" in samples:  # population="bernstein": as e's Bernstein above
        mu_ab = tiled(*_moment_beta(samples["mu_basis_logit"]))
    else:
        mu_ab = beta_ab("pop_logit_mean", "pop_log_conc")
    return e_ab, mu_ab, np.full(n, float(np.exp(np.median(samples["mu_ns_log_b"]))))


def _moment_beta(draws):
    """(mean, concentration) of the Beta with the Bernstein mixture's mean and variance at the draws' median
    logits."""
    mean, var = bernstein_moments(np.median(np.reshape(draws, (-1, E_BASIS)), 0))
    return mean, mean * (1.0 - mean) / var - 1.0


_SAMPLERS = {}


def _sampler(effects, settings, n, mixture=False, pairs=0):
    """One compiled NUTS per (effect set, settings, size, mixture, vehicle-to-vehicle tests): databases of the
    same size reuse it."""
    from numpyro.infer import MCMC, NUTS

    learn_e = settings.e_prior if settings.e_prior in ("learned", "bernstein") else None
    # CONFIRM_THINNING is in the key: a bench that changes it in-process must not get a sampler of the old length
    key = (tuple(id(x) for x in effects), settings.chains, settings.warmup, settings.draws, settings.target_accept, n,
           settings.population, mixture, CONFIRM_THINNING, pairs, learn_e, settings.channels, settings.discrepancy)
    if key not in _SAMPLERS:
        # Shared effect parameters trade off against every test's phi (a moment vs a moved impact
        # centre), mu/mu0 (a moment vs less tangential impulse) and e: one dense mass-matrix block
        # for them mixes. With phi and the non-sideswipe u alone in it, a contact moment's fit on
        # off-model databases failed the gate in 7 of 10 (R-hat of lam 1.015-1.036, also with
        # warmup 1000); with e and the sideswipe mu/mu0 added it passed (issue 11). k and d stay out:
        # most records fix them, and the block's cost grows with its size.
        if settings.population not in POPULATIONS:
            raise InputError(f"population: expected one of {POPULATIONS}, got {settings.population!r}")
        # A confirming fit does not adapt its mass (run_nuts gives it one from a pilot run): numpyro's
        # warm-up re-estimated the 161-dimensional block from windows of 25-100 draws, rank-deficient, and
        # spent 280 000-350 000 leapfrog steps per chain at a step size near 0.007 (bench/bench_check.py,
        # issue 12). The base fit, diagonal, still adapts its mass.
        pilot = _uses_pilot(effects)
        kernel = NUTS(functools.partial(model, effects=effects, population=settings.population, mixture=mixture,
                                        learn_e=learn_e),
                      target_accept_prob=settings.target_accept, dense_mass=_dense_blocks(effects),
                      adapt_mass_matrix=not pilot)
        thin = CONFIRM_THINNING if pilot else BASE_THINNING.get(settings.channels, 1)
        # No numpyro bar: run_nuts runs the chains with inference.run_sequential_loop (one compiled loop for
        # every chain and the pilot), which prints a line before and after instead.
        mcmc = MCMC(kernel, num_warmup=settings.warmup, num_samples=settings.draws * thin, thinning=thin,
                    num_chains=settings.chains, chain_method="sequential", progress_bar=False, jit_model_args=True)
        mcmc.compiled = False
        _SAMPLERS[key] = mcmc
    return _SAMPLERS[key]


def _uses_pilot(effects):
    """Whether a fit takes its fixed mass from a pilot run (a confirming fit; see run_nuts)."""
    return bool(effects)


def _dense_blocks(effects):
    """The sampler's dense mass-matrix blocks (numpyro's ``dense_mass`` list): see :func:`_sampler`."""
    sites = tuple(f"{x.name}.{p.name}" for x in effects for p in x.params)
    return [sites + ("phi_z", "mu_ns_u", "e", "mu_frac")] if sites else []


@dataclass
class Fit:
    """A fitted test-level model and its criticism."""

    effects: tuple
    samples: dict  # site -> (chains, draws, ...)
    pred: np.ndarray  # (S, n, C)
    loglik: np.ndarray  # (S, n): per test
    elpd_i: np.ndarray  # (items,) PSIS-LOO per measured value, in mask order
    pareto_k: np.ndarray  # (items,)
    loo_pit: np.ndarray  # (n, C), NaN where not measured
    ppc_p: np.ndarray  # (n, C) two-sided posterior-predictive p
    z_loo: np.ndarray  # (n, C) standardised LOO residual
    interval90: np.ndarray  # (n, C, 2) posterior-predictive 90 % (with noise)
    diagnostics: dict
    effect_summary: dict = field(default_factory=dict)

    @property
    def elpd(self):
        return float(self.elpd_i.sum())

    @property
    def elpd_se(self):
        return float(math.sqrt(len(self.elpd_i) * np.var(self.elpd_i)))


def fit(data, effects=(), settings=Settings(), *, progress=False):
    """NUTS on the test-level model, then posterior predictive, PSIS-LOO and LOO-PIT."""
    import numpyro

    from .inference import enable_compilation_cache

    numpyro.enable_x64()
    enable_compilation_cache()
    n = data["obs"].shape[0]
    mixture = bool(np.any(data["open_group"]))
    mcmc = _sampler(effects, settings, n, mixture, n_pairs(data))
    run_nuts(mcmc, data, effects, settings, progress)
    samples = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    if mixture:  # each draw's group of an open-group test, from its conditional posterior
        from scipy.special import expit

        log_odds = samples.pop("group_log_odds")
        rng = np.random.default_rng(settings.seed)
        samples["sideswipe_p"] = expit(log_odds)  # P(sideswipe | the draw's mu/mu0): p_sideswipe averages it
        samples["sideswipe_z"] = rng.random(log_odds.shape) < samples["sideswipe_p"]
    diverging = int(np.asarray(mcmc.get_extra_fields()["diverging"]).sum())
    return criticise(data, effects, samples, diverging)


CONFIRM_THINNING = 3  # a confirming fit samples three times its draws and keeps every third (see run_nuts)
# A base fit of contaminated channels samples twice its draws and keeps every second: each test's parameters
# can fit a value or call it a gross error, and at 4 x (500 + 750) the base fit failed the gate in 10 of the
# 20 mixed off-model marker-offset databases, every time by a little (R-hat of mu_ns_u, mu_frac 1.010-1.014,
# bulk ESS 306-394; docs/criticism.md).
BASE_THINNING = {"outlier": 2}
PILOT_SHRINK = 100.0  # pseudo-draws of the Laplace covariance in a confirming fit's mass-matrix estimate


def run_nuts(mcmc, data, effects, settings, progress=False, extra_fields=("diverging",)):
    """Run a check fit's NUTS (:func:`_sampler`) from the Laplace approximation (issue 12).

    The chains start apart around the mode, with the Laplace covariance as the
    initial inverse mass (inference.laplace_start_items). From numpyro's own
    start (unit mass) a base fit spent 80 % of its leapfrog steps in warm-up, a
    confirming fit 87 % (bench/bench_check.py). A confirming fit does not adapt
    its dense block (see _sampler): a pilot warm-up with the Laplace mass gives
    draws whose covariance (second half, shrunk toward the Laplace one) is the
    mass of the real run. The Laplace mass alone left a contact moment's fit at
    R-hat 1.025, bulk ESS 116 (tests/check_databases.py's seed 100). Its trees
    are short (about 31 steps per draw), so it samples :data:`CONFIRM_THINNING`
    times its draws and keeps one in :data:`CONFIRM_THINNING`: on the off-model suite's 10
    contact-moment databases the fits passed the diagnostics in 6 without
    thinning (bulk ESS of lambda down to 261), 7 thinned by 2 and 9 thinned by
    3 (docs/criticism.md); a second pilot did not help. A database with
    open-group tests starts so too since session 22 (one mu/mu0 site per open
    test, :func:`_open_group_terms`): with a site per group its posterior was
    a cross, and from the Laplace start a short run's chains disagreed (R-hat
    of u 1.17); now the full-length fit passes the gate from it
    (bench/bench_check_open.py: min bulk ESS 1431, against 889 from numpyro's start).
    """
    import jax

    from .inference import laplace_start_items, one_blas_thread, run_sequential_loop

    with one_blas_thread():  # the whole run: numpyro's start factorises the dense mass with LAPACK
        init, mass = laplace_start_items(mcmc, data, settings.seed, data["obs"].shape[0], _dense_blocks(effects),
                                         pairs_of(data))
        # numpyro reads the initial mass at each run's init, so one compiled sampler per shape serves every database
        mcmc.sampler._inverse_mass_matrix = mass
        key, pilot_key = jax.random.split(jax.random.PRNGKey(settings.seed))
        if _uses_pilot(effects):  # the sampler was built without mass adaptation (_sampler)
            run_sequential_loop(mcmc, pilot_key, data, init, warmup=True, show_progress=progress, compiled_start=True)
            mcmc.sampler._inverse_mass_matrix = _pilot_mass(_unconstrained(mcmc, data), mass)
            init = mcmc.post_warmup_state.z
            mcmc.post_warmup_state = None  # warm up again: the step size for the new mass
        run_sequential_loop(mcmc, key, data, init, extra_fields=extra_fields, show_progress=progress,
                            compiled_start=True)


def _unconstrained(mcmc, data):
    """The last run's draws (site -> (chains, draws, ...)) in the sampler's unconstrained space.

    Each site's own bijection, as numpyro's (collecting ``z.<site>`` fails on the effects' dotted names).
    """
    import jax.numpy as jnp

    from .inference import site_transforms

    transforms = site_transforms(mcmc.sampler.model, data)
    return {k: np.asarray(transforms[k].inv(jnp.asarray(v)))
            for k, v in mcmc.get_samples(group_by_chain=True).items() if k in transforms}


def _pilot_mass(z, laplace):
    """Inverse mass per block of ``laplace`` from the pilot's unconstrained draws ``z`` (site -> (chains, draws, ...)),
    their second half pooled over chains and shrunk toward the Laplace block."""
    out = {}
    for block, lap in laplace.items():
        x = np.concatenate([np.asarray(z[k])[:, np.shape(z[k])[1] // 2:].reshape(-1, int(np.prod(np.shape(z[k])[2:])))
                            for k in block], axis=1)
        m, lap = len(x), np.asarray(lap)
        est = np.cov(x, rowvar=False) if lap.ndim == 2 else x.var(0, ddof=1)
        out[block] = (m * est + PILOT_SHRINK * lap) / (m + PILOT_SHRINK)
    return out


@functools.lru_cache(maxsize=32)
def _predict_draws(effects):
    import jax

    def one(phys, e, mu, phi, k, d, flat, pairs):
        return predictions(phys, e, mu, phi, k, d, effects, _unpack(effects, flat), pairs.shape[0])

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, 0, 0, 0, None)))


def criticise(data, effects, samples, diverging=0):
    """Everything :class:`Fit` holds, from posterior draws."""
    from numpyro.diagnostics import summary
    from scipy import stats
    from scipy.special import logsumexp

    flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in samples.items()}
    phi = local_params(flat["phi_z"], data["phi_nom"][None], data["phi_sd"][None])
    d = local_params(flat["d_z"], data["d_nom"][None], data["d_sd"][None])
    eff = {f"{x.name}.{p.name}": flat[f"{x.name}.{p.name}"] for x in effects for p in x.params}
    mu = mu_used(flat, data)
    pred = np.asarray(_predict_draws(tuple(effects))(data["phys"], flat["e"], mu, phi, flat["k"], d, eff,
                                                     pairs_of(data)))
    obs, sigma, mask = data["obs"], data["sigma"], data["mask"] > 0
    # The channel law standardised: Normal, Student-t in units of its scale (channel_scale) or the
    # contaminated Normal in units of sigma; the scale each draw's own with a discrepancy: (S, n, C), else (1, n, C)
    if "channel_df" in data:
        law = stats.t(data["channel_df"])
    elif "channel_outlier" in data:
        law = ContaminatedNormal(*np.asarray(data["channel_outlier"]))
    else:
        law = stats.norm()
    scale = channel_scale(with_discrepancy(dict(data, sigma=sigma[None]), flat))
    ts = (obs[None] - pred) / scale
    ll_c = np.where(mask[None], law.logpdf(ts) - np.log(scale), 0.0)
    loglik = ll_c.sum(-1)  # (S, n)
    # Leave one *measurement* out: is each measured value predicted by the test's other
    # measurements and the population? (Leaving a whole test out would send its own
    # parameters back to their prior, and PSIS would fail.)
    n, C = mask.shape
    ii, cc = np.nonzero(mask)
    items = ll_c[:, ii, cc].T  # (items, S)
    lw, khat = _psis(-items)
    elpd_i = logsumexp(lw + items, axis=1)
    w = np.exp(lw)
    t_items = ts[:, ii, cc].T  # (items, S)
    pred_items = pred[:, ii, cc].T
    loo_pit = np.full((n, C), np.nan)
    loo_pit[ii, cc] = np.sum(w * law.cdf(t_items), axis=1)
    mean_loo = np.sum(w * pred_items, axis=1)
    var_loo = np.sum(w * (pred_items - mean_loo[:, None]) ** 2, axis=1)
    z_loo = np.full((n, C), np.nan)
    # against the stated sigma, not the discrepancy's too: the error a missing effect leaves, in the
    # instruments' units, falls when the effect is added whatever tau absorbed
    z_loo[ii, cc] = (obs[ii, cc] - mean_loo) / np.sqrt(sigma[ii, cc] ** 2 + var_loo)
    ppc = law.cdf(ts).mean(0)
    ppc_p = 2 * np.minimum(ppc, 1 - ppc)
    rng = np.random.default_rng(0)
    rep = pred + scale * law.rvs(size=pred.shape, random_state=rng)
    interval = np.stack([np.quantile(rep, 0.05, axis=0), np.quantile(rep, 0.95, axis=0)], -1)
    ppc_p[~mask] = np.nan
    # phi_z, d_z: prior-only where phi or d is fixed; sideswipe_z: a group drawn from the (diagnosed) continuous sites
    sites = [k for k in samples if k not in ("phi_z", "d_z", "sideswipe_z", "sideswipe_p")]
    diagnosed = {k: samples[k] for k in sites}
    for site in ("tau", "noise_scale"):  # a channel no test measures has a prior-only one (its sigma is unchanged)
        if site in samples:
            diagnosed[site] = samples[site][..., np.asarray(data[f"{site}_on"]) > 0]
    summ = summary(diagnosed, group_by_chain=True)
    rhat = {k: float(np.nanmax(summ[k]["r_hat"])) for k in sites}
    ess = {k: float(np.nanmin(summ[k]["n_eff"])) for k in sites}
    # the row (test) where a per-test site mixes worst, so that a failed gate names it
    worst = {k: {"r_hat": int(np.nanargmax(summ[k]["r_hat"])), "ess": int(np.nanargmin(summ[k]["n_eff"]))}
             for k in sites if k in TEST_SITES}
    diagnostics = {"divergences": diverging, "max_r_hat": rhat, "min_ess": ess, "worst_row": worst}
    effect_summary = {}
    for name, draws in eff.items():
        effect_summary[name] = {"mean": float(np.mean(draws)), "median": float(np.median(draws)),
                                "eti90": [float(np.quantile(draws, 0.05)), float(np.quantile(draws, 0.95))]}
    return Fit(tuple(effects), samples, pred, loglik, elpd_i, khat, loo_pit, ppc_p, z_loo, interval, diagnostics,
               effect_summary)


def _psis(log_ratios):
    """Pareto-smoothed importance log weights along the last axis, normalised (arviz-stats)."""
    from arviz_stats.base.array import array_stats
    from scipy.special import logsumexp

    lw, khat = array_stats.psislw(log_ratios, r_eff=1.0, axis=-1)
    lw = np.asarray(lw)
    return lw - logsumexp(lw, axis=-1, keepdims=True), np.asarray(khat)


def diagnostics_problems(fit_, test_ids=None):
    """Diagnostics failures of a check fit (the thresholds of :mod:`bayes_sideswipe.criticism`); with
    ``test_ids`` (one per row), a per-test site's failure names the test where it is worst."""
    from .criticism import ESS_MIN, RHAT_MAX

    d = fit_.diagnostics
    worst = d.get("worst_row", {})

    def where(site, stat):
        return f" at test {test_ids[worst[site][stat]]}" if test_ids is not None and site in worst else ""

    out = []
    if d["divergences"]:
        out.append(f"{d['divergences']} divergent transitions")
    for site, r in d["max_r_hat"].items():
        if not r <= RHAT_MAX:
            out.append(f"R-hat of {site} up to {r:.3f}{where(site, 'r_hat')} (> {RHAT_MAX})")
    for site, e in d["min_ess"].items():
        if not e >= ESS_MIN:
            out.append(f"bulk ESS of {site} down to {e:.0f}{where(site, 'ess')} (< {ESS_MIN})")
    return out


def loo_warnings(fit_):
    """PSIS-LOO reliability (Vehtari et al. 2017: Pareto k > 0.7 means that measurement's LOO is approximate)."""
    bad_k = int(np.sum(fit_.pareto_k > 0.7))
    if bad_k:
        return [f"PSIS-LOO approximate for {bad_k} of {len(fit_.pareto_k)} measurements (Pareto k > 0.7, "
                f"max {float(np.max(fit_.pareto_k)):.2f})"]
    return []


# --------------------------------------------------------------------------
# verdict


def rmse(fit_):
    """Root mean square of the standardised LOO residuals over all measured channels."""
    z = fit_.z_loo[np.isfinite(fit_.z_loo)]
    return float(np.sqrt(np.mean(z**2)))


def verdict(fit_, meta):
    """Where the model fails: flagged (test, channel) items and the binomial test against the nominal rate."""
    from scipy.stats import binom

    arrays = meta["arrays"]
    p_loo = 2 * np.minimum(fit_.loo_pit, 1 - fit_.loo_pit)
    measured = np.isfinite(p_loo)
    flagged = measured & (p_loo < FLAG_P)
    n_items, n_flag = int(measured.sum()), int(flagged.sum())
    p_binom = float(binom.sf(n_flag - 1, n_items, FLAG_P)) if n_flag else 1.0
    by_channel = {c: int(flagged[:, j].sum()) for j, c in enumerate(I.CHANNELS) if measured[:, j].any()}
    by_group = {}
    for g in sorted(set(arrays["group"])):
        sel = np.asarray(arrays["group"]) == g
        by_group[g] = {"flagged": int(flagged[sel].sum()), "items": int(measured[sel].sum()),
                       "rmse": float(np.sqrt(np.nanmean(fit_.z_loo[sel] ** 2)))}
    tests = [{"test_id": arrays["test_id"][i], "channels": [I.CHANNELS[j] for j in np.flatnonzero(flagged[i])]}
             for i in range(flagged.shape[0]) if flagged[i].any()]
    return {"items": n_items, "flagged": n_flag, "expected": FLAG_P * n_items, "p_binomial": p_binom,
            "fails": p_binom < FAIL_P, "by_channel": by_channel, "by_group": by_group, "tests": tests,
            "rmse": rmse(fit_)}


# --------------------------------------------------------------------------
# which effect is missing: score tests and signatures


def _point(fit_, data):
    """Posterior medians of the per-test parameters (natural scale) and effect parameters."""
    s = {k: v.reshape((-1,) + v.shape[2:]) for k, v in fit_.samples.items()}
    phi = local_params(s["phi_z"], data["phi_nom"][None], data["phi_sd"][None])
    d = local_params(s["d_z"], data["d_nom"][None], data["d_sd"][None])
    theta = np.stack([share_pairs(np.median(s["e"], 0), pairs_of(data)), np.median(mu_used(s, data), 0),
                      np.median(phi, 0), np.median(s["k"], 0), np.median(d, 0)], -1)
    current = {f"{x.name}.{p.name}": float(np.median(s[f"{x.name}.{p.name}"])) for x in fit_.effects for p in x.params}
    return theta, current


def _prior_precision(data, samples):
    """Diagonal prior precision of (e, mu/mu0, phi, k, d) per test (the group priors' curvature, or the
    learned populations' at their posterior medians; linearised)."""
    def beta_var(ab):
        a, b = ab[:, 0], ab[:, 1]
        return a * b / ((a + b) ** 2 * (a + b + 1))

    phi_sd = np.maximum(data["phi_sd"], 1e-4)  # a fixed phi: stiff, not singular
    k_sd = np.where(np.asarray(data["phys"]["has_inertia"]), 1e-4, K_PRIOR[1])
    d_sd = np.maximum(data["d_sd"], 1e-4)
    e_ab, mu_ab, b = population_ab(samples, data)
    ns_var = near_one_moments(b)[1]
    z = samples.get("sideswipe_z")  # only the drawn groups are needed, flattened over chains
    flat = {} if z is None else {"sideswipe_z": z.reshape((-1,) + z.shape[2:])}
    sideswipe = np.mean(sideswipe_used(flat, data), 0) > 0.5
    mu_prec = np.where(sideswipe, 1 / beta_var(mu_ab), 1 / ns_var)
    return np.stack([1 / beta_var(e_ab), mu_prec, 1 / phi_sd**2, 1 / k_sd**2,
                     1 / d_sd**2], -1)


@functools.lru_cache(maxsize=64)
def _jacobian_fn(base_effects, candidate, pairs=False):
    """jit-compiled (prediction, J_theta, J_beta) of one candidate (cached: reused across databases).

    Per barrier row: (C,), (C, 5), (C, q). With ``pairs``, per vehicle-to-vehicle
    test instead: (2, C), (2, C, 2, 5) (both vehicles' channels on both rows'
    parameters), (2, C, q).
    """
    import jax

    effects = tuple(base_effects) + (candidate,)
    names = [p.name for p in candidate.params]

    def f(th, beta, phys, base_params):
        p = dict(zip(names, beta))
        return I.predict_vector(dict(phys, d=th[4]), th[0], th[1], th[2], th[3], effects, tuple(base_params) + (p,))

    def g(th, beta, phys, base_params):  # th (2, 5) and phys of vehicles a, b; the test's e, mu/mu0 are a's
        p = dict(zip(names, beta))
        ta, tb = (jax.tree_util.tree_map(lambda x: x[j], phys) for j in (0, 1))
        return I.predict_pair_vector(dict(ta, d=th[0, 4]), dict(tb, d=th[1, 4]), th[0, 0], th[0, 1], th[0, 2], th[1, 2],
                                     th[0, 3], th[1, 3], effects, tuple(base_params) + (p,))

    h = g if pairs else f
    ax = (0, None, 0, None)
    return jax.jit(lambda th, beta, phys, bp: (jax.vmap(h, in_axes=ax)(th, beta, phys, bp),
                                               jax.vmap(jax.jacfwd(h, argnums=0), in_axes=ax)(th, beta, phys, bp),
                                               jax.vmap(jax.jacfwd(h, argnums=1), in_axes=ax)(th, beta, phys, bp)))


def _jacobians(data, base_effects, current, candidate, theta):
    """Standardised residuals r (n, C), the blocks of J_theta and J_beta (n, C, q) at the candidate's null
    (Student-t or contaminated channels: r the pseudo-residuals and the Jacobians scaled, :func:`_pseudo_residuals`).

    A block is ``(rows, J)``: the rows whose parameters interact (one barrier
    test's row; a vehicle-to-vehicle test's two) and their J_theta, (rows x C,
    rows x 5).
    """
    import jax
    import jax.numpy as jnp

    null = jnp.asarray([p.null for p in candidate.params], dtype=jnp.float64)
    base_params = _unpack(base_effects, {k: jnp.asarray(v) for k, v in current.items()})
    theta = jnp.asarray(theta)
    n_p = n_pairs(data)
    nb = theta.shape[0] - 2 * n_p
    head = jax.tree_util.tree_map(lambda x: x[:nb], data["phys"])
    pred, jt, jb = (np.asarray(x) for x in
                    _jacobian_fn(tuple(base_effects), candidate)(theta[:nb], null, head, base_params))
    blocks = [([i], jt[i]) for i in range(nb)]
    if n_p:
        paired = jax.tree_util.tree_map(lambda x: x[nb:].reshape((n_p, 2) + x.shape[1:]), data["phys"])
        pp, pt, pb = (np.asarray(x) for x in _jacobian_fn(tuple(base_effects), candidate, True)(
            theta[nb:].reshape(n_p, 2, 5), null, paired, base_params))
        C = pp.shape[-1]
        pred = np.concatenate([pred, pp.reshape(2 * n_p, C)])
        jb = np.concatenate([jb, pb.reshape(2 * n_p, C, -1)])
        blocks += [(list(rows), J.reshape(2 * C, 10)) for rows, J in zip(pair_index(theta.shape[0], n_p), pt)]
    scale = data["mask"] / data["sigma"]
    r = (data["obs"] - pred) * scale
    r, info = _pseudo_residuals(r, data)
    scale = scale * math.sqrt(info)
    blocks = [(rows, J * scale[rows].reshape(-1)[:, None]) for rows, J in blocks]  # J's rows: (vehicle, channel)
    return r, blocks, jb * scale[..., None]


def _pseudo_residuals(r, data):
    """The channel law's pseudo-residuals of standardised residuals ``r`` and its Fisher information per
    sigma^-2: ``r`` and 1 for Normal channels, :func:`_student_score` or :func:`_outlier_score` otherwise."""
    if "channel_df" in data:  # Student-t channels: the score and information of its location (channel_scale)
        return _student_score(r, float(data["channel_df"]))
    if "channel_outlier" in data:
        return _outlier_score(r, *(float(x) for x in np.asarray(data["channel_outlier"])))
    return r, 1.0


def _student_score(r, nu):
    """Pseudo-residuals and Fisher information (per unit sigma^-2) of Student-t channels with sd sigma.

    A value's log density ``-(nu + 1)/2 log(1 + r^2/(nu - 2))`` in its standardised residual r has
    score ``psi(r) = (nu + 1) r / (nu - 2 + r^2)`` (per sigma) and expected information
    ``c = nu (nu + 1) / ((nu + 3)(nu - 2))``. With the Jacobians scaled by sqrt(c) and r replaced by
    psi(r)/sqrt(c), the Normal-channel formulas of :func:`score_tests` give the t's score statistic
    (U = J' psi, information c J'MJ): an outlying value enters with its bounded psi. The information is
    the t's own: if the errors are in fact Normal, E[psi^2] is 1.44 (nu = 5), not c = 1.25, and the
    statistic is about 15 % too large (liberal); a sandwich variance would not assume the law.
    """
    c = nu * (nu + 1.0) / ((nu + 3.0) * (nu - 2.0))
    return (nu + 1.0) * r / (nu - 2.0 + r**2) / math.sqrt(c), c


@functools.lru_cache(maxsize=8)
def _outlier_information(p, kappa):
    return ContaminatedNormal(p, kappa).information()


def _outlier_score(r, p, kappa):
    """Pseudo-residuals and Fisher information of contaminated channels (:class:`ContaminatedNormal`), as
    :func:`_student_score` for the t: r becomes ``psi(r) / sqrt(c)``, ``c = E[psi^2]`` under the law. A value
    far in the gross component's range enters with ``psi ~ r / kappa^2``; in the body ``psi ~ r`` and c is
    near 1 (0.88 at p = 0.05, kappa = 4), so on outlier-free data the statistic is close to the Normal's."""
    c = _outlier_information(p, kappa)
    return ContaminatedNormal(p, kappa).score(np.asarray(r)) / math.sqrt(c), c


def _efficient(blocks, Jb, prec):
    """Project J_beta off what each test's own parameters (with their prior) can mimic (``blocks``: see
    :func:`_jacobians`)."""
    out = np.empty_like(Jb)
    for rows, Jt in blocks:
        jb = Jb[rows].reshape(-1, Jb.shape[-1])
        A = Jt.T @ Jt + np.diag(prec[rows].reshape(-1))
        out[rows] = (jb - Jt @ np.linalg.solve(A, Jt.T @ jb)).reshape(len(rows), Jb.shape[1], -1)
    return out


def score_tests(fit_, data, candidates):
    """Rank candidate effects by the score (LM) test at their null value; returns a list of dicts, best first."""
    from scipy.stats import chi2

    data = at_discrepancy(data, fit_.samples)  # with a discrepancy, the channels' sd at its posterior median
    theta, current = _point(fit_, data)
    prec = _prior_precision(data, fit_.samples)
    rows = []
    for cand in candidates:
        r, blocks, Jb = _jacobians(data, fit_.effects, current, cand, theta)
        Je = _efficient(blocks, Jb, prec)
        # The efficient score: at the posterior median (not exactly the mode) r keeps a part the
        # tests' own parameters would absorb; projecting it out keeps that part out of the statistic.
        U = np.einsum("ncq,nc->q", Je, r)
        info = np.einsum("ncq,ncp->qp", Jb, Je)  # J_b' M J_b: the efficient information
        info = 0.5 * (info + info.T)
        lm = float(U @ np.linalg.pinv(info, rcond=1e-10) @ U)
        if len(cand.params) == 1 and cand.params[0].null == cand.params[0].low and U[0] < 0:
            lm = 0.0  # one-sided: the data push the parameter below its bound
        cov = np.linalg.pinv(info, rcond=1e-10)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        prior_sd = np.asarray([float(np.sqrt(p.prior.variance)) for p in cand.params])
        # Smallest size detected with 80 % power at alpha = 0.001, per parameter (linearised).
        mde = np.where(np.diag(info) > 0, math.sqrt(NCP_DETECT) * se, np.inf)
        rss = float(np.sum(r**2))
        rows.append({"effect": cand.name, "lm": lm, "df": len(cand.params), "p": float(chi2.sf(lm, len(cand.params))),
                     "explains": lm / rss if rss > 0 else 0.0,
                     "step": {p.name: float(v) for p, v in zip(cand.params, cov @ U)},
                     "mde": {p.name: float(v) for p, v in zip(cand.params, mde)},
                     "detectable": bool(np.any(mde < prior_sd)),
                     "signature": Je.reshape(-1, Je.shape[-1])})
    rows.sort(key=lambda d: (-d["lm"], d["effect"]))
    return rows


def _canonical_correlation(a, b):
    """Largest canonical correlation between the column spaces of a and b (cosine of the smallest angle)."""
    def basis(m):
        u, s, _ = np.linalg.svd(m, full_matrices=False)
        return u[:, s > 1e-9 * max(s.max(), 1e-300)]

    qa, qb = basis(a), basis(b)
    if qa.shape[1] == 0 or qb.shape[1] == 0:
        return float("nan")
    return float(np.clip(np.linalg.svd(qa.T @ qb, compute_uv=False).max(), 0.0, 1.0))


def similarity_matrix(ranking):
    names = [r["effect"] for r in ranking]
    m = np.full((len(names), len(names)), np.nan)
    for i, a in enumerate(ranking):
        for j, b in enumerate(ranking):
            m[i, j] = 1.0 if i == j else _canonical_correlation(a["signature"], b["signature"])
    return names, m


def identifiability(fit_, data, meta, candidates, *, leading=None):
    """Which candidates the instrumentation can detect and tell apart, and which instruments would separate them.

    ``leading``: the candidates to separate (default: the two best by score
    test). Instruments not yet carried by every test are tried one at a time,
    then in pairs, with :data:`bayes_sideswipe.instruments.TYPICAL_SIGMA`.
    """
    import itertools

    ranking = score_tests(fit_, data, candidates)
    names, sim = similarity_matrix(ranking)
    lead = list(leading or [r["effect"] for r in ranking[:2]])
    idx = [names.index(n) for n in lead]

    def assess(ranked, sim_m):
        undetectable = [r["effect"] for r in ranked if not r["detectable"]]
        pairs = [(names[a], names[b], float(sim_m[a, b])) for ai, a in enumerate(idx) for b in idx[ai + 1:]]
        worst = max((v for *_, v in pairs if np.isfinite(v)), default=float("nan"))
        separable = not any(n in undetectable for n in lead) and (not np.isfinite(worst) or worst < SIMILAR)
        return {"undetectable": undetectable, "pairs": pairs, "max_similarity": worst, "separable": separable,
                "mde": {r["effect"]: r["mde"] for r in ranked}}

    now = assess(ranking, sim)
    every, _ = I.present_instruments(meta["arrays"])
    missing = [k for k in I.INSTRUMENTS if k not in every]
    options = []
    for size in (1, 2):
        for combo in itertools.combinations(missing, size):
            arr2 = meta["arrays"]
            for inst in combo:
                arr2 = I.with_instrument(arr2, inst)
            data2 = dict(data, obs=arr2["obs"], sigma=arr2["sigma"], mask=arr2["mask"], phys=I.physics_arrays(arr2))
            # The added channels have no observations: only Jacobians (signatures, MDEs) are used.
            r2 = sorted(score_tests(fit_, data2, candidates), key=lambda d: names.index(d["effect"]))
            option = assess(r2, similarity_matrix(r2)[1])
            option["instruments"] = list(combo)
            options.append(option)
        if any(o["separable"] for o in options):
            break  # a single instrument is enough: do not recommend two
    options.sort(key=lambda o: (not o["separable"], len(o["instruments"]),
                                o["max_similarity"] if np.isfinite(o["max_similarity"]) else 2.0))
    recommend = next((o["instruments"] for o in options if o["separable"]), None)
    return {"ranking": [{k: v for k, v in r.items() if k != "signature"} for r in ranking],
            "similarity": {"effects": names, "matrix": sim.tolist()}, "leading": lead, "now": now,
            "options": options, "recommend": recommend, "instruments_present": every}


def consistent_with_none(sizes):
    """Whether every parameter's 90 % interval contains its null value (``sizes``: name -> eti90, null)."""
    return bool(sizes) and all(s.get("null") is not None and s["eti90"][0] <= s["null"] <= s["eti90"][1]
                               for s in sizes.values())


def conclusion_inputs(ranking, steps, candidates=()):
    """The candidates' results as :func:`decide_conclusion` reads them, in score-rank order.

    Each row: ``effect``, ``lm``, ``p``, ``fit`` (None, or the confirming fit:
    ``added_to`` the effects already in the model, ``elpd_diff``,
    ``elpd_diff_se``, ``kept``) and ``sizes`` (parameter -> ``median``,
    ``eti90``, ``null``; from the final model when kept, else from its own fit).
    """
    nulls = {f"{c.name}.{p.name}": p.null for c in candidates for p in c.params}
    final_sizes = next((s["effect_sizes"] for s in reversed(steps) if s["accepted"]), {})
    fits, model = {}, []
    for s in steps:
        fits[s["effect"]] = ({"added_to": list(model), "elpd_diff": s["elpd_diff"], "elpd_diff_se": s["elpd_diff_se"],
                              "kept": bool(s["accepted"])}, s["effect_sizes"])
        if s["accepted"]:
            model.append(s["effect"])
    rows = []
    for r in ranking:
        f, own = fits.get(r["effect"], (None, {}))
        prefix = r["effect"] + "."
        src = final_sizes if f and f["kept"] else own
        rows.append({"effect": r["effect"], "lm": r["lm"], "p": r["p"], "fit": f,
                     "sizes": {k[len(prefix):]: dict(v, null=nulls.get(k)) for k, v in src.items()
                               if k.startswith(prefix)}})
    return rows


def _pm(f):
    return f"{f['elpd_diff']:+.1f} ± {f['elpd_diff_se']:.1f}"


def _elpd(f):
    return f"ELPD-LOO {_pm(f)}"


def _intervals(sizes):
    return ", ".join(f"{k} {s['eti90'][0]:.3g} to {s['eti90'][1]:.3g} (null {s['null']:.3g})" for k, s in sizes.items())


def decide_conclusion(cands, ident, alpha, rival=None):
    """Which effect, if any, the report names, and whether it can be told apart: a pure function.

    ``cands``: :func:`conclusion_inputs` rows, best score first. ``ident``:
    ``now`` (``separable``, ``max_similarity``, ``undetectable``), ``leading``
    and ``recommend`` of :func:`identifiability`. ``rival``: optional ELPD-LOO
    comparison of the named effect's fit against the runner-up's fit from the
    same model (``effect``, ``elpd_diff``, ``elpd_diff_se``); :func:`run_check`
    makes none. Rules (``docs/criticism.md``, "The conclusion"): only a kept
    effect is named; a kept effect whose every 90 % interval contains its null
    is reported as kept but not named; "distinguishable" needs separable
    signatures, a score gap >= :data:`DECISIVE` and no kept runner-up fit that
    the named fit fails to beat by more than 2 SE.
    """
    kept = [c for c in cands if c["fit"] and c["fit"]["kept"]]
    none_size = [c["effect"] for c in kept if consistent_with_none(c["sizes"])]
    out = {"named": None, "separable": None, "kept": [c["effect"] for c in kept], "consistent_with_none": none_size,
           "runner_up": None, "elpd_vs_runner_up": rival}
    top = cands[0]
    now = ident["now"] if ident else {"separable": True, "max_similarity": float("nan"), "undetectable": []}
    leading = ident["leading"] if ident else [top["effect"]]
    recommend = ident.get("recommend") if ident else None
    x = kept[0] if kept else top
    runner = next((c for c in cands if c["effect"] != x["effect"]), None)
    gap = x["lm"] - (runner["lm"] if runner else 0.0)

    def apart():
        """Why the leading candidates cannot be told apart by their signatures and score gap, or None."""
        if any(n in now["undetectable"] for n in leading):
            why = ", ".join(n for n in leading if n in now["undetectable"]) + \
                " would be absorbed by the tests' own parameters at plausible sizes"
        elif not now["separable"]:
            why = f"their residual signatures have canonical correlation {now['max_similarity']:.2f} (>= {SIMILAR})"
        elif runner is not None and gap < DECISIVE:
            why = f"their score statistics differ by only {gap:.1f} (< {DECISIVE})"
        else:
            return None
        measure = (f"measuring {' and '.join(recommend)} would separate them" if recommend
                   else "no one or two added instruments would separate them")
        return (f"the leading candidates {' and '.join(leading)} cannot be told apart with this "
                f"instrumentation ({why}); {measure}")

    def finish(reason, text, named=None, separable=None, mentioned=()):
        # Every other kept effect is listed, so a second kept effect is never hidden behind the first.
        also = [f"{c['effect']} is kept as well ({_elpd(c['fit'])}"
                + (", but its size is consistent with none" if c["effect"] in none_size else "") + ")"
                for c in kept[1:] if c["effect"] not in mentioned]
        return dict(out, named=named, separable=separable, reason=reason, text="; ".join([text] + also))

    if not kept:
        f = top["fit"]
        tried = f"; adding {top['effect']} does not improve ELPD-LOO by more than 2 SE ({_pm(f)})" if f else ""
        if top["p"] >= alpha:
            return finish("no_effect_indicated", f"no missing effect is indicated (best score-test p = {top['p']:.3g})"
                          + tried)
        # Significant by score test yet not kept: the score test is local and the ELPD decides, so nothing is named.
        text = (f"no effect is named: {top['effect']} ranks first by score test (p = {top['p']:.2g}) but "
                + (f"its confirming fit is not kept ({_elpd(f)}, needs > 2 SE)" if f else "it has no confirming fit"))
        why = apart()
        return finish("not_kept", text + (f"; {why}" if why else ""), separable=False if why else None)

    if runner is not None:
        rf = runner["fit"]
        how = (None if rf is None else "rival" if rf["added_to"] == x["fit"]["added_to"]
               else "added" if x["effect"] in rf["added_to"] else None)
        out["runner_up"] = {"effect": runner["effect"], "fit": how, "kept": rf["kept"] if how else None}
    kept_text = f"{x['effect']} is kept ({_elpd(x['fit'])})"
    why = apart()
    if x["effect"] in none_size:
        text = f"{kept_text}, but its size is consistent with none (90 %: {_intervals(x['sizes'])}), so it is not named"
        return finish("consistent_with_none", text + (f"; {why}" if why else ""), separable=False if why else None)
    if why:
        return finish("cannot_tell_apart", f"{kept_text}, but {why}", separable=False)
    ru = out["runner_up"]
    if ru is None:
        elpd_note = "it is the only candidate"
    elif ru["fit"] == "rival" and ru["kept"]:
        beats = rival is not None and rival["effect"] == runner["effect"] and \
            rival["elpd_diff"] > 2 * rival["elpd_diff_se"]
        if not beats:
            vs = (f"{x['effect']}'s fit beats {runner['effect']}'s only by {_pm(rival)}"
                  if rival is not None and rival["effect"] == runner["effect"] else "the two fits were not compared")
            return finish("elpd_does_not_separate",
                          f"{x['effect']} and {runner['effect']} cannot be told apart by ELPD-LOO: both confirming "
                          f"fits are kept and {vs} (needs > 2 SE)", separable=False, mentioned=(runner["effect"],))
        elpd_note = f"its fit beats {runner['effect']}'s by {_pm(rival)}"
    elif ru["fit"] == "rival":
        elpd_note = f"{runner['effect']}'s own confirming fit is not kept ({_elpd(runner['fit'])})"
    elif ru["fit"] == "added":
        elpd_note = (f"{runner['effect']} added on top of it is "
                     + ("kept too" if ru["kept"] else "not kept") + f" ({_elpd(runner['fit'])})")
    else:
        elpd_note = f"{runner['effect']} had no confirming fit, its score statistic stands in"
    scores = (f"signature correlation {now['max_similarity']:.2f}, score-statistic gap {gap:.0f}; "
              if runner is not None else "")
    return finish("named", f"{x['effect']} is the missing effect the data point to ({_elpd(x['fit'])}); it is "
                  f"distinguishable from the other candidates ({scores}{elpd_note})", named=x["effect"], separable=True,
                  mentioned=(runner["effect"],) if ru and ru["fit"] == "added" else ())


def conclude(ranking, steps, ident, alpha, candidates=()):
    """The report's conclusion: :func:`decide_conclusion` on the ranking and the confirming fits."""
    return decide_conclusion(conclusion_inputs(ranking, steps, candidates), ident, alpha)


# --------------------------------------------------------------------------
# the loop: base model, rank, confirm, history


def compare(new, old):
    """ELPD-LOO difference new - old and its standard error (paired over the measurements)."""
    d = new.elpd_i - old.elpd_i
    return float(d.sum()), float(math.sqrt(len(d) * np.var(d)))


def history_row(label, fit_, meta):
    v = verdict(fit_, meta)
    return {"model": label, "effects": [x.name for x in fit_.effects], "rmse": v["rmse"], "elpd": fit_.elpd,
            "elpd_se": fit_.elpd_se, "flagged": v["flagged"], "items": v["items"], "fails": v["fails"],
            "effect_sizes": fit_.effect_summary, "diagnostics_ok": not diagnostics_problems(fit_),
            "loo_warnings": loo_warnings(fit_)}


def tests_counted(n_rows, pairs):
    """'40 barrier tests', or '12 barrier and 6 vehicle-to-vehicle tests (a row per vehicle)'."""
    barrier = n_rows - 2 * pairs
    if not pairs:
        return f"{barrier} barrier tests"
    return f"{barrier} barrier and {pairs} vehicle-to-vehicle tests (a row per vehicle)"


def run_check(records, candidates, settings=Settings(), *, source="<tests>", progress=False, log=None):
    """Base fit, verdict, score ranking, confirming fits, forward selection; returns a JSON-ready report.

    At each step the best-ranked remaining candidate is fitted; it is kept
    only if ELPD-LOO improves by more than 2 standard errors. The base model
    and every tried model go into ``history``.
    """
    log = log or (lambda *_: None)
    data, meta = prepare(records, settings, source=source)
    ids = meta["arrays"]["test_id"]  # one per row (a vehicle-to-vehicle test's two rows share theirs)
    log(f"fitting the base model on {tests_counted(len(ids), meta['arrays']['n_pairs'])}")
    current = fit(data, (), settings, progress=progress)
    base = current
    history = [history_row("base (rigid-body PIM)", current, meta)]
    steps = []
    remaining = list(candidates)
    ident = identifiability(current, data, meta, remaining) if remaining else None
    first_ranking = ident["ranking"] if ident else []
    for _ in range(settings.max_effects):
        if not remaining:
            break
        ranking = score_tests(current, data, remaining)
        best = ranking[0]
        if steps and best["p"] >= settings.alpha:
            break  # after the first step, only significant candidates are tried
        cand = next(c for c in remaining if c.name == best["effect"])
        log(f"confirming fit with {cand.name}")
        trial = fit(data, current.effects + (cand,), settings, progress=progress)
        d, se = compare(trial, current)
        accepted = d > 2 * se
        row = history_row(" + ".join(["base"] + [x.name for x in trial.effects]), trial, meta)
        row.update(elpd_diff=d, elpd_diff_se=se, accepted=accepted)
        history.append(row)
        steps.append({"effect": cand.name, "ranking": [{k: v for k, v in r.items() if k != "signature"}
                                                       for r in ranking],
                      "elpd_diff": d, "elpd_diff_se": se, "accepted": accepted,
                      "rmse_before": rmse(current), "rmse_after": rmse(trial),
                      "effect_sizes": trial.effect_summary, "discrepancy": discrepancy_summary(trial, data),
                      "diagnostics": diagnostics_problems(trial, ids),
                      "loo_warnings": loo_warnings(trial)})
        if not accepted:
            break
        current = trial
        remaining = [c for c in remaining if c.name != cand.name]
    return {
        "source": source, "priors": meta["priors"], "settings": settings.__dict__,
        "instruments": dict(zip(("every_test", "some_tests"), I.present_instruments(meta["arrays"]))),
        "tests": ids, "vehicle_to_vehicle_tests": meta["arrays"]["n_pairs"],
        "skipped_tests": meta["arrays"]["skipped"], "base": verdict(base, meta),
        "base_diagnostics": diagnostics_problems(base, ids), "final_model": [x.name for x in current.effects],
        "final": verdict(current, meta), "final_diagnostics": diagnostics_problems(current, ids),
        "p_sideswipe": {"base": p_sideswipe(base, data, ids), "final": p_sideswipe(current, data, ids)},
        "discrepancy": {"base": discrepancy_summary(base, data), "final": discrepancy_summary(current, data)},
        "steps": steps, "history": history, "identifiability": ident,
        "conclusion": conclude(first_ranking, steps, ident, settings.alpha, candidates) if candidates else None,
        "_fits": {"base": base, "final": current}, "_meta": meta, "_data": data,
    }

