"""check's model discrepancy (``Settings.discrepancy``; issue 11): an extra sd per channel (or per channel and
group), learned, added to each sigma in quadrature in the model, the criticism and the score tests; or
(``"scale"``) a learned factor on each channel's sigma."""

import numpy as np
import pytest
from scipy import stats

from bayes_sideswipe import check as C
from bayes_sideswipe import instruments as I
from bayes_sideswipe.errors import InputError
from check_databases import prior_draws

SITES = C.TEST_SITES + ("tau",)  # the model's sites that prior_draws stands in for


@pytest.fixture(scope="module")
def records():
    from bayes_sideswipe import synthetic

    return synthetic.generate(10, seed=5, nuisance="off", level="mixed")[0]


def test_prior_scale_is_each_measured_channels_median_sigma(records):
    data, _ = C.prepare(records, C.Settings(discrepancy="channel"))
    off, _ = C.prepare(records, C.Settings())
    assert "tau_scale" not in off  # the default model has no tau site, its data and compiled fits unchanged
    sigma, mask = data["sigma"], data["mask"] > 0
    for j, c in enumerate(I.CHANNELS):
        if mask[:, j].any():
            assert data["tau_on"][j] == 1 and data["tau_scale"][j] == np.median(sigma[mask[:, j], j]), c
        else:  # measured by no test ("mixed" has no gyro or accelerometer): no discrepancy
            assert data["tau_on"][j] == 0, c
    assert data["tau_on"].sum() < len(I.CHANNELS)
    wide = C.with_tau(data, np.full(len(I.CHANNELS), 0.3))["sigma"]
    on = data["tau_on"] > 0
    np.testing.assert_allclose(wide[:, on], np.sqrt(sigma[:, on] ** 2 + 0.09))
    np.testing.assert_array_equal(wide[:, ~on], sigma[:, ~on])


@pytest.mark.parametrize("by", ["channel", "group"])
def test_criticism_uses_each_draws_widened_sigma_as_the_model_does(records, by):
    """criticise's per-test log likelihood is the Normal with sd sqrt(sigma^2 + tau^2) of each draw's tau (the
    row's group's with ``"group"``), which is the model's likelihood (``_loglik_fn`` on :func:`check.with_tau`'s
    data)."""
    data, _ = C.prepare(records, C.Settings(discrepancy=by))
    samples = prior_draws(data, SITES)
    assert samples["tau"].shape == (2, 30) + ((2,) if by == "group" else ()) + (len(I.CHANNELS),)
    fit = C.criticise(data, (), samples)
    flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in samples.items()}
    m = data["mask"] > 0
    group = np.where(data["sideswipe"], 0, 1)
    loglik = C._loglik_fn(())
    for s in (0, 17, 59):
        mu_ns = 1.0 - (1.0 - C.MU_NS_LOW) * flat["mu_ns_u"][s]
        phi = C.local_params(flat["phi_z"][s], data["phi_nom"], data["phi_sd"])
        d = C.local_params(flat["d_z"][s], data["d_nom"], data["d_sd"])
        wide = C.with_tau(data, flat["tau"][s])
        total = loglik(wide, flat["e"][s], flat["mu_frac"][s], mu_ns, phi, flat["k"][s], d, {})
        assert fit.loglik[s].sum() == pytest.approx(float(total), rel=1e-10)
        tau = data["tau_on"] * flat["tau"][s]
        extra = tau[group] if by == "group" else tau[None, :]  # (n, C): each row's own
        sd = np.sqrt(data["sigma"] ** 2 + extra**2)
        by_hand = stats.norm(fit.pred[s][m], sd[m]).logpdf(data["obs"][m]).sum()
        assert fit.loglik[s].sum() == pytest.approx(by_hand, rel=1e-10)
    # tau is diagnosed (R-hat, ESS) where it acts
    assert "tau" in fit.diagnostics["max_r_hat"] and "tau" in fit.diagnostics["min_ess"]


def test_a_group_discrepancy_has_each_groups_scale_and_needs_every_group(records):
    data, _ = C.prepare(records, C.Settings(discrepancy="group"))
    sigma, mask = data["sigma"], data["mask"] > 0
    assert data["tau_scale"].shape == data["tau_on"].shape == (2, len(I.CHANNELS))
    for g, rows in enumerate((data["sideswipe"], ~data["sideswipe"])):
        assert rows.any()
        for j in range(len(I.CHANNELS)):
            sel = rows & mask[:, j]
            assert data["tau_on"][g, j] == float(sel.any())
            if sel.any():
                assert data["tau_scale"][g, j] == np.median(sigma[sel, j])
    open_records = records.assign(group=[None] + list(records.group[1:]))
    with pytest.raises(InputError, match=r"column 'group' is missing for test\(s\) \['SYN005-001'\].*discrepancy "
                                         r"'group'"):
        C.prepare(open_records, C.Settings(discrepancy="group"))
    C.prepare(open_records, C.Settings(discrepancy="channel"))  # one per channel needs no group
    with pytest.raises(InputError, match=r"discrepancy: expected one of \('', 'channel', 'group', 'scale'\), got 'test'"):
        C.prepare(records, C.Settings(discrepancy="test"))


