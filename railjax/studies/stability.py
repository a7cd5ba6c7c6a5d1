"""Running stability by brute force: speeds x disturbances on ideal track in one compiled program.

The batched method of docs/stability.md §2. Every member starts from a lateral disturbance of
amplitude ``A`` (the four wheelsets and both bogies displaced by ``A``, the carbody centred, all at
rest: :func:`disturbance_state`) and runs at constant speed on ideal track (straight, no
irregularity). All members run the same distance, ``duration_s`` at the highest speed (so at
least ``duration_s`` at every speed; the hunting wavelength hardly depends on the speed, so each
member sees about as many cycles). What each run ended in is measured over its final window and
decided by the decay test of :mod:`railjax.analysis.limit_cycle`.

The **non-linear critical speed** is the lowest speed at which any disturbance leads to sustained
motion (a limit cycle, flange hunting, growth or derailment). A refinement batch of as many
members as the grid (hence the same compiled program) splits the grid interval below it. The
**linear critical speed** beside it is :func:`railjax.analysis.critical_speed.find_critical_speed`
with the same creep law and geometry. The bifurcation is reported **subcritical** when sustained
motion starts below the linear critical speed, or when at one speed a smaller disturbance dies out
while a larger one ends on motion :data:`PROPORTIONAL_FACTOR` times larger per unit disturbance
(two attractors coexist, docs/stability.md §1); else **supercritical**.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis import limit_cycle as lc
from railjax.analysis.critical_speed import CriticalSpeed, find_critical_speed
from railjax.common import resources
from railjax.common.checks import check_number, check_numbers
from railjax.common.errors import ConfigError
from railjax.common.jsonio import to_jsonable
from railjax.common.precision import require_float64
from railjax.common.progress import check_progress, progress_bar
from railjax.common.units import check_speeds_kmh, kmh_to_ms
from railjax.model import conventions as cv
from railjax.model.dynamics import prepare
from railjax.model.options import ModelOptions, check_options
from railjax.model.params import VehicleParams, validate_params
from railjax.model.track import Track
from railjax.model.vary import stack_sets
from railjax.solve.integrate import integrate
from railjax.solve.plan import RunConfig, RunPlan, make_plan
from railjax.solve.simulate import SimulationResult, shard_batch, simulate

__all__ = [
    "MemberRunner",
    "bifurcation_kind",
    "check_amplitudes",
    "check_decay_test",
    "decay_test_text",
    "inner_speeds",
    "onset",
    "study_plan",
    "to_mm",
    "DEFAULT_AMPLITUDES_M",
    "DEFAULT_DURATION_S",
    "StabilityResult",
    "disturbance_state",
    "hunting_run",
    "ideal_track",
    "stability",
]

DEFAULT_AMPLITUDES_M = (1e-3, 3e-3, 6e-3)
"""Default disturbances [m]: small, half way, and one that reaches the flange (6 mm is the half
clearance of the shipped presets)."""
DEFAULT_DURATION_S = 20.0
"""Default run length [s] at the highest speed (docs/stability.md §2: 10-30 s)."""
WINDOW_FRACTION = 0.25
"""Each of the two windows of the decay test is this fraction of the run."""
FLOOR_M = 1e-5
"""A final amplitude below this [m] (0.01 mm) has decayed, whatever its trend."""
SETTLE_TOL = 0.02
"""Relative change of the amplitude between the two windows that still counts as settled."""
SAVE_SPACING_M = 0.25
"""Spacing of the samples the window measures read [m]: a peak is missed by at most
``1 - cos(pi s / wavelength)``, 0.2 % at the 13 m wavelength of hunting at 240 km/h."""
MAX_CHUNK = 128
"""Most members per compiled call (rounded to a multiple of the device count)."""
MIN_WINDOW_SAMPLES = 16


def disturbance_state(amplitude_m) -> jnp.ndarray:
    """(38,) start state: wheelsets and bogies displaced laterally by ``amplitude_m`` [m].

    At rest, the carbody centred.
    """
    idx = jnp.array(cv.I_Y_W + cv.I_Y_B)
    return jnp.zeros(cv.N_STATE).at[idx].set(jnp.asarray(amplitude_m, dtype=jnp.float64))


def ideal_track(distance_m: float) -> Track:
    """Straight, perfectly aligned track covering ``distance_m`` [m] (two nodes, zero alignment)."""
    return Track(values=np.zeros(2), slopes=np.zeros(2), dx=float(math.ceil(distance_m)))


@functools.partial(jax.jit, static_argnames=("plan", "n_window"))
def _members_jit(plan: RunPlan, n_window: int, models, track, set_index, speeds_kmh, amplitudes_m):
    """Members ``(set, speed, amplitude)``; ``models`` has a leading parameter-set axis."""

    def member(i, speed_kmh, amplitude_m):
        model = jax.tree_util.tree_map(lambda x: x[i], models)
        metrics, series = integrate(plan, model, track, speed_kmh, disturbance_state(amplitude_m))
        dt = plan.save_spacing_m / kmh_to_ms(speed_kmh)
        out = lc.final_motion(series.u, n_window, dt)
        out["diverged"] = metrics.diverged
        return out

    return jax.vmap(member)(set_index, speeds_kmh, amplitudes_m)


@dataclasses.dataclass(frozen=True)
class Batch:
    """Members of one batch, ``(n_speed, n_amplitude)`` arrays (SI)."""

    speeds_kmh: np.ndarray
    outcome: np.ndarray
    amplitude_m: np.ndarray
    growth_rate: np.ndarray
    frequency_hz: np.ndarray

    @property
    def sustained(self) -> np.ndarray:
        """(n_speed, n_amplitude) bool: the motion did not decay."""
        return self.outcome >= lc.LIMIT_CYCLE


@dataclasses.dataclass(frozen=True)
class StabilityResult:
    """Result of :func:`stability`: the bifurcation diagram and the critical speeds.

    Attributes:
        amplitudes_m: (n_a,) disturbances [m].
        grid: the speeds asked for, :class:`Batch` ``(n_speed, n_a)``.
        refinement: the batch splitting the grid interval below the first sustained motion, or
            ``None``.
        nonlinear_critical_speed_kmh: lowest speed with sustained motion [km/h]; NaN when every
            run decayed.
        onset_bracket_kmh: ``(lo, hi)``: the highest speed below it at which every run decayed
            (NaN when sustained motion starts at the first speed) and the speed itself.
        linear: the linear critical speed with the same creep law and geometry.
        bifurcation: ``"subcritical"``, ``"supercritical"`` or ``None`` (no sustained motion).
        small_disturbance_onset_kmh: lowest speed at which the smallest disturbance's motion is
            sustained [km/h] (NaN: none); where the centred state loses stability in the runs.
        settings: how the runs were made (durations, windows, decay test, model choices).
    """

    amplitudes_m: np.ndarray
    grid: Batch
    refinement: Batch | None
    nonlinear_critical_speed_kmh: float
    onset_bracket_kmh: tuple[float, float]
    linear: CriticalSpeed
    bifurcation: str | None
    small_disturbance_onset_kmh: float
    settings: dict

    def members(self) -> list[dict]:
        """One record per run (grid, then refinement), in JSON units."""
        out = []
        for batch, refined in ((self.grid, False), (self.refinement, True)):
            if batch is None:
                continue
            for i, v in enumerate(batch.speeds_kmh):
                for k, a in enumerate(self.amplitudes_m):
                    out.append({
                        "speed_kmh": float(v),
                        "disturbance_mm": to_mm(a),
                        "outcome": lc.OUTCOMES[int(batch.outcome[i, k])],
                        "amplitude_mm": float(batch.amplitude_m[i, k] * 1e3),
                        "growth_rate": float(batch.growth_rate[i, k]),
                        "frequency_hz": float(batch.frequency_hz[i, k]),
                        "refinement": refined,
                    })  # fmt: skip
        return out

    def cycle(self) -> dict | None:
        """The largest sustained motion at the non-linear critical speed, or ``None``."""
        if not math.isfinite(self.nonlinear_critical_speed_kmh):
            return None
        rows = [m for m in self.members()
                if m["speed_kmh"] == self.nonlinear_critical_speed_kmh
                and m["outcome"] not in ("decayed", "decaying")]  # fmt: skip
        best = max(rows, key=lambda m: m["amplitude_mm"])
        half = self.settings["half_clearance_m"] * 1e3
        return {
            "amplitude_mm": best["amplitude_mm"],
            "frequency_hz": best["frequency_hz"],
            "outcome": best["outcome"],
            "reaches_flange": best["amplitude_mm"] >= half,
            "disturbance_mm": best["disturbance_mm"],
        }

    def to_dict(self) -> dict:
        """The result as one JSON-ready object (units in the key names or in ``"units"``)."""
        lin = self.linear
        lo, hi = self.onset_bracket_kmh
        return {
            "nonlinear_critical_speed_kmh": to_jsonable(self.nonlinear_critical_speed_kmh),
            "onset_bracket_kmh": [to_jsonable(lo), to_jsonable(hi)],
            "linear_critical_speed_kmh": lin.speed_kmh if lin.found else None,
            "linear_critical_frequency_hz": lin.frequency_hz if lin.found else None,
            "linear_critical_mode": lin.mode or None,
            "bifurcation": self.bifurcation,
            "small_disturbance_onset_kmh": to_jsonable(self.small_disturbance_onset_kmh),
            "cycle": self.cycle(),
            "disturbances_mm": [to_mm(a) for a in self.amplitudes_m],
            "runs": {k: v for k, v in self.settings.items() if k != "half_clearance_m"},
            "half_clearance_mm": self.settings["half_clearance_m"] * 1e3,
            "members": self.members(),
            "units": {"growth_rate": "1/s", "settle_tol": "1"},
        }


def to_mm(x_m: float) -> float:
    """``x_m`` in mm, without the binary rounding of the unit change (3e-3 m -> 3.0 mm)."""
    return float(np.round(x_m * 1e3, 9))


def check_amplitudes(amplitudes_m, half_clearance_m: float) -> np.ndarray:
    """The disturbances [m], sorted and unique, each in ``(0, half_clearance_m]`` (else raises)."""
    a = np.atleast_1d(check_numbers(amplitudes_m, "amplitudes_m", unit="m"))
    if a.ndim != 1 or a.size == 0:
        raise ConfigError(f"amplitudes_m must be one or more numbers [m], got shape {a.shape}")
    bad = a[~np.isfinite(a) | (a <= 0.0) | (a > half_clearance_m * (1 + 1e-9))]
    if bad.size:
        raise ConfigError(
            f"amplitudes_m = {bad[0]:g} m is outside (0, {half_clearance_m:g}] m: a disturbance "
            "reaches the flange at the half clearance (one started deeper is pressed into the "
            "rail at once, and its wheel lifts)"
        )
    return np.unique(a)


def study_plan(params, speeds_kmh, duration_s, options, integrator) -> tuple[RunPlan, int]:
    """``(plan, samples per window)`` of the members: ``duration_s`` at the highest speed."""
    distance = duration_s * kmh_to_ms(float(speeds_kmh.max()))
    config = RunConfig(length_m=distance, lead_in_m=0.0, save_spacing_m=SAVE_SPACING_M,
                       options=options, integrator=integrator)  # fmt: skip
    plan = make_plan(config, params, speeds_kmh)
    n_window = int(WINDOW_FRACTION * plan.n_saves)
    if n_window < MIN_WINDOW_SAMPLES:
        raise ConfigError(
            f"{resources.spell('duration_s', '--duration-s')} = {duration_s:g} s is too short: "
            "each window of the decay test needs "
            f"{MIN_WINDOW_SAMPLES} samples {plan.save_spacing_m:g} m apart"
        )
    return plan, n_window


class MemberRunner:
    """Runs ``(set, speed, amplitude)`` members in chunks of one compiled program."""

    def __init__(self, sets, plan, n_window, n_members, bar, floor_m, settle_tol):
        self.models = jax.vmap(prepare)(stack_sets(list(sets)))
        self.plan, self.n_window, self.bar = plan, n_window, bar
        self.floor_m, self.settle_tol = floor_m, settle_tol
        n_dev = jax.local_device_count()
        self.chunk = -(-min(n_members, MAX_CHUNK) // n_dev) * n_dev
        self.track = ideal_track(plan.track_length_m)
        self.half_clear = np.array([0.5 * float(p.track.clearance) for p in sets])

    def run(self, speeds_kmh, amplitudes_m) -> list[Batch]:
        """One :class:`Batch` per set; ``speeds_kmh`` is ``(n_speed,)`` or ``(n_sets, n_speed)``."""
        n_sets = self.half_clear.size
        speeds = np.broadcast_to(np.asarray(speeds_kmh, float), (n_sets, np.shape(speeds_kmh)[-1]))
        shape = (n_sets, speeds.shape[1], amplitudes_m.size)
        axes = (np.arange(n_sets)[:, None, None], speeds[:, :, None], amplitudes_m[None, None, :])
        i, v, a = (np.broadcast_to(x, shape).ravel() for x in axes)
        n = v.size
        pad = -n % self.chunk
        # Padded with copies of the last member: every call has the chunk's shape (one program).
        i, v, a = (np.concatenate([x, np.repeat(x[-1:], pad)]) for x in (i, v, a))
        parts = []
        for s in range(0, v.size, self.chunk):
            part = (jnp.asarray(i[s : s + self.chunk]), jnp.asarray(v[s : s + self.chunk]),
                    jnp.asarray(a[s : s + self.chunk]))  # fmt: skip
            out = _members_jit(self.plan, self.n_window, self.models, self.track,
                               *shard_batch(part, self.chunk))  # fmt: skip
            parts.append(jax.tree_util.tree_map(np.asarray, out))
            self.bar.update(1)
        out = {k: np.concatenate([p[k] for p in parts])[:n].reshape(shape) for k in parts[0]}
        half = np.broadcast_to(self.half_clear[:, None, None], shape)
        outcome = lc.classify(out["amplitude_m"], out["previous_m"], out["diverged"], half,
                              floor_m=self.floor_m, settle_tol=self.settle_tol)  # fmt: skip
        return [
            Batch(
                speeds_kmh=speeds[k].copy(),
                outcome=outcome[k],
                amplitude_m=out["amplitude_m"][k],
                growth_rate=out["growth_per_s"][k],
                frequency_hz=out["frequency_hz"][k],
            )  # fmt: skip
            for k in range(n_sets)
        ]


def check_decay_test(floor_m, settle_tol) -> tuple[float, float]:
    """The decay test's ``floor_m`` [m] (> 0) and ``settle_tol`` (in (0, 1)), or raises."""
    floor_m = check_number(floor_m, "floor_m", unit="m", positive=True)
    settle_tol = check_number(settle_tol, "settle_tol", positive=True)
    if settle_tol >= 1.0:
        raise ConfigError(f"settle_tol must be in (0, 1), got {settle_tol:g}")
    return floor_m, settle_tol


