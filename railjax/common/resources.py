"""Resource guard: estimate the memory and the work of a job before anything is allocated.

Every entry point (track synthesis :func:`railjax.model.track.sample_alignment`, CSV resampling
:func:`railjax.model.track.track_from_samples` and :func:`railjax.io.track_files.load_alignment`,
:func:`railjax.solve.simulate.simulate`, :func:`~railjax.solve.simulate.simulate_many`,
:func:`~railjax.solve.sweep.sweep`, :func:`railjax.studies.tuning_problem.tuning_problem` and
:func:`~railjax.studies.tune.tune`, :func:`railjax.studies.paper.study.run_paper_study`, and the
commands built on them) calls one check here after validating its arguments and before building an
array. A job that cannot run is refused with :class:`ResourceError` (a
:class:`railjax.common.errors.ConfigError`; on the command line the usual one-line ``railjax: error:
...``, exit status 2) whose message names the estimate, the limit and what to change.

Limits, process-wide:

* **memory**: :data:`DEFAULT_MEMORY_FRACTION` (half) of the physical memory
  (``SC_PAGE_SIZE * SC_PHYS_PAGES``), or ``max_memory_gb`` [GB = 1e9 bytes] set by
  ``railjax.configure(max_memory_gb=...)`` (or, for one block, ``with
  railjax.common.resources.limits(max_memory_gb=...)``; ``--max-memory-gb`` on the commands);
* **work**: at most :data:`MAX_STEPS_PER_MEMBER` integration steps per member and
  :data:`MAX_TOTAL_STEPS` in all (``max_steps=``, ``max_total_steps=``, same places). The
  messages give the estimated run time at :data:`SECONDS_PER_STEP_CORE` per trajectory-step and
  core (``benchmarks/README.md``).

Long but feasible jobs run: a sweep is chunked, so its estimate is one chunk plus what is kept
for every member. The estimates (bytes, float64 = 8 B; ``n`` track nodes, ``N`` the FFT size,
the power of two >= ``2 n``; ``S`` saved samples per member):

* track synthesis, per member: ``8 (4 N + 6 n)`` (two inverse real FFTs and three complex half
  spectra; values, slopes, positions, taper, the band-pass of the scaling), plus ``16 N`` once
  for the spectrum's amplitudes (host constants);
* a measured track resampled: ``8 * 14 n`` (spline evaluation, taper, the track);
* time series, per member and copy: ``S * 536`` (time, distance, acc 3, u 4, sum_y 4, y 8, q 8,
  state 38); a chunk holds three copies (scan output, joined array, host copy), a sweep keeps
  two of every member's (the chunks and the joined result);
* integration state, per member: :data:`STATE_BYTES`, plus with the time-loop assessment
  ``8 (16 L + 8 B + 8 R)`` (``L = 2 m / step`` the 2 m ring, ``B`` the N_MV blocks, ``R`` the
  100 m instability ring); forward-mode tangents multiply it by ``1 + n_params``, reverse mode
  adds :data:`REVERSE_BYTES_PER_STEP` per step of one checkpointed segment;
* kept per member: metrics 200 B (+ 256 B with the assessment), three copies (chunks, joined,
  results file), plus 96 B of member bookkeeping;
* parameter sets of a design (``vary=``), per set: :data:`SET_BYTES` for the validated set on
  the host, plus :data:`PREPARED_SET_BYTES` for a sweep's prepared models or
  :data:`MODES_SET_BYTES` for a modal analysis. Estimated from the grid's size
  (:func:`design_estimate`), before any set is built: validating one takes about 1.3 ms.

Measured against XLA's own figures (``compiled.memory_analysis()`` of a sweep chunk), the track
term is within 1.6x above and the series term within 10 %.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import numbers
import os
import sys

from railjax.common.errors import ConfigError, ResourceError

DEFAULT_MEMORY_FRACTION = 0.5
"""Without ``max_memory_gb``, jobs may use this fraction of the physical memory."""
MAX_STEPS_PER_MEMBER = 10**9
"""Default limit of integration steps per member (50 000 km at the default 50 mm step)."""
MAX_TOTAL_STEPS = 10**13
"""Default limit of trajectory-steps (members x steps) of one job."""
SECONDS_PER_STEP_CORE = 12e-6
"""Wall time [s] of one trajectory-step (one RK4 step of one member) on one CPU core
(``benchmarks/README.md``: 6.2 us on 2 cores), for the run-time estimates in the messages."""

SERIES_FLOATS = 67
"""Floats per saved sample: time, distance, acc (3), u (4), sum_y (4), y (8), q (8), state (38)."""
SERIES_CHUNK_COPIES = 3
"""Series copies of a chunk: the time loop's output, its joined array, the host copy."""
SERIES_KEPT_COPIES = 2
"""Series copies a sweep keeps of every member: the chunks and the joined result."""
METRIC_BYTES = 200
"""Metrics of one member [B] (25 numbers)."""
ASSESSMENT_BYTES = 256
"""The time-loop assessment of one member [B] (32 numbers)."""
KEPT_COPIES = 3
"""Copies of the kept metrics: the chunks, the joined result, the results file."""
MEMBER_BOOKKEEPING_BYTES = 96
"""Host arrays per member: seed, level, speed, set and band grids, flat and sliced [B]."""
STATE_BYTES = 64e3
"""Integration state of one member [B]: state, RK4 stages, forces, accumulators (rounded up)."""
REVERSE_BYTES_PER_STEP = 48e3
"""Reverse mode stores about this much per trajectory-step of the segment it recomputes [B]
(45 kB measured without checkpointing, ``benchmarks/README.md``)."""
FFT_FLOATS = 4
"""Floats per FFT point of a synthesis: two real inverse FFTs, three complex half spectra."""
TRACK_NODE_FLOATS = 6
"""Floats per node of a synthesis: values, slopes, positions, taper, the scaling band-pass."""
RESAMPLE_NODE_FLOATS = 14
"""Floats per node of a resampled measurement: spline values and slopes, taper, the track."""

