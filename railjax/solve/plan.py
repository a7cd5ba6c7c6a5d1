"""Run configuration and its static layout: what a run is asked to do, and how many steps it takes.

Two objects, one for each side of the ``jit`` boundary:

* :class:`RunConfig` is what a user asks for (evaluated length, lead-in, step, save grid, model
  options), in SI units, validated on construction.
* :class:`RunPlan` is the static layout :func:`make_plan` derives from it: step in distance,
  number of steps and saves, the evaluated window. It is hashable (part of the compile key) and
  holds **no speed and no parameter value**, so that every speed, seed, track or parameter set of
  the same shapes runs through one compiled program (``jax.grad`` and ``jax.vmap`` over them
  included).

The step is fixed in distance (``dt = step_m / speed``): members of a batch at different speeds
take the same steps and do equal work. Below about 180 km/h the step is set by RK4's stability
on the stiff creep modes (rate ~ C / speed, so the stable distance step grows as speed^2), above
it by accuracy: :func:`default_step_m` takes the largest ``DEFAULT_STEP_M / n`` (n = 1, 2, ...)
within :data:`STABILITY_LIMIT` at the lowest speed, 0.25 m from about 180 km/h, 62.5 mm at
100 km/h, so the steps divide the 0.25 m save and track grids and nearby speeds share a
program. (A sweep may split its speeds into groups that each take their own step:
:func:`railjax.solve.sweep.sweep`.) The save grid is uniform in
distance (``save_spacing_m``), hence the same for every speed; ``save_rate_hz`` is a convenience
that picks the spacing giving at least that rate at the lowest speed of the run.

With ``RunConfig(integrator="etdrk4")`` the stiff creep part is integrated exponentially and the
bound is the flange spring's instead (:data:`EXPONENTIAL_STABILITY_LIMIT`, stable step growing as
the speed): the same ladder gives 0.25 m from about 90 km/h.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from railjax.common import resources
from railjax.common.checks import check_flag, check_number
from railjax.common.errors import ConfigError
from railjax.common.units import check_speeds_kmh, kmh_to_ms
from railjax.model.options import ModelOptions, check_options
from railjax.model.params import VehicleParams, validate_params
from railjax.solve.step import default_step_m, stable_step_m

DEFAULT_LEAD_IN_M = 100.0
"""Default distance [m] before the evaluated stretch: taper, train length and transient."""
INTEGRATORS = ("rk4", "etdrk4")
"""Time integrators: classical Runge-Kutta, or exponential time differencing RK4 with the
linearised car as its exponential part (:func:`railjax.solve.integrate.etdrk4_step`)."""
TRACK_MARGIN_M = 10.0
"""Track synthesised beyond the leading wheelset's last position [m]."""
MIN_EVALUATED_STEPS = 10
"""Fewest integration steps in the evaluated stretch: a max and an rms over fewer say nothing."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """What one run (or every member of a sweep) is asked to do; SI units.

    Each length and rate is one number (an int, float, NumPy scalar or 0-d array, stored as a
    float); anything else is refused with a :class:`ConfigError` naming the field.

    Attributes:
        length_m: evaluated length of track [m] after the lead-in (> 0).
        lead_in_m: distance [m] before the evaluated stretch (>= 0): the track taper and the
            start-up transient, excluded from the metrics.
        step_m: integration step in distance [m]; ``None``: :func:`default_step_m` at the lowest
            speed (the largest ``0.25 m / n`` that is stable). A given step that is unstable
            raises.
        save_spacing_m: keep time series every this distance [m] (rounded to whole steps).
        save_rate_hz: keep time series at least at this rate [Hz] at the lowest speed (an
            alternative to ``save_spacing_m``; the spacing then depends on the speeds).
        options: static model choices.
        include_gravity: floor accelerations as an accelerometer reads them (``+ g roll_c``).
        assess: compute the assessment by the standards (EN 12299 comfort, Sperling, EN 14363)
            inside the time loop at constant memory (:mod:`railjax.analysis.loop_assessment`),
            returned as ``Metrics.assessment``.
        integrator: ``"rk4"`` (classical Runge-Kutta, stability-bound on the creep modes below
            about 180 km/h) or ``"etdrk4"`` (exponential: the linearised car exactly, the rest by
            ETDRK4; 0.25 m down to about 90 km/h). See :data:`INTEGRATORS`.

    With neither ``save_spacing_m`` nor ``save_rate_hz``, runs return metrics only.
    """

    length_m: float = 1000.0
    lead_in_m: float = DEFAULT_LEAD_IN_M
    step_m: float | None = None
    save_spacing_m: float | None = None
    save_rate_hz: float | None = None
    options: ModelOptions = ModelOptions()
    include_gravity: bool = False
    assess: bool = False
    integrator: str = "rk4"

    def __post_init__(self):
        # One number each (NumPy scalars and 0-d arrays too), kept as a float: the config is
        # hashable and compares by value whatever kind of number it was given.
        lengths = {"length_m": {"positive": True}, "lead_in_m": {"non_negative": True}}
        lengths |= {n: {"positive": True, "allow_none": True}
                    for n in ("step_m", "save_spacing_m", "save_rate_hz")}  # fmt: skip
        for name, rule in lengths.items():
            object.__setattr__(self, name, check_number(getattr(self, name), name, **rule))
        if self.save_spacing_m is not None and self.save_rate_hz is not None:
            raise ConfigError("give save_spacing_m or save_rate_hz, not both")
        check_options(self.options)
        if not isinstance(self.integrator, str) or self.integrator not in INTEGRATORS:
            raise ConfigError(
                f"integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}"
            )
        for name in ("include_gravity", "assess"):
            check_flag(getattr(self, name), name)

    @property
    def saves(self) -> bool:
        """Whether runs return time series."""
        return self.save_spacing_m is not None or self.save_rate_hz is not None


def segment_length(n_blocks: int, target: float) -> int:
    """Save blocks per checkpointed segment: near ``target``, padding the run as little as can be.

    The loop runs whole segments only (one copy of the step in the compiled program: a separate
    remainder loop would double the compile time), so ``n_segments * length - n_blocks`` blocks
    are padding, computed and masked out. Among the lengths within a factor 2 of ``target`` the
    one with the least padding (a divisor of ``n_blocks`` has none), then the nearest to it.
    """
    target = max(1.0, float(target))
    lo, hi = max(1, math.ceil(target / 2)), max(1, min(n_blocks, math.floor(2 * target)))
    if lo > hi:
        return max(1, min(n_blocks, round(target)))
    return min(
        range(lo, hi + 1),
        key=lambda d: ((-n_blocks) % d, abs(math.log(d / target)), d),
    )


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """Static layout of a run (hashable, part of the compile key; no speed, no parameter value).

    Attributes:
        step_m: integration step in distance [m].
        n_saves: number of save blocks.
        n_sub: steps per save block (series are sampled at the first step of each block).
        i_start, i_end: step indices of the evaluated stretch ``[i_start, i_end)``.
        save: whether time series are returned.
        options: model choices.
        include_gravity: add ``g * roll_c`` to the floor accelerations (accelerometer reading).
        assess: run the assessment by the standards in the time loop
            (:mod:`railjax.analysis.loop_assessment`).
        n_comfort_blocks: capacity of its N_MV list of 5 s blocks (from the lowest speed; a
            power of two, so that the plan changes only when the count doubles); 0 without it.
        integrator: ``"rk4"`` or ``"etdrk4"`` (:data:`INTEGRATORS`).
    """

    step_m: float
    n_saves: int
    n_sub: int
    i_start: int
    i_end: int
    save: bool
    options: ModelOptions = ModelOptions()
    include_gravity: bool = False
    assess: bool = False
    n_comfort_blocks: int = 0
    integrator: str = "rk4"

    @property
    def n_steps(self) -> int:
        """Total number of integration steps."""
        return self.n_saves * self.n_sub

    @property
    def distance_m(self) -> float:
        """Distance travelled by the leading wheelset [m]."""
        return self.n_steps * self.step_m

    @property
    def save_spacing_m(self) -> float:
        """Distance between saved samples [m]."""
        return self.n_sub * self.step_m

    @property
    def saves_per_segment(self) -> int:
        """Save blocks per checkpointed segment: about sqrt(n_steps) steps per segment.

        Reverse-mode differentiation then stores one carry per segment and recomputes one
        segment at a time: memory O(sqrt(n_steps)) instead of O(n_steps).
        """
        return segment_length(self.n_saves, math.sqrt(self.n_steps) / self.n_sub)

    @property
    def n_segments(self) -> int:
        """Checkpointed segments; the last may run past ``n_saves`` (padding, masked out)."""
        return -(-self.n_saves // self.saves_per_segment)

    @property
    def track_length_m(self) -> float:
        """Track length [m] a run of this plan reads (leading wheelset's distance + margin).

        The trailing wheelsets read behind the leading one, so its distance bounds them all.
        """
        return float(math.ceil(self.distance_m + TRACK_MARGIN_M))


def make_plan(config: RunConfig, params: VehicleParams, speeds_kmh) -> RunPlan:
    """Validate a run for concrete parameters and speeds and lay out its steps.

    Args:
        config: the run asked for.
        params: concrete vehicle parameters (validated; they bound the stable step).
        speeds_kmh: every speed that will run with this plan [km/h].

    Raises:
        ConfigError: bad speeds, a given ``step_m`` unstable at the lowest speed, or an
            evaluated length of fewer than :data:`MIN_EVALUATED_STEPS` steps.
        railjax.common.errors.ParameterError: bad parameters.
    """
    if not isinstance(config, RunConfig):
        raise ConfigError(f"config must be a RunConfig, got {type(config).__name__}")
    validate_params(params)
    v_min = float(check_speeds_kmh(speeds_kmh).min())
    limit = stable_step_m(params, v_min, config.integrator)
    if config.step_m is None:
        step_m = default_step_m(params, v_min, config.integrator)
    elif config.step_m > limit:
        raise ConfigError(
            f"step_m = {config.step_m:g} m is unstable at {v_min:g} km/h for integrator "
            f"{config.integrator!r} (limit {limit:.3g} m)"
        )
    else:
        step_m = float(config.step_m)
    if config.save_spacing_m is not None:
        n_sub = max(1, round(config.save_spacing_m / step_m))
    elif config.save_rate_hz is not None:
        n_sub = max(1, math.floor(kmh_to_ms(v_min) / (config.save_rate_hz * step_m)))
    else:
        n_sub = 1
    if not math.isfinite((config.lead_in_m + config.length_m) / step_m):
        raise ConfigError(f"step_m = {step_m:g} m is too small for a count of steps")
    i_start = round(config.lead_in_m / step_m)
    i_end = i_start + round(config.length_m / step_m)
    if i_end - i_start < MIN_EVALUATED_STEPS:
        name = resources.spell("length_m", "--length-m")
        raise ConfigError(
            f"{name} = {config.length_m:g} m holds {i_end - i_start} integration step(s) of "
            f"{step_m:g} m: the metrics need at least {MIN_EVALUATED_STEPS} "
            f"({MIN_EVALUATED_STEPS * step_m:g} m)"
        )
    n_blocks = 0
    if config.assess:
        from railjax.analysis.loop_assessment import comfort_block_capacity

        n_blocks = comfort_block_capacity((i_end - i_start) * step_m, kmh_to_ms(v_min))
    return RunPlan(
        step_m=float(step_m),
        n_saves=-(-i_end // n_sub),
        n_sub=n_sub,
        i_start=i_start,
        i_end=i_end,
        save=config.saves,
        options=config.options,
        include_gravity=bool(config.include_gravity),
        assess=bool(config.assess),
        n_comfort_blocks=n_blocks,
        integrator=config.integrator,
    )


def plan_for_sets(config: RunConfig, sets, speeds_kmh) -> RunPlan:
    """The plan stable at ``speeds_kmh`` for every parameter set of ``sets`` (the smallest step).

    The one rule for a program that runs several cars: a parameter design's sets
    (:func:`railjax.solve.sweep.sweep`) or the cars a differentiable objective can reach (the
    corners of its box, :func:`railjax.studies.member_objective.stable_plans`). Each set is
    validated by :func:`make_plan`; a given ``config.step_m`` must be stable for all of them.
    """
    return min((make_plan(config, p, speeds_kmh) for p in sets), key=lambda pl: pl.step_m)


def check_stable(plan: RunPlan, params: VehicleParams, speeds_kmh) -> None:
    """Raise :class:`ConfigError` if ``plan``'s step is unstable at the lowest of ``speeds_kmh``."""
    v_min = float(check_speeds_kmh(speeds_kmh).min())
    limit = stable_step_m(params, v_min, plan.integrator)
    if plan.step_m > limit:
        raise ConfigError(
            f"the plan's step {plan.step_m:g} m is unstable at {v_min:g} km/h for integrator "
            f"{plan.integrator!r} "
            f"(limit {limit:.3g} m): make the plan with the lowest speed"
        )
    if plan.assess:
        from railjax.analysis.loop_assessment import comfort_block_capacity

        need = comfort_block_capacity((plan.i_end - plan.i_start) * plan.step_m, kmh_to_ms(v_min))
        if need > plan.n_comfort_blocks:
            raise ConfigError(
                f"the plan holds {plan.n_comfort_blocks} comfort blocks but {v_min:g} km/h needs "
                f"{need}: make the plan with the lowest speed"
            )


MIN_SPECTRUM_BINS = 3
"""Frequencies a spectrum needs inside its peak band
(:func:`railjax.analysis.spectra.find_peaks`)."""


def min_spectrum_length_m(plan: RunPlan, speeds_kmh) -> float:
    """Shortest evaluated length [m] whose saved series give spectra at every speed.

    Welch's estimate over a record of ``T`` seconds has frequencies ``k / T``: three of them up
    to the top of the peak band (20 Hz, :data:`railjax.analysis.spectra.DEFAULT_BAND_HZ`) need ``T
    >= 3 / 20 s`` at the highest speed, and ``2 x 3`` saved samples (the Nyquist limit).
    """
    from railjax.analysis.spectra import DEFAULT_BAND_HZ

    v_max = kmh_to_ms(float(check_speeds_kmh(speeds_kmh).max()))
    record_s = MIN_SPECTRUM_BINS / DEFAULT_BAND_HZ[1]
    return max(record_s * v_max, 2 * MIN_SPECTRUM_BINS * plan.save_spacing_m)


def check_spectrum_length(plan: RunPlan, speeds_kmh, *, name: str = "length_m") -> None:
    """Raise :class:`ConfigError` if the evaluated stretch is too short for spectra.

    Only for runs that keep series for spectra (``plan.save``); see
    :func:`min_spectrum_length_m`. ``name`` is the length's name in the message.
    """
    if not plan.save:
        return
    have = (plan.i_end - plan.i_start) * plan.step_m
    need = min_spectrum_length_m(plan, speeds_kmh)
    n_samples = -(-plan.i_end // plan.n_sub) - -(-plan.i_start // plan.n_sub)
    if have < need - 1e-9 or n_samples < 2 * MIN_SPECTRUM_BINS:
        from railjax.analysis.spectra import DEFAULT_BAND_HZ

        top = DEFAULT_BAND_HZ[1]
        v_max = float(check_speeds_kmh(speeds_kmh).max())
        raise ConfigError(
            f"{name} = {have:g} m is too short for the spectra: they need at least "
            f"{math.ceil(need * 100) / 100:g} m at {v_max:g} km/h (a "
            f"{MIN_SPECTRUM_BINS / top:g} s record for {MIN_SPECTRUM_BINS} frequencies up to "
            f"{top:g} Hz, and {2 * MIN_SPECTRUM_BINS} saved samples)"
        )


def check_track_covers(track, plan: RunPlan) -> None:
    """Raise :class:`ConfigError` unless ``track`` (or every track of a batch) covers the plan."""
    have = float(np.min(np.asarray(track.dx))) * (track.values.shape[-1] - 1)
    if have + 1e-9 < plan.distance_m:
        raise ConfigError(
            f"track covers {have:g} m but the run needs {plan.distance_m:g} m "
            f"(lead-in + length, rounded to whole save blocks)"
        )
