"""Student-t and contaminated-Normal channels (``channels="student"``, ``"outlier"``; issue 11): one density
in the model, the criticism and the score tests. No sampling: draws from the model's prior stand in for a posterior."""

import math

import numpy as np
import pytest
from scipy import integrate, stats

from bayes_sideswipe import check as C
from bayes_sideswipe.errors import InputError
from check_databases import prior_draws


def _t(nu, loc, sd):  # scipy's Student-t with sd (not scale) sd
    return stats.t(nu, loc=loc, scale=sd * math.sqrt((nu - 2) / nu))


def test_student_score_is_the_t_location_score_with_unit_variance():
    nu, sigma = C.CHANNEL_DF, 0.7
    r = np.linspace(-8.0, 8.0, 33)
    psi, c = C._student_score(r, nu)
    h = 1e-6  # d/d(prediction) of the log density, times sigma, is sqrt(c) * psi
    y = r * sigma
    grad = (_t(nu, h, sigma).logpdf(y) - _t(nu, -h, sigma).logpdf(y)) / (2 * h)
    np.testing.assert_allclose(grad * sigma, math.sqrt(c) * psi, rtol=1e-6, atol=1e-9)
    # the pseudo-residual has variance 1 under its own law (c is the Fisher information per sigma^-2)
    law = _t(nu, 0.0, 1.0)
    var = integrate.quad(lambda x: C._student_score(np.array(x), nu)[0] ** 2 * law.pdf(x), -np.inf, np.inf)[0]
    assert var == pytest.approx(1.0, rel=1e-8)
    assert np.abs(psi).max() < np.abs(r).max() / 4  # an outlying value's pull is bounded
    # Normal channels are the limit: psi -> r and c -> 1
    psi_big, c_big = C._student_score(r, 1e7)
    np.testing.assert_allclose(psi_big, r, rtol=1e-4, atol=1e-6)
    assert c_big == pytest.approx(1.0, abs=1e-6)


def test_outlier_score_is_the_contaminated_location_score_with_unit_variance():
    p, kappa = C.OUTLIER_P, C.OUTLIER_SCALE
    law = C.ContaminatedNormal(p, kappa)
    x = np.linspace(-30.0, 30.0, 61)
    dens = (1 - p) * stats.norm.pdf(x) + p * stats.norm.pdf(x, scale=kappa)
    np.testing.assert_allclose(np.exp(law.logpdf(x)), dens, rtol=1e-12)
    np.testing.assert_allclose(law.cdf(x), (1 - p) * stats.norm.cdf(x) + p * stats.norm.cdf(x, scale=kappa), rtol=1e-12)
    h = 1e-6
    np.testing.assert_allclose(law.score(x), -(law.logpdf(x + h) - law.logpdf(x - h)) / (2 * h), rtol=1e-6, atol=1e-9)
    psi, c = C._outlier_score(x, p, kappa)
    var = integrate.quad(lambda t: C._outlier_score(np.array(t), p, kappa)[0] ** 2 * np.exp(law.logpdf(t)),
                         -np.inf, np.inf, limit=200)[0]
    assert var == pytest.approx(1.0, rel=1e-7)
    # the body is the Normal's, a gross error's pull is small: psi ~ r within 1 sigma, ~ r / kappa^2 far out
    np.testing.assert_allclose(psi[np.abs(x) <= 1] * math.sqrt(c), x[np.abs(x) <= 1], rtol=0.05)
    np.testing.assert_allclose(psi[np.abs(x) >= 8] * math.sqrt(c), x[np.abs(x) >= 8] / kappa**2, rtol=1e-3)
    # replicates follow the law (a share p of them gross errors)
    draws = law.rvs(200_000, np.random.default_rng(0))
    assert stats.kstest(draws, law.cdf).pvalue > 0.01
    assert np.mean(np.abs(draws) > 5) == pytest.approx(p * 2 * stats.norm.sf(5 / kappa), rel=0.15)


@pytest.fixture(scope="module")
def records():
    from bayes_sideswipe import synthetic

    return synthetic.generate(10, seed=5, nuisance="off", level="mixed")[0]


