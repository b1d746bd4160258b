"""numpyro distributions with numpyro's densities and less code to compile (issue 12).

numpyro's ``Beta.log_prob`` computes its boundary branch (``x`` exactly 0 or
1) on every call and keeps it only where ``x`` is on the boundary; that branch
calls ``jax.scipy.special.betaln``, whose 1100-1400 lines of StableHLO were
58 % of the check model's log density (6301 lines; 2376 without them) and
half of its gradient's compile time. Off the boundary numpyro's value is its
Dirichlet's, which this Beta keeps unchanged, so the densities, gradients and
samplers' draws are numpyro's bit for bit; on the boundary ``log B(a, b)`` is
``lgamma a + lgamma b - lgamma(a + b)`` (a few ulp from ``betaln``).
"""

import jax
import jax.numpy as jnp
import numpyro.distributions as dist
from jax.scipy.special import gammaln, xlog1py, xlogy
from numpyro.distributions.util import validate_sample


class Beta(dist.Beta):
    """``numpyro.distributions.Beta`` without ``betaln`` in its compiled log density (see the module)."""

    @validate_sample
    def log_prob(self, value):
        a, b = self.concentration1, self.concentration0
        # numpyro's double where: the gradient flows through the interior value only
        is_boundary = (value == 0.0) | (value == 1.0)
        safe_value = jnp.where(is_boundary, 0.5, value)
        safe_complement = jnp.where(is_boundary, 0.5, 1.0 - value)
        interior = self._dirichlet.log_prob(jnp.stack([safe_value, safe_complement], axis=-1))
        boundary = xlogy(a - 1.0, value) + xlogy(b - 1.0, 1.0 - value) - (gammaln(a) + gammaln(b) - gammaln(a + b))
        return jnp.where(is_boundary, jax.lax.stop_gradient(boundary), interior)


def beta_logpdf(x, a, b, log_beta):
    """``jax.scipy.stats.beta.logpdf(x, a, b)`` with ``log B(a, b)`` given (``scipy.special.betaln``).

    For a Beta whose ``a, b`` are data: its ``betaln`` (1138 lines of StableHLO,
    a third of a reconstruction's log density) is computed once on the host,
    not compiled into the sampler. jax's operations otherwise, in its order;
    scipy's ``log B`` is a few ulp from the one XLA compiled, so a
    reconstruction's draws change (not their distribution).
    """
    log_linear = xlogy(a - 1.0, x) + xlog1py(b - 1.0, -x)
    result = jnp.where((x > 1.0) | (x < 0.0), -jnp.inf, -log_beta + log_linear)
    return jnp.where((a <= 0.0) | (b <= 0.0), jnp.nan, result)
