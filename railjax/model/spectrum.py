"""The target of the track synthesis: ORE B176 alignment PSD and UIC 518 quality levels.

Documented in docs/track.md §1-§2. Spatial frequency ``Omega`` [rad/m]; one-sided PSD
[m^2/(rad/m)] unless a name says otherwise (``_per_cycle``: per cycle/m; ``_mm2``: mm^2).
:func:`quality_sigma` gives the D1-band (3-25 m) standard deviation of a quality level (QN1, QN2)
at a speed class.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from railjax.common.errors import TrackError

# --- §1 ORE B176 spectrum -------------------------------------------------------------------

OMEGA_C = 0.8246
"""ORE B176 corner frequency Omega_c [rad/m]."""
OMEGA_R = 0.0206
"""ORE B176 low-frequency corner Omega_r [rad/m]."""
A_LOW = 2.119e-7
"""ORE B176 roughness constant for the low level (good track) [m rad]."""
A_HIGH = 6.125e-7
"""ORE B176 roughness constant for the high level (poor track) [m rad]."""
D1_BAND_M = (3.0, 25.0)
"""Wavelength band D1 of EN 14363 / UIC 518 [m]."""

MM2_PER_CYCLE_FACTOR = 2.0 * math.pi * 1e6
"""m^2/(rad/m) -> mm^2/(cycle/m), one-sided to one-sided (docs/track.md §1)."""


def ore_b176_psd(omega, A=A_HIGH):
    """ORE B176 alignment PSD, ONE-SIDED, in m^2/(rad/m) (docs/track.md §1).

    ``S(omega) = A Omega_c^2 / ((omega^2 + Omega_r^2) (omega^2 + Omega_c^2))``.

    Args:
        omega: (...) spatial angular frequency [rad/m], >= 0 (wavelength ``2 pi / omega``).
        A: roughness constant [m rad]; :data:`A_LOW` (good track) or :data:`A_HIGH` (poor).

    Returns:
        (...) one-sided PSD [m^2/(rad/m)]; integrate over ``omega >= 0`` to get a variance.
        Multiply by :data:`MM2_PER_CYCLE_FACTOR` for mm^2/(cycle/m).

    Example:
        >>> float(ore_b176_psd(1.0, A_LOW)) > 0
        True
    """
    omega = jnp.asarray(omega, dtype=jnp.float64)
    return A * OMEGA_C**2 / ((omega**2 + OMEGA_R**2) * (omega**2 + OMEGA_C**2))


def _ore_antiderivative(omega):
    # Partial fractions of Omega_c^2 / ((w^2 + r^2)(w^2 + c^2)); docs/track.md §1.
    k = OMEGA_C**2 / (OMEGA_C**2 - OMEGA_R**2)
    return k * (jnp.arctan(omega / OMEGA_R) / OMEGA_R - jnp.arctan(omega / OMEGA_C) / OMEGA_C)


def band_variance(A, lambda_min_m: float, lambda_max_m: float):
    """Variance [m^2] of the ONE-SIDED ORE B176 PSD over a wavelength band, in closed form (§1).

    Args:
        A: roughness constant [m rad] (scalar or array).
        lambda_min_m: shortest wavelength of the band [m] (upper frequency ``2 pi / lambda_min``).
        lambda_max_m: longest wavelength of the band [m].

    Returns:
        ``int S(omega) d omega`` over ``[2 pi/lambda_max, 2 pi/lambda_min]`` [m^2]. For D1
        (3-25 m) this is ``2.4028 A``.
    """
    hi = _ore_antiderivative(2.0 * math.pi / lambda_min_m)
    lo = _ore_antiderivative(2.0 * math.pi / lambda_max_m)
    return A * (hi - lo)


def omega_to_cycles(omega):
    """Spatial frequency: (...) [rad/m] -> (...) [cycle/m] (divide by 2 pi)."""
    return omega / (2.0 * math.pi)


def cycles_to_omega(f):
    """Spatial frequency: (...) [cycle/m] -> (...) [rad/m] (multiply by 2 pi)."""
    return f * (2.0 * math.pi)


def psd_per_rad_to_per_cycle(psd):
    """PSD density: (...) per rad/m -> per cycle/m, same sidedness and unit of amplitude.

    ``S_f(f) = 2 pi S_omega(2 pi f)`` because ``d omega = 2 pi df``.
    """
    return psd * (2.0 * math.pi)


def psd_per_cycle_to_per_rad(psd):
    """PSD density: (...) per cycle/m -> per rad/m (divide by 2 pi); inverse of the above."""
    return psd / (2.0 * math.pi)


def psd_si_to_mm2_per_cycle(psd):
    """One-sided (...) m^2/(rad/m) -> one-sided mm^2/(cycle/m): multiply by 2 pi 10^6 (§1)."""
    return psd * MM2_PER_CYCLE_FACTOR


def psd_mm2_per_cycle_to_si(psd):
    """One-sided (...) mm^2/(cycle/m) -> one-sided m^2/(rad/m); inverse of the above."""
    return psd / MM2_PER_CYCLE_FACTOR


def one_sided_to_two_sided(psd):
    """(...) one-sided PSD (``omega >= 0``) -> two-sided PSD (``S(-omega) = S(omega)``): halve it.

    The unit (per rad/m or per cycle/m) is unchanged; the variance is the integral over the whole
    real line for the two-sided spectrum.
    """
    return psd / 2.0


def two_sided_to_one_sided(psd):
    """(...) two-sided PSD -> one-sided PSD on ``omega >= 0``: double it (same unit)."""
    return psd * 2.0


# --- §2 UIC 518 quality levels ----------------------------------------------------------------

_SPEED_CLASS_UPPER_KMH = (80.0, 120.0, 160.0, 200.0, 300.0)
_SIGMA_MM = {"QN1": (1.5, 1.2, 1.0, 0.8, 0.7), "QN2": (1.8, 1.5, 1.3, 1.1, 1.0)}
_ISOLATED_MM = {"QN1": (12.0, 8.0, 6.0, 5.0, 4.0), "QN2": (14.0, 10.0, 8.0, 7.0, 6.0)}
QUALITIES = tuple(_SIGMA_MM)
"""Quality levels known to :func:`quality_sigma`: ``("QN1", "QN2")``."""


def _speed_class(vmax_kmh: float) -> int:
    try:
        v = float(vmax_kmh)
    except (TypeError, ValueError):
        raise TrackError(f"maximum speed must be a number in km/h, got {vmax_kmh!r}") from None
    if not (math.isfinite(v) and 0.0 < v <= 300.0):
        raise TrackError(f"maximum speed {v:g} km/h is outside the UIC 518 range (0, 300] km/h")
    # Classes are closed above: 80 < V <= 120 is class 1 (docs/track.md §2).
    return next(i for i, upper in enumerate(_SPEED_CLASS_UPPER_KMH) if v <= upper)


def _quality_key(quality: str) -> str:
    key = str(quality).strip().upper()
    if key not in _SIGMA_MM:
        raise TrackError(
            f"unknown track quality {quality!r}; expected one of {', '.join(QUALITIES)}"
        )
    return key


def quality_sigma(quality: str, vmax_kmh: float) -> float:
    """Alignment standard deviation in the D1 band (3-25 m) [m] for a quality level.

    See docs/track.md §2.

    Args:
        quality: ``"QN1"`` or ``"QN2"`` (UIC 518 4th ed. / EN 14363).
        vmax_kmh: the vehicle's maximum speed [km/h], in (0, 300]; classes are
            ``V <= 80``, ``80 < V <= 120``, ``120 < V <= 160``, ``160 < V <= 200``,
            ``200 < V <= 300``.

    Returns:
        sigma_y [m], e.g. 1.1e-3 for QN2 at 200 km/h.

    Raises:
        TrackError: unknown quality or speed outside (0, 300] km/h.

    Example:
        >>> quality_sigma("QN2", 200.0)
        0.0011
    """
    return _SIGMA_MM[_quality_key(quality)][_speed_class(vmax_kmh)] * 1e-3


def isolated_defect_max(quality: str, vmax_kmh: float) -> float:
    """Maximum isolated alignment defect in the D1 band [m] (zero-to-peak), docs/track.md §2.

    Same arguments, classes and errors as :func:`quality_sigma`; e.g. 7e-3 for QN2 at 200 km/h.
    """
    return _ISOLATED_MM[_quality_key(quality)][_speed_class(vmax_kmh)] * 1e-3
