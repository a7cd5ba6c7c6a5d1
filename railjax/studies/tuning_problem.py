"""A tuning problem: the car, the tuned parameters, the objective and the members it runs.

:func:`tuning_problem` validates and builds it; :class:`TuningProblem` gives the objective, its
gradient (forward or reverse mode) and their compiled programs through its
:class:`~railjax.studies.member_objective.MemberObjective` (the :class:`Objective` is the
reduction); :func:`check_gradient` compares the gradient with central differences.
:mod:`railjax.studies.tune` describes the objective.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Callable, Mapping, Sequence

import jax
import numpy as np

from railjax.common import resources
from railjax.common.checks import check_count, check_number, check_seeds
from railjax.common.errors import ConfigError
from railjax.common.precision import require_float64
from railjax.common.units import check_speeds_kmh, kmh_to_ms
from railjax.model.params import (
    VehicleParams,
    validate_params,
)
from railjax.model.spectrum import quality_sigma
from railjax.model.trackspec import TrackSpec
from railjax.solve.plan import RunConfig, RunPlan
from railjax.studies.member_objective import MemberObjective, gradient_mode, stable_plans
from railjax.studies.objective import Objective
from railjax.studies.tunable import Tunable, make_tunable

__all__ = [
    "TuningProblem",
    "check_gradient",
    "check_tune",
    "tuning_problem",
]


@dataclasses.dataclass(frozen=True)
class TuningProblem:
    """A validated tuning problem: everything but the optimiser (build with :func:`tuning_problem`).

    Attributes:
        params: the starting car.
        tunable: tuned parameters and their coordinates.
        objective: what is minimised (the reduction of :attr:`member_objective`).
        speeds_kmh: speeds of the members [km/h].
        quality: track-quality label (``"QN2"`` or ``"sigma=..."``).
        sigma_m: D1-band standard deviation of the alignment [m].
        seeds: training seeds.
        validation_seeds: held-out seeds (never used for the gradient).
        plan: static run layout of every member, stable for every car of the bounds' box.
        track: track synthesis settings.
        config: the run asked for.
        alignment_scale: the factor ``sigma_m`` includes on the quality's sigma (1: none).
    """

    params: VehicleParams
    tunable: Tunable
    objective: Objective
    speeds_kmh: tuple[float, ...]
    quality: str
    sigma_m: float
    seeds: tuple[int, ...]
    validation_seeds: tuple[int, ...]
    plan: RunPlan
    track: TrackSpec
    config: RunConfig
    alignment_scale: float = 1.0

    def settings(self) -> dict:
        """The problem as plain values (for reports and ``--json``)."""
        t = self.tunable
        return {
            "params": list(t.names),
            "bounds": {n: list(b) for n, b in zip(t.names, t.bounds, strict=True) if b},
            "speeds_kmh": list(self.speeds_kmh),
            "quality": self.quality,
            "sigma_m": self.sigma_m,
            **({"alignment_scale": self.alignment_scale} if self.alignment_scale != 1.0 else {}),
            "seeds": list(self.seeds),
            "validation_seeds": list(self.validation_seeds),
            "length_m": float(self.config.length_m),
            "lead_in_m": float(self.config.lead_in_m),
            "step_m": self.plan.step_m,
            "options": dataclasses.asdict(self.config.options),
            "objective": self.objective.settings(),
            "track": dataclasses.asdict(self.track),
        }

    @property
    def member_objective(self) -> MemberObjective:
        """The objective as a :class:`MemberObjective` (its compiled programs, its gradients)."""
        return MemberObjective(self.params, self.tunable, self.objective, (self.plan,),
                               self.track, self.speeds_kmh, has_aux=True)  # fmt: skip

    def members(self, seeds) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Flat ``(seeds, sigmas, speeds)`` of the members of ``seeds`` x speeds."""
        return self.member_objective.members(seeds, self.sigma_m)

    def evaluate(self, z, members, *, per_member_params: bool = False):
        """``(loss, aux)`` at ``z`` over ``members`` (pure; :meth:`Objective.__call__` for aux)."""
        return self.member_objective.evaluate(z, members, per_member=per_member_params)

    def _mode(self, mode: str) -> str:
        return gradient_mode(mode, self.tunable.size)

    def value_and_grad(self, mode: str = "auto") -> Callable:
        """``(z, members) -> ((loss, aux), gradient)`` in ``mode`` (compiled)."""
        return functools.partial(self.member_objective.value_and_grad, mode=self._mode(mode))

    def loss_fn(self, members, mode: str = "auto") -> Callable:
        """Scalar ``z -> loss`` over ``members``, ``jax.grad`` in ``mode`` (``MemberObjective``)."""
        return self.member_objective.loss_fn(members, self._mode(mode))

    def searched_loss(self, mode: str = "auto") -> tuple[Callable, tuple]:
        """``(loss, args)``: ``loss(z, *args, members, None)`` is :meth:`loss_fn`'s scalar.

        One function per static key (``MemberObjective.searched_loss``).
        """
        return self.member_objective.searched_loss(self._mode(mode))

    def compiled(self, kind: str, mode: str = "auto") -> Callable:
        """The compiled ``"loss"`` (``(z, members) -> (loss, aux)``) or ``"value_and_grad"``.

        One program per static key of :attr:`member_objective`, member count and mode, shared by
        every problem that differs only in values: starting car, bounds, seeds, sigma, and
        speeds that keep the plan's step.
        """
        if kind == "loss":
            return self.member_objective.value
        if kind == "value_and_grad":
            return self.value_and_grad(mode)
        raise ValueError(f"kind must be 'loss' or 'value_and_grad', got {kind!r}")


