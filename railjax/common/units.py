"""Units at the public boundary: speeds in km/h outside, m/s inside; one speed range for all.

Every public function takes and returns speeds as ``speed_kmh``; the physics core works in SI
(``speed`` [m/s]). The conversion and the accepted range live here, once.
"""

from __future__ import annotations

import numpy as np

from railjax.common.errors import ConfigError

KMH_PER_MS = 3.6
"""km/h in one m/s."""

SPEED_MIN_KMH = 5.0
"""Lowest accepted speed [km/h]: the creep 'damping' grows as 1/speed, and so does the work."""
SPEED_MAX_KMH = 600.0
"""Highest accepted speed [km/h] (also the top of the critical-speed search)."""


def kmh_to_ms(speed_kmh):
    """Speed [km/h] -> [m/s] (works on floats, numpy and JAX arrays, tracers)."""
    return speed_kmh / KMH_PER_MS


def ms_to_kmh(speed):
    """Speed [m/s] -> [km/h]."""
    return speed * KMH_PER_MS


def check_speeds_kmh(speeds_kmh, *, name: str = "speed_kmh") -> np.ndarray:
    """Validate concrete speeds [km/h]; return them as a 1-D float array.

    Raises:
        ConfigError: empty, non-numeric, non-finite or outside
            [:data:`SPEED_MIN_KMH`, :data:`SPEED_MAX_KMH`].
    """
    if isinstance(speeds_kmh, str):
        raise ConfigError(f"{name} must be a number or a sequence of numbers, got {speeds_kmh!r}")
    try:
        v = np.atleast_1d(np.asarray(speeds_kmh, dtype=float))
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be numbers [km/h], got {speeds_kmh!r}") from None
    if v.ndim != 1:
        raise ConfigError(f"{name} must be a scalar or a 1-D sequence, got shape {v.shape}")
    if v.size == 0:
        raise ConfigError(f"{name}: at least one speed is needed")
    bad = v[~np.isfinite(v) | (v < SPEED_MIN_KMH) | (v > SPEED_MAX_KMH)]
    if bad.size:
        raise ConfigError(
            f"{name} = {bad[0]:g} km/h is outside {SPEED_MIN_KMH:g}-{SPEED_MAX_KMH:g} km/h"
        )
    return v