def test_a_noise_scale_multiplies_each_measured_channels_sigma(records):
    data, _ = C.prepare(records, C.Settings(discrepancy="scale"))
    assert "tau_scale" not in data
    measured = (data["mask"] > 0).any(0)
    np.testing.assert_array_equal(data["noise_scale_on"], measured.astype(float))
    assert 0 < measured.sum() < len(I.CHANNELS)  # "mixed": no gyro or accelerometer
    np.testing.assert_array_equal(data["noise_scale_sd"], C.NOISE_SCALE_SD)
    s = np.linspace(0.7, 1.5, len(I.CHANNELS))
    wide = C.with_scale(data, s)["sigma"]
    np.testing.assert_allclose(wide[:, measured], data["sigma"][:, measured] * s[measured], rtol=1e-15)
    np.testing.assert_array_equal(wide[:, ~measured], data["sigma"][:, ~measured])
    draws = C.with_scale(dict(data, sigma=data["sigma"][None]), np.stack([s, 1 / s]))["sigma"]  # a draw axis
    assert draws.shape == (2,) + data["sigma"].shape
    np.testing.assert_allclose(draws[1][:, measured], data["sigma"][:, measured] / s[measured], rtol=1e-15)


@pytest.fixture(scope="module")
def scale_draws(records):
    """Prior draws standing in for a posterior of the noise-scale model, and their criticism."""
    data, _ = C.prepare(records, C.Settings(discrepancy="scale"))
    samples = prior_draws(data, C.TEST_SITES + ("noise_scale",))
    return data, samples, C.criticise(data, (), samples)


def test_criticism_uses_each_draws_noise_scale_as_the_model_does(scale_draws):
    """With ``discrepancy="scale"``, criticise's log likelihood is the Normal with sd sigma times each draw's
    noise scale, the model's likelihood (``_loglik_fn`` on :func:`check.with_scale`'s data); the scale is
    diagnosed and summarised where a test measures its channel."""
    data, samples, fit = scale_draws
    assert samples["noise_scale"].shape == (2, 30, len(I.CHANNELS))
    flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in samples.items()}
    m = data["mask"] > 0
    for s in (0, 17, 59):
        mu_ns = 1.0 - (1.0 - C.MU_NS_LOW) * flat["mu_ns_u"][s]
        phi = C.local_params(flat["phi_z"][s], data["phi_nom"], data["phi_sd"])
        d = C.local_params(flat["d_z"][s], data["d_nom"], data["d_sd"])
        total = C._loglik_fn(())(C.with_scale(data, flat["noise_scale"][s]), flat["e"][s], flat["mu_frac"][s], mu_ns,
                                 phi, flat["k"][s], d, {})
        assert fit.loglik[s].sum() == pytest.approx(float(total), rel=1e-10)
        factor = np.where(data["noise_scale_on"] > 0, flat["noise_scale"][s], 1.0)
        by_hand = stats.norm(fit.pred[s][m], (data["sigma"] * factor)[m]).logpdf(data["obs"][m]).sum()
        assert fit.loglik[s].sum() == pytest.approx(by_hand, rel=1e-10)
    assert "noise_scale" in fit.diagnostics["max_r_hat"]
    summary = C.discrepancy_summary(fit, data)
    assert set(summary) == {c for c, on in zip(I.CHANNELS, data["noise_scale_on"]) if on}
    j = I.CHANNELS.index("video_vy")
    assert summary["video_vy"]["median"] == pytest.approx(np.median(flat["noise_scale"][:, j]))


def test_score_tests_take_the_fits_median_noise_scale(scale_draws):
    from bayes_sideswipe import effects as E

    data, samples, fit = scale_draws
    median = np.median(samples["noise_scale"].reshape(-1, len(I.CHANNELS)), 0)
    cands = E.load_effects(["contact_moment", "tire_impulse"])
    by_hand = dict(data, sigma=data["sigma"] * np.where(data["noise_scale_on"] > 0, median, 1.0))
    got = {r["effect"]: r["lm"] for r in C.score_tests(fit, data, cands)}
    plain = C.criticise(data, (), {k: v for k, v in samples.items() if k != "noise_scale"})
    want = {r["effect"]: r["lm"] for r in C.score_tests(plain, by_hand, cands)}
    assert got == pytest.approx(want, rel=1e-12)
    assert got != pytest.approx({r["effect"]: r["lm"] for r in C.score_tests(plain, data, cands)}, rel=1e-3)


