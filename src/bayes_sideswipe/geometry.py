"""Crush-surface geometry of a small-overlap barrier test (Appendix 1).

Fig. A-1: vehicle of overall width ``O_W`` engaging the barrier with overlap
``O_L`` on its left front. The crush surface is idealised as a line, and the
impact centre C lies on it at ``(d cos phi, d sin phi)`` from the CG (vehicle
frame, x forward, y left). ``A_p`` is the mean distance from the front bumper
to the base and to the top of the windshield.

The equations are used exactly as printed. Note that Eq. A1 puts the line
through ``(0, O_W/2)`` and ``(A_p, O_W/2 - O_L)`` in CG-centred coordinates,
i.e. its longitudinal origin is the CG, not the front bumper; this is what
reproduces Table 2 (``phi = 29°`` gives ``d = 1.26 m``), so we keep it.

All lengths in metres, angles in radians. Pure functions of arrays (JAX-
traceable); :func:`impact_centre_distance` validates concrete inputs.
"""

import jax.numpy as jnp
import numpy as np

from . import pim  # noqa: F401  (switches on float64 before any array is made)
from .errors import InputError


def windshield_distance(windshield_base, windshield_top):
    """``A_p``: mean of front-bumper-to-windshield base and top distances (App. 1)."""
    return 0.5 * (windshield_base + windshield_top)


def crush_angle(overlap_length, a_p):
    """Γ from overlap and A_p, Eq. A5: ``Γ = π/2 - atan(O_L / A_p)``."""
    return jnp.pi / 2 - jnp.arctan2(overlap_length, a_p)


def phi_bounds(overall_width, overlap_length, a_p):
    """Open interval of ``phi`` for which C lies on the crush line (Eqs. A3, A4).

    ``0 < d cos phi < A_p`` with C on the line of Eq. A1 means C runs from
    ``(0, O_W/2)`` (``phi -> 90°``) to ``(A_p, O_W/2 - O_L)``.
    """
    lower = jnp.arctan2(overall_width / 2 - overlap_length, a_p)
    return lower, jnp.full_like(jnp.asarray(lower, dtype=float), jnp.pi / 2)


def impact_centre_distance(phi, overall_width, overlap_length, a_p):
    """``d(phi)`` on the crush line, Eq. A2: ``d = A_p O_W / (2 (A_p sin phi + O_L cos phi))``.

    Raises :class:`InputError` for concrete ``phi`` outside :func:`phi_bounds`.
    """
    if not pim._is_traced((phi, overall_width, overlap_length, a_p)):
        for name, value in (("overall_width", overall_width), ("overlap_length", overlap_length), ("a_p", a_p)):
            if not np.all(np.asarray(value) > 0):
                raise InputError(f"{name} must be > 0 m, got {value!r}")
        lo, hi = (np.asarray(b) for b in phi_bounds(overall_width, overlap_length, a_p))
        p = np.asarray(phi)
        if not np.all((p > lo) & (p < hi)):
            raise InputError(
                f"phi = {np.degrees(p)} deg is outside the crush-line bounds of Eqs. A3/A4: "
                f"expected {np.degrees(lo)} < phi < {np.degrees(hi)} deg"
            )
    return crush_line_distance(phi, overall_width, overlap_length, a_p)


def crush_line_distance(phi, overall_width, overlap_length, a_p):
    """Eq. A2 without the bounds check of :func:`impact_centre_distance` (for a sampler's phi, traced or not)."""
    return a_p * overall_width / (2 * (a_p * jnp.sin(phi) + overlap_length * jnp.cos(phi)))


def radius_of_gyration(inertia, mass):
    """``k = sqrt(I / m)`` (Eq. 2)."""
    return jnp.sqrt(inertia / mass)


def scale_inertia(curb_inertia, curb_mass, test_mass):
    """Yaw inertia at test mass with the curb radius of gyration held constant (Eq. 2).

    ``I_test = k^2 m_test`` with ``k^2 = I_curb / m_curb`` ("Calculation of
    Collision Parameters").
    """
    if not pim._is_traced((curb_inertia, curb_mass, test_mass)):
        for name, value in (("curb_inertia", curb_inertia), ("curb_mass", curb_mass), ("test_mass", test_mass)):
            if not np.all(np.asarray(value) > 0):
                raise InputError(f"{name} must be > 0, got {value!r}")
    return curb_inertia / curb_mass * test_mass
