"""Host drivers over the differentiable core: one run (:func:`simulate`), sweeps (:func:`sweep`).

Each driver validates its input, lays out the run (:func:`railjax.solve.plan.make_plan`), calls the
pure core under exactly one ``jit`` and returns numpy arrays. The core is public too:

* :func:`railjax.solve.integrate.integrate`: one member, ``(plan, model, track, speed_kmh, y0)``;
* :func:`sweep_members`: a batch of members whose tracks are synthesised from seeds inside the
  computation, ``(plan, spec, model, seeds, sigmas_m, speeds_kmh)``; ``jax.grad`` of a Monte
  Carlo objective goes through it (see docs/api.md, "The differentiable core").

A sweep runs quality x speed x seed members in chunks of ``chunk_size`` through one compiled
chunk function; on a host with several XLA devices (``railjax.configure(host_devices="all")``)
each chunk's batch axis is split over them. The same seed gives the same realisation, scaled to
each quality level, at every speed (common random numbers). Batch axes come first.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Sequence

import jax
import numpy as np

from railjax.common import resources
from railjax.common.checks import check_count, check_flag, check_number, check_numbers, check_seeds
from railjax.common.errors import ConfigError
from railjax.common.precision import require_float64
from railjax.common.progress import check_progress
from railjax.common.units import check_speeds_kmh
from railjax.model.dynamics import prepare
from railjax.model.params import VehicleParams, check_one_car
from railjax.model.spectrum import quality_sigma
from railjax.model.trackspec import TrackSpec
from railjax.model.vary import ParameterDesign, parameter_design, parameter_sets, stack_sets
from railjax.solve import distributed
from railjax.solve.chunking import default_chunk_size, open_checkpoint, run_chunks
from railjax.solve.integrate import (
    Metrics,
    Series,
)
from railjax.solve.plan import (
    RunConfig,
    RunPlan,
    make_plan,
    plan_for_sets,
)
from railjax.solve.simulate import config_with, hunting_band_centres, warn_single_device

__all__ = [
    "SweepResult",
    "speed_groups",
    "sweep",
]


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """Result of :func:`sweep`: numpy arrays with axes ``(quality, speed, seed, ...)``.

    Attributes:
        metrics: :class:`Metrics`, each field shaped ``(n_quality, n_speed, n_seed, ...)``,
            preceded by ``design.shape`` when parameters were varied.
        series: :class:`Series` shaped ``(n_quality, n_speed, n_seed, n_time, ...)`` (same
            leading design axes) or ``None``.
        qualities: quality labels (``"QN1"``, ``"QN2"`` or ``"sigma=..."``).
        sigmas_m: (n_quality,) D1-band standard deviation of the alignment [m].
        speeds_kmh: (n_speed,) speeds [km/h].
        seeds: (n_seed,) integer seeds of the track realisations (shared by all speeds and
            qualities: common random numbers).
        plan: the static run layout.
        settings: the sweep's settings (for results files).
        design: the varied parameter sets (:class:`railjax.model.vary.ParameterDesign`), or
            ``None``.
        plans: (n_speed,) the plan each speed ran with (speed groups take their own steps;
            :func:`speed_groups`); ``plan`` is the lowest speed's.
    """

    metrics: Metrics
    series: Series | None
    qualities: tuple[str, ...]
    sigmas_m: np.ndarray
    speeds_kmh: np.ndarray
    seeds: np.ndarray
    plan: RunPlan
    settings: dict
    design: ParameterDesign | None = None
    plans: tuple[RunPlan, ...] | None = None

    @property
    def n_failed(self) -> np.ndarray:
        """(``*design.shape``, n_quality, n_speed) number of diverged members."""
        return np.sum(self.metrics.diverged, axis=-1)


def _levels(qualities, vmax_kmh, sigmas_m, scale=1.0) -> tuple[np.ndarray, tuple[str, ...]]:
    """D1-band sigmas [m] and labels: quality names' (times ``scale``) or explicit sigmas'."""
    if isinstance(scale, bool) or not (isinstance(scale, numbers.Real) and 0 < scale < math.inf):
        raise ConfigError(f"alignment_scale must be a positive number, got {scale!r}")
    if sigmas_m is not None:
        if scale != 1.0:
            raise ConfigError(
                "alignment_scale scales the quality levels' sigmas: with explicit sigmas_m, "
                "give them as they are to run"
            )
        sig = np.atleast_1d(check_numbers(sigmas_m, "sigmas_m", unit="m"))
        if sig.ndim != 1 or sig.size == 0 or np.any(~np.isfinite(sig)) or np.any(sig <= 0):
            raise ConfigError("sigmas_m must be a non-empty sequence of positive numbers [m]")
        return sig, tuple(f"sigma={s * 1e3:g}mm" for s in sig)
    if isinstance(qualities, str):
        qualities = (qualities,)
    if not qualities:
        raise ConfigError("at least one quality level is needed")
    sig = np.array([quality_sigma(q, vmax_kmh) for q in qualities]) * float(scale)
    return sig, tuple(qualities)


def _models_and_plan(params, design, config, speeds):
    """The prepared model(s) and the plan stable for every parameter set (the smallest step)."""
    if design is None:
        return prepare(params), make_plan(config, params, speeds)
    sets = parameter_sets(params, design)
    models = jax.jit(jax.vmap(prepare))(stack_sets(sets))
    return jax.tree_util.tree_map(np.asarray, models), plan_for_sets(config, sets, speeds)


COMPILE_COST_STEPS = 2.0e6
"""What one compilation costs, in trajectory-steps (about 12 s at 6 us per trajectory-step on
the 2-core development machine): the price :func:`speed_groups` puts on a further group."""


def speed_groups(plan_at, speeds_kmh, members_per_speed: int, mode=None) -> list[list[int]]:
    """Partition the speeds of a sweep into groups, each run with the step of its lowest speed.

    The stable step grows as speed^2, so one plan for all speeds makes the fast members take the
    slow members' small steps. Each group costs a compilation (:data:`COMPILE_COST_STEPS`) plus
    its members x its steps; ``mode=None`` picks the partition of the sorted speeds into runs of
    neighbours that minimises the total (dynamic programming), so small sweeps stay one program
    and long ones split. ``True``: one group per distinct plan; ``False``: one group.

    Args:
        plan_at: ``speed_kmh -> RunPlan`` (the plan whose lowest speed it is).
        speeds_kmh: (n,) speeds [km/h].
        members_per_speed: members that run at each speed.
        mode: ``None`` (cost model), ``True`` or ``False``.

    Returns:
        Lists of indices into ``speeds_kmh``, each sorted by speed.
    """
    order = [int(i) for i in np.argsort(np.asarray(speeds_kmh, dtype=float), kind="stable")]
    if mode is False or len(order) == 1:
        return [order]
    plans = [plan_at(float(speeds_kmh[i])) for i in order]
    if mode is True:
        groups: list[list[int]] = []
        for k, i in enumerate(order):
            if k and plans[k] == plans[k - 1]:
                groups[-1].append(i)
            else:
                groups.append([i])
        return groups
    n = len(order)
    best = [0.0] + [math.inf] * n  # best[j]: cheapest partition of the first j speeds
    cut = [0] * (n + 1)
    for j in range(1, n + 1):
        for i in range(j):  # group order[i:j], stepped for its lowest speed order[i]
            cost = best[i] + COMPILE_COST_STEPS + members_per_speed * (j - i) * plans[i].n_steps
            if cost < best[j]:
                best[j], cut[j] = cost, i
    groups, j = [], n
    while j > 0:
        groups.append(order[cut[j] : j])
        j = cut[j]
    return groups[::-1]


def sweep(
    params: VehicleParams,
    *,
    speeds_kmh: Sequence[float],
    qualities: Sequence[str] = ("QN2",),
    vmax_kmh: float = 200.0,
    sigmas_m: Sequence[float] | None = None,
    alignment_scale: float = 1.0,
    n_seeds: int = 16,
    seed0: int = 0,
    vary=None,
    config: RunConfig | None = None,
    track: TrackSpec = TrackSpec(),
    chunk_size: int | None = None,
    progress: bool | None = None,
    group_speeds: bool | None = None,
    checkpoint: str | os.PathLike | None = None,
    keep_checkpoint: bool = False,
    distribute: bool | None = None,
    **settings,
) -> SweepResult:
    """Monte Carlo sweep over [parameter sets x] track qualities x speeds x seeds, one program.

    Args:
        params: vehicle parameters, one car (several: ``vary``).
        speeds_kmh: speeds [km/h] (a sequence; one number is one speed).
        qualities: UIC 518 levels (``"QN1"``, ``"QN2"``) for the speed class ``vmax_kmh``.
        vmax_kmh: the vehicle's maximum speed [km/h], which selects the level's sigma.
        sigmas_m: explicit D1-band standard deviations [m] instead of ``qualities``.
        alignment_scale: factor on every quality level's D1-band sigma, keeping the levels'
            names (a preset's scenario: :class:`railjax.model.scenario.TrackScenario`); not
            with ``sigmas_m``. Recorded in the settings when not 1.
        n_seeds: number of track realisations.
        seed0: first seed; seeds are ``seed0 .. seed0 + n_seeds - 1``.
        vary: parameter sets replacing values of ``params`` (:mod:`railjax.model.vary`): a grid
            ``{"c_yc": [10e3, 20e3], "conicity": [0.1, 0.2]}`` or a list of ``{name: value}``
            sets, SI. Every set runs the same seeds (common random numbers) in the same
            compiled chunks; the step is the one stable for the most demanding set.
        config: the run of every member (:class:`railjax.solve.plan.RunConfig`; default metrics
            only).
        track: how tracks are synthesised (:class:`railjax.model.trackspec.TrackSpec`).
        chunk_size: members per compiled call (bounded memory; one compilation for all chunks;
            rounded up to a multiple of the device count; the unit of ``checkpoint`` and
            ``progress``). ``None``: :func:`default_chunk_size` for each speed group (up to
            :data:`DEFAULT_CHUNK_SIZE`, fewer where series or long tracks would take more
            than :data:`CHUNK_MEMORY_BYTES`).
        progress: progress of the chunks: ``None`` (default) a bar on stderr when it is a
            terminal, nothing otherwise; ``True`` the bar, or a line every 30 s in a log;
            ``False`` none (:mod:`railjax.common.progress`).
        group_speeds: run the speeds in groups with their own (larger) steps and programs
            (:func:`speed_groups`): ``None`` when the saved steps pay for the extra
            compilation, ``True`` one group per distinct default step, ``False`` one program
            with the lowest speed's step. Series must share their save grid across groups
            (otherwise one group runs). Each member's results do not depend on the grouping
            beyond the step it runs with (``result.plans``).
        checkpoint: a directory (created; its parent must exist) that keeps every finished
            chunk (:mod:`railjax.solve.checkpoint`): a sweep killed midway and called again with the
            same arguments and checkpoint loads the chunks done and computes only the rest,
            with a result bitwise equal to an uninterrupted sweep. A checkpoint of a different
            sweep (other settings, parameters, chunking or versions) is refused with
            :class:`railjax.solve.checkpoint.CheckpointMismatch`. ``None``: no checkpoint.
        keep_checkpoint: leave the checkpoint in place when the sweep returns (delete it once
            the results are saved); by default it is deleted on return.
        distribute: split the members over the processes of a distributed run
            (:mod:`railjax.solve.distributed`; every process calls ``sweep`` with the same arguments
            and gets the whole result, bitwise that of one process with the same local device
            count and ``chunk_size``; the default chunk size depends on the process count):
            ``None`` whenever ``railjax.configure(distributed=...)`` joined several processes;
            ``False``: each process runs the whole sweep. Not with a ``checkpoint`` (yet).
        **settings: :class:`RunConfig` fields replacing those of ``config`` (``length_m=...``).

    Returns:
        :class:`SweepResult`; arrays shaped ``(*design.shape, quality, speed, seed, ...)`` with
        ``vary``, ``(quality, speed, seed, ...)`` without.

    Raises:
        ConfigError: bad arguments; :class:`railjax.common.errors.ResourceError` (a ConfigError)
            when one chunk plus what is kept of every member exceeds the memory limit, or the steps
            the work limit (:mod:`railjax.common.resources`), before any member array is built.
    """
    require_float64()
    check_one_car(params)
    config = config_with(config, settings, RunConfig())
    if not isinstance(track, TrackSpec):
        raise ConfigError(f"track must be a TrackSpec, got {type(track).__name__}")
    vmax_kmh = check_number(vmax_kmh, "vmax_kmh", unit="km/h", finite=False)  # kind; range: UIC 518
    sig, labels = _levels(qualities, vmax_kmh, sigmas_m, alignment_scale)
    seed0, n_seeds = check_seeds(seed0, check_count("n_seeds", n_seeds))
    speeds = check_speeds_kmh(speeds_kmh, name="speeds_kmh")
    chunk_size, progress, keep_checkpoint, distribute = _check_run_switches(
        chunk_size, progress, keep_checkpoint, group_speeds, distribute, checkpoint
    )
    design = None if vary is None else parameter_design(vary)
    n_sets = design.n_sets if design else 1
    n_all = n_sets * len(sig) * len(speeds) * n_seeds
    if design is not None:  # before the sets are validated and prepared: the base car's plan
        _check_sweep(make_plan(config, params, speeds), n_all, chunk_size, track, n_sets)
    model, plan = _models_and_plan(params, design, config, speeds)
    track.validate(plan.track_length_m, config.lead_in_m)
    # Before any member array: one chunk plus what is kept of every member must fit.
    _check_sweep(plan, n_all, chunk_size, track, n_sets)
    warn_single_device()

    seeds = np.arange(int(seed0), int(seed0) + n_seeds)
    lead = (design.shape if design else ()) + (len(sig), len(speeds), len(seeds))
    flat, g_iv = _member_grid(params, design, sig, speeds, seeds, plan)
    sets = [params] if design is None else parameter_sets(params, design)
    groups, plans = _grouped_plans(sets, config, speeds, plan, g_iv.size // len(speeds),
                                   group_speeds)  # fmt: skip
    runs = _group_runs(groups, plans, g_iv, flat, chunk_size, track)
    settings = _sweep_settings(
        labels=labels, vmax_kmh=vmax_kmh, sig=sig, alignment_scale=alignment_scale,
        speeds=speeds, n_seeds=n_seeds, seed0=seed0, config=config, plan=plan, plans=plans,
        track=track, design=design,
    )  # fmt: skip
    store, firsts = _open_store(checkpoint, model, runs, track, flat, settings)
    outs = _run_groups(runs, track, model, progress, store, firsts, distribute)
    metrics, series = _scatter_members([(r[0], o) for r, o in zip(runs, outs, strict=True)],
                                       g_iv.size)  # fmt: skip
    metrics, series = jax.tree_util.tree_map(
        lambda a: a.reshape(lead + a.shape[1:]), (metrics, series)
    )
    if store is not None and not keep_checkpoint:
        store.remove()
    return SweepResult(
        metrics=metrics,
        series=series,
        qualities=labels,
        sigmas_m=sig,
        speeds_kmh=speeds,
        seeds=seeds,
        plan=plan,
        settings=settings,
        design=design,
        plans=tuple(plans),
    )


def _group_runs(groups, plans, g_iv, flat, chunk_size, track):
    """Each speed group's ``(pick, plan, members, chunk)``: its members and compiled chunk."""
    runs = []
    for group in groups:
        pick = np.isin(g_iv, group)
        members = [a[pick] for a in flat]
        chunk = _chunk(chunk_size, plans[group[0]], members[0].size, track.dx_m)
        runs.append((pick, plans[group[0]], members, chunk))
    return runs


def _sweep_settings(*, labels, vmax_kmh, sig, alignment_scale, speeds, n_seeds, seed0, config,
                    plan, plans, track, design) -> dict:  # fmt: skip
    """The sweep's settings as plain values (:attr:`SweepResult.settings`, the checkpoint key)."""
    return {
        "qualities": list(labels),
        "vmax_kmh": float(vmax_kmh),
        "sigmas_m": sig.tolist(),
        # Named only when not 1, so that the results files of plain levels read as before.
        **({"alignment_scale": float(alignment_scale)} if alignment_scale != 1.0 else {}),
        "speeds_kmh": speeds.tolist(),
        "n_seeds": n_seeds,
        "seed0": int(seed0),
        **_config_settings(config, plan),
        "steps_m": [plans[i].step_m for i in range(len(speeds))],
        **dataclasses.asdict(track),
        "vary": design.settings() if design else None,
    }


def _open_store(checkpoint, model, runs, track, flat, settings):
    """``(store, firsts)``: the opened checkpoint (or ``None``), each group's first chunk in it."""
    store = None
    n_chunks = [-(-members[0].size // chunk) for _, _, members, chunk in runs]
    if checkpoint is not None:
        # One checkpoint for all speed groups: their chunks numbered on, one key for the sweep.
        group_plans = tuple(run_plan for _, run_plan, _, _ in runs)
        chunks = tuple(chunk for *_, chunk in runs)
        if len(runs) == 1:  # one group: its plan and chunk as they are
            group_plans, chunks = group_plans[0], chunks[0]
        store = open_checkpoint(checkpoint, model, group_plans, track, flat, chunks, settings,
                                 sum(n_chunks))  # fmt: skip
    firsts = np.cumsum([0, *n_chunks[:-1]])  # each group's first chunk in the checkpoint
    return store, firsts


def _run_groups(runs, track, model, progress, store, firsts, distribute):
    """Every group's members run in its compiled chunks: one output per group."""

    def run(k, members):  # members of group k, in its compiled chunks
        _, run_plan, _, chunk = runs[k]
        return run_chunks(run_plan, track, model, members, chunk, progress, store,
                           int(firsts[k]))  # fmt: skip

    if distribute:  # each process runs whole chunks of its share; all gather the results
        return distributed.run_shared([(m, c, p.n_steps) for _, p, m, c in runs], run)
    return [run(k, r[2]) for k, r in enumerate(runs)]


def _check_run_switches(chunk_size, progress, keep_checkpoint, group_speeds, distribute,
                        checkpoint):  # fmt: skip
    """:func:`sweep`'s switches checked: ``(chunk_size, progress, keep_checkpoint, distribute)``."""
    if chunk_size is not None:
        chunk_size = check_count("chunk_size", chunk_size)
    progress = check_progress(progress)
    keep_checkpoint = check_flag(keep_checkpoint, "keep_checkpoint")
    for name, flag in (("group_speeds", group_speeds), ("distribute", distribute)):
        if flag not in (None, True, False):
            raise ConfigError(f"{name} must be None, True or False, got {flag!r}")
    if distribute is None:
        distribute = distributed.process_count() > 1
    if distribute and checkpoint is not None:  # every process would write the same directory
        raise ConfigError("a checkpoint does not combine with a sweep split over processes yet")
    return chunk_size, progress, keep_checkpoint, distribute


def _member_grid(params, design, sig, speeds, seeds, plan):
    """The sweep's members, flat in ``(set, quality, speed, seed)`` order, and each one's speed.

    Returns ``([set index, seed, sigma, speed, hunting frequency], speed index)``, each ``(n,)``.
    """
    n_sets = design.n_sets if design else 1
    g_set, g_sig, g_speed, g_seed = np.meshgrid(
        np.arange(n_sets), sig, speeds, seeds, indexing="ij"
    )
    g_fh = _sweep_hunting(params, design, speeds, plan)[:, None, :, None] + 0.0 * g_sig
    g_iv = np.broadcast_to(np.arange(len(speeds))[None, None, :, None], g_sig.shape).ravel()
    flat = [
        g_set.ravel(),
        g_seed.ravel().astype(np.int64),
        g_sig.ravel(),
        g_speed.ravel(),
        g_fh.ravel(),
    ]
    return flat, g_iv


def _check_sweep(plan: RunPlan, n_members: int, chunk_size, track: TrackSpec, n_sets: int):
    """The resource guard of a sweep of ``n_members`` (:mod:`railjax.common.resources`)."""
    chunk = _chunk(chunk_size, plan, n_members, track.dx_m)
    resources.check_run(plan, what="sweep", n_members=n_members, chunk=chunk, dx_m=track.dx_m,
                        n_sets=n_sets)  # fmt: skip


def _chunk(chunk_size: int | None, plan: RunPlan, n_members: int, dx_m) -> int:
    """Members per compiled call as the chunk loop runs them: a multiple of the device count."""
    if chunk_size is None:
        chunk_size = default_chunk_size(plan, n_members, dx_m)
    n_dev = jax.local_device_count()
    return -(-min(chunk_size, n_members) // n_dev) * n_dev


def _grouped_plans(sets, config, speeds, plan, members_per_speed, mode):
    """``(groups, plans)``: the speed groups and each speed's plan (``plan`` for one group).

    With series, a group's plan keeps the sweep's save grid (its spacing as an explicit
    ``save_spacing_m``); a group whose steps do not divide it, or whose samples fall elsewhere,
    makes the whole sweep one group.
    """
    if plan.save:
        config = dataclasses.replace(config, save_spacing_m=plan.save_spacing_m, save_rate_hz=None)

    def plan_at(v):
        return plan_for_sets(config, sets, [v])

    groups = speed_groups(plan_at, speeds, members_per_speed, mode)
    if len(groups) == 1:
        return groups, [plan] * len(speeds)
    plans = [None] * len(speeds)
    for group in groups:
        group_plan = plan_for_sets(config, sets, speeds[group])
        for i in group:
            plans[i] = group_plan
    if plan.save and not all(_same_save_grid(plan, p) for p in plans):
        return [list(range(len(speeds)))], [plan] * len(speeds)
    return groups, plans


def _same_save_grid(a: RunPlan, b: RunPlan) -> bool:
    """Whether two plans save the same samples of the same stretch (so series can stack)."""
    from railjax.solve.samples import evaluated_samples

    return (
        a.n_saves == b.n_saves
        and math.isclose(a.save_spacing_m, b.save_spacing_m, rel_tol=1e-12)
        and np.array_equal(evaluated_samples(a, a.n_saves), evaluated_samples(b, b.n_saves))
    )


def _scatter_members(parts, total: int):
    """The groups' member outputs put back in the flat member order."""
    if len(parts) == 1:
        return parts[0][1]

    def place(*leaves):
        out = np.empty((total,) + leaves[0].shape[1:], leaves[0].dtype)
        for (pick, _), leaf in zip(parts, leaves, strict=True):
            out[pick] = leaf
        return out

    return jax.tree_util.tree_map(place, *[res for _, res in parts])


def _sweep_hunting(params, design, speeds, plan) -> np.ndarray:
    """(n_sets, n_speed) instability band centres [Hz] (NaN unless the plan assesses)."""
    sets = [params] if design is None else parameter_sets(params, design)
    return np.stack([hunting_band_centres(p, speeds, plan) for p in sets])


def _config_settings(config: RunConfig, plan: RunPlan) -> dict:
    """The run settings as plain values for results files (the step actually used)."""
    return {
        "length_m": float(config.length_m),
        "lead_in_m": float(config.lead_in_m),
        "step_m": plan.step_m,
        "save_spacing_m": plan.save_spacing_m if plan.save else None,
        "save_rate_hz": config.save_rate_hz,
        "options": dataclasses.asdict(config.options),
        "include_gravity": bool(config.include_gravity),
        "assess": bool(config.assess),
        # Named only when not the default, so that RK4 results files read as before.
        **({"integrator": plan.integrator} if plan.integrator != "rk4" else {}),
    }
