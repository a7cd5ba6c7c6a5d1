"""Differentiable objectives over Monte Carlo members, as functions of named parameters.

One mechanism under :func:`railjax.tune` and :func:`railjax.identify`, open to a user's own
objective in a few lines::

    def mean_rms(metrics, model, values):  # the members' metrics -> a scalar
        return metrics.acc_rms.mean()

    obj = member_objective(car, ["c_yc", "c_xc"], mean_rms, bounds={"c_xc": (5e3, 2e5)},
                           speeds_kmh=[200.0], length_m=500.0)
    members = obj.members(range(16), sigma_m=1.1e-3)
    value, grad = obj.value_and_grad(obj.z0(), members)

**Parameters** are named (vehicle parameters, and :data:`~railjax.studies.tunable.TRACK_PARAMETERS`
where allowed) and handled in the log coordinates ``z`` of
:class:`~railjax.studies.tunable.Tunable`: ``p = p0 exp(z)`` without bounds, a sigmoid onto the
log box with them.

**Members** are ``(seeds, sigmas_m, speeds_kmh)`` arrays: member ``i`` runs track ``seeds[i]``
(synthesised inside the computation) at D1 sigma ``sigmas_m[i]`` [m], times ``alignment_scale``
when that is a parameter, and speed ``speeds_kmh[i]`` [km/h], through
:func:`railjax.solve.simulate.sweep_members` (the batch of the sweeps). With ``per_speed`` each
speed has its own plan (its own step) and ``members`` is a tuple of such triples, one per speed.
All members of a call run in one program (no chunking).

**The reduction** is the user's: ``reduce(metrics, model, values)`` with ``metrics`` the members'
:class:`~railjax.solve.integrate.Metrics` (a tuple of them, one per speed, with ``per_speed``),
``model`` the car's :class:`~railjax.model.dynamics.PreparedModel` (its linearisation, its
clearance, ...) and ``values`` ``{name: value}`` [SI], returning a scalar or a vector, or
``(that, aux)`` with ``has_aux``. Arrays that change between calls without recompiling (targets,
weights) pass as ``data`` and arrive as a fourth argument. A reduction that averages members
should select diverged ones away (``jnp.where(metrics.diverged, ...)``): their NaNs then never
reach a forward-mode derivative, and reverse mode drops their cotangents
(:func:`drop_nonfinite_cotangent`).

**The plan** (step, steps, save grid; static) is stable for every parameter set the coordinates
can reach: the step is the smallest of the starting car's and of each bounded vehicle parameter
at each end of its box, the others at their starting values (:func:`stable_plans`). An unbounded
parameter counts with its starting value: a value that needs a finer step shows as a diverged
member, never as a silently wrong one.

**Derivatives**: forward mode (one batched ``jax.jvp`` tangent per parameter: memory of a forward
run, cost growing with the count) or reverse mode (``jax.grad`` through the checkpointed time
loop: memory O(sqrt(steps)), cost independent of the count); ``mode="auto"`` picks forward up to
:data:`FORWARD_MAX_PARAMS` parameters (the crossover of ``benchmarks/gradient_memory.py``).
:meth:`MemberObjective.value_and_jacobian` differentiates a vector (forward mode).

**Compilation**: one program per static structure (names, which are bounded, plans, track
synthesis, reduction, member counts, mode); the starting car, the bounds, seeds, sigmas, speeds
of the same plan and ``data`` are arguments, so new values never retrace. The reduction is part of
the key: pass the same function (or an equal, hashable object such as a frozen dataclass with a
``__call__``) to reuse the programs.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common.checks import SEED_LIMIT
from railjax.common.errors import ConfigError
from railjax.common.precision import require_float64
from railjax.common.units import check_speeds_kmh
from railjax.model.dynamics import prepare
from railjax.model.params import VehicleParams, with_values
from railjax.model.trackspec import TrackSpec
from railjax.solve.plan import RunConfig, RunPlan, plan_for_sets
from railjax.solve.simulate import config_with, replicate_like, shard_batch, sweep_members
from railjax.studies.tunable import TRACK_PARAMETERS, Tunable, make_tunable, tunable_values

__all__ = [
    "FORWARD_MAX_PARAMS",
    "GRADIENT_MODES",
    "MemberObjective",
    "box_cars",
    "drop_nonfinite_cotangent",
    "gradient_mode",
    "member_objective",
    "stable_plans",
]


FORWARD_MAX_PARAMS = 3
"""``mode="auto"`` differentiates in forward mode up to this many parameters, reverse mode above."""

GRADIENT_MODES = ("auto", "forward", "reverse")


def gradient_mode(mode: str, n_params: int) -> str:
    """``"forward"`` or ``"reverse"``: ``mode`` itself, or what ``"auto"`` picks for the count."""
    if mode not in GRADIENT_MODES:
        raise ConfigError(f"gradient mode must be one of {', '.join(GRADIENT_MODES)}")
    if mode == "auto":
        return "forward" if n_params <= FORWARD_MAX_PARAMS else "reverse"
    return mode


@jax.custom_vjp
def drop_nonfinite_cotangent(x):
    """Identity whose reverse pass replaces non-finite cotangents by zero.

    Applied to each member's copy of the parameters: a diverged member's objective has zero
    cotangent, but back-propagating it through the member's NaN states gives ``0 * nan = nan``,
    which the sum over members would spread to every parameter.
    """
    return x


def _drop_fwd(x):
    return x, None


def _drop_bwd(_, g):
    return (jax.tree_util.tree_map(lambda a: jnp.where(jnp.isfinite(a), a, 0.0), g),)


drop_nonfinite_cotangent.defvjp(_drop_fwd, _drop_bwd)


# --- the plan ----------------------------------------------------------------------------------


def box_cars(params: VehicleParams, bounds: Mapping) -> list[VehicleParams]:
    """The starting car and, per bounded vehicle parameter, the car at each end of its box.

    ``bounds``: ``{name: (lo, hi) or None}`` [SI]; track parameters and ``None`` are skipped.
    """
    cars = [params]
    for n, b in bounds.items():
        if b is not None and n not in TRACK_PARAMETERS:
            cars += [with_values(params, **{n: float(x)}) for x in b]
    return cars


def stable_plans(
    config: RunConfig, params: VehicleParams, bounds: Mapping, speeds_kmh, *, per_speed=False
) -> tuple[RunPlan, ...]:
    """The plans of an objective: stable for every parameter set of the box (module docstring).

    One plan for all ``speeds_kmh`` (stable at the lowest), or with ``per_speed`` one per speed
    (each with its own step). The rule is :func:`railjax.solve.plan.plan_for_sets` over
    :func:`box_cars` of ``bounds`` (``{name: (lo, hi) or None}`` [SI]).
    """
    speeds = [float(v) for v in check_speeds_kmh(speeds_kmh)]
    cars = box_cars(params, bounds)
    groups = [[v] for v in speeds] if per_speed else [speeds]
    return tuple(plan_for_sets(config, cars, g) for g in groups)


# --- the objective -----------------------------------------------------------------------------


class _Static(NamedTuple):
    """What the compiled programs depend on (hashable): the structure, never a value."""

    names: tuple[str, ...]
    bounded: tuple[bool, ...]
    plans: tuple[RunPlan, ...]
    track: TrackSpec
    reduce: Any
    has_aux: bool
    per_speed: bool


@dataclasses.dataclass(frozen=True)
class MemberObjective:
    """A differentiable objective of named parameters over Monte Carlo members.

    Build with :func:`member_objective` (or directly, from a :class:`Tunable` and plans such as
    :func:`stable_plans` gives). ``z`` are the coordinates of :attr:`tunable`; ``members`` come
    from :meth:`members` (or are built by hand, see the module docstring); ``data`` is an optional
    pytree of arrays handed to the reduction as its fourth argument.

    Attributes:
        params: the starting car (parameters not named keep these values).
        tunable: the named parameters, their starting values and bounds.
        reduce: ``(metrics, model, values[, data]) -> value`` or ``-> (value, aux)``.
        plans: one static run layout, or one per speed with ``per_speed``.
        track: track synthesis settings of the members.
        speeds_kmh: the speeds :meth:`members` builds members at [km/h].
        has_aux: the reduction returns ``(value, aux)``.
        per_speed: one plan and one member group per speed; ``metrics`` is then a tuple.
    """

    params: VehicleParams
    tunable: Tunable
    reduce: Callable
    plans: tuple[RunPlan, ...]
    track: TrackSpec = TrackSpec()
    speeds_kmh: tuple[float, ...] = ()
    has_aux: bool = False
    per_speed: bool = False

    @property
    def static(self) -> _Static:
        """The compile key (hashable): names, box flags, plans, track, reduction, layout."""
        t = self.tunable
        return _Static(t.names, t.bounded, tuple(self.plans), self.track, self.reduce,
                       bool(self.has_aux), bool(self.per_speed))  # fmt: skip

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names, in coordinate order."""
        return self.tunable.names

    def z0(self) -> np.ndarray:
        """Coordinates of the starting values."""
        return self.tunable.z0()

    def values(self, z) -> dict[str, float]:
        """``{name: value}`` [SI] at ``z`` (host floats)."""
        return self.tunable.as_dict(z)

    def mode(self, mode: str = "auto") -> str:
        """The mode ``mode`` resolves to for this objective's parameter count."""
        return gradient_mode(mode, self.tunable.size)

    def members(self, seeds, sigma_m: float):
        """Members for every seed at every speed: ``(seeds, sigmas_m, speeds_kmh)`` flat arrays.

        Seed-major (member ``i * n_speeds + j`` is seed ``i`` at speed ``j`` of
        :attr:`speeds_kmh`), split over the devices where the count allows. With ``per_speed``, a
        tuple of such triples, one per speed.

        Args:
            seeds: track seeds, whole numbers in ``[0, 2^63 - 1)``
                (:data:`railjax.common.checks.SEED_LIMIT`).
            sigma_m: D1-band standard deviation of the alignment [m].
        """
        seeds = np.asarray(seeds if isinstance(seeds, np.ndarray) else list(seeds))
        if seeds.ndim != 1 or seeds.size == 0 or seeds.dtype.kind not in "iu":
            raise ConfigError(f"seeds must be a non-empty sequence of whole numbers, got {seeds}")
        if np.any(seeds < 0) or np.any(seeds >= SEED_LIMIT):
            raise ConfigError(f"seeds must lie in [0, {SEED_LIMIT}), got {seeds}")
        if not (np.isfinite(sigma_m) and sigma_m > 0):
            raise ConfigError(f"sigma_m must be a positive number [m], got {sigma_m!r}")
        groups = [(v,) for v in self.speeds_kmh] if self.per_speed else [self.speeds_kmh]
        if not self.speeds_kmh or len(groups) != len(self.plans):
            raise ConfigError(f"speeds {self.speeds_kmh} do not match {len(self.plans)} plan(s)")
        out = []
        for group in groups:
            s, v = np.meshgrid(seeds.astype(np.int64), np.asarray(group, dtype=float),
                               indexing="ij")  # fmt: skip
            n = s.size
            out.append(shard_batch((jnp.asarray(s.ravel()), jnp.full(n, float(sigma_m)),
                                    jnp.asarray(v.ravel())), n))  # fmt: skip
        return tuple(out) if self.per_speed else out[0]

    def _args(self, z, members=None):
        z = jnp.asarray(z, jnp.float64)
        if members is not None and not isinstance(z, jax.core.Tracer):
            z = replicate_like(z, members)  # the type it comes back with: compiled once
        return self.params, self.tunable.arrays(), z

    def evaluate(self, z, members, data=None, *, per_member: bool = False):
        """``(value, aux)`` at ``z`` (``aux`` ``{}`` without ``has_aux``): traceable, not compiled.

        ``per_member``: each member runs with its own copy of the model whose non-finite
        cotangents are dropped (what reverse mode differentiates).
        """
        return _evaluate(self.static, *self._args(z), members, data, per_member)

    def value(self, z, members, data=None):
        """The reduction at ``z`` (``(value, aux)`` with ``has_aux``), compiled."""
        out = _value_jit(self.static, *self._args(z, members), members, data)
        return out if self.has_aux else out[0]

    def value_and_grad(self, z, members, mode: str = "auto", data=None):
        """``(value, gradient)`` (``((value, aux), gradient)`` with ``has_aux``) of a scalar.

        ``mode``: ``"forward"``, ``"reverse"`` or ``"auto"`` (module docstring). Compiled.
        """
        (value, aux), grad = _value_and_grad_jit(
            self.static, self.mode(mode), *self._args(z, members), members, data
        )
        return ((value, aux) if self.has_aux else value), grad

    def value_and_jacobian(self, z, members, data=None):
        """``(value, J)`` (``((value, aux), J)`` with ``has_aux``), ``J = d value / dz``.

        ``J`` has shape ``value.shape + (n_params,)``: forward mode, one batched tangent per
        parameter. Compiled.
        """
        (value, aux), tangents = _value_and_grad_jit(
            self.static, "forward", *self._args(z, members), members, data
        )
        jac = jnp.moveaxis(tangents, 0, -1)
        return ((value, aux) if self.has_aux else value), jac

    def jacobian(self, z, members, data=None) -> jax.Array:
        """``d value / dz``, shape ``value.shape + (n_params,)`` (:meth:`value_and_jacobian`)."""
        return self.value_and_jacobian(z, members, data)[1]

    def loss_fn(self, members, mode: str = "auto", data=None) -> Callable:
        """Traceable scalar ``z -> value`` whose ``jax.grad`` is computed in ``mode``.

        Forward mode is wired in through ``jax.custom_vjp``, so a caller that asks for a
        reverse-mode gradient (the ``optax`` line searches) gets the forward-mode one.
        """
        loss, args = self.searched_loss(mode)
        return lambda z: loss(z, *args, members, data)

    def searched_loss(self, mode: str = "auto") -> tuple[Callable, tuple]:
        """``(loss, args)``: :meth:`loss_fn`'s scalar as ``loss(z, *args, members, data)``.

        ``loss`` is one function per static key and mode, and the parameters and bounds come in
        ``args`` as arrays: a line search compiled around it (``railjax.tune``'s lbfgs) is
        compiled once and shared by every problem and member set of the same shapes, where a
        closure over the arrays would embed them as constants and compile again.
        """
        return _searched_loss_fn(self.static, self.mode(mode)), (
            self.params,
            self.tunable.arrays(),
        )

    def check_gradient(self, z, members, *, mode: str = "auto", h: float = 1e-4, data=None):
        """The gradient at ``z`` against central finite differences in ``z`` (step ``h``).

        Returns ``{"gradient", "finite_difference", "rel_err", "h"}`` with ``rel_err`` the largest
        ``|g - fd|`` over the components divided by ``max |fd|`` (``h`` in log coordinates: a
        relative step of the parameter).
        """
        z = jnp.asarray(z, dtype=jnp.float64)
        g = np.asarray(self.value_and_grad(z, members, mode, data)[1])

        def at(x):
            out = self.value(x, members, data)
            return float(out[0] if self.has_aux else out)

        fd = np.empty_like(g)
        for i in range(z.shape[0]):
            e = jnp.zeros_like(z).at[i].set(h)
            fd[i] = (at(z + e) - at(z - e)) / (2 * h)
        scale = max(float(np.max(np.abs(fd))), 1e-300)
        return {
            "gradient": g.tolist(),
            "finite_difference": fd.tolist(),
            "rel_err": float(np.max(np.abs(g - fd)) / scale),
            "h": h,
        }


