"""The non-linear critical speed along a path in speed: a speed ramp, and continuation.

Two recipes of docs/stability.md §3 beside the brute force of :mod:`railjax.studies.stability`,
both from the flange-reaching disturbance (:func:`disturbance_state` at the half clearance):

* :func:`speed_ramp`: one run with the speed falling linearly inside the integrator,
  ``V(t) = max(V_start - a t, V_end)``. The creepages use the current speed at every Runge-Kutta
  stage, and the track (ideal by default, or one given) is read at the travelled distance
  ``x(t) = integral of V`` (:func:`travelled_m`). The hunting dies after the last block of
  :data:`BLOCK_S` whose largest ``|u|`` reaches ``dead_amplitude_m``; the speed then is the
  estimate (the figure draws the :data:`ENVELOPE_S` sliding maximum of those peaks). The
  orbit lags behind a falling speed, so the estimate is biased low by the rate: the ramp runs
  at ``a`` and at ``a / 2`` in one compiled call and reports both, their difference (the bias
  of the slower ramp, to first order in the rate) and the estimate extrapolated to rate zero.
* :func:`continuation` (ideal track): from the hunting orbit at the highest speed, the speed is
  lowered step by step, each step starting from the previous step's last state, until the orbit
  collapses (the decay test of :mod:`railjax.analysis.limit_cycle`). Sequential in speed (one
  ``lax.scan``), batched over parameter sets (``vmap``): every set's path in one compiled call.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis import limit_cycle as lc
from railjax.common.checks import check_number
from railjax.common.errors import ConfigError
from railjax.common.jsonio import to_jsonable
from railjax.common.precision import require_float64
from railjax.common.units import check_speed_kmh, check_speeds_kmh, kmh_to_ms
from railjax.model.dynamics import evaluate_model, prepare
from railjax.model.options import ModelOptions, check_options
from railjax.model.params import VehicleParams, validate_params
from railjax.model.track import Track
from railjax.model.vary import stack_sets
from railjax.solve.integrate import DERAIL_MARGIN_M, integrate, rk4_step
from railjax.solve.plan import RunConfig, RunPlan, check_track_covers, plan_for_sets
from railjax.solve.simulate import check_one_track
from railjax.solve.step import DEFAULT_STEP_M, default_step_m
from railjax.studies.stability import (
    FLOOR_M,
    MIN_WINDOW_SAMPLES,
    SAVE_SPACING_M,
    SETTLE_TOL,
    WINDOW_FRACTION,
    check_decay_test,
    disturbance_state,
    ideal_track,
)

__all__ = ["ContinuationResult", "RampResult", "continuation", "speed_ramp", "travelled_m"]

ENVELOPE_S = 0.5
"""Sliding window of the ramp's envelope [s]: two periods of hunting at 4 Hz."""
BLOCK_S = 0.02
"""The ramp keeps the largest ``|u|`` of each block of about this length [s]."""
EARLY_S = 3.0
"""A ramp whose motion dies within this [s] of its start began below the onset: a flange start
below the non-linear critical speed decays within a few seconds."""
DEAD_AMPLITUDE_M = 1e-3
"""Envelope under which the ramp's hunting has died [m]: far below a flange cycle, far above the
centred state's remaining motion."""

_evaluate = jax.jit(evaluate_model, static_argnames="options")


@dataclasses.dataclass(frozen=True)
class RampResult:
    """Result of :func:`speed_ramp` (two ramps: ``rates_kmh_s = (a, a / 2)``).

    Attributes:
        rates_kmh_s: (2,) deceleration [km/h per s].
        estimate_kmh: (2,) speed at which the hunting died [km/h]; NaN when it did not die
            before ``v_end_kmh`` (``persists``) or had died before the first envelope window.
        persists: (2,) bool, still hunting when the speed reached ``v_end_kmh``.
        died_early: (2,) bool, the motion died within :data:`EARLY_S` of the start: the ramp
            began below the non-linear critical speed (no estimate).
        diverged: (2,) bool, the run derailed or lifted a wheel (frozen from then on).
        time_s: (n,) time of each envelope block [s].
        speed_kmh: (2, n) speed at that time [km/h].
        envelope_m: (2, n) sliding-window envelope of ``max |u|`` [m].
        settings: the ramp's settings.
    """

    rates_kmh_s: np.ndarray
    estimate_kmh: np.ndarray
    persists: np.ndarray
    died_early: np.ndarray
    diverged: np.ndarray
    time_s: np.ndarray
    speed_kmh: np.ndarray
    envelope_m: np.ndarray
    settings: dict

    @property
    def rate_bias_kmh(self) -> float:
        """The slower ramp's bias [km/h], to first order in the rate.

        The estimate at ``a`` minus that at ``a / 2``: negative, the orbit outlives a falling
        speed.
        """
        return float(self.estimate_kmh[0] - self.estimate_kmh[1])

    @property
    def extrapolated_kmh(self) -> float:
        """The estimate extrapolated linearly to rate zero [km/h]."""
        return float(self.estimate_kmh[1] - self.rate_bias_kmh)

    def to_dict(self) -> dict:
        """JSON-ready summary (no series)."""
        return {
            "rates_kmh_s": self.rates_kmh_s.tolist(),
            "estimate_kmh": [to_jsonable(v) for v in self.estimate_kmh],
            "rate_bias_kmh": to_jsonable(self.rate_bias_kmh),
            "extrapolated_kmh": to_jsonable(self.extrapolated_kmh),
            "persists": self.persists.tolist(),
            "died_early": self.died_early.tolist(),
            "diverged": self.diverged.tolist(),
            **self.settings,
        }


