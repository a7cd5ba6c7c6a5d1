"""Gradient-based tuning of suspension parameters on a Monte Carlo ride objective.

The objective is a pure function ``z -> scalar`` of unconstrained coordinates ``z`` (one per tuned
parameter), evaluated on a fixed set of track seeds (common random numbers: every evaluation sees
the same realisations) through :func:`railjax.solve.simulate.sweep_members`, the compiled core of
:func:`railjax.solve.sweep.sweep`: the tracks are synthesised from the seeds inside the computation,
so a new parameter value never retraces.

**Parametrisation** (:class:`Tunable`): each parameter ``p`` is tuned in log space, which keeps it
positive and makes a step a relative change. Without bounds ``p = p0 exp(z)`` (``z = 0`` is the
starting car); with box bounds ``[lo, hi]`` (SI, ``0 < lo < hi``)
``log p = log lo + (log hi - log lo) sigmoid(z)``, a smooth bijection onto the open box.

**Objective** (:class:`Objective`), a weighted sum of named terms, each a mean over the members
(seeds x speeds), in m/s^2 for the acceleration terms and dimensionless for N_MV (the penalties
and :data:`DIVERGED_PENALTY` are in the units of the terms' values):

* ``"rms_worst"``: the rms floor lateral acceleration at the worst of the three points
  (centre, front, rear: spec `assessment.md` §1);
* ``"rms_points"``: the weighted sum of the three points' rms (``point_weights``);
* ``"nmv_worst"``: the EN 12299 simplified mean comfort N_MV, lateral term only
  (as :func:`railjax.analysis.comfort.nmv_lateral`, Harrell-Davis 95th percentile of the 5 s rms
  values of the Wd-weighted acceleration, so that it is smooth), at the worst point, dimensionless.
  It is computed in the time loop at every step (:mod:`railjax.analysis.loop_assessment`,
  ``RunConfig(assess=True)``): no series is kept, so memory does not grow with the length, and new
  speeds keep the program. It needs at least one 5 s block of evaluated stretch at the highest
  speed; the Wd filter runs over the whole run, lead-in included, so that its 0.4 Hz high-pass has
  settled when the evaluated stretch begins;

plus two smooth penalties:

* **stability**: the linear critical speed must not fall below ``min_critical_kmh``. With
  ``g = max Re lam`` of the Jacobian (:func:`railjax.model.linearise.jacobian`, linear Kalker,
  centred equilibrium) at ``min_critical_kmh``, the car is stable there iff ``g < 0``; the penalty
  is ``critical_weight * softplus(g_s / critical_scale)`` with ``g_s`` the soft maximum
  ``critical_scale * logsumexp(Re lam / critical_scale)`` over the non-neutral eigenvalues.
  The soft maximum is what makes it differentiable everywhere: where two branches cross as the
  least-damped one the hard maximum has a kink, the soft one blends them; a complex-conjugate pair
  (equal real parts) only shifts it by ``critical_scale * log 2``, and ``g_s >= g`` always
  (conservative). Eigenvalue derivatives are the diagonal of ``V^-1 dA V`` (JAX's ``eig`` rule),
  exact for the simple eigenvalues this car has (checked against finite differences in the tests);
* **flange** (off unless ``flange_weight > 0``): ``flange_weight * softplus((u - u_ref) / s)``
  with ``u`` the largest wheelset displacement of the member and ``u_ref = flange_fraction``
  times the half clearance.

**Failures**: a member that diverged (non-finite, derailed, lifted wheel; see
:mod:`railjax.solve.integrate`) contributes :attr:`Objective.diverged_penalty` (10 m/s^2, about 30
times the reference car's rms) in place of its terms, with zero gradient; its own NaNs never reach
the optimiser (forward mode selects them away; reverse mode drops them per member, see
:func:`drop_nonfinite_cotangent`).

**Gradients**: forward mode (one batched ``jax.jvp`` tangent per parameter; memory independent of
the length, cost growing with the number of parameters) or reverse mode (``jax.grad`` through the
checkpointed time loop of :func:`railjax.solve.integrate.integrate`; memory O(sqrt(steps)), cost
independent of the number of parameters). ``"auto"`` picks forward mode up to
:data:`FORWARD_MAX_PARAMS` parameters, the crossover measured by ``benchmarks/gradient_memory.py``
(see ``benchmarks/README.md``).

**Flange model for gradients**: the exact dead-band flange spring (paper eq. (3)) is kinked at
the half clearance; the gradient of the Monte Carlo mean is still usable, as measured in
``benchmarks/README.md`` ("Gradients through flange contact"), so tuning runs the same exact model
as ``railjax simulate`` by default. ``ModelOptions(flange="smooth")`` is available through the
run config.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis import critical_speed as _modes
from railjax.common import resources
from railjax.common.checks import check_seeds
from railjax.common.errors import ConfigError
from railjax.common.precision import require_float64
from railjax.common.units import check_speeds_kmh, kmh_to_ms
from railjax.model.dynamics import prepare
from railjax.model.params import (
    UNITS,
    VehicleParams,
    with_values,
)
from railjax.model.spectrum import quality_sigma
from railjax.model.trackspec import TrackSpec
from railjax.solve.plan import RunConfig, RunPlan, make_plan
from railjax.solve.simulate import shard_batch, sweep_members
from railjax.studies.objective import Objective, drop_nonfinite_cotangent, soft_growth_rate
from railjax.studies.optimize import check_count, make_optimizer, minimise
from railjax.studies.tunable import (
    FORWARD_MAX_PARAMS,
    GRADIENT_MODES,
    Tunable,
    make_tunable,
    tunable_values,
)

__all__ = [
    "TuneResult",
    "TuningProblem",
    "check_gradient",
    "check_tune",
    "tune",
    "tuning_problem",
]


@dataclasses.dataclass(frozen=True)
class TuningProblem:
    """A validated tuning problem: everything but the optimiser (build with :func:`tuning_problem`).

    Attributes:
        params: the starting car.
        tunable: tuned parameters and their coordinates.
        objective: what is minimised.
        speeds_kmh: speeds of the members [km/h].
        quality: track-quality label (``"QN2"`` or ``"sigma=..."``).
        sigma_m: D1-band standard deviation of the alignment [m].
        seeds: training seeds.
        validation_seeds: held-out seeds (never used for the gradient).
        plan: static run layout of every member.
        track: track synthesis settings.
        config: the run asked for.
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

    def settings(self) -> dict:
        """The problem as plain values (for reports and ``--json``)."""
        t = self.tunable
        return {
            "params": list(t.names),
            "bounds": {n: list(b) for n, b in zip(t.names, t.bounds, strict=True) if b},
            "speeds_kmh": list(self.speeds_kmh),
            "quality": self.quality,
            "sigma_m": self.sigma_m,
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
    def static(self) -> _Static:
        """What the compiled programs depend on (hashable): names, box flags, objective, run."""
        return _Static(self.tunable.names, self.tunable.bounded, self.objective, self.plan,
                       self.track)  # fmt: skip

    def members(self, seeds) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Flat ``(seeds, sigmas, speeds)`` of the members of ``seeds`` x speeds."""
        s, v = np.meshgrid(np.asarray(seeds, dtype=np.int64), self.speeds_kmh, indexing="ij")
        n = s.size
        return shard_batch(
            (jnp.asarray(s.ravel()), jnp.full(n, self.sigma_m), jnp.asarray(v.ravel())), n
        )

    def evaluate(self, z, members, *, per_member_params: bool = False):
        """``(loss, aux)`` at ``z`` over ``members`` (pure; see the module docstring).

        ``aux`` has the mean of each objective term over the members that ran through, the
        number of diverged members, the largest ``|u|`` [m] and, with a stability penalty, the
        soft growth rate [1/s] at ``min_critical_kmh`` and the penalty.
        """
        return _evaluate(self.static, self.params, self.tunable.arrays(), z, members,
                         per_member_params)  # fmt: skip

    def _mode(self, mode: str) -> str:
        if mode not in GRADIENT_MODES:
            raise ConfigError(f"gradient mode must be one of {', '.join(GRADIENT_MODES)}")
        if mode == "auto":
            return "forward" if self.tunable.size <= FORWARD_MAX_PARAMS else "reverse"
        return mode

    def value_and_grad(self, mode: str = "auto") -> Callable:
        """``(z, members) -> ((loss, aux), gradient)`` (pure; :meth:`compiled` for its jit)."""
        return functools.partial(_value_and_grad, self.static, self._mode(mode), self.params,
                                 self.tunable.arrays())  # fmt: skip

    def loss_fn(self, members, mode: str = "auto") -> Callable:
        """Scalar ``z -> loss`` over ``members`` whose ``jax.grad`` is computed in ``mode``.

        Forward mode is wired in through ``jax.custom_vjp``, so a caller that asks for a
        reverse-mode gradient (the ``optax`` line searches) gets the forward-mode one.
        """
        if self._mode(mode) == "reverse":
            return lambda z: self.evaluate(z, members, per_member_params=True)[0]
        vg = self.value_and_grad(mode)

        @jax.custom_vjp
        def loss(z):
            return self.evaluate(z, members)[0]

        def fwd(z):
            (value, _), grad = vg(z, members)
            return value, grad

        loss.defvjp(fwd, lambda grad, ct: (ct * grad,))
        return loss

    def compiled(self, kind: str, mode: str = "auto") -> Callable:
        """The compiled ``"loss"`` (``(z, members) -> (loss, aux)``) or ``"value_and_grad"``.

        One program per :attr:`static` key, member count and mode, shared by every problem
        that differs only in values: starting car, bounds, seeds, sigma, and speeds that keep
        the plan's step.
        """
        arrays = self.tunable.arrays()
        if kind == "loss":
            return functools.partial(_loss_jit, self.static, self.params, arrays)
        if kind == "value_and_grad":
            return functools.partial(_vg_jit, self.static, self._mode(mode), self.params, arrays)
        raise ValueError(f"kind must be 'loss' or 'value_and_grad', got {kind!r}")


class _Static(NamedTuple):
    names: tuple[str, ...]
    bounded: tuple[bool, ...]
    objective: Objective
    plan: RunPlan
    track: TrackSpec


def _car(names, params: VehicleParams, values) -> VehicleParams:
    return with_values(params, **{n: values[i] for i, n in enumerate(names)})


def _evaluate(static: _Static, params, arrays, z, members, per_member_params=False):
    """:meth:`TuningProblem.evaluate` as a pure function of arrays (``static`` hashable)."""
    obj = static.objective
    model = prepare(_car(static.names, params, tunable_values(static.bounded, arrays, z)))
    seeds, sigmas, speeds = members
    run_model = model
    if per_member_params:  # reverse mode: each member's cotangent cleaned on its own
        n = seeds.shape[0]
        run_model = jax.tree_util.tree_map(
            lambda a: drop_nonfinite_cotangent(jnp.broadcast_to(a, (n, *a.shape))), model
        )
    metrics, _ = sweep_members(static.plan, static.track, run_model, seeds, sigmas, speeds)
    diverged = metrics.diverged
    rms = metrics.acc_rms
    parts = {
        "rms_worst": jnp.max(rms, axis=-1),
        "rms_points": rms @ jnp.asarray(obj.point_weights),
    }
    if static.plan.assess:  # N_MV from the time loop (smooth percentile)
        parts["nmv_worst"] = jnp.max(metrics.assessment.nmv_y_smooth, axis=-1)
    member = sum(w * parts[k] for k, w in obj.terms)
    u = jnp.max(metrics.u_max, axis=-1)
    flange = jnp.zeros_like(u)
    if obj.flange_weight > 0:
        u_ref = obj.flange_fraction * 0.5 * model.params.track.clearance
        flange = obj.flange_weight * jax.nn.softplus((u - u_ref) / obj.flange_scale_m)
    member = jnp.where(diverged, obj.diverged_penalty, member + flange)
    loss = jnp.mean(member)
    n_ok = jnp.sum(~diverged)
    # Term means over the members that ran through (NaN when none did).
    aux = {
        k: jnp.where(n_ok > 0, jnp.sum(jnp.where(diverged, 0.0, parts[k])), jnp.nan)
        / jnp.maximum(n_ok, 1)
        for k in obj.names
    }
    aux["flange_penalty"] = jnp.mean(jnp.where(diverged, 0.0, flange))
    aux["n_diverged"] = jnp.sum(diverged)
    aux["u_max_m"] = jnp.max(jnp.where(diverged, 0.0, u))
    if obj.min_critical_kmh is not None:
        g = soft_growth_rate(model, obj.min_critical_kmh, obj.critical_scale)
        penalty = obj.critical_weight * jax.nn.softplus(g / obj.critical_scale)
        loss = loss + penalty
        aux["growth_rate_per_s"] = g
        aux["critical_penalty"] = penalty
    return loss, aux


def _value_and_grad(static: _Static, mode: str, params, arrays, z, members):
    """``((loss, aux), gradient)`` in ``mode`` (``"forward"`` or ``"reverse"``)."""
    if mode == "reverse":
        return jax.value_and_grad(
            lambda x: _evaluate(static, params, arrays, x, members, True), has_aux=True
        )(z)

    def push(t):
        return jax.jvp(lambda x: _evaluate(static, params, arrays, x, members), (z,), (t,),
                       has_aux=True)  # fmt: skip

    # One batched tangent per parameter; the primal does not depend on them (out_axes None).
    eye = jnp.eye(z.shape[0], dtype=z.dtype)
    value, tangents, aux = jax.vmap(push, out_axes=(None, 0, None))(eye)
    return (value, aux), tangents


def _loss(static: _Static, params, arrays, z, members):
    return _evaluate(static, params, arrays, z, members)


_loss_jit = jax.jit(_loss, static_argnums=0)
_vg_jit = jax.jit(_value_and_grad, static_argnums=(0, 1))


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
    n_seeds: int = 16,
    n_validation_seeds: int = 16,
    seed0: int = 0,
    objective: Objective | str | Mapping[str, float] = "rms_worst",
    min_critical_kmh: float | None = None,
    critical_margin: float = 1.1,
    flange_weight: float = 0.0,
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
        n_seeds: training realisations, seeds ``seed0 ..``.
        n_validation_seeds: held-out realisations, the seeds after the training ones.
        seed0: first training seed.
        objective: an :class:`Objective`, a term name or ``{term: weight}``.
        min_critical_kmh: critical speed to keep [km/h]; default ``critical_margin * vmax_kmh``
            (unless ``objective`` is an :class:`Objective`, which carries its own).
        critical_margin: see ``min_critical_kmh``.
        flange_weight: weight of the flange penalty [m/s^2] (0: off; see :class:`Objective`),
            unless ``objective`` is an :class:`Objective`.
        config: run of every member (default: 500 m evaluated, metrics only).
        track: track synthesis settings.
        **settings: :class:`railjax.solve.plan.RunConfig` fields replacing those of ``config``.
    """
    require_float64()
    from railjax.solve.simulate import config_with  # one rule for keyword run settings

    config = config_with(config, settings, RunConfig(length_m=500.0))
    if not isinstance(track, TrackSpec):
        raise ConfigError(f"track must be a TrackSpec, got {type(track).__name__}")
    tunable = make_tunable(params, names, bounds)
    if not isinstance(objective, Objective):
        if not (math.isfinite(critical_margin) and critical_margin > 0):
            raise ConfigError(f"critical_margin must be > 0, got {critical_margin!r}")
        v_crit = critical_margin * vmax_kmh if min_critical_kmh is None else min_critical_kmh
        objective = Objective(
            terms=objective, min_critical_kmh=v_crit, flange_weight=float(flange_weight)
        )
    speeds = check_speeds_kmh(speeds_kmh)
    config = _series_for(objective, config)
    if sigma_m is not None:
        if not (math.isfinite(sigma_m) and sigma_m > 0):
            raise ConfigError(f"sigma_m must be a positive number [m], got {sigma_m!r}")
        label, sigma = f"sigma={sigma_m * 1e3:g}mm", float(sigma_m)
    else:
        if not isinstance(quality, str):
            raise ConfigError(f"quality must be a name such as 'QN2', got {quality!r}")
        label, sigma = quality, float(quality_sigma(quality, vmax_kmh))
    n_seeds = check_count("n_seeds", n_seeds)
    n_validation_seeds = check_count("n_validation_seeds", n_validation_seeds)
    # Training and held-out seeds are one consecutive range.
    seed0, _ = check_seeds(
        seed0, n_seeds + n_validation_seeds, count_name="n_seeds + n_validation_seeds"
    )
    # The step must be stable for the starting car; a tuned damper that needs a finer step
    # shows as a diverged member (penalised), never as a silently wrong one.
    plan = make_plan(config, params, speeds)
    track.validate(plan.track_length_m, config.lead_in_m)
    if "nmv_worst" in objective.names:
        _check_comfort_block(plan, speeds)
    mode = "forward" if tunable.size <= FORWARD_MAX_PARAMS else "reverse"  # as "auto" picks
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
    )