def _evaluate(static: _Static, params, arrays, z, members, data, per_member=False):
    """:meth:`MemberObjective.evaluate` as a pure function of arrays (``static`` hashable)."""
    values = tunable_values(static.bounded, arrays, z)
    named = {n: values[i] for i, n in enumerate(static.names)}
    car = {n: v for n, v in named.items() if n not in TRACK_PARAMETERS}
    model = prepare(with_values(params, **car))
    groups = members if static.per_speed else (members,)
    if len(groups) != len(static.plans):
        raise ConfigError(f"{len(groups)} member group(s) for {len(static.plans)} plan(s)")
    runs = []
    for plan, (seeds, sigmas, speeds) in zip(static.plans, groups, strict=True):
        run_model = model
        if per_member:  # reverse mode: each member's cotangent cleaned on its own
            n = seeds.shape[0]
            run_model = jax.tree_util.tree_map(
                lambda a, n=n: drop_nonfinite_cotangent(jnp.broadcast_to(a, (n, *a.shape))), model
            )
        if "alignment_scale" in named:
            sigmas = sigmas * named["alignment_scale"]
        metrics, _ = sweep_members(plan, static.track, run_model, seeds, sigmas, speeds)
        runs.append(metrics)
    metrics = tuple(runs) if static.per_speed else runs[0]
    out = static.reduce(metrics, model, named, *(() if data is None else (data,)))
    return out if static.has_aux else (out, {})