def travelled_m(t, v_start, v_end, rate):
    """Distance [m] at time ``t`` [s] of the ramp ``V(t) = max(v_start - rate t, v_end)`` [m/s]."""
    t_end = (v_start - v_end) / rate
    tc = jnp.minimum(t, t_end)
    return v_start * tc - 0.5 * rate * tc**2 + v_end * jnp.maximum(t - t_end, 0.0)


@functools.partial(jax.jit, static_argnames=("options", "n_blocks", "n_sub"))
def _ramp_jit(model, track, dt, v_start, v_end, rates, y0, *, options, n_blocks, n_sub):
    derail = 0.5 * model.params.track.clearance + DERAIL_MARGIN_M

    def ramp(rate):
        def rhs(t, y):
            v = jnp.maximum(v_start - rate * t, v_end)
            # The model reads the track at speed x time: the time at which the current speed
            # has covered the travelled distance puts every wheelset where the ramp has taken it.
            return _evaluate(model, track, v, travelled_m(t, v_start, v_end, rate) / v, y,
                             options=options)  # fmt: skip

        def step(carry, k):
            y, dead = carry
            y_new, ev = rk4_step(rhs, k * dt, y, dt)
            abs_u = jnp.max(jnp.abs(ev.u))
            bad = ~jnp.all(jnp.isfinite(y_new)) | (abs_u > derail) | jnp.any(ev.forces.Q <= 0.0)
            dead = dead | bad
            return (jnp.where(dead, y, y_new), dead), abs_u

        def block(carry, b):
            carry, peaks = jax.lax.scan(step, carry, b * n_sub + jnp.arange(n_sub))
            return carry, jnp.max(peaks)

        (_, dead), peaks = jax.lax.scan(block, (y0, jnp.zeros((), bool)), jnp.arange(n_blocks))
        return peaks, dead

    return jax.vmap(ramp)(rates)


def _sliding_max(x: np.ndarray, width: int) -> np.ndarray:
    """Max over the ``width`` samples ending at each sample (fewer at the start)."""
    out = x.copy()
    for k in range(1, width):
        out[..., k:] = np.maximum(out[..., k:], x[..., :-k])
    return out