def decay_test_text(floor_m: float, settle_tol: float) -> str:
    """The decay test in words, for reports."""
    return (
        f"decayed when the final window's max |u| is under {floor_m * 1e3:g} mm, decaying when "
        f"it is at most {1 - settle_tol:g} x the window before's; windows of "
        f"{WINDOW_FRACTION:g} of the run each"
    )


def inner_speeds(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` speeds strictly between ``lo`` and ``hi`` [km/h], evenly spaced."""
    return np.linspace(lo, hi, n + 2)[1:-1]


def onset(batches: list[Batch]) -> tuple[float, float]:
    """``(lo, hi)``: the lowest speed with sustained motion (``hi``) and the speed below it.

    ``lo`` is the highest speed below ``hi`` (every run there died out); NaN when ``hi`` is the
    lowest speed run.
    """
    v = np.concatenate([b.speeds_kmh for b in batches])
    sustained = np.concatenate([b.sustained.any(axis=1) for b in batches])
    order = np.argsort(v)
    v, sustained = v[order], sustained[order]
    if not sustained.any():
        return math.nan, math.nan
    i = int(np.argmax(sustained))
    return (float(v[i - 1]) if i > 0 else math.nan), float(v[i])


PROPORTIONAL_FACTOR = 2.0
"""Two disturbances at one speed coexist on different attractors when the larger one's final
amplitude per unit disturbance is this many times the smaller one's (a linear response is
proportional: factor 1)."""


def _coexist(b: Batch, amplitudes_m: np.ndarray) -> bool:
    """Whether at some speed a smaller disturbance dies out while a larger one does not."""
    gain = b.amplitude_m / amplitudes_m
    for s, g in zip(b.sustained, gain, strict=True):
        for k in np.flatnonzero(~s):
            larger = np.arange(k + 1, s.size)
            if np.any(s[larger] & (g[larger] > PROPORTIONAL_FACTOR * g[k])):
                return True
    return False


def bifurcation_kind(batches, amplitudes_m, v_nl: float, lo: float, linear: CriticalSpeed):
    """``"subcritical"``, ``"supercritical"`` or ``None`` by the rule of the module docstring."""
    if not math.isfinite(v_nl):
        return None
    resolution = v_nl - lo if math.isfinite(lo) else 0.0
    if linear.found and v_nl < linear.speed_kmh - resolution:
        return "subcritical"
    if any(_coexist(b, amplitudes_m) for b in batches):
        return "subcritical"
    return "supercritical"


def _first_sustained(batches: list[Batch], k: int) -> float:
    """Lowest speed at which disturbance ``k``'s motion is sustained [km/h] (NaN: none)."""
    v = np.concatenate([b.speeds_kmh for b in batches])
    s = np.concatenate([b.sustained[:, k] for b in batches])
    return float(v[s].min()) if s.any() else math.nan


def stability(
    params: VehicleParams,
    speeds_kmh,
    amplitudes_m=DEFAULT_AMPLITUDES_M,
    *,
    duration_s: float = DEFAULT_DURATION_S,
    options: ModelOptions = ModelOptions(),
    integrator: str = "rk4",
    refine: bool = True,
    floor_m: float = FLOOR_M,
    settle_tol: float = SETTLE_TOL,
    progress: bool | None = None,
) -> StabilityResult:
    """The bifurcation diagram by brute force, and the non-linear and linear critical speeds.

    Args:
        params: vehicle parameters (a car on a contact table too).
        speeds_kmh: speeds of the grid [km/h] (sorted; duplicates dropped).
        amplitudes_m: lateral disturbances [m] (:func:`disturbance_state`), each in ``(0, half
            clearance]``; include one that reaches the flange (docs/stability.md §2).
        duration_s: run length at the highest speed [s]; every member runs the same distance.
        options: model choices (creep law, flange); the linear critical speed uses the same.
        integrator: ``"rk4"`` or ``"etdrk4"`` (:class:`railjax.RunConfig`).
        refine: run a second batch (the grid's size) inside the grid interval below the first
            sustained motion, to narrow the non-linear critical speed.
        floor_m: final amplitude under which a run has decayed [m].
        settle_tol: relative change between the two final windows that counts as settled [1].
        progress: a bar over the compiled calls (``None``: on a terminal).

    Returns:
        A :class:`StabilityResult`.

    Raises:
        railjax.ConfigError: bad speeds, amplitudes, durations or options; the resource guard's
            :class:`railjax.ResourceError` before anything runs.
        railjax.ParameterError: ``params`` not one valid car.

    Example (a coarse diagram, about 15 s on 2 cores)::

        res = railjax.stability(car, [220.0, 240.0, 260.0], [1e-3, 6e-3], duration_s=10.0)
        res.nonlinear_critical_speed_kmh, res.bifurcation
    """
    require_float64()
    validate_params(params)
    check_options(options)
    progress = check_progress(progress)
    v = np.unique(check_speeds_kmh(speeds_kmh))
    a = check_amplitudes(amplitudes_m, 0.5 * float(params.track.clearance))
    duration_s = check_number(duration_s, "duration_s", unit="s", positive=True)
    floor_m, settle_tol = check_decay_test(floor_m, settle_tol)
    refine = bool(refine) and v.size >= 2
    plan, n_window = study_plan(params, v, duration_s, options, integrator)
    n_members = v.size * a.size
    n_calls_each = -(-n_members // min(n_members, MAX_CHUNK))
    resources.check_run(plan, what="stability", n_members=n_members * (1 + refine),
                        chunk=min(n_members, MAX_CHUNK), given_track_nodes=2,
                        keep_series=False)  # fmt: skip
    total = n_calls_each * (1 + refine)
    desc = f"stability, {n_members} runs of {duration_s:g} s" + (" + refinement" * refine)
    with progress_bar(progress, total=total, unit="call", desc=desc) as bar:
        runner = MemberRunner([params], plan, n_window, n_members, bar, floor_m, settle_tol)
        (grid,) = runner.run(v, a)
        batches = [grid]
        lo, hi = onset(batches)
        refinement = None
        if refine and math.isfinite(lo):
            (refinement,) = runner.run(inner_speeds(lo, hi, v.size), a)
            batches.append(refinement)
            lo, hi = onset(batches)
    linear = find_critical_speed(params, options=options)
    settings = {
        "duration_s": duration_s,
        "distance_m": plan.distance_m,
        "window_m": n_window * plan.save_spacing_m,
        "step_m": plan.step_m,
        "floor_mm": floor_m * 1e3,
        "settle_tol": settle_tol,
        "decay_test": decay_test_text(floor_m, settle_tol),
        "disturbance": "wheelsets and bogies displaced laterally by the amplitude, at rest",
        "creep_law": options.creep_law,
        "flange": options.flange,
        "integrator": integrator,
        "contact_geometry": "linear" if params.wheel_rail is None else "table",
        "half_clearance_m": float(runner.half_clear[0]),
    }
    return StabilityResult(
        amplitudes_m=a,
        grid=grid,
        refinement=refinement,
        nonlinear_critical_speed_kmh=hi,
        onset_bracket_kmh=(lo, hi),
        linear=linear,
        bifurcation=bifurcation_kind(batches, a, hi, lo, linear),
        small_disturbance_onset_kmh=_first_sustained(batches, 0),
        settings=settings,
    )


def hunting_run(
    params: VehicleParams,
    speed_kmh: float,
    amplitude_m: float,
    *,
    distance_m: float,
    step_m: float | None = None,
    options: ModelOptions = ModelOptions(),
    integrator: str = "rk4",
) -> SimulationResult:
    """One member of the study again, with its time series (``series.u``, ``series.time``).

    The same start (:func:`disturbance_state`), ideal track, distance and step as the study's
    members (``distance_m``, ``step_m``: :attr:`StabilityResult.settings`; the study's step is
    that of its lowest speed), saved every :data:`SAVE_SPACING_M`: its final window is the one
    the study measured. ``step_m=None``: the default step at ``speed_kmh``.
    """
    distance_m = check_number(distance_m, "distance_m", unit="m", positive=True)
    config = RunConfig(length_m=distance_m, lead_in_m=0.0, step_m=step_m,
                       save_spacing_m=SAVE_SPACING_M, options=check_options(options),
                       integrator=integrator)  # fmt: skip
    plan = make_plan(config, params, [speed_kmh])
    track = ideal_track(plan.track_length_m)
    return simulate(params, track, speed_kmh, config, initial_state=disturbance_state(amplitude_m))
