"""Units at the public boundary: speeds in km/h outside, m/s inside; one speed range for all.

Every public function takes and returns speeds as ``speed_kmh``; the physics core works in SI
(``speed`` [m/s]). The conversion and the accepted range live here, once.
"""

from __future__ import annotations

import numpy as np

from railjax.common.checks import check_number, check_numbers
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

    A scalar is one speed. Strings and bools are refused, inside a list too (NumPy would read
    ``"200"`` as 200 km/h and ``True`` as 1 km/h).

    Raises:
        ConfigError: empty, non-numeric, not 1-D, non-finite or outside
            [:data:`SPEED_MIN_KMH`, :data:`SPEED_MAX_KMH`].
    """
    v = np.atleast_1d(check_numbers(speeds_kmh, name, unit="km/h"))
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


def check_speed_kmh(speed_kmh, *, name: str = "speed_kmh", hint: str = "") -> float:
    """Validate one concrete speed [km/h] (a number, not a sequence); return it as a float.

    Args:
        speed_kmh: the speed.
        name: the argument's name for messages.
        hint: where several speeds go instead, appended to the message for a sequence.

    Raises:
        ConfigError: several values, not a number (:func:`railjax.common.checks.check_number`),
            or a speed :func:`check_speeds_kmh` refuses.
    """
    v = check_number(speed_kmh, name, unit="km/h", finite=False, hint=hint)
    return float(check_speeds_kmh(v, name=name)[0])