SET_BYTES = 8e3
"""One validated parameter set on the host [B]: its values and :class:`VehicleParams` (3-8 kB
measured)."""
PREPARED_SET_BYTES = 24e3
"""A sweep's prepared model of one parameter set [B]: 11 kB, on the device and on the host."""
MODES_SET_BYTES = 250e3
"""The modal analysis of one parameter set [B]: Jacobians, spectra with eigenvectors and the
per-set mode records (100-250 kB measured on a critical-speed map and a modes map)."""

_F64 = 8
_GB = 1e9
_UNSET = object()
_limits = {
    "max_memory_gb": None,
    "max_steps": MAX_STEPS_PER_MEMBER,
    "max_total_steps": MAX_TOTAL_STEPS,
    "cli": False,
}


# --- limits -----------------------------------------------------------------------------------


def physical_memory_bytes() -> float | None:
    """This machine's physical memory [B], or ``None`` where ``os.sysconf`` cannot tell."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit_bytes() -> float | None:
    """The memory limit in force [B]; ``None``: no memory guard (unknown memory, no setting)."""
    if _limits["max_memory_gb"] is not None:
        return _limits["max_memory_gb"] * _GB
    phys = physical_memory_bytes()
    return None if phys is None else DEFAULT_MEMORY_FRACTION * phys


def current_limits() -> dict:
    """``{"max_memory_gb", "max_steps", "max_total_steps"}`` in force (memory: the effective GB)."""
    mem = memory_limit_bytes()
    return {
        "max_memory_gb": None if mem is None else mem / _GB,
        "max_steps": _limits["max_steps"],
        "max_total_steps": _limits["max_total_steps"],
    }


def _positive(name: str, value, kind=float):
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real)
    if not (ok and math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} must be a positive number, got {value!r}")
    return kind(value)


def set_limits(*, max_memory_gb=_UNSET, max_steps=_UNSET, max_total_steps=_UNSET) -> dict:
    """Change the process-wide limits (what ``railjax.configure`` calls); return them.

    Args:
        max_memory_gb: memory limit [GB = 1e9 B]; ``None``: the default,
            :data:`DEFAULT_MEMORY_FRACTION` of the physical memory.
        max_steps: integration steps per member; ``None``: :data:`MAX_STEPS_PER_MEMBER`.
        max_total_steps: trajectory-steps of one job; ``None``: :data:`MAX_TOTAL_STEPS`.

    Arguments left out stay as they are.
    """
    new = {}  # all checked before any is changed
    if max_memory_gb is not _UNSET:
        new["max_memory_gb"] = (
            None if max_memory_gb is None else _positive("max_memory_gb", max_memory_gb)
        )
    for name, value, default in (
        ("max_steps", max_steps, MAX_STEPS_PER_MEMBER),
        ("max_total_steps", max_total_steps, MAX_TOTAL_STEPS),
    ):
        if value is not _UNSET:
            new[name] = default if value is None else _positive(name, value, int)
    _limits.update(new)
    return current_limits()


@contextlib.contextmanager
def limits(*, max_memory_gb=None, max_steps=None, max_total_steps=None, cli: bool = False):
    """The limits for one block (``None``: leave that one as it is), restored afterwards.

    ``cli=True`` (the command line) words the messages' hints in command-line options.

    Example:
        >>> with limits(max_memory_gb=2.0):
        ...     round(memory_limit_bytes() / 1e9, 3)
        2.0
    """
    saved = dict(_limits)
    try:
        given = {
            "max_memory_gb": max_memory_gb,
            "max_steps": max_steps,
            "max_total_steps": max_total_steps,
        }
        set_limits(**{k: v for k, v in given.items() if v is not None})
        _limits["cli"] = bool(cli) or saved["cli"]
        yield current_limits()
    finally:
        _limits.clear()
        _limits.update(saved)


def spell(api: str, cli: str) -> str:
    """``cli`` inside the command line (:func:`limits` with ``cli=True``), else ``api``."""
    return cli if _limits["cli"] else api


# --- estimates --------------------------------------------------------------------------------


_HUGE = 10**30  # stands for a count that overflows a float: refused all the same


def _count(ratio: float) -> int:
    return _HUGE if not (math.isfinite(ratio) and ratio < _HUGE) else int(math.ceil(ratio))


def track_nodes(length_m: float, dx_m: float) -> int:
    """Nodes of a synthesised track (as :func:`railjax.model.track.sample_alignment` lays them)."""
    return _count(length_m / dx_m - 1e-9) + 1


def fft_size(n_nodes: int) -> int:
    """The synthesis FFT size: the power of two >= twice the nodes (period >= 2 x track)."""
    return 1 << max(0, (2 * n_nodes - 1).bit_length())


def synthesis_bytes(n_nodes: int) -> float:
    """Memory [B] of one track synthesis of ``n_nodes`` nodes, FFTs included (see the module)."""
    return _F64 * (FFT_FLOATS * fft_size(n_nodes) + TRACK_NODE_FLOATS * n_nodes)


def series_bytes(plan) -> float:
    """One copy of one member's time series [B] (0 without series)."""
    return float(plan.n_saves * SERIES_FLOATS * _F64) if plan.save else 0.0