# --- gradient check -----------------------------------------------------------------------------


def check_gradient(problem: TuningProblem, z=None, *, mode: str = "auto", h: float = 1e-4) -> dict:
    """Gradient of the training objective against central finite differences in ``z``.

    Returns ``{"gradient", "finite_difference", "rel_err", "h"}`` with ``rel_err`` the largest
    ``|g - fd|`` over the components divided by ``max |fd|`` (float64; ``h`` in log space, a
    relative step of the parameter).
    """
    z = jnp.asarray(problem.tunable.z0() if z is None else z, dtype=jnp.float64)
    members = problem.members(problem.seeds)
    _, g = problem.compiled("value_and_grad", mode)(z, members)
    loss = problem.compiled("loss")
    g = np.asarray(g)
    fd = np.empty_like(g)
    for i in range(z.shape[0]):
        e = jnp.zeros_like(z).at[i].set(h)
        fd[i] = (float(loss(z + e, members)[0]) - float(loss(z - e, members)[0])) / (2 * h)
    scale = max(float(np.max(np.abs(fd))), 1e-300)
    return {
        "gradient": g.tolist(),
        "finite_difference": fd.tolist(),
        "rel_err": float(np.max(np.abs(g - fd)) / scale),
        "h": h,
    }


# --- optimisation ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """Result of :func:`tune` (host values, SI).

    Attributes:
        problem: the problem solved.
        initial: ``{"params", "objective", "validation_objective", "critical_speed_kmh"}`` of
            the starting car.
        final: the same for the returned car: the step with the best held-out objective.
        history: per step ``{"step", "objective", "validation_objective", "params",
            "n_diverged", "gradient"}`` (objectives at that step's parameters).
        best_step: the step of ``final``.
        stopped_early: early stopping ended the run.
        gradient_check: :func:`check_gradient` at the start, or ``None``.
        settings: optimiser and problem settings.
        wall_s: wall time of the optimisation [s] (compilation included).
    """

    problem: TuningProblem
    initial: dict
    final: dict
    history: list[dict]
    best_step: int
    stopped_early: bool
    gradient_check: dict | None
    settings: dict
    wall_s: float

    @property
    def params(self) -> VehicleParams:
        """The tuned car."""
        return with_values(self.problem.params, **self.final["params"])

    def to_dict(self) -> dict:
        """The JSON report of ``railjax tune --json``."""
        return {
            "initial": self.initial,
            "final": self.final,
            "history": self.history,
            "best_step": self.best_step,
            "stopped_early": self.stopped_early,
            "gradient_check_rel_err": (
                None if self.gradient_check is None else self.gradient_check["rel_err"]
            ),
            "gradient_check": self.gradient_check,
            "settings": self.settings,
            "wall_s": self.wall_s,
        }

    def save_preset(self, path, *, name: str = "tuned"):
        """Write the tuned car as a preset file (:func:`railjax.model.presets.save_preset`)."""
        from railjax.model.presets import save_preset

        p = self.problem
        on = (
            f"{len(p.seeds)} training seeds from {p.seeds[0]} ({len(p.validation_seeds)} "
            f"held out), {p.quality} track, {'/'.join(f'{v:g}' for v in p.speeds_kmh)} km/h, "
            f"{p.config.length_m:g} m, objective {'+'.join(p.objective.names)}"
        )
        sources = {
            n: f"tuned by railjax tune from {self.initial['params'][n]:g} {UNITS[n]} ({on})"
            for n in p.tunable.names
        }
        return save_preset(
            self.params,
            path,
            name=name,
            sources=sources,
            description=f"Tuned by railjax tune: {', '.join(p.tunable.names)} on {on}.",
        )


def _critical_speed_kmh(params: VehicleParams) -> float:
    return float(_modes.critical_speed(params))


def _point(problem, z, objective, validation) -> dict:
    params = problem.tunable.as_dict(z)
    return {
        "params": params,
        "objective": float(objective),
        "validation_objective": float(validation),
        "critical_speed_kmh": _critical_speed_kmh(with_values(problem.params, **params)),
    }


def tune(
    problem: TuningProblem,
    *,
    steps: int = 30,
    optimizer: str = "adam",
    learning_rate: float = 0.1,
    patience: int | None = 10,
    gradient_mode: str = "auto",
    check: bool = False,
    progress: bool = False,
) -> TuneResult:
    """Minimise the training objective; return the step with the best held-out objective.

    Per step: the training loss and gradient at ``z`` (one compiled program, the one
    :func:`check_gradient` uses), the held-out loss at ``z`` (one compiled forward program) and
    the optimiser update (compiled); nothing retraces between steps. The run stops early after
    ``patience`` steps without a better held-out objective
    (:func:`railjax.studies.optimize.minimise`).

    Args:
        problem: from :func:`tuning_problem`.
        steps: optimiser steps (>= 1).
        optimizer: optax optimiser by name (:func:`railjax.studies.optimize.optimizer_names`;
            ``"lbfgs"`` with its zoom line search).
        learning_rate: step size in log space (0.1: about 10 % per step at first with adam).
        patience: early-stopping patience in steps (``None``: never).
        gradient_mode: ``"auto"``, ``"forward"`` or ``"reverse"`` (see the module docstring).
        check: run :func:`check_gradient` at the start.
        progress: a progress bar over the steps on stderr.
    """
    require_float64()
    mode = problem._mode(gradient_mode)
    # Bad settings fail before any compilation.
    make_optimizer(optimizer, learning_rate)
    check_count("steps", steps)
    check_count("patience", patience, allow_none=True)
    check_tune(problem, steps=steps, gradient_mode=mode)
    t_start = time.perf_counter()
    gcheck = check_gradient(problem, mode=mode) if check else None
    train = problem.members(problem.seeds)
    held = problem.members(problem.validation_seeds)
    vg, loss = problem.compiled("value_and_grad", mode), problem.compiled("loss")
    run = minimise(
        lambda z: vg(z, train),
        problem.tunable.z0(),
        held_out=lambda z: loss(z, held),
        loss_fn=problem.loss_fn(train, mode) if optimizer == "lbfgs" else None,
        steps=steps,
        optimizer=optimizer,
        learning_rate=learning_rate,
        patience=patience,
        progress=progress,
        desc="tune",
    )
    history = [
        {
            "step": h["step"],
            "objective": h["objective"],
            "validation_objective": h["validation_objective"],
            "params": problem.tunable.as_dict(h["z"]),
            "n_diverged": int(h["aux"]["n_diverged"]),
            "gradient": h["gradient"],
        }
        for h in run.history
    ]
    h0, hb = history[0], history[run.best_step]
    initial = _point(problem, problem.tunable.z0(), h0["objective"], h0["validation_objective"])
    final = _point(problem, run.best_z, hb["objective"], hb["validation_objective"])
    settings = {
        "optimizer": optimizer,
        "learning_rate": None if optimizer == "lbfgs" else float(learning_rate),
        "steps": int(steps),
        "patience": patience,
        "gradient_mode": mode,
        **problem.settings(),
    }
    return TuneResult(
        problem=problem,
        initial=initial,
        final=final,
        history=history,
        best_step=run.best_step,
        stopped_early=run.stopped_early,
        gradient_check=gcheck,
        settings=settings,
        wall_s=time.perf_counter() - t_start,
    )
