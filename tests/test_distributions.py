"""bayes_sideswipe.distributions.Beta is numpyro's Beta with less code to compile (issue 12)."""

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
import pytest
from scipy import stats

from bayes_sideswipe.distributions import Beta

jax.config.update("jax_enable_x64", True)

A = np.array([0.3, 1.0, 1.0, 2.5, 8.0, 40.0, 900.0])
B = np.array([0.7, 1.0, 3.0, 30.0, 2.0, 60.0, 1200.0])
X = np.array([1e-300, 1e-9, 0.03, 0.5, 0.97, 1 - 1e-12, 0.999])


def test_interior_density_and_gradients_are_numpyros_bit_for_bit():
    ours = lambda a, b, x: Beta(a, b).log_prob(x).sum()  # noqa: E731
    theirs = lambda a, b, x: dist.Beta(a, b).log_prob(x).sum()  # noqa: E731
    for x in X:
        xs = np.full_like(A, x)
        np.testing.assert_array_equal(Beta(A, B).log_prob(xs), dist.Beta(A, B).log_prob(xs))
        for g_ours, g_theirs in zip(jax.grad(ours, (0, 1, 2))(A, B, xs), jax.grad(theirs, (0, 1, 2))(A, B, xs)):
            np.testing.assert_array_equal(g_ours, g_theirs)


@pytest.mark.parametrize("a, b, x", [(1.0, 3.0, 0.0), (2.0, 1.0, 1.0), (1.0, 1.0, 0.0), (2.0, 5.0, 0.0)])
def test_boundary_density_is_the_beta_density(a, b, x):
    got = float(Beta(a, b).log_prob(x))
    want = stats.beta.logpdf(x, a, b)
    if np.isfinite(want):
        assert got == pytest.approx(want, rel=1e-13, abs=1e-13)
    else:
        assert got == want == -np.inf
    assert np.isfinite(float(jax.grad(lambda a_: Beta(a_, b).log_prob(0.5))(a)))


def test_compiled_density_is_much_smaller_than_numpyros():
    """The reason it exists: numpyro's boundary branch compiles jax's betaln wherever the density's value is
    needed (a sampler's potential energy; a gradient alone drops the branch as dead code)."""
    def lines(cls):
        f = jax.value_and_grad(lambda ab, x: cls(ab[0], ab[1]).log_prob(x).sum())
        return jax.jit(f).lower(jnp.ones((2, 5)), jnp.full(5, 0.5)).as_text().count("\n")

    assert lines(Beta) < lines(dist.Beta) / 3, (lines(Beta), lines(dist.Beta))


def test_beta_logpdf_with_its_log_beta_given_is_jaxs_beta_logpdf():
    from jax.scipy.stats import beta as jbeta
    from scipy.special import betaln

    from bayes_sideswipe.distributions import beta_logpdf

    lb = betaln(A, B)
    for x in (-0.1, 0.0, *X, 1.0, 1.5):
        xs = np.full_like(A, x)
        want = jax.jit(jbeta.logpdf)(xs, A, B)
        got = jax.jit(beta_logpdf)(xs, A, B, lb)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)  # scipy's and jax's betaln: a few ulp apart
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
    assert np.isnan(float(beta_logpdf(0.5, -1.0, 2.0, 0.0)))
