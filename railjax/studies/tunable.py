"""Named parameters as unconstrained coordinates: their map into bounds (tuning, identification).

Each parameter ``p`` is handled in log space: without bounds ``p = p0 exp(z)``; with a box
``[lo, hi]`` (SI, ``0 < lo < hi``) ``log p = log lo + (log hi - log lo) sigmoid(z)``, a smooth
bijection onto the open box. The names are vehicle parameters
(:func:`railjax.model.params.parameter_names`) and, where a study allows it, the track parameters
of :data:`TRACK_PARAMETERS`. :mod:`railjax.studies.member_objective` differentiates objectives
in these coordinates.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common.checks import check_pair
from railjax.common.errors import ConfigError
from railjax.model.params import (
    UNITS,
    VehicleParams,
    parameter_names,
    to_dict,
    unknown_parameters_message,
)

__all__ = [
    "TRACK_PARAMETERS",
    "Tunable",
    "make_tunable",
]


TRACK_PARAMETERS = {
    "alignment_scale": "factor on the track sigma of every member [1] (starts at 1)",
}
"""Named parameters that are not the car's: ``{name: meaning}``. ``alignment_scale`` multiplies
the D1 sigma of every member's track (the synthesised realisation scales with it)."""


# --- the parametrisation --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Tunable:
    """Tuned parameters and their log-space coordinates ``z`` (see the module docstring).

    Attributes:
        names: parameter names (:func:`railjax.model.params.parameter_names`).
        initial: starting values [SI], one per name.
        bounds: per name ``(lo, hi)`` [SI] or ``None`` (unbounded, positive).
    """

    names: tuple[str, ...]
    initial: tuple[float, ...]
    bounds: tuple[tuple[float, float] | None, ...]

    @property
    def size(self) -> int:
        """Number of tuned parameters."""
        return len(self.names)

    @property
    def box(self) -> dict[str, tuple[float, float] | None]:
        """``{name: (lo, hi) or None}`` [SI]."""
        return dict(zip(self.names, self.bounds, strict=True))

    @property
    def bounded(self) -> tuple[bool, ...]:
        """Which parameters have box bounds (static: part of the compile key)."""
        return tuple(b is not None for b in self.bounds)

    def arrays(self) -> dict[str, jax.Array]:
        """The numbers of the parametrisation, as arrays (traced: new values never recompile)."""
        lo = [math.log(b[0]) if b else 0.0 for b in self.bounds]
        hi = [math.log(b[1]) if b else 0.0 for b in self.bounds]
        return {
            "initial": jnp.asarray(self.initial, dtype=jnp.float64),
            "log_lo": jnp.asarray(lo, dtype=jnp.float64),
            "log_hi": jnp.asarray(hi, dtype=jnp.float64),
        }

    def values(self, z) -> jax.Array:
        """(n,) parameter values [SI] at coordinates ``z`` (traceable)."""
        return tunable_values(self.bounded, self.arrays(), z)

    def coordinates(self, values) -> np.ndarray:
        """(n,) coordinates ``z`` of values [SI] (inverse of :meth:`values`; host)."""
        v = np.asarray(values, dtype=float)
        z = np.empty(self.size)
        for i, b in enumerate(self.bounds):
            if b is None:
                z[i] = math.log(v[i] / self.initial[i])
            else:
                s = (math.log(v[i]) - math.log(b[0])) / (math.log(b[1]) - math.log(b[0]))
                z[i] = math.log(s / (1.0 - s))
        return z

    def z0(self) -> np.ndarray:
        """Coordinates of the starting values."""
        return self.coordinates(self.initial)

    def as_dict(self, z) -> dict[str, float]:
        """``{name: value}`` [SI] at ``z`` (host floats)."""
        return dict(zip(self.names, np.asarray(self.values(z)).tolist(), strict=True))


def tunable_values(bounded: tuple[bool, ...], arrays: dict, z) -> jax.Array:
    """Parameter values [SI] at ``z``: ``p0 exp(z)``, or the sigmoid map onto a log box."""
    z = jnp.asarray(z, dtype=jnp.float64)
    free = arrays["initial"] * jnp.exp(z)
    lo, hi = arrays["log_lo"], arrays["log_hi"]
    boxed = jnp.exp(lo + (hi - lo) * jax.nn.sigmoid(z))
    return jnp.where(jnp.asarray(bounded), boxed, free)


def unit_of(name: str) -> str:
    """The SI unit of a named parameter (``"1"`` for a track parameter)."""
    return UNITS.get(name, "1")


def make_tunable(
    params: VehicleParams, names, bounds, *, start=None, track: bool = False, what: str = "tune"
) -> Tunable:
    """Validated :class:`Tunable` (bad names, duplicates, empty or non-positive bounds refused).

    Args:
        params: the starting car (the starting values, unless ``start`` gives them).
        names: parameter names, in coordinate order.
        bounds: ``{name: (lo, hi)}`` [SI] for the names that have a box (start inside it).
        start: ``{name: value}`` [SI] starting values replacing the car's (1 for a track
            parameter).
        track: also accept the names of :data:`TRACK_PARAMETERS`.
        what: the verb of the messages (``"tune"``: "... not tuned").
    """
    if isinstance(names, str):
        names = (names,)
    if not isinstance(names, list | tuple):
        raise ConfigError(f"names must be parameter names (a sequence of str), got {names!r}")
    names = tuple(names)
    if not names:
        raise ConfigError(f"name at least one parameter to {what}")
    known = set(parameter_names()) | (set(TRACK_PARAMETERS) if track else set())
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(unknown_parameters_message(unknown, f" to {what}"))
    if len(set(names)) != len(names):
        raise ConfigError(f"parameter named twice in {', '.join(names)}")
    bounds = dict(bounds or {})
    stray = sorted(set(bounds) - set(names))
    if stray:
        raise ConfigError(f"bounds given for parameter(s) not {what}d: {', '.join(stray)}")
    start = dict(start or {})
    stray = sorted(set(start) - set(names))
    if stray:
        raise ConfigError(f"start given for parameter(s) not {what}d: {', '.join(stray)}")
    current = to_dict(params) | dict.fromkeys(TRACK_PARAMETERS, 1.0)
    init, box = [], []
    for n in names:
        v = float(start.get(n, current[n]))
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{n} = {v:g} {unit_of(n)}: log coordinates need a positive value")
        b = bounds.get(n)
        if b is not None:
            lo, hi = check_pair(b, f"bounds of {n}", unit=UNITS[n])
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ConfigError(
                    f"bounds of {n} must satisfy 0 < lo < hi [{unit_of(n)}], got {lo:g}:{hi:g}"
                )
            if not lo < v < hi:
                raise ConfigError(
                    f"{n} = {v:g} {unit_of(n)} lies outside its bounds {lo:g}:{hi:g}: start inside"
                )
            b = (lo, hi)
        init.append(v)
        box.append(b)
    return Tunable(names, tuple(init), tuple(box))