def _series_for(objective: Objective, config: RunConfig) -> RunConfig:
    """The run config of the objective: no series (metrics, and N_MV, reduced in the loop)."""
    return dataclasses.replace(
        config, save_spacing_m=None, save_rate_hz=None, assess="nmv_worst" in objective.names
    )


def _check_comfort_block(plan: RunPlan, speeds) -> None:
    """N_MV needs one 5 s block of evaluated stretch at the highest speed."""
    from railjax.analysis.comfort import COMFORT_WINDOW_S

    v = float(np.max(speeds))
    have_s = (plan.i_end - plan.i_start) * plan.step_m / kmh_to_ms(v)
    if have_s < COMFORT_WINDOW_S - 1e-9:
        raise ConfigError(
            f"objective nmv_worst needs at least one {COMFORT_WINDOW_S:g} s comfort block: "
            f"the evaluated stretch lasts {have_s:.3f} s at {v:g} km/h"
        )


def _check_resources(plan, track, n_train, n_held, n_params, mode, steps=1) -> None:
    """Refuse, before anything is built, a problem beyond the limits of :mod:`resources`.

    ``n_train``, ``n_held``: training and held-out members (seeds x speeds). All members of an
    objective run in one program (no chunking), the training and the held-out one after the
    other, so the larger set counts. Forward mode carries one tangent per parameter with the
    state; reverse mode recomputes one checkpointed segment. Work: ``steps`` optimiser steps,
    each a gradient (about 2.3 + 1.15 n forward runs in forward mode, 6.5 in reverse mode,
    ``benchmarks/README.md``) and a held-out objective.
    """
    n_max = max(n_train, n_held)
    cost = 2.3 + 1.15 * n_params if mode == "forward" else 6.5
    runs = steps * (cost * n_train + n_held)
    resources.check_run(
        plan,
        what="tuning problem",
        n_members=n_max,
        chunk=n_max,
        dx_m=track.dx_m,
        tangents=n_params if mode == "forward" else 0,
        reverse=mode == "reverse",
        extra_steps=int(max(runs - n_max, 0) * plan.n_steps),
        hint=resources.spell(
            "use fewer seeds (n_seeds, n_validation_seeds), speeds or a shorter length_m",
            "use fewer --seeds/--validation-seeds or a shorter --length-m",
        ),
        work_hint=resources.spell(
            "use fewer steps, seeds (n_seeds, n_validation_seeds) or a shorter length_m",
            "use fewer --steps, --seeds/--validation-seeds or a shorter --length-m",
        ),
    )