def state_bytes(plan) -> float:
    """Integration state of one member [B], the time-loop assessment's windows included."""
    if not plan.assess:
        return STATE_BYTES
    ring_2m = math.floor(2.0 / plan.step_m + 1e-9) + 2
    inst_sub = max(1, round(1.0 / plan.step_m))
    inst_ring = max(1, round(100.0 / (inst_sub * plan.step_m)))
    return STATE_BYTES + _F64 * (16 * ring_2m + 8 * plan.n_comfort_blocks + 8 * inst_ring)


def kept_bytes(plan) -> float:
    """What a sweep keeps of every member besides its series [B]."""
    metrics = METRIC_BYTES + (ASSESSMENT_BYTES if plan.assess else 0)
    return KEPT_COPIES * metrics + MEMBER_BOOKKEEPING_BYTES


@dataclasses.dataclass(frozen=True)
class Estimate:
    """What a job needs: memory by part [B] and work.

    Attributes:
        what: the job, for messages (``"sweep"``, ``"track synthesis"``...).
        parts: ``{part: bytes}``; parts are ``"tracks"``, ``"series"`` (in the chunk),
            ``"kept series"``, ``"state"``, ``"kept metrics"``, ``"track copy"``, ``"file"``,
            ``"resampled"``.
        detail: a few words on the sizes (members per chunk, FFT size).
        steps_per_member: integration steps of one member (0: no integration).
        total_steps: trajectory-steps of the whole job.
        length_m, step_m: the distance one member runs [m] and its step [m] (for messages).
    """

    what: str
    parts: dict
    detail: str = ""
    steps_per_member: int = 0
    total_steps: int = 0
    length_m: float = 0.0
    step_m: float = 0.0

    @property
    def bytes(self) -> float:
        """Total estimated memory [B]."""
        return float(sum(self.parts.values()))

    @property
    def dominant(self) -> str:
        """The part needing the most memory."""
        return max(self.parts, key=self.parts.get)


