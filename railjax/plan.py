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
:func:`railjax.engine.sweep`.) The save grid is uniform in
distance (``save_spacing_m``), hence the same for every speed; ``save_rate_hz`` is a convenience
that picks the spacing giving at least that rate at the lowest speed of the run.

With ``RunConfig(integrator="etdrk4")`` the stiff creep part is integrated exponentially and the
bound is the flange spring's instead (:data:`EXPONENTIAL_STABILITY_LIMIT`, stable step growing as
the speed): the same ladder gives 0.25 m from about 90 km/h.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import jax
import jax.numpy as jnp
import numpy as np

from railjax import resources
from railjax.creep import contact_patch, creep_coefficients
from railjax.errors import ConfigError
from railjax.options import ModelOptions
from railjax.params import VehicleParams, validate_params
from railjax.units import check_speeds_kmh, kmh_to_ms

DEFAULT_STEP_M = 0.25
"""Largest default integration step in distance [m], where it is stable (from about 180 km/h).

Set by accuracy: at 0.24 m and 200 km/h the max and rms floor accelerations lie within 6e-5
relative of an adaptive Dopri8 reference (rtol 1e-10), at 0.32 m within 2.5e-4
(``benchmarks/step_convergence.py``); 0.25 m also divides the save and track grids.
"""
DEFAULT_LEAD_IN_M = 100.0
"""Default distance [m] before the evaluated stretch: taper, train length and transient."""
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
INTEGRATORS = ("rk4", "etdrk4")
"""Time integrators: classical Runge-Kutta, or exponential time differencing RK4 with the
linearised car as its exponential part (:func:`railjax.integrate.etdrk4_step`)."""
TRACK_MARGIN_M = 10.0
"""Track synthesised beyond the leading wheelset's last position [m]."""
MIN_EVALUATED_STEPS = 10
"""Fewest integration steps in the evaluated stretch: a max and an rms over fewer say nothing."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """What one run (or every member of a sweep) is asked to do; SI units.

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
            inside the time loop at constant memory (:mod:`railjax.streaming`), returned as
            ``Metrics.assessment``.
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
        _positive("length_m", self.length_m)
        _non_negative("lead_in_m", self.lead_in_m)
        for name in ("step_m", "save_spacing_m", "save_rate_hz"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name))
        if self.save_spacing_m is not None and self.save_rate_hz is not None:
            raise ConfigError("give save_spacing_m or save_rate_hz, not both")
        if not isinstance(self.options, ModelOptions):
            raise ConfigError(f"options must be a ModelOptions, got {type(self.options).__name__}")
        if self.integrator not in INTEGRATORS:
            raise ConfigError(
                f"integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}"
            )
        for name in ("include_gravity", "assess"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ConfigError(f"{name} must be True or False, got {getattr(self, name)!r}")

    @property
    def saves(self) -> bool:
        """Whether runs return time series."""
        return self.save_spacing_m is not None or self.save_rate_hz is not None


def _positive(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if value <= 0:
        raise ConfigError(f"{name} must be positive, got {value:g}")


def _non_negative(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if value < 0:
        raise ConfigError(f"{name} must be non-negative, got {value:g}")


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
        assess: run the assessment by the standards in the time loop (:mod:`railjax.streaming`).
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
        return max(1, round(math.sqrt(self.n_steps) / self.n_sub))

    @property
    def track_length_m(self) -> float:
        """Track length [m] a run of this plan reads (leading wheelset's distance + margin).

        The trailing wheelsets read behind the leading one, so its distance bounds them all.
        """
        return float(math.ceil(self.distance_m + TRACK_MARGIN_M))


def stiff_rate_constant(params: VehicleParams) -> jax.Array:
    """``C`` [m/s^2] such that the stiffest creep eigenvalue is about ``C / speed`` [1/s].

    From linear Kalker at the static load (:func:`railjax.creep.creep_coefficients`): the spin
    mode ``2 f11 r0^2 / J_yw``, the wheelset lateral ``2 f22 / m_w`` and yaw
    ``2 f11 e0^2 / J_zw`` creep 'dampings' times speed.
    """
    patch = contact_patch(params)
    f11, f22, _ = creep_coefficients(patch, patch.q0)
    b, c = params.bodies, params.contact
    return jnp.maximum(
        jnp.maximum(2 * f11 * c.r0**2 / b.J_yw, 2 * f22 / b.m_w), 2 * f11 * c.e0**2 / b.J_zw
    )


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


def make_plan(config: RunConfig, params: VehicleParams, speeds_kmh) -> RunPlan:
    """Validate a run for concrete parameters and speeds and lay out its steps.

    Args:
        config: the run asked for.
        params: concrete vehicle parameters (validated; they bound the stable step).
        speeds_kmh: every speed that will run with this plan [km/h].

    Raises:
        ConfigError: bad speeds, a given ``step_m`` unstable at the lowest speed, or an
            evaluated length of fewer than :data:`MIN_EVALUATED_STEPS` steps.
        railjax.params.ParameterError: bad parameters.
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
        from railjax.streaming import comfort_block_capacity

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
        from railjax.streaming import comfort_block_capacity

        need = comfort_block_capacity((plan.i_end - plan.i_start) * plan.step_m, kmh_to_ms(v_min))
        if need > plan.n_comfort_blocks:
            raise ConfigError(
                f"the plan holds {plan.n_comfort_blocks} comfort blocks but {v_min:g} km/h needs "
                f"{need}: make the plan with the lowest speed"
            )


MIN_SPECTRUM_BINS = 3
"""Frequencies a spectrum needs inside its peak band (:func:`railjax.spectra.find_peaks`)."""


def min_spectrum_length_m(plan: RunPlan, speeds_kmh) -> float:
    """Shortest evaluated length [m] whose saved series give spectra at every speed.

    Welch's estimate over a record of ``T`` seconds has frequencies ``k / T``: three of them up
    to the top of the peak band (20 Hz, :data:`railjax.spectra.DEFAULT_BAND_HZ`) need ``T >=
    3 / 20 s`` at the highest speed, and ``2 x 3`` saved samples (the Nyquist limit).
    """
    from railjax.spectra import DEFAULT_BAND_HZ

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
        from railjax.spectra import DEFAULT_BAND_HZ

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


@dataclasses.dataclass(frozen=True)
class TrackSpec:
    """How the tracks of a sweep are synthesised from seeds (static; see ``sample_alignment``).

    The length is not part of the spec: it follows from the run (:attr:`RunPlan.track_length_m`).

    Attributes:
        dx_m: grid step [m].
        taper_m: raised-cosine lead-in taper [m] (must lie inside the run's lead-in).
        lambda_min_m: shortest synthesised wavelength [m].
        lambda_max_m: longest synthesised wavelength [m] (the D1 scaling holds for any band
            that covers part of 3-25 m).
        gaussian: Gaussian coefficients instead of deterministic amplitudes with random phases.
    """

    dx_m: float = 0.25
    taper_m: float = 20.0
    lambda_min_m: float = 1.0
    lambda_max_m: float = 120.0
    gaussian: bool = False

    def validate(self, length_m: float, lead_in_m: float) -> None:
        """Raise :class:`railjax.track.TrackError`/:class:`ConfigError` for a bad spec."""
        from railjax.track import validate_track_config

        if self.taper_m > lead_in_m:
            raise ConfigError(
                f"taper_m = {self.taper_m:g} m must lie inside lead_in_m = {lead_in_m:g} m"
            )
        validate_track_config(
            length_m=length_m,
            dx_m=self.dx_m,
            taper_m=self.taper_m,
            lambda_min_m=self.lambda_min_m,
            lambda_max_m=self.lambda_max_m,
        )

    def sample(self, key, sigma_m, length_m: float):
        """One realisation ``length_m`` [m] long (static), D1-band sigma ``sigma_m`` [m]."""
        from railjax.track import sample_alignment

        return sample_alignment(
            key,
            sigma_m,
            length_m=length_m,
            dx_m=self.dx_m,
            taper_m=self.taper_m,
            lambda_min_m=self.lambda_min_m,
            lambda_max_m=self.lambda_max_m,
            gaussian=self.gaussian,
        )