def test_criticism_and_model_use_the_same_channel_density(records):
    """criticise's per-test log likelihood (scipy) is the model's (numpyro's Normal or StudentT) at each draw."""
    totals = {}
    for channels in C.CHANNELS:
        data, _ = C.prepare(records, C.Settings(channels=channels))
        assert ("channel_df" in data) == (channels == "student")
        assert ("channel_outlier" in data) == (channels == "outlier")
        samples = prior_draws(data, C.TEST_SITES)
        fit = C.criticise(data, (), samples)
        flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in samples.items()}
        loglik = C._loglik_fn(())
        for s in (0, 17, 59):
            mu_ns = 1.0 - (1.0 - C.MU_NS_LOW) * flat["mu_ns_u"][s]
            phi = C.local_params(flat["phi_z"][s], data["phi_nom"], data["phi_sd"])
            d = C.local_params(flat["d_z"][s], data["d_nom"], data["d_sd"])
            total = loglik(data, flat["e"][s], flat["mu_frac"][s], mu_ns, phi, flat["k"][s], d, {})
            assert fit.loglik[s].sum() == pytest.approx(float(total), rel=1e-10)
        assert np.all((fit.loo_pit[np.isfinite(fit.loo_pit)] >= 0) & (fit.loo_pit[np.isfinite(fit.loo_pit)] <= 1))
        totals[channels] = fit.loglik.sum()
    assert totals["normal"] != pytest.approx(totals["student"])  # the switch changes the density
    assert totals["normal"] != pytest.approx(totals["outlier"])


@pytest.mark.parametrize("channels", ["student", "outlier"])
def test_score_is_the_gradient_of_the_channel_log_likelihood(records, channels):
    """sum J_beta' r of the score tests (t or contaminated channels) is d/d(beta) of their log likelihood at the
    candidate's null, the per-test parameters held (finite differences through :func:`check.predictions`)."""
    from bayes_sideswipe import effects as E

    cand = E.load_effects(["contact_moment"])[0]
    data, _ = C.prepare(records, C.Settings(channels=channels))
    rng = np.random.default_rng(2)
    n = data["obs"].shape[0]
    theta = np.stack([rng.uniform(0.05, 0.3, n), np.where(data["sideswipe"], rng.uniform(0.2, 0.8, n), 0.99),
                      data["phi_nom"], np.full(n, 1.45), data["d_nom"]], -1)
    r, _, Jb = C._jacobians(data, (), {}, cand, theta)
    score = float(np.einsum("nc,nc->", Jb[..., 0], r))

    def loglik(lam):
        pred = np.asarray(C.predictions(data["phys"], *theta.T, (cand,), ({"lam": lam},)))
        m = data["mask"] > 0
        if channels == "student":
            return _t(C.CHANNEL_DF, pred[m], data["sigma"][m]).logpdf(data["obs"][m]).sum()
        r = (data["obs"][m] - pred[m]) / data["sigma"][m]
        return (C.ContaminatedNormal(C.OUTLIER_P, C.OUTLIER_SCALE).logpdf(r) - np.log(data["sigma"][m])).sum()

    null, h = cand.params[0].null, 1e-6
    assert score == pytest.approx((loglik(null + h) - loglik(null - h)) / (2 * h), rel=1e-5)


def test_unknown_channels_are_refused(records):
    with pytest.raises(InputError, match=r"channels: expected one of \('normal', 'student', 'outlier'\), got 'cauchy'"):
        C.prepare(records, C.Settings(channels="cauchy"))


def test_a_failed_gate_names_the_test_where_a_per_test_site_mixes_worst(records):
    """A check fit's diagnostics say which test's site failed (session 22: the IIHS open-group fit's R-hat of
    mu_frac 1.023 named no test). Draws whose two chains disagree on one test's mu/mu0 only."""
    data, meta = C.prepare(records, C.Settings())
    samples = {k: v.copy() for k, v in prior_draws(data, C.TEST_SITES, n_draws=400).items()}
    ids = meta["arrays"]["test_id"]
    samples["mu_frac"][1, :, 3] = np.clip(samples["mu_frac"][1, :, 3] + 0.3, 0.0, 1.0)  # chain 2 elsewhere
    samples["k"][1, :100, 6] = samples["k"][1, 0, 6]  # chain 2 stuck for a quarter of its draws: low ESS
    fit = C.criticise(data, (), samples)
    problems = C.diagnostics_problems(fit, ids)
    assert any(p.startswith("R-hat of mu_frac") and f"at test {ids[3]} " in p for p in problems), problems
    assert any(p.startswith("bulk ESS of k") and f"at test {ids[6]} " in p for p in problems), problems
    assert not any("at test" in p for p in C.diagnostics_problems(fit))  # without the ids, no names


def test_base_fit_of_contaminated_channels_draws_twice_and_thins():
    """A base fit of ``channels="outlier"`` samples twice its draws and keeps every second (check.BASE_THINNING);
    other base fits keep every draw, and a confirming fit thins by CONFIRM_THINNING whatever the law."""
    from bayes_sideswipe import effects as E

    s = C.Settings(channels="outlier")
    base = C._sampler((), s, 12)
    assert (base.num_samples, base.thinning) == (2 * s.draws, 2)
    assert C._sampler((), C.Settings(), 12).thinning == 1
    confirm = C._sampler(tuple(E.load_effects(["contact_moment"])), s, 12)
    assert (confirm.num_samples, confirm.thinning) == (C.CONFIRM_THINNING * s.draws, C.CONFIRM_THINNING)