def _value_and_grad(static: _Static, mode: str, params, arrays, z, members, data):
    """``((value, aux), derivative)`` in ``mode``: the gradient, or tangents ``(n, *shape)``."""
    if mode == "reverse":
        return jax.value_and_grad(
            lambda x: _evaluate(static, params, arrays, x, members, data, True), has_aux=True
        )(z)

    def push(t):
        return jax.jvp(lambda x: _evaluate(static, params, arrays, x, members, data), (z,), (t,),
                       has_aux=True)  # fmt: skip

    # One batched tangent per parameter; the primal does not depend on them (out_axes None).
    eye = jnp.eye(z.shape[0], dtype=z.dtype)
    value, tangents, aux = jax.vmap(push, out_axes=(None, 0, None))(eye)
    return (value, aux), tangents


def _value(static: _Static, params, arrays, z, members, data):
    return _evaluate(static, params, arrays, z, members, data)


@functools.cache
def _searched_loss_fn(static: _Static, mode: str) -> Callable:
    """``(z, params, arrays, members, data) -> value``, ``jax.grad`` in ``mode`` (one per key)."""

    def loss(z, params, arrays, members, data):
        if mode == "reverse":
            return _evaluate(static, params, arrays, z, members, data, True)[0]

        @jax.custom_vjp
        def forward_loss(x):
            return _evaluate(static, params, arrays, x, members, data)[0]

        def fwd(x):
            (value, _), grad = _value_and_grad(static, "forward", params, arrays, x, members, data)
            return value, grad

        forward_loss.defvjp(fwd, lambda grad, ct: (ct * grad,))
        return forward_loss(z)

    return loss


