"""Hertz contact ellipse of a wheel on its rail (docs/contact.md §4, the patch's semi-axes).

The semi-axes ``a`` (rolling direction) and ``b`` (lateral) of the contact ellipse from the
normal load, the principal relative curvatures and the elastic constants, with Hertz's
coefficients ``m, n`` from the complete elliptic integrals, tabulated once at import over the
curvature angle and interpolated (:func:`hertz_m_n`). Used once per parameter set by
:func:`railjax.model.creep.contact_patch` and per table cell by the profile geometry.

References:
    K. L. Johnson, "Contact Mechanics", Cambridge University Press, 1985, §4.2.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from railjax.model.interp import hermite_uniform


# ----------------------------------------------------------------------------------------------
# Hertz ellipse: m, n from the complete elliptic integrals (Johnson 1985, §4.2).
# ----------------------------------------------------------------------------------------------
def _complete_elliptic_np(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Complete elliptic integrals K(e), E(e) for e = sqrt(1 - g^2), by the AGM (numpy)."""
    a = np.ones_like(g)
    b = np.array(g, dtype=np.float64)
    c = np.sqrt(1.0 - g**2)
    weight = 0.5
    total = weight * c**2
    for _ in range(40):  # quadratic convergence: far more than enough in float64
        a, b, c = 0.5 * (a + b), np.sqrt(a * b), 0.5 * (a - b)
        weight *= 2.0
        total = total + weight * c**2
    k_int = np.pi / (2.0 * a)
    return k_int, k_int * (1.0 - total)


def _hertz_of_ratio_np(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hertz ellipse of semi-axis ratio g = b/a <= 1 (a along the smaller curvature sum A).

    Returns (cos(theta), m, n) with cos(theta) = (B - A)/(A + B), from Johnson (1985) eq. 4.39:
    B/A = ((a/b)^2 E - K)/(K - E), and A + B = 3 N E(e) / (2 pi a b^2 E*), which gives
    a = m k, b = n k with m^3 = 2 E / (pi g^2), n^3 = 2 E g / pi and
    k^3 = 3 N (1 - nu^2) / (2 E_young (A + B)) for two bodies of the same steel.
    """
    k_int, e_int = _complete_elliptic_np(g)
    cos_theta = (e_int * (1.0 + g**2) - 2.0 * k_int * g**2) / (e_int * (1.0 - g**2))
    m = np.cbrt(2.0 * e_int / (np.pi * g**2))
    n = np.cbrt(2.0 * e_int * g / np.pi)
    return cos_theta, m, n


def _hertz_m_n_np(cos_theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Invert cos(theta) -> g by bisection (cos(theta) decreases in g), return m, n (numpy)."""
    cos_theta = np.asarray(cos_theta, dtype=np.float64)
    lo = np.full_like(cos_theta, 1e-6)
    hi = np.full_like(cos_theta, 1.0 - 1e-14)
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        c_mid, _, _ = _hertz_of_ratio_np(mid)
        too_flat = c_mid > cos_theta  # ellipse still too elongated: g must grow
        lo = np.where(too_flat, mid, lo)
        hi = np.where(too_flat, hi, mid)
    _, m, n = _hertz_of_ratio_np(0.5 * (lo + hi))
    small = cos_theta < 1e-9  # circle: theta = 90 deg exactly
    return np.where(small, 1.0, m), np.where(small, 1.0, n)


def _signed_axis_np(t: np.ndarray) -> np.ndarray:
    """f(t) = (semi-axis along x) / k for t = arcsin((B - A)/(A + B)) [rad] (numpy).

    t >= 0: A <= B, the x axis carries the smaller curvature sum, a = m k; t < 0: a = n k.
    The lateral semi-axis is f(-t) k. One function of a signed variable keeps the
    interpolation smooth through the circular contact (t = 0), where the roles of m and n swap.
    """
    m, n = _hertz_m_n_np(np.sin(np.abs(t)))
    return np.where(t >= 0.0, m, n)


# Table of log f on a uniform grid of t = 90 deg - theta (signed), with exact slopes, for cubic
# Hermite interpolation. The grid runs to theta = 5 deg (a/b ~ 1/40 or 40), beyond Kalker's table.
_T_MAX = math.radians(85.0)
_T_STEP = math.radians(0.5)
_T_GRID = np.linspace(-_T_MAX, _T_MAX, int(round(2 * _T_MAX / _T_STEP)) + 1)
_LOGF_GRID = np.log(_signed_axis_np(_T_GRID))
_DT = 1e-6
_DLOGF_GRID = (np.log(_signed_axis_np(_T_GRID + _DT)) - np.log(_signed_axis_np(_T_GRID - _DT))) / (
    2 * _DT
)


def _log_axis_factor(t):
    """The table's log f(t) (see :func:`_signed_axis_np`), held at its ends beyond +-85 deg."""
    return hermite_uniform(t, _LOGF_GRID, _DLOGF_GRID, _T_STEP, -_T_MAX)[0]


def hertz_m_n(theta_deg):
    """Hertz coefficients m, n [1] at the auxiliary angle theta [deg] (docs/contact.md §4).

    Args:
        theta_deg: (...) auxiliary angle, cos(theta) = |B - A| / (A + B), in [5, 90] deg
            (clamped outside).

    Returns:
        (m, n): (...) each; the semi-axis along the smaller curvature sum is m k, the other n k.

    The values are exact Hertz theory (complete elliptic integrals, Johnson 1985 §4.2) tabulated
    every 0.5 deg at import and interpolated by cubic Hermite splines in log: they reproduce the
    table of docs/contact.md §4 to its printed digits except n(10 deg), printed 0.319 where the
    theory gives 0.311 (the printed pair is not self-consistent: n/m = b/a = 0.0470 at 10 deg).
    """
    t = jnp.radians(90.0 - jnp.asarray(theta_deg, dtype=jnp.float64))
    return jnp.exp(_log_axis_factor(t)), jnp.exp(_log_axis_factor(-t))


def hertz_semi_axes(normal_load, curvature_x, curvature_y, young_modulus, poisson_ratio):
    """Hertz semi-axes ``(a, b)`` [m] of two bodies of the same material (docs/contact.md §4).

    Args:
        normal_load: (...) normal load N [N].
        curvature_x: (...) curvature sum A_H [1/m] in the rolling direction,
            ``(1/R_wx + 1/R_rx) / 2``.
        curvature_y: (...) curvature sum B_H [1/m] across it, ``(1/R_wy + 1/R_ry) / 2``
            (a concave wheel hollow has a negative curvature). Must be > 0.
        young_modulus: E [Pa].
        poisson_ratio: nu [1].

    Returns:
        (a, b): (...) semi-axes along x (rolling) and y [m].
    """
    total = curvature_x + curvature_y
    k = jnp.cbrt(3.0 * normal_load * (1.0 - poisson_ratio**2) / (2.0 * young_modulus * total))
    # Signed t = arcsin((B - A)/(A + B)); clipping keeps arcsin away from its singular ends.
    s = jnp.clip((curvature_y - curvature_x) / total, -math.sin(_T_MAX), math.sin(_T_MAX))
    t = jnp.arcsin(s)
    return jnp.exp(_log_axis_factor(t)) * k, jnp.exp(_log_axis_factor(-t)) * k