def track_estimate(
    length_m: float,
    dx_m: float,
    *,
    what: str = "track synthesis",
    n_tracks: int = 1,
    analysis: bool = False,
) -> Estimate:
    """Memory of synthesising ``n_tracks`` tracks ``length_m`` [m] long on a ``dx_m`` [m] grid.

    ``analysis``: also the D1 band-pass and figure of ``railjax track`` (6 floats per node).
    """
    n = track_nodes(length_m, dx_m)
    parts = {"tracks": n_tracks * synthesis_bytes(n) + 2 * _F64 * fft_size(n)}
    if analysis:
        parts["tracks"] += _F64 * TRACK_NODE_FLOATS * n
    return Estimate(what, parts, f"{n:.3g} nodes, FFTs of 2^{fft_size(n).bit_length() - 1}")


def design_estimate(
    n_sets: int, *, what: str = "parameter grid", per_set_bytes: float = SET_BYTES
) -> Estimate:
    """Memory of building ``n_sets`` parameter sets of a design, ``per_set_bytes`` [B] each.

    ``n_sets`` is the grid's size (the product of its axes' lengths), known before any set is.
    """
    n = int(n_sets)
    return Estimate(what, {"parameter sets": n * float(per_set_bytes)}, f"{n:.3g} parameter sets")


def resample_estimate(span_m: float, dx_m: float, *, analysis: bool = False) -> Estimate:
    """Memory of resampling a measured alignment spanning ``span_m`` [m] onto ``dx_m`` [m]."""
    n = _count(span_m / dx_m) + 1
    floats = RESAMPLE_NODE_FLOATS + (TRACK_NODE_FLOATS if analysis else 0)
    return Estimate("track resampling", {"resampled": _F64 * floats * n}, f"{n:.3g} nodes")


