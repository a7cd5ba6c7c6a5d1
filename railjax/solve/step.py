"""The integration step: its stability bound from the stiffest modes, and the default step ladder.

Explicit RK4 is stable for ``dt * rate <= STABILITY_LIMIT``; the stiff rates are the creep
relaxation of the wheelsets (growing with 1/speed) and the flange spring. Steps are in metres of
travel so that one plan serves a band of speeds.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from railjax.common.units import kmh_to_ms
from railjax.model.creep import contact_patch, creep_coefficients
from railjax.model.params import VehicleParams

DEFAULT_STEP_M = 0.25
"""Largest default integration step in distance [m], where it is stable (from about 180 km/h).

Set by accuracy: at 0.24 m and 200 km/h the max and rms floor accelerations lie within 6e-5
relative of an adaptive Dopri8 reference (rtol 1e-10), at 0.32 m within 2.5e-4
(``benchmarks/step_convergence.py``); 0.25 m also divides the save and track grids.
"""
STABILITY_LIMIT = 1.5
"""Largest allowed dt * (stiffest real eigenvalue) for RK4 (its limit on the real axis: 2.785)."""
EXPONENTIAL_STABILITY_LIMIT = 2.5
"""Largest allowed ``dt * sqrt(k_yr / m_w)`` for the exponential integrator ``"etdrk4"``.

The stiff creep part is integrated exactly, so what bounds its step is the flange contact
spring treated explicitly: ETDRK4's amplification on ``dy/dt = (lambda + i omega) y`` with the
``lambda`` part exponential stays within 1 up to ``dt omega = 2.83`` for ``lambda = 0`` (more for
``lambda < 0``), and within 1 for any degree of creep saturation (an explicit part
``-s lambda``, ``0 <= s <= 1``), from the scalar stability function of Cox & Matthews (2002).
"""


@jax.jit
def stiff_rate_constant(params: VehicleParams) -> jax.Array:
    """``C`` [m/s^2] such that the stiffest creep eigenvalue is about ``C / speed`` [1/s].

    From linear Kalker at the static load (:func:`railjax.model.creep.creep_coefficients`): the spin
    mode ``2 f11 r0^2 / J_yw``, the wheelset lateral ``2 f22 / m_w`` and yaw
    ``2 f11 e0^2 / J_zw`` creep 'dampings' times speed.
    """
    patch = contact_patch(params)
    f11, f22, _ = creep_coefficients(patch, patch.q0)
    b, c = params.bodies, params.contact
    return jnp.maximum(
        jnp.maximum(2 * f11 * c.r0**2 / b.J_yw, 2 * f22 / b.m_w), 2 * f11 * c.e0**2 / b.J_zw
    )


@jax.jit
def flange_rate(params: VehicleParams) -> jax.Array:
    """``sqrt(k_yr / m_w)`` [1/s]: the wheelset on the flange contact spring."""
    return jnp.sqrt(params.track.k_yr / params.bodies.m_w)


def stable_step_m(params: VehicleParams, speed_kmh: float, integrator: str = "rk4") -> float:
    """Largest distance step [m] stable at ``speed_kmh`` (concrete) for ``integrator``.

    ``"rk4"``: within :data:`STABILITY_LIMIT` on the stiffest creep rate (grows as speed^2);
    ``"etdrk4"``: within :data:`EXPONENTIAL_STABILITY_LIMIT` on :func:`flange_rate` (grows as
    speed).
    """
    speed = kmh_to_ms(float(speed_kmh))
    if integrator == "etdrk4":
        return EXPONENTIAL_STABILITY_LIMIT * speed / float(flange_rate(params))
    return STABILITY_LIMIT * speed**2 / float(stiff_rate_constant(params))


def default_step_m(params: VehicleParams, speed_kmh: float, integrator: str = "rk4") -> float:
    """The default step [m] at ``speed_kmh``: the largest ``DEFAULT_STEP_M / n`` stable there.

    ``n = 1, 2, ...``. RK4: 0.25 m from about 180 km/h, 0.125 m at 130 km/h, 62.5 mm at
    100 km/h, 50 mm at 80 km/h (the stable step grows as speed^2, :func:`stable_step_m`).
    ETDRK4: 0.25 m from about 90 km/h, 0.125 m from about 45 km/h (grows as speed).
    """
    limit = stable_step_m(params, speed_kmh, integrator)
    return DEFAULT_STEP_M / max(1, math.ceil(DEFAULT_STEP_M / limit - 1e-12))