def test_score_tests_take_the_fits_median_discrepancy(records):
    from bayes_sideswipe import effects as E

    data, _ = C.prepare(records, C.Settings(discrepancy="channel"))
    samples = prior_draws(data, SITES)
    fit = C.criticise(data, (), samples)
    median = np.median(samples["tau"].reshape(-1, len(I.CHANNELS)), 0)
    cands = E.load_effects(["contact_moment", "tire_impulse"])
    by_hand = dict(data, sigma=np.sqrt(data["sigma"] ** 2 + (data["tau_on"] * median) ** 2))
    got = {r["effect"]: r["lm"] for r in C.score_tests(fit, data, cands)}
    plain = C.criticise(data, (), {k: v for k, v in samples.items() if k != "tau"})
    want = {r["effect"]: r["lm"] for r in C.score_tests(plain, by_hand, cands)}
    assert got == pytest.approx(want, rel=1e-12)
    assert got != pytest.approx({r["effect"]: r["lm"] for r in C.score_tests(plain, data, cands)}, rel=1e-3)


def _fit_base(records, truth, discrepancy):
    """The base model with ``discrepancy`` fitted to ``records`` (4 x (300 + 400)); its diagnostics must pass."""
    settings = C.Settings(phi_prior_sd=truth["phi_prior_sd"], chains=4, warmup=300, draws=400, discrepancy=discrepancy)
    data, meta = C.prepare(records, settings)
    fit = C.fit(data, (), settings)
    assert not C.diagnostics_problems(fit), C.diagnostics_problems(fit)
    return data, meta, fit


@pytest.mark.slow
def test_an_unstated_noise_on_one_channel_is_learned_as_that_channels_discrepancy():
    """Off-model tests (synthetic nuisance "off") whose video vy carries an extra error of sd 0.4 m/s that no
    sigma states (stated 0.2): the fitted discrepancy of vy covers 0.4, the other channels' stay small, and
    the LOO-PIT flags of vy are near the nominal rate. Out of model: the check's nuisance priors are not the
    generator's."""
    from bayes_sideswipe import synthetic

    records, truth = synthetic.generate(16, seed=11, nuisance="off", level="full")
    rng = np.random.default_rng(4)
    records = records.assign(vy_post=records.vy_post + rng.normal(0.0, 0.4, len(records)))
    data, meta, fit = _fit_base(records, truth, "channel")
    taus = C.discrepancy_summary(fit, data)
    lo, hi = taus["video_vy"]["eti90"]
    assert lo <= 0.4 <= hi and lo > 0.2, taus["video_vy"]
    others = [t["median"] / t["prior_scale"] for c, t in taus.items() if c != "video_vy"]
    assert max(others) < taus["video_vy"]["median"] / taus["video_vy"]["prior_scale"] / 2, taus
    assert C.verdict(fit, meta)["by_channel"]["video_vy"] <= 2


@pytest.mark.slow
def test_a_misstated_sigma_is_learned_as_that_channels_noise_scale():
    """Off-model tests (synthetic nuisance "off": every instrument's true noise already 0.8-1.2 times its
    stated sigma, unknown to the fit) whose video vy noise is made 1.6 times its stated sigma: the fitted
    noise scale of vy covers 1.6 and exceeds 1, and no other channel's median is as large."""
    from bayes_sideswipe import synthetic

    records, truth = synthetic.generate(24, seed=11, nuisance="off", level="full")
    rng = np.random.default_rng(4)
    already = truth["sigma_scale"]["video"]  # the generator's own factor on the video noise
    extra = records.sigma_vy * np.sqrt(1.6**2 - already**2)
    records = records.assign(vy_post=records.vy_post + extra * rng.standard_normal(len(records)))
    data, meta, fit = _fit_base(records, truth, "scale")
    scales = C.discrepancy_summary(fit, data)
    lo, hi = scales["video_vy"]["eti90"]
    assert lo <= 1.6 <= hi and lo > 1.0, scales["video_vy"]
    assert max(s["median"] for c, s in scales.items() if c != "video_vy") < scales["video_vy"]["median"], scales
    assert C.verdict(fit, meta)["by_channel"]["video_vy"] <= 2
