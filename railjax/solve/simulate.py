"""One run (:func:`simulate`) and batches of runs (:func:`simulate_many`, :func:`sweep_members`).

Each driver validates its input, lays out the run (:func:`railjax.solve.plan.make_plan`), calls the
pure core (:func:`railjax.solve.integrate.integrate`) under exactly one ``jit`` and returns numpy
arrays. :func:`sweep_members` is the pure batch whose tracks are synthesised from seeds inside the
computation, ``(plan, spec, model, seeds, sigmas_m, speeds_kmh)``: ``jax.grad`` of a Monte Carlo
objective goes through it, and :func:`railjax.solve.sweep.sweep` runs it chunk by chunk.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common import resources
from railjax.common.checks import check_array, describe
from railjax.common.errors import ConfigError
from railjax.common.precision import require_float64
from railjax.common.units import check_speed_kmh, check_speeds_kmh
from railjax.model import conventions as cv
from railjax.model.dynamics import PreparedModel, prepare
from railjax.model.params import VehicleParams
from railjax.model.track import Track
from railjax.model.trackspec import TrackSpec
from railjax.solve.integrate import (
    STATUS_NAMES,
    Metrics,
    Series,
    integrate,
    member_operators,
)
from railjax.solve.plan import (
    RunConfig,
    RunPlan,
    check_stable,
    check_track_covers,
    make_plan,
)

__all__ = [
    "DEFAULT_SAVE_SPACING_M",
    "SimulationResult",
    "batch_sharding",
    "simulate",
    "simulate_many",
    "sweep_members",
]


DEFAULT_SAVE_SPACING_M = 0.25
"""Save grid of :func:`simulate` [m]: 222 Hz at 200 km/h, 111 Hz at 100 km/h, any speed alike."""


def config_with(config: RunConfig | None, overrides: dict, default: RunConfig) -> RunConfig:
    """``config`` (or ``default``) with RunConfig fields replaced by keyword."""
    base = default if config is None else config
    if not isinstance(base, RunConfig):
        raise ConfigError(f"config must be a RunConfig, got {type(base).__name__}")
    fields = {f.name for f in dataclasses.fields(RunConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ConfigError(
            f"unknown run setting(s) {', '.join(unknown)}; "
            f"RunConfig has {', '.join(sorted(fields))}"
        )
    # The two save settings exclude each other: a rate given by keyword replaces the default
    # spacing rather than clashing with it.
    if "save_rate_hz" in overrides and "save_spacing_m" not in overrides:
        overrides = {**overrides, "save_spacing_m": None}
    return dataclasses.replace(base, **overrides) if overrides else base


@dataclasses.dataclass(frozen=True)
class SimulationResult:
    """Result of :func:`simulate` (numpy arrays).

    Attributes:
        metrics: :class:`Metrics` of the run.
        series: :class:`Series` on the save grid, or ``None``.
        plan: the run's static layout.
        speed_kmh: speed [km/h].
    """

    metrics: Metrics
    series: Series | None
    plan: RunPlan
    speed_kmh: float

    @property
    def status(self) -> str:
        """``"ok"``, ``"flange contact"`` or ``"diverged"``."""
        return STATUS_NAMES[int(self.metrics.status)]


# The drivers' single jit boundary: only the plan is static, so a new speed, track, parameter
# value or initial state of the same shapes reuses the compiled program.
_integrate_jit = jax.jit(integrate, static_argnames=("plan",))


def simulate(
    params: VehicleParams,
    track: Track,
    speed_kmh: float,
    config: RunConfig | None = None,
    *,
    initial_state=None,
    **settings,
) -> SimulationResult:
    """Run the car over ``track`` at constant speed.

    Args:
        params: vehicle parameters.
        track: alignment; must cover the lead-in plus the evaluated length (raises otherwise).
        speed_kmh: speed [km/h], one number (several speeds: :func:`railjax.solve.sweep.sweep`).
        config: the run (:class:`railjax.solve.plan.RunConfig`); default: lead-in 100 m, series
            every :data:`DEFAULT_SAVE_SPACING_M`.
        initial_state: (38,) start state (finite numbers: a list, NumPy or JAX array); default
            centred at rest.
        **settings: :class:`RunConfig` fields replacing those of ``config``, e.g.
            ``length_m=500.0``, ``save_spacing_m=None`` (metrics only), ``save_rate_hz=100.0``,
            ``assess=True`` (comfort and running behaviour in ``metrics.assessment``, the
            instability band centred on :func:`railjax.analysis.modes.hunting_frequency`).

    Returns:
        A :class:`SimulationResult`; its ``metrics.status`` says ok, flange contact or diverged.

    Raises:
        ConfigError: bad arguments (several speeds, a track that is not one :class:`Track`...),
            or (:class:`railjax.common.errors.ResourceError`) series or
            steps beyond the limits of :mod:`railjax.common.resources`, checked before the run.
        railjax.common.errors.ParameterError: ``params`` not one valid car.

    Example:
        >>> import jax, railjax
        >>> from railjax.model.track import sample_alignment
        >>> _ = railjax.configure()
        >>> tr = sample_alignment(jax.random.key(0), 1.1e-3, length_m=120.0, dx_m=0.25)
        >>> r = simulate(railjax.load_preset(), tr, 200.0, length_m=8.0, lead_in_m=20.0)
        >>> r.series.acc.shape, r.status  # 28 m every 0.25 m; centre, front, rear
        ((112, 3), 'ok')
    """
    require_float64()
    config = config_with(config, settings, RunConfig(save_spacing_m=DEFAULT_SAVE_SPACING_M))
    v = check_speed_kmh(speed_kmh, hint=SEVERAL_SPEEDS_HINT)
    plan = make_plan(config, params, [v])
    check_one_track(track)
    check_track_covers(track, plan)
    nodes = int(np.size(track.values))
    resources.check_run(plan, what="simulate", n_members=1, chunk=1, given_track_nodes=nodes,
                        keep_series=False)  # fmt: skip
    # Always an array: None and an array are different pytrees, hence different programs.
    if initial_state is None:
        y0 = jnp.zeros(cv.N_STATE)
    else:
        y0 = jnp.asarray(check_array(initial_state, "initial_state", shape=(cv.N_STATE,)))
    speed = jnp.asarray(v)
    f_h = hunting_band_centres(params, [v], plan)[0]
    metrics, series = _integrate_jit(plan, prepare(params), track, speed, y0, f_h)
    metrics, series = jax.tree_util.tree_map(np.asarray, (metrics, series))
    return SimulationResult(metrics=metrics, series=series, plan=plan, speed_kmh=v)


SEVERAL_SPEEDS_HINT = "several speeds run through railjax.sweep(params, speeds_kmh=[...])"
"""Where several speeds go when :func:`simulate` is given them."""


def check_one_track(track, name: str = "track") -> None:
    """Refuse anything but one concrete :class:`Track` (not a batch, a spec or an array).

    Raises:
        ConfigError: naming ``name`` and where the value given belongs instead.
    """
    if isinstance(track, TrackSpec):
        raise ConfigError(
            f"{name} must be a Track (railjax.sample_alignment(...)), got a TrackSpec: a "
            "TrackSpec says how railjax.sweep synthesises its tracks"
        )
    if not isinstance(track, Track):
        raise ConfigError(
            f"{name} must be a Track (railjax.sample_alignment(...), or "
            "railjax.model.track.track_from_samples(distance_m, alignment_m, dx_m=...) for "
            f"measured samples), got {describe(track)}"
        )
    shape = np.shape(track.values)
    if len(shape) != 1:
        raise ConfigError(
            f"{name} must be one track, got a batch of {shape[:-1]} tracks of {shape[-1]} nodes: "
            "batches run through railjax.solve.simulate.simulate_many"
        )


def hunting_band_centres(params: VehicleParams, speeds_kmh, plan: RunPlan) -> np.ndarray:
    """(n_speed,) instability band centres [Hz] when ``plan.assess`` (else NaN, unused).

    The modal analysis runs only when a 100 m instability window fits in the stretch.
    """
    v = np.atleast_1d(np.asarray(speeds_kmh, dtype=float))
    fits = (plan.i_end - plan.i_start) * plan.step_m >= 100.0
    if not (plan.assess and fits):
        return np.full(v.shape, np.nan)
    from railjax.analysis.modes import hunting_frequencies

    return hunting_frequencies(params, v)


def batch_sharding():
    """Sharding that splits a leading batch axis over all local devices (``None`` for one)."""
    devices = jax.local_devices()
    if len(devices) < 2:
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


@functools.cache
def warn_single_device() -> None:
    cores = os.cpu_count() or 1
    if jax.default_backend() == "cpu" and jax.local_device_count() == 1 and cores > 1:
        warnings.warn(
            f"railjax sweeps run on 1 of {cores} cores: call "
            "railjax.configure(host_devices='all') right after import (before any JAX "
            "computation) to use them all",
            RuntimeWarning,
            stacklevel=3,
        )


def shard_batch(arrays, n_members: int):
    sharding = batch_sharding()
    if sharding is not None and n_members % sharding.mesh.size == 0:
        return jax.device_put(arrays, sharding)
    return arrays


def replicate_like(tree, reference):
    """``tree`` replicated over the mesh a leaf of ``reference`` is split over, else unchanged.

    A compiled call with inputs on the batch mesh returns arrays typed with that mesh; a value
    that goes round a loop through such calls (an optimiser's coordinates and state) would
    differ in type between its first, unplaced value and the later ones, and each call would be
    traced and compiled twice. Placed on the mesh from the start, once.
    """
    for leaf in jax.tree_util.tree_leaves(reference):
        sharding = getattr(leaf, "sharding", None)
        if isinstance(sharding, jax.sharding.NamedSharding) and not isinstance(
            leaf, jax.core.Tracer
        ):
            replicated = jax.sharding.NamedSharding(sharding.mesh, jax.sharding.PartitionSpec())
            return jax.device_put(tree, replicated)
    return tree


@functools.partial(jax.jit, static_argnames=("plan",))
def _many_jit(plan, model, tracks, speeds_kmh, hunting_hz):
    def one(tr, v, f_h):
        return integrate(plan, model, tr, v, hunting_hz=f_h)

    return jax.vmap(one)(tracks, speeds_kmh, hunting_hz)


def simulate_many(
    params: VehicleParams,
    tracks: Track,
    speeds_kmh: Sequence[float],
    plan: RunPlan,
) -> tuple[Metrics, Series | None]:
    """Batched runs: one member per (track, speed) pair, vmapped in one compiled call.

    ``tracks`` has a leading batch axis matching ``speeds_kmh``; ``plan`` must be stable at the
    lowest speed (make it with all the speeds). Returns device arrays.
    """
    require_float64()
    v = check_speeds_kmh(speeds_kmh)
    check_stable(plan, params, v)
    check_track_covers(tracks, plan)
    if tracks.values.shape[0] != v.size:
        raise ConfigError(f"{tracks.values.shape[0]} tracks for {v.size} speeds")
    nodes = int(np.size(tracks.values))
    resources.check_run(plan, what="simulate_many", n_members=v.size, chunk=v.size,
                        given_track_nodes=nodes, keep_series=False)  # fmt: skip
    f_h = jnp.asarray(hunting_band_centres(params, v, plan))
    tracks, speeds, f_h = shard_batch((tracks, jnp.asarray(v), f_h), v.size)
    return _many_jit(plan, prepare(params), tracks, speeds, f_h)


def sweep_members(
    plan: RunPlan,
    spec: TrackSpec,
    model: PreparedModel,
    seeds: jax.Array,
    sigmas_m: jax.Array,
    speeds_kmh: jax.Array,
    hunting_hz: jax.Array | None = None,
    shared_speed: bool = False,
) -> tuple[Metrics, Series | None]:
    """A batch of members, pure: track ``seeds[i]`` at ``sigmas_m[i]``, run at ``speeds_kmh[i]``.

    Each track is ``spec.sample(jax.random.key(seed), sigma, plan.track_length_m)``, synthesised
    inside the computation. Differentiable in ``model`` (every parameter), ``sigmas_m`` and
    ``speeds_kmh``; ``plan`` and ``spec`` are static.

    Args:
        plan: static run layout, stable at the lowest speed (:func:`make_plan`).
        spec: track synthesis settings.
        model: prepared parameters: one set shared by the members, or one per member (every
            leaf with a leading ``(B,)`` axis, e.g. ``jax.vmap(prepare)`` of stacked sets).
        seeds: (B,) integer seeds.
        sigmas_m: (B,) D1-band standard deviations [m].
        speeds_kmh: (B,) speeds [km/h].
        hunting_hz: (B,) instability band centres [Hz] when ``plan.assess``; ``None``: NaN
            (no instability rms).
        shared_speed: static; the caller's promise that every member runs at
            ``speeds_kmh[0]``. With one shared ``model`` and ``plan.integrator == "etdrk4"``,
            the exponential operators are then made once for the batch
            (:func:`railjax.solve.integrate.member_operators`), and each step applies them as
            one matrix product over the members: 0.58 s against 0.76 s for 64 members x 400 m
            at 100 km/h on one core (benchmarks/README.md, ``exponential.py``).

    Returns:
        ``(Metrics, Series | None)`` with a leading batch axis ``B``.
    """
    length = plan.track_length_m
    # Shapes are static: a model whose scalars carry a batch axis is one per member.
    model_axis = 0 if jnp.ndim(model.params.bodies.m_c) == 1 else None

    if hunting_hz is None:
        hunting_hz = jnp.full(jnp.shape(speeds_kmh), jnp.nan)

    operators = None
    if shared_speed and model_axis is None and plan.integrator == "etdrk4":
        operators = member_operators(plan, model, speeds_kmh[0])

    def member(model, seed, sigma, speed_kmh, f_h):
        track = spec.sample(jax.random.key(seed), sigma, length)
        return integrate(plan, model, track, speed_kmh, hunting_hz=f_h, operators=operators)

    return jax.vmap(member, in_axes=(model_axis, 0, 0, 0, 0))(
        model, seeds, sigmas_m, speeds_kmh, hunting_hz
    )


sweep_chunk = jax.jit(sweep_members, static_argnames=("plan", "spec", "shared_speed"))
"""``jax.jit`` of :func:`sweep_members`: the compiled chunk every :func:`sweep` runs."""
