"""Reference runs with an adaptive diffrax solver, and the outputs at given states.

For convergence studies and cross-checks of the fixed-step core (:mod:`railjax.solve.integrate`).
The outputs are computed by the same functions the core uses (``floor_acceleration``,
``WheelsetForces.Y_wheel``), so a quantity means the same thing whichever solver produced the
states. Both functions compile once per set of static choices (solver, tolerances, options):
a new speed, track or parameter set of the same shapes reuses the compiled program.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common.errors import ConfigError
from railjax.common.precision import require_float64
from railjax.common.units import check_speeds_kmh, kmh_to_ms
from railjax.model import conventions as cv
from railjax.model.dynamics import evaluate_model, floor_acceleration, make_vector_field, prepare
from railjax.model.options import ModelOptions
from railjax.model.params import VehicleParams, validate_params
from railjax.model.track import Track
from railjax.solve.integrate import Series

SOLVERS = ("dopri8", "dopri5", "tsit5")


@functools.partial(jax.jit, static_argnames=("options", "include_gravity"))
def _outputs(model, track, speed, times, states, options, include_gravity):
    def one(t, y):
        ev = evaluate_model(model, track, speed, t, y, options)
        a = floor_acceleration(model.params, ev.ddq, y[: cv.N_Q], include_gravity=include_gravity)
        return a, ev.u, ev.forces.lateral, ev.forces.Y_wheel, ev.forces.Q

    return jax.vmap(one)(times, states)


def outputs_at(
    params: VehicleParams,
    track: Track,
    speed_kmh: float,
    times,
    states,
    *,
    options: ModelOptions = ModelOptions(),
    include_gravity: bool = False,
) -> Series:
    """Re-evaluate the model at saved ``(times (n,) [s], states (n, 38))`` to get the outputs."""
    require_float64()
    speed = jnp.asarray(kmh_to_ms(float(check_speeds_kmh(speed_kmh)[0])))
    times, states = jnp.asarray(times, jnp.float64), jnp.asarray(states, jnp.float64)
    a, u, sum_y, y_w, q_w = _outputs(
        prepare(params), track, speed, times, states, options, bool(include_gravity)
    )
    t = np.asarray(times)
    return Series(
        time=t,
        distance=t * float(speed),
        acc=np.asarray(a),
        u=np.asarray(u),
        sum_y=np.asarray(sum_y),
        y=np.asarray(y_w),
        q=np.asarray(q_w),
        state=np.asarray(states),
    )


@functools.partial(jax.jit, static_argnames=("solver", "rtol", "atol", "options", "max_steps"))
def _adaptive_states(model, track, speed, times, y0, solver, rtol, atol, options, max_steps):
    import diffrax

    solvers = {"dopri8": diffrax.Dopri8, "dopri5": diffrax.Dopri5, "tsit5": diffrax.Tsit5}
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(make_vector_field(options)),
        solvers[solver](),
        t0=times[0],
        t1=times[-1],
        dt0=1e-4,
        y0=y0,
        args=(model, track, speed),
        saveat=diffrax.SaveAt(ts=times),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
    )
    return sol.ys


def simulate_adaptive(
    params: VehicleParams,
    track: Track,
    speed_kmh: float,
    times,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    solver: str = "dopri8",
    options: ModelOptions = ModelOptions(),
    include_gravity: bool = False,
    max_steps: int = 2_000_000,
    initial_state=None,
) -> Series:
    """Reference run with an adaptive diffrax solver, saved at ``times`` [s] (increasing).

    Args:
        params: vehicle parameters.
        track: alignment.
        speed_kmh: speed [km/h].
        times: (n,) save times [s], increasing; the run starts at ``times[0]``.
        rtol: relative tolerance of the PID step-size controller.
        atol: absolute tolerance of the PID step-size controller.
        solver: ``"dopri8"``, ``"dopri5"`` or ``"tsit5"``.
        options: model choices.
        include_gravity: floor accelerations as an accelerometer reads them.
        max_steps: step budget of the adaptive solver.
        initial_state: (38,) state at ``times[0]``; default centred at rest.
    """
    require_float64()
    if solver not in SOLVERS:
        raise ConfigError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    validate_params(params)
    speed = jnp.asarray(kmh_to_ms(float(check_speeds_kmh(speed_kmh)[0])))
    times = jnp.asarray(times, dtype=jnp.float64)
    if times.ndim != 1 or times.size < 2 or not bool(jnp.all(jnp.diff(times) > 0)):
        raise ConfigError("times must be a 1-D increasing sequence of at least two values [s]")
    y0 = jnp.zeros(cv.N_STATE) if initial_state is None else jnp.asarray(initial_state, jnp.float64)
    states = _adaptive_states(
        prepare(params), track, speed, times, y0, solver, float(rtol), float(atol), options,
        int(max_steps),
    )  # fmt: skip
    return outputs_at(
        params, track, speed_kmh, times, states, options=options, include_gravity=include_gravity
    )