def run_estimate(
    plan,
    *,
    what: str,
    n_members: int,
    chunk: int,
    dx_m: float | None = None,
    given_track_nodes: int = 0,
    keep_series: bool = True,
    tangents: int = 0,
    reverse: bool = False,
    extra_steps: int = 0,
    n_sets: int = 1,
) -> Estimate:
    """Memory and work of ``n_members`` runs of ``plan``, ``chunk`` at a time.

    Args:
        plan: the run's :class:`railjax.solve.plan.RunPlan`.
        what: the job, for messages.
        n_members: members of the whole job.
        chunk: members run at once (one compiled call).
        dx_m: grid step [m] of tracks synthesised inside the computation (``None``: none).
        given_track_nodes: nodes of tracks passed in (copied to the device), all members.
        keep_series: every member's series is kept (a sweep), not only the chunk's.
        tangents: forward-mode tangents carried with the state (``n_params`` of a gradient).
        reverse: reverse-mode gradient (one checkpointed segment recomputed per member).
        extra_steps: trajectory-steps of further runs of the job (work only).
        n_sets: parameter sets of a ``vary=`` design (above 1: their validated sets and
            prepared models, :data:`SET_BYTES` + :data:`PREPARED_SET_BYTES` each).
    """
    n_members, chunk = int(n_members), int(chunk)
    parts = {}
    if dx_m is not None:
        n = track_nodes(plan.track_length_m, dx_m)
        parts["tracks"] = chunk * synthesis_bytes(n) + 2 * _F64 * fft_size(n)
        fft = f", FFTs of 2^{fft_size(n).bit_length() - 1}"
    else:
        fft = ""
    if given_track_nodes:
        parts["track copy"] = 2 * _F64 * float(given_track_nodes)
    state = state_bytes(plan) * (1 + tangents)
    if reverse:
        seg_steps = plan.saves_per_segment * plan.n_sub
        n_segments = plan.n_segments
        state += REVERSE_BYTES_PER_STEP * seg_steps + state_bytes(plan) * n_segments
    parts["state"] = chunk * state
    if plan.save:
        parts["series"] = chunk * SERIES_CHUNK_COPIES * series_bytes(plan)
        if keep_series:
            parts["kept series"] = n_members * SERIES_KEPT_COPIES * series_bytes(plan)
    parts["kept metrics"] = n_members * kept_bytes(plan)
    sets = ""
    if n_sets > 1:
        parts["parameter sets"] = int(n_sets) * (SET_BYTES + PREPARED_SET_BYTES)
        sets = f", {int(n_sets):.3g} parameter sets"
    return Estimate(
        what,
        parts,
        f"{chunk} of {n_members} members at a time{sets}{fft}",
        steps_per_member=plan.n_steps,
        total_steps=n_members * plan.n_steps + int(extra_steps),
        length_m=plan.distance_m,
        step_m=plan.step_m,
    )


def file_estimate(path, *, what: str, bytes_per_byte: float) -> Estimate:
    """Memory of reading a file of ``path``'s size (0 where it cannot be sized)."""
    try:
        size = os.path.getsize(path)
    except OSError:
        size = 0
    return Estimate(what, {"file": bytes_per_byte * size}, f"{size / _GB:.3g} GB file")


# --- the check --------------------------------------------------------------------------------

_PART_NAMES = {
    "tracks": "tracks and their FFTs",
    "series": "time series in the chunk",
    "kept series": "kept time series",
    "state": "integration state",
    "kept metrics": "kept metrics",
    "track copy": "track copy",
    "file": "the file's rows",
    "resampled": "the resampled track",
    "parameter sets": "parameter sets",
}


def default_hint(est: Estimate) -> str:
    """What to change for the part of ``est`` that needs the most memory."""
    part = est.dominant
    if part in ("series", "kept series"):
        return spell(
            "keep fewer samples (a lower save_rate_hz, a wider save_spacing_m, or no series "
            "for metrics only) or run fewer members (n_seeds)",
            "keep fewer samples (a lower --save-rate-hz, or --no-series) or fewer --seeds",
        )
    if part == "kept metrics":
        return spell("run fewer members (n_seeds, speeds, levels)", "use fewer --seeds")
    if part == "state":
        return spell(
            "use a larger step_m, fewer members per chunk (chunk_size) or a shorter length_m",
            "use a shorter --length-m",
        )
    if part == "file":
        return "use a smaller file"
    if part == "parameter sets":
        return spell("vary fewer values", "use fewer --vary values")
    if part == "resampled":
        return spell(
            "use a coarser grid (dx_m) or a shorter stretch of the measurement",
            "use a coarser --dx-m or a shorter stretch of the measurement",
        )
    return spell(
        "use a shorter length_m or a coarser track grid (dx_m)", "use a shorter --length-m"
    )


def _gb(b: float) -> str:
    return f"{b / _GB:.3g} GB"


def _duration(seconds: float) -> str:
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