_value_jit = jax.jit(_value, static_argnums=0)
_value_and_grad_jit = jax.jit(_value_and_grad, static_argnums=(0, 1))


def member_objective(
    params: VehicleParams,
    names: Sequence[str],
    reduce: Callable,
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    speeds_kmh: Sequence[float] = (200.0,),
    per_speed: bool = False,
    has_aux: bool = False,
    config: RunConfig | None = None,
    track: TrackSpec = TrackSpec(),
    **settings,
) -> MemberObjective:
    """A :class:`MemberObjective`: ``reduce`` over members as a function of ``names``.

    Args:
        params: the starting car.
        names: parameters (vehicle parameters, or ``alignment_scale``), in coordinate order.
        reduce: ``(metrics, model, values[, data]) -> value`` (module docstring).
        bounds: ``{name: (lo, hi)}`` box bounds [SI], optional per parameter.
        start: ``{name: value}`` starting values [SI] (default: the car's; 1 for the scale).
        speeds_kmh: speeds of the members [km/h].
        per_speed: one plan (its own step) per speed (module docstring).
        has_aux: ``reduce`` returns ``(value, aux)``.
        config: the run of every member (default: :class:`RunConfig`'s), metrics only (its save
            settings are dropped; ``assess=True`` adds ``metrics.assessment``).
        track: track synthesis settings.
        **settings: :class:`~railjax.solve.plan.RunConfig` fields replacing those of ``config``.

    Raises:
        railjax.ConfigError: bad names, bounds, speeds or run settings, or a track spec that
            cannot cover the run.
    """
    require_float64()
    config = config_with(config, settings, RunConfig())
    # Metrics only: the reduction sees the members' metrics, series would only cost memory.
    config = dataclasses.replace(config, save_spacing_m=None, save_rate_hz=None)
    if not isinstance(track, TrackSpec):
        raise ConfigError(f"track must be a TrackSpec, got {type(track).__name__}")
    if not callable(reduce):
        raise ConfigError(f"reduce must be a function of (metrics, model, values), got {reduce!r}")
    tunable = make_tunable(params, names, bounds, start=start, track=True, what="differentiate")
    speeds = tuple(float(v) for v in check_speeds_kmh(speeds_kmh))
    plans = stable_plans(config, params, tunable.box, speeds, per_speed=per_speed)
    for plan in plans:
        track.validate(plan.track_length_m, config.lead_in_m)
    return MemberObjective(params, tunable, reduce, plans, track, speeds, bool(has_aux),
                           bool(per_speed))  # fmt: skip