def speed_ramp(
    params: VehicleParams,
    v_start_kmh: float,
    v_end_kmh: float,
    *,
    rate_kmh_s: float = 5.0,
    amplitude_m: float | None = None,
    options: ModelOptions = ModelOptions(),
    dead_amplitude_m: float = DEAD_AMPLITUDE_M,
    track: Track | None = None,
) -> RampResult:
    """The speed at which hunting dies on a falling speed, at ``rate_kmh_s`` and at half of it.

    Args:
        params: vehicle parameters.
        v_start_kmh: starting speed [km/h], above the non-linear critical speed.
        v_end_kmh: lowest speed [km/h] (the ramp holds it once reached; below ``v_start_kmh``).
        rate_kmh_s: deceleration [km/h per s] (GENSYS's recipe: 5); also run at half of it.
        amplitude_m: starting disturbance [m]; default: the half clearance (at the flange).
        options: model choices (creep law, flange).
        dead_amplitude_m: envelope under which the hunting has died [m].
        track: the alignment, read at the travelled distance (GENSYS starts the ramp with a
            small irregularity); default ideal track. It must cover the ramp's distance.

    Returns:
        A :class:`RampResult`.

    Raises:
        railjax.ConfigError: bad speeds, rate or amplitudes.
    """
    require_float64()
    validate_params(params)
    check_options(options)
    v0 = check_speed_kmh(v_start_kmh, name="v_start_kmh")
    v1 = check_speed_kmh(v_end_kmh, name="v_end_kmh")
    if not v1 < v0:
        raise ConfigError(f"a ramp falls: v_end_kmh = {v1:g} must be below v_start_kmh = {v0:g}")
    rate = check_number(rate_kmh_s, "rate_kmh_s", unit="km/h per s", positive=True)
    half_clear = 0.5 * float(params.track.clearance)
    a = half_clear if amplitude_m is None else amplitude_m
    a = check_number(a, "amplitude_m", unit="m", positive=True)
    if a > half_clear * (1 + 1e-9):
        raise ConfigError(f"amplitude_m = {a:g} m is beyond the half clearance {half_clear:g} m")
    dead = check_number(dead_amplitude_m, "dead_amplitude_m", unit="m", positive=True)
    if not dead < a:
        raise ConfigError(f"dead_amplitude_m = {dead:g} m must be below the start's {a:g} m")
    # Stable at the lowest speed (the creep modes' rate ~ C / V), accurate at the highest.
    dt = min(default_step_m(params, v1) / kmh_to_ms(v1), DEFAULT_STEP_M / kmh_to_ms(v0))
    duration = (v0 - v1) / (rate / 2) + 2 * ENVELOPE_S
    n_sub = max(1, round(BLOCK_S / dt))
    n_blocks = math.ceil(duration / (n_sub * dt))
    rates = np.array([rate, rate / 2])
    distance = float(travelled_m(n_blocks * n_sub * dt, kmh_to_ms(v0), kmh_to_ms(v1),
                                 kmh_to_ms(rate / 2)))  # fmt: skip
    ideal = track is None
    if ideal:
        track = ideal_track(distance + 20.0)
    else:
        check_one_track(track)
        check_track_covers(track, RunPlan(step_m=distance, n_saves=1, n_sub=1, i_start=0,
                                          i_end=1, save=False))  # fmt: skip
    peaks, diverged = _ramp_jit(
        prepare(params), track, dt, kmh_to_ms(v0), kmh_to_ms(v1), kmh_to_ms(rates),
        disturbance_state(a), options=options, n_blocks=n_blocks, n_sub=n_sub,
    )  # fmt: skip
    peaks, diverged = np.asarray(peaks), np.asarray(diverged)
    t = (np.arange(n_blocks) + 1) * n_sub * dt
    speed = np.maximum(v0 - rates[:, None] * t[None, :], v1)
    env = _sliding_max(peaks, max(1, round(ENVELOPE_S / (n_sub * dt))))
    estimate = np.full(2, np.nan)
    persists, early = np.zeros(2, bool), np.zeros(2, bool)
    for i in range(2):
        # The last block whose peak reaches the threshold (the envelope's window would add its
        # own length as a lag).
        alive = np.flatnonzero(peaks[i] >= dead)
        last = alive[-1] if alive.size else 0
        # Still hunting when the speed reached the ramp's end: the estimate lies below it.
        persists[i] = alive.size > 0 and bool(speed[i, last] <= v1)
        # Died while the start's transient was still decaying: the ramp began below the onset.
        early[i] = not persists[i] and t[last] < EARLY_S
        if not (persists[i] or early[i] or diverged[i]):
            estimate[i] = speed[i, last]
    settings = {
        "v_start_kmh": v0,
        "v_end_kmh": v1,
        "disturbance_mm": a * 1e3,
        "dead_amplitude_mm": dead * 1e3,
        "envelope_s": ENVELOPE_S,
        "time_step_s": dt,
        "creep_law": options.creep_law,
        "flange": options.flange,
        "track": "ideal" if ideal else "given",
    }
    return RampResult(rates, estimate, persists, early, diverged, t, speed, env, settings)


@dataclasses.dataclass(frozen=True)
class ContinuationResult:
    """Result of :func:`continuation`: each parameter set's path down in speed.

    Attributes:
        speeds_kmh: (n_speed,) speeds in the order run (descending) [km/h].
        outcome: (n_sets, n_speed) outcome index (:data:`railjax.analysis.limit_cycle.OUTCOMES`).
        amplitude_m: (n_sets, n_speed) final-window amplitude [m].
        frequency_hz: (n_sets, n_speed) its frequency [Hz].
        collapse_kmh: (n_sets,) lowest speed the orbit held before it first collapsed [km/h]
            (the last speed when it never did); NaN when no orbit was sustained at the first
            speed or the path diverged before it collapsed.
        collapsed: (n_sets,) bool, the orbit collapsed within the speeds run.
        diverged: (n_sets,) bool, a step derailed or lifted a wheel before the orbit collapsed
            (the later steps start from a frozen state and say nothing).
        settings: durations, windows, model choices.
    """

    speeds_kmh: np.ndarray
    outcome: np.ndarray
    amplitude_m: np.ndarray
    frequency_hz: np.ndarray
    collapse_kmh: np.ndarray
    collapsed: np.ndarray
    diverged: np.ndarray
    settings: dict


