"""The car linearised about the centred state on ideal track: Jacobian of the vector field.

The Jacobian is exact (``jax.jacfwd``), in SI state units, at a given speed; the modal analysis
(:mod:`railjax.analysis.modes`) and the exponential integrator use it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from railjax.common.units import (
    kmh_to_ms,
)
from railjax.model.dynamics import PreparedModel, initial_state, make_vector_field, prepare
from railjax.model.options import ModelOptions
from railjax.model.params import VehicleParams
from railjax.model.track import Track

KALKER = ModelOptions(creep_law="kalker")
"""The default options of the linearisation: linear Kalker creep law."""


def zero_track(n: int = 4, dx: float = 1.0) -> Track:
    """A straight, perfectly aligned track (values and slopes zero) on ``n`` nodes ``dx`` apart."""
    return Track(values=jnp.zeros(n), slopes=jnp.zeros(n), dx=jnp.asarray(dx, dtype=jnp.float64))


def jacobian_si(model: PreparedModel, speed, options: ModelOptions) -> jax.Array:
    """:func:`jacobian` at ``speed`` [m/s] (the vector field's unit)."""
    vector_field = make_vector_field(options)
    args = (model, zero_track(), jnp.asarray(speed, dtype=jnp.float64))
    t0 = jnp.zeros(())
    return jax.jacfwd(lambda s: vector_field(t0, s, args))(initial_state())


def jacobian(model: PreparedModel, speed_kmh, options: ModelOptions = KALKER) -> jax.Array:
    """(38, 38) state Jacobian ``A`` [1/s, ...] of the vector field at the centred equilibrium.

    Args:
        model: from :func:`railjax.model.dynamics.prepare`.
        speed_kmh: scalar speed [km/h] (may be traced; not range-checked).
        options: static model choices; linear Kalker by default (see the module docstring).
    """
    return jacobian_si(model, kmh_to_ms(jnp.asarray(speed_kmh, dtype=jnp.float64)), options)


def linearise(params: VehicleParams, speed_kmh, options: ModelOptions = KALKER) -> jax.Array:
    """(38, 38) Jacobian ``A`` of the model at the centred equilibrium, ``d(state)/dt = A state``.

    Args:
        params: vehicle parameters.
        speed_kmh: scalar speed [km/h] (> 0; may be traced).
        options: static model choices; linear Kalker by default.

    Example (shapes only, which costs no compilation; ``jax.jit(linearise)`` for the numbers):
        >>> import jax
        >>> import railjax; _ = railjax.configure()
        >>> jax.eval_shape(linearise, railjax.load_preset(), 100.0).shape
        (38, 38)
    """
    return jacobian(prepare(params), speed_kmh, options)