def check_tune(problem: TuningProblem, *, steps: int = 30, gradient_mode: str = "auto") -> None:
    """Refuse a :func:`tune` run beyond the memory and work limits of the resource guard.

    What :func:`tune` checks first, for callers that want the refusal before anything else
    (the command line, before its log line).

    Raises:
        railjax.common.errors.ResourceError: the estimate, the limit and what to change.
    """
    n_speeds = len(problem.speeds_kmh)
    _check_resources(problem.plan, problem.track, len(problem.seeds) * n_speeds,
                     len(problem.validation_seeds) * n_speeds, problem.tunable.size,
                     problem._mode(gradient_mode), steps)  # fmt: skip


def _seeds(n: int, start: int) -> tuple[int, ...]:
    return tuple(range(int(start), int(start) + n))


def tuning_problem(
    params: VehicleParams,
    names: Sequence[str] = ("c_yc", "c_xc"),
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    speeds_kmh: Sequence[float] = (200.0,),
    quality: str = "QN2",
    vmax_kmh: float = 200.0,
    sigma_m: float | None = None,
    alignment_scale: float = 1.0,
    n_seeds: int = 16,
    n_validation_seeds: int = 16,
    seed0: int = 0,
    objective: Objective | str | Mapping[str, float] = "rms_worst",
    min_critical_kmh: float | None = None,
    critical_margin: float = 1.1,
    flange_weight: float = 0.0,
    stability_kmh: float | None = None,
    stability_weight: float = 1.0,
    config: RunConfig | None = None,
    track: TrackSpec = TrackSpec(),
    **settings,
) -> TuningProblem:
    """Build and validate a :class:`TuningProblem`.

    Args:
        params: the starting car.
        names: parameters to tune (any of :func:`railjax.model.params.parameter_names`, positive).
        bounds: ``{name: (lo, hi)}`` box bounds [SI], optional per parameter.
        speeds_kmh: speeds of the objective [km/h] (each seed runs at each speed).
        quality: UIC 518 level (``"QN1"``/``"QN2"``) for the speed class ``vmax_kmh``.
        vmax_kmh: the vehicle's maximum speed [km/h].
        sigma_m: explicit D1-band sigma [m] instead of ``quality``.
        alignment_scale: factor on ``quality``'s D1-band sigma, keeping its name (a preset's
            scenario: :class:`railjax.model.scenario.TrackScenario`); not with ``sigma_m``.
        n_seeds: training realisations, seeds ``seed0 ..``.
        n_validation_seeds: held-out realisations, the seeds after the training ones.
        seed0: first training seed.
        objective: an :class:`Objective`, a term name or ``{term: weight}``.
        min_critical_kmh: critical speed to keep [km/h]; default ``critical_margin * vmax_kmh``
            (unless ``objective`` is an :class:`Objective`, which carries its own).
        critical_margin: see ``min_critical_kmh``.
        flange_weight: weight of the flange penalty [m/s^2] (0: off; see :class:`Objective`),
            unless ``objective`` is an :class:`Objective`.
        stability_kmh: speed [km/h] of the non-linear stability term (how a flange-reaching
            disturbance decays on ideal track, :func:`railjax.studies.stability_term.decay_measure`;
            e.g. 1.1 x vmax), unless ``objective`` is an :class:`Objective`; ``None``: off.
        stability_weight: its weight [m/s^2].
        config: run of every member (default: 500 m evaluated, metrics only).
        track: track synthesis settings.
        **settings: :class:`railjax.solve.plan.RunConfig` fields replacing those of ``config``.
    """
    require_float64()
    from railjax.solve.simulate import config_with  # one rule for keyword run settings

    validate_params(params)
    config = config_with(config, settings, RunConfig(length_m=500.0))
    if not isinstance(track, TrackSpec):
        raise ConfigError(f"track must be a TrackSpec, got {type(track).__name__}")
    tunable = make_tunable(params, names, bounds)
    vmax_kmh = check_number(vmax_kmh, "vmax_kmh", unit="km/h", finite=False)  # kind; range: UIC 518
    if not isinstance(objective, Objective):
        critical_margin = check_number(critical_margin, "critical_margin", finite=False)
        if not (math.isfinite(critical_margin) and critical_margin > 0):
            raise ConfigError(f"critical_margin must be > 0, got {critical_margin!r}")
        v_crit = critical_margin * vmax_kmh if min_critical_kmh is None else min_critical_kmh
        objective = Objective(terms=objective, min_critical_kmh=v_crit, flange_weight=flange_weight,
                              stability_kmh=stability_kmh,
                              stability_weight=stability_weight)  # fmt: skip
    speeds = check_speeds_kmh(speeds_kmh, name="speeds_kmh")
    config = _series_for(objective, config)
    scale = alignment_scale
    if isinstance(scale, bool) or not (isinstance(scale, numbers.Real) and 0 < scale < math.inf):
        raise ConfigError(f"alignment_scale must be a positive number, got {scale!r}")
    if sigma_m is not None:
        sigma_m = check_number(sigma_m, "sigma_m", unit="m", finite=False)
        if not (math.isfinite(sigma_m) and sigma_m > 0):
            raise ConfigError(f"sigma_m must be a positive number [m], got {sigma_m!r}")
        if scale != 1.0:
            raise ConfigError("alignment_scale scales the quality's sigma, not an explicit sigma_m")
        label, sigma = f"sigma={sigma_m * 1e3:g}mm", float(sigma_m)
    else:
        if not isinstance(quality, str):
            raise ConfigError(f"quality must be a name such as 'QN2', got {quality!r}")
        label, sigma = quality, float(quality_sigma(quality, vmax_kmh)) * float(scale)
    n_seeds = check_count("n_seeds", n_seeds)
    n_validation_seeds = check_count("n_validation_seeds", n_validation_seeds)
    # Training and held-out seeds are one consecutive range.
    seed0, _ = check_seeds(
        seed0, n_seeds + n_validation_seeds, count_name="n_seeds + n_validation_seeds"
    )
    # The step is stable for every car of the box (and the starting car); an unbounded value
    # that needs a finer step shows as a diverged member (penalised), never as a silently wrong
    # one.
    (plan,) = stable_plans(config, params, tunable.box, speeds)
    if objective.stability_kmh is not None and objective.stability_plan is None:
        from railjax.studies.member_objective import box_cars
        from railjax.studies.stability_term import decay_plan

        stab = decay_plan(config, box_cars(params, tunable.box), objective.stability_kmh,
                          objective.stability_duration_s)  # fmt: skip
        objective = dataclasses.replace(objective, stability_plan=stab)
    track.validate(plan.track_length_m, config.lead_in_m)
    if "nmv_worst" in objective.names:
        _check_comfort_block(plan, speeds)
    mode = gradient_mode("auto", tunable.size)
    n_speeds = len(speeds)
    _check_resources(plan, track, n_seeds * n_speeds, n_validation_seeds * n_speeds,
                     tunable.size, mode)  # fmt: skip
    seeds = _seeds(n_seeds, seed0)
    validation = _seeds(n_validation_seeds, seed0 + n_seeds)
    return TuningProblem(
        params=params,
        tunable=tunable,
        objective=objective,
        speeds_kmh=tuple(float(v) for v in speeds),
        quality=label,
        sigma_m=sigma,
        seeds=seeds,
        validation_seeds=validation,
        plan=plan,
        track=track,
        config=config,
        alignment_scale=float(scale),
    )


# --- gradient check -----------------------------------------------------------------------------


def check_gradient(problem: TuningProblem, z=None, *, mode: str = "auto", h: float = 1e-4) -> dict:
    """Gradient of the training objective against central finite differences in ``z``.

    Returns ``{"gradient", "finite_difference", "rel_err", "h"}`` with ``rel_err`` the largest
    ``|g - fd|`` over the components divided by ``max |fd|`` (float64; ``h`` in log space, a
    relative step of the parameter; :meth:`MemberObjective.check_gradient`).
    """
    z = problem.tunable.z0() if z is None else z
    members = problem.members(problem.seeds)
    return problem.member_objective.check_gradient(z, members, mode=problem._mode(mode), h=h)