def run_time_s(steps: float) -> float:
    """Estimated wall time [s] of ``steps`` trajectory-steps on this machine's CPU cores."""
    return steps * SECONDS_PER_STEP_CORE / (os.cpu_count() or 1)


def _memory_source(limit: float) -> str:
    how = spell("railjax.configure(max_memory_gb=...)", "--max-memory-gb")
    if _limits["max_memory_gb"] is not None:
        return f"set by {how}"
    phys = physical_memory_bytes() or 0.0
    return f"{DEFAULT_MEMORY_FRACTION:g} of this machine's {_gb(phys)}; change it with {how}"


LONG_JOB_S = 30.0
"""Estimated integration time [s] from which a command-line job prints its estimate first."""


def check(est: Estimate, hint: str | None = None, work_hint: str | None = None) -> Estimate:
    """Raise :class:`ResourceError` if ``est`` exceeds a limit; return it otherwise.

    The message is one line: the estimate (with its largest parts), the limit and where it
    comes from, then what to change: ``hint`` for memory (default: :func:`default_hint`),
    ``work_hint`` for the total work (default: fewer members or a shorter length). Inside the
    command line (:func:`limits` with ``cli=True``) a job estimated at :data:`LONG_JOB_S` or more
    of integration prints the estimate on stderr first.
    """
    limit = memory_limit_bytes()
    if limit is not None and est.bytes > limit:
        parts = sorted(est.parts.items(), key=lambda kv: -kv[1])
        big = [(k, v) for k, v in parts[:3] if v >= 0.01 * est.bytes]
        shown = ", ".join(f"{_PART_NAMES[k]} {_gb(v)}" for k, v in big)
        detail = f"; {est.detail}" if est.detail else ""
        raise ResourceError(
            f"{est.what} needs about {_gb(est.bytes)} of memory ({shown}{detail}), more than "
            f"the limit of {_gb(limit)} ({_memory_source(limit)}): {hint or default_hint(est)}"
        )
    cores = os.cpu_count() or 1
    max_steps, max_total = _limits["max_steps"], _limits["max_total_steps"]
    if est.steps_per_member > max_steps:
        one = _duration(run_time_s(est.steps_per_member) * cores)
        raise ResourceError(
            f"{est.what} needs {est.steps_per_member:.3g} integration steps per member "
            f"({est.length_m:.3g} m at a step of {est.step_m:g} m, about {one} per member on "
            f"one core), more than the limit of {max_steps:.3g} (set in Python by "
            f"railjax.configure(max_steps=...)): "
            + spell("use a shorter length_m or a larger step_m", "use a shorter --length-m")
        )
    if est.total_steps > max_total:
        raise ResourceError(
            f"{est.what} needs {est.total_steps:.3g} trajectory-steps in all (members x steps, "
            f"about {_duration(run_time_s(est.total_steps))} on {cores} cores), more than the "
            f"limit of {max_total:.3g} (set in Python by "
            f"railjax.configure(max_total_steps=...)): "
            + (
                work_hint
                or spell(
                    "run fewer members or a shorter length_m",
                    "use fewer --seeds or a shorter --length-m",
                )
            )
        )
    if _limits["cli"] and run_time_s(est.total_steps) >= LONG_JOB_S:
        # A long command-line job says up front what it will take (its progress follows); once,
        # although the command checks before its log line and the driver again before its work.
        memory = "" if limit is None else f" of the limit {_gb(limit)}"
        line = (
            f"railjax: {est.what}: about {_gb(est.bytes)}{memory} of memory, "
            f"{est.total_steps:.3g} trajectory-steps, about "
            f"{_duration(run_time_s(est.total_steps))} of integration on {cores} cores"
        )
        if line not in _announced:
            _announced.add(line)
            print(line, file=sys.stderr, flush=True)
    return est


_announced: set[str] = set()  # the estimates printed so far by this process


def check_run(plan, *, hint: str | None = None, work_hint: str | None = None, **estimate):
    """:func:`check` of :func:`run_estimate` (``plan`` and its keywords); the estimate."""
    return check(run_estimate(plan, **estimate), hint, work_hint)
