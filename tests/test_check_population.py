"""The Bernstein mixture population of e (``e_prior="bernstein"``; issue 11): its centre, moments and density."""

import numpy as np
import pytest
from scipy import integrate, stats

from bayes_sideswipe import check as C


@pytest.mark.parametrize("a0, b0", [(0.4, 2.7), (2.0, 5.0), (1.0, 1.0)])
def test_the_centre_is_the_betas_mass_per_bin_with_a_floor(a0, b0):
    logits = C.bernstein_centre(a0, b0)
    w = np.exp(logits)
    assert w.shape == (C.E_BASIS,) and w.sum() == pytest.approx(1.0)
    assert w.min() >= C.E_BASIS_FLOOR / C.E_BASIS * (1 - 1e-12)  # every component reachable
    mass = np.diff(stats.beta(a0, b0).cdf(np.linspace(0, 1, C.E_BASIS + 1)))
    np.testing.assert_allclose(w, (1 - C.E_BASIS_FLOOR) * mass + C.E_BASIS_FLOOR / C.E_BASIS)
    if a0 == b0 == 1.0:  # Uniform(0, 1) is the equal-weight mixture exactly
        np.testing.assert_allclose(w, 1.0 / C.E_BASIS)


def test_density_integrates_to_one_and_its_moments_are_bernstein_moments():
    logits = np.random.default_rng(0).normal(size=C.E_BASIS)
    density = C._bernstein_density_fn()

    def f(e):
        return float(np.exp(density(logits, np.array([e]))))

    total = integrate.quad(f, 0, 1)[0]
    mean = integrate.quad(lambda e: e * f(e), 0, 1)[0]
    second = integrate.quad(lambda e: e * e * f(e), 0, 1)[0]
    assert total == pytest.approx(1.0, abs=1e-9)
    m, v = C.bernstein_moments(logits)
    assert m == pytest.approx(mean, abs=1e-9)
    assert v == pytest.approx(second - mean**2, abs=1e-9)
    # The density of several tests is the sum of their log densities.
    e = np.array([0.05, 0.3, 0.9])
    assert float(density(logits, e)) == pytest.approx(sum(np.log(f(x)) for x in e))


def test_population_ab_of_bernstein_draws_is_the_moment_matched_beta():
    """The score tests' e precision (population_ab) takes the Beta with the mixture's mean and variance at
    the median logits."""
    logits = C.bernstein_centre(0.4, 2.7) + np.array([0.5, 0, -0.3, 0, 0.2, 0, 0, -1.0])
    draws = logits + 0.01 * np.random.default_rng(1).standard_normal((2, 300, C.E_BASIS))
    data = {"sideswipe": np.array([True, False, True]), "e_ab": np.ones((3, 2)), "mu_ab": np.ones((3, 2)),
            "ns_b": np.ones(3)}
    e_ab, mu_ab, ns_b = C.population_ab({"e_basis_logit": draws}, data)
    mean, var = C.bernstein_moments(np.median(draws.reshape(-1, C.E_BASIS), 0))
    a, b = e_ab[0]
    assert e_ab.shape == (3, 2) and np.all(e_ab == e_ab[0])
    assert a / (a + b) == pytest.approx(mean) and a * b / ((a + b) ** 2 * (a + b + 1)) == pytest.approx(var)
    assert mu_ab is data["mu_ab"] and ns_b is data["ns_b"]  # mu/mu0 not learned here: the group priors


def test_the_bernstein_population_is_the_models_e_factor():
    """e_prior="bernstein" puts the logits' site and its density of the tests' e in the model (and nothing
    of it under the other e priors, whose data and compiled fits stay as they were)."""
    import numpyro
    from numpyro import handlers

    from bayes_sideswipe import synthetic

    records, _ = synthetic.generate(12, seed=3, nuisance="off")
    data, _ = C.prepare(records, C.Settings(e_prior="bernstein"))
    np.testing.assert_allclose(data["e_basis_centre"], C.bernstein_centre(*data["e_centre"]))
    assert "e_basis_centre" not in C.prepare(records, C.Settings(e_prior="learned"))[0]
    with numpyro.validation_enabled():
        tr = handlers.trace(handlers.seed(C.model, 0)).get_trace(data, (), "learned", learn_e="bernstein")
    logits, e = tr["e_basis_logit"]["value"], tr["e"]["value"]
    assert logits.shape == (C.E_BASIS,)
    assert float(tr["e_population"]["fn"].log_factor) == pytest.approx(float(C._bernstein_density_fn()(logits, e)))
    other = handlers.trace(handlers.seed(C.model, 0)).get_trace(data, (), "learned", learn_e="learned")
    assert "e_basis_logit" not in other and "e_pop_logit_mean" in other


def test_population_bernstein_is_the_sideswipe_mu_law_and_moment_matched_for_the_score_tests():
    """population="bernstein": the sideswipe tests' mu/mu0 under a Bernstein mixture (logits about the sideswipe
    group prior's bins), the non-sideswipe u under Beta(1, b) as with "learned"; population_ab takes the
    mixture's moment-matched Beta."""
    from numpyro import handlers

    from bayes_sideswipe import synthetic

    records, _ = synthetic.generate(12, seed=4, nuisance="off")
    data, _ = C.prepare(records, C.Settings(population="bernstein"))
    np.testing.assert_allclose(data["mu_basis_centre"], C.bernstein_centre(*data["mu_ab"][0]))
    assert "mu_basis_centre" not in C.prepare(records, C.Settings())[0]
    tr = handlers.trace(handlers.seed(C.model, 1)).get_trace(data, (), "bernstein")
    assert "pop_logit_mean" not in tr and tr["mu_basis_logit"]["value"].shape == (C.E_BASIS,)
    logits, mu, u = (np.asarray(tr[k]["value"]) for k in ("mu_basis_logit", "mu_frac", "mu_ns_u"))
    b = float(np.exp(tr["mu_ns_log_b"]["value"]))
    w = np.exp(logits) / np.exp(logits).sum()
    a_j, b_j = np.arange(1, C.E_BASIS + 1), C.E_BASIS - np.arange(C.E_BASIS)
    mix = np.log([w @ stats.beta(a_j, b_j).pdf(x) for x in mu])
    ss = data["sideswipe"]
    expected = mix[ss].sum() + stats.beta(1.0, b).logpdf(u[~ss]).sum()
    assert float(tr["population"]["fn"].log_factor) == pytest.approx(expected, rel=1e-10)
    draws = {"mu_basis_logit": np.tile(logits, (2, 5, 1)), "mu_ns_log_b": np.full((2, 5), np.log(b))}
    _, mu_ab, ns_b = C.population_ab(draws, data)
    mean, var = C.bernstein_moments(logits)
    a, bb = mu_ab[0]
    assert a / (a + bb) == pytest.approx(mean) and a * bb / ((a + bb) ** 2 * (a + bb + 1)) == pytest.approx(var)
    np.testing.assert_allclose(ns_b, b)