@functools.partial(jax.jit, static_argnames=("plan", "n_window"))
def _continuation_jit(plan, n_window, models, track, speeds_kmh, y0):
    def path(model):
        def step(y, v):
            metrics, series = integrate(plan, model, track, v, y)
            out = lc.final_motion(series.u, n_window, plan.save_spacing_m / kmh_to_ms(v))
            out["diverged"] = metrics.diverged
            return series.state[-1], out

        return jax.lax.scan(step, y0, speeds_kmh)[1]

    return jax.vmap(path)(models)


def continuation(
    params,
    speeds_kmh,
    *,
    duration_s: float = 10.0,
    amplitude_m: float | None = None,
    options: ModelOptions = ModelOptions(),
    floor_m: float = FLOOR_M,
    settle_tol: float = SETTLE_TOL,
) -> ContinuationResult:
    """Lower the speed step by step from the hunting orbit until it collapses.

    Args:
        params: one car, or a sequence of cars (one path each, all in one compiled call).
        speeds_kmh: speeds [km/h], run from the highest down (sorted so); the first should be
            above the non-linear critical speed so that the disturbance settles on the orbit.
        duration_s: run length at each speed [s] (at the highest speed; the same distance at
            every step).
        amplitude_m: disturbance of the first step [m]; default: the half clearance.
        options: model choices.
        floor_m: final amplitude under which a step's motion has decayed [m].
        settle_tol: relative change between two windows that counts as settled
            (:func:`railjax.analysis.limit_cycle.classify`).

    Returns:
        A :class:`ContinuationResult`.
    """
    require_float64()
    check_options(options)
    cars = [params] if isinstance(params, VehicleParams) else list(params)
    if not cars or not all(isinstance(c, VehicleParams) for c in cars):
        raise ConfigError("params must be a VehicleParams or a sequence of them")
    v = np.sort(np.unique(check_speeds_kmh(speeds_kmh)))[::-1].copy()
    duration_s = check_number(duration_s, "duration_s", unit="s", positive=True)
    half = 0.5 * float(cars[0].track.clearance)
    if any(0.5 * float(c.track.clearance) != half for c in cars):
        raise ConfigError("the cars of one continuation share the clearance")
    a = half if amplitude_m is None else check_number(amplitude_m, "amplitude_m", positive=True)
    if a > half * (1 + 1e-9):
        raise ConfigError(f"amplitude_m = {a:g} m is beyond the half clearance {half:g} m")
    floor_m, settle_tol = check_decay_test(floor_m, settle_tol)
    config = RunConfig(length_m=duration_s * kmh_to_ms(v[0]), lead_in_m=0.0,
                       save_spacing_m=SAVE_SPACING_M, options=options)  # fmt: skip
    plan = plan_for_sets(config, cars, v)
    n_window = int(WINDOW_FRACTION * plan.n_saves)
    if n_window < MIN_WINDOW_SAMPLES:
        raise ConfigError(f"duration_s = {duration_s:g} s is too short for the decay test")
    models = jax.vmap(prepare)(stack_sets(cars))
    out = _continuation_jit(plan, n_window, models, ideal_track(plan.track_length_m),
                            jnp.asarray(v), disturbance_state(a))  # fmt: skip
    out = jax.tree_util.tree_map(np.asarray, out)
    outcome = lc.classify(out["amplitude_m"], out["previous_m"], out["diverged"], half,
                          floor_m=floor_m, settle_tol=settle_tol)  # fmt: skip
    # The orbit holds while its motion is sustained and finite; a diverged step ends the path.
    held_step = (outcome >= lc.LIMIT_CYCLE) & (outcome != lc.DIVERGED)
    collapse = np.full(len(cars), np.nan)
    collapsed, diverged = np.zeros(len(cars), bool), np.zeros(len(cars), bool)
    for i, s in enumerate(held_step):
        n_held = int(np.cumprod(s).sum())
        diverged[i] = n_held < v.size and outcome[i, n_held] == lc.DIVERGED
        collapsed[i] = n_held < v.size and not diverged[i]
        if n_held and not diverged[i]:
            collapse[i] = v[n_held - 1]
    settings = {"duration_s": duration_s, "distance_m": plan.distance_m,
                "window_m": n_window * plan.save_spacing_m, "disturbance_mm": a * 1e3,
                "creep_law": options.creep_law, "flange": options.flange}  # fmt: skip
    return ContinuationResult(v, outcome, out["amplitude_m"], out["frequency_hz"], collapse,
                              collapsed, diverged, settings)  # fmt: skip
