"""One sweep over several processes or hosts, on JAX's own distributed runtime.

Every process runs the same program (SPMD). :func:`railjax.configure` with ``distributed=...``
joins the processes through :func:`jax.distributed.initialize` (nothing happens on import);
afterwards :func:`railjax.solve.sweep.sweep` splits its flat member list by process, each process
runs its share in the same compiled chunks a single process would use, and the numpy results are
gathered so that every process returns the whole :class:`~railjax.solve.sweep.SweepResult`. Process
0 (:func:`is_main`) is the one that writes files and prints; ``railjax simulate --distributed``
does just that.

How the processes find each other, in the order tried:

* explicitly: ``ClusterSpec(coordinator_address="host0:1234", num_processes=4, process_id=i)``
  (CLI ``--coordinator``, ``--num-processes``, ``--process-id``);
* environment: ``JAX_COORDINATOR_ADDRESS`` (read by JAX), ``JAX_NUM_PROCESSES`` and
  ``JAX_PROCESS_ID`` (read here);
* a cluster scheduler JAX recognises, for whatever is still unset: SLURM (``SLURM_NTASKS``,
  ``SLURM_PROCID``, ``SLURM_STEP_NODELIST``, ...; the port from ``SLURM_JOB_ID`` unless
  ``JAX_COORDINATOR_PORT``), Open MPI (``OMPI_MCA_orte_hnp_uri``), Kubernetes jobs, Cloud TPU.

Splitting: members are independent and their tracks are synthesised from seeds, so a process
needs no data, only its share. Shares are contiguous blocks of **whole chunks** of each speed
group (balanced by integration steps), so every member runs in exactly the chunk, at exactly the
position, that a single process with the same local device count and ``chunk_size`` gives it:
the combined result is bitwise the single-process one. A process left without a chunk of some
group runs one padding chunk, so ``chunk_size`` should not exceed members / processes (the
default, :func:`railjax.solve.chunking.default_chunk_size`, makes the chunks a multiple of the
process count; compare with a single process at that ``chunk_size``).

Gathering uses :func:`jax.experimental.multihost_utils.process_allgather` (cross-process
collectives; on CPU JAX 0.10 uses gloo, which needs no setup). Every process holds every member's
results afterwards, which the resource guard already counts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
from collections.abc import Callable, Sequence

import jax
import numpy as np

from railjax.common.errors import ConfigError

ENV_COORDINATOR = "JAX_COORDINATOR_ADDRESS"
ENV_NUM_PROCESSES = "JAX_NUM_PROCESSES"
ENV_PROCESS_ID = "JAX_PROCESS_ID"


@dataclasses.dataclass(frozen=True)
class ClusterSpec:
    """How this process joins a distributed run; ``None`` fields come from the environment.

    Attributes:
        coordinator_address: ``host:port`` of process 0's coordinator service (every process
            gives the same); default ``JAX_COORDINATOR_ADDRESS`` or the scheduler's.
        num_processes: processes in the run; default ``JAX_NUM_PROCESSES`` or the scheduler's.
        process_id: this process, ``0 .. num_processes - 1``; default ``JAX_PROCESS_ID`` or the
            scheduler's.
        timeout_s: how long to wait for the other processes to join [s].
    """

    coordinator_address: str | None = None
    num_processes: int | None = None
    process_id: int | None = None
    timeout_s: int = 300

    def resolved(self) -> ClusterSpec:
        """The spec with the railjax environment variables filled in and every field checked."""
        address = self.coordinator_address or os.environ.get(ENV_COORDINATOR) or None
        n = _int_setting("num_processes", self.num_processes, ENV_NUM_PROCESSES, low=1)
        pid = _int_setting("process_id", self.process_id, ENV_PROCESS_ID, low=0)
        if address is not None:
            host, _, port = str(address).rpartition(":")
            if not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise ConfigError(
                    f"coordinator address must be HOST:PORT (port 1-65535), got {address!r}"
                )
        if n is not None and pid is not None and pid >= n:
            raise ConfigError(f"process id {pid} is not below the process count {n}")
        timeout = self.timeout_s
        if isinstance(timeout, bool) or not isinstance(timeout, int) or timeout < 1:
            raise ConfigError(f"timeout_s must be a whole number of seconds >= 1, got {timeout!r}")
        return ClusterSpec(address, n, pid, timeout)


def _int_setting(name: str, value, env: str, low: int) -> int | None:
    source = name
    if value is None and os.environ.get(env):
        value, source = os.environ[env].strip(), env
        try:
            value = int(value)
        except ValueError:
            raise ConfigError(f"{env} must be a whole number, got {value!r}") from None
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ConfigError(f"{source} must be a whole number >= {low}, got {value!r}")
    return int(value)


def initialize(spec: ClusterSpec | None = None) -> tuple[int, int]:
    """Join the distributed run (before any JAX computation); called by :func:`railjax.configure`.

    Args:
        spec: explicit settings; ``None``: all from the environment or the scheduler.

    Returns:
        ``(process_id, num_processes)``.

    Raises:
        ConfigError: bad settings, nothing saying where the coordinator is, JAX's backends
            already started (a process that went on alone would write the whole result itself),
            or the other processes not joining within ``timeout_s``.
    """
    spec = (spec or ClusterSpec()).resolved()
    if jax.distributed.is_initialized():
        return jax.process_index(), jax.process_count()
    from jax._src import xla_bridge  # the one place JAX says whether it is too late

    if xla_bridge.backends_are_initialized():
        raise ConfigError(
            "the distributed runtime must start before any JAX computation: call "
            "railjax.configure(distributed=...) right after import"
        )
    if jax.config.jax_cpu_collectives_implementation is None:  # the gather needs them on CPU
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            coordinator_address=spec.coordinator_address,
            num_processes=spec.num_processes,
            process_id=spec.process_id,
            initialization_timeout=spec.timeout_s,
        )
    except ValueError as exc:  # nothing set and no scheduler recognised
        raise ConfigError(
            f"cannot start the distributed run ({exc}): give the coordinator address, the "
            f"process count and this process's id (--coordinator, --num-processes, --process-id "
            f"or {ENV_COORDINATOR}, {ENV_NUM_PROCESSES}, {ENV_PROCESS_ID}), or run under a "
            "scheduler JAX recognises (SLURM, Open MPI)"
        ) from None
    except RuntimeError as exc:  # JAX's wording, e.g. a timeout joining the coordinator
        raise ConfigError(f"cannot join the distributed run: {exc}") from None
    return jax.process_index(), jax.process_count()


def process_count() -> int:
    """Processes in the run (1 unless :func:`initialize` joined several)."""
    return jax.process_count() if jax.distributed.is_initialized() else 1


def is_main() -> bool:
    """Whether this is process 0, the one that writes files and prints."""
    return not jax.distributed.is_initialized() or jax.process_index() == 0


def chunk_owners(n_chunks: Sequence[int], costs: Sequence[float], n_processes: int) -> list:
    """The process that runs each chunk: contiguous blocks over the chunks, balanced by cost.

    Args:
        n_chunks: (n_runs,) chunks of each run (speed group), in order.
        costs: (n_runs,) cost of one chunk of each run (e.g. members x integration steps).
        n_processes: processes to share them.

    Returns:
        One ``(n_chunks[i],)`` integer array per run: the owning process of each chunk,
        non-decreasing over the runs' chunks taken in order.
    """
    pairs = zip(n_chunks, costs, strict=True)
    weights = np.concatenate([np.full(int(n), float(c)) for n, c in pairs])
    total = weights.sum()
    if weights.size == 0 or total <= 0:
        return [np.zeros(int(n), int) for n in n_chunks]
    # A chunk goes to the process whose slice of the total cost holds the chunk's start, so
    # process 0 (which reports) always has work; the margin absorbs the sums' round-off.
    start = np.cumsum(weights) - weights
    owner = np.minimum((start * n_processes / total + 1e-9).astype(int), n_processes - 1)
    return np.split(owner, np.cumsum(n_chunks)[:-1])


def _member_indices(owner: np.ndarray, chunk: int, n: int, process: int) -> np.ndarray:
    """Indices of the members in ``process``'s chunks of a run of ``n`` members."""
    mine = np.flatnonzero(owner == process)
    if mine.size == 0:
        return np.zeros(0, int)
    return np.arange(mine[0] * chunk, min((mine[-1] + 1) * chunk, n))


def run_shared(
    runs: Sequence[tuple[Sequence[np.ndarray], int, float]],
    run: Callable[[int, list[np.ndarray]], object],
):
    """Run each process's share of the members and gather everything on every process.

    Args:
        runs: per run (speed group) ``(members, chunk, cost)``: the flat member arrays (each
            ``(n, ...)``), the chunk size it runs with and the cost of one member (its steps).
        run: ``run(i, members) -> pytree of numpy arrays with a leading member axis``, the
            results of the given members of run ``i`` (run in chunks of ``chunk``).

    Returns:
        One pytree per run, for all ``n`` members in their original order.
    """
    # gloo announces each new communicator on the C++ stdout: the chunks' own collectives (over
    # the local devices, which JAX routes through gloo too once distributed) and the gather's.
    with _stdout_to_stderr():
        return _run_shared(runs, run)


def _run_shared(runs, run):
    n_proc, me = jax.process_count(), jax.process_index()
    sizes = [int(np.size(m[0])) for m, _, _ in runs]
    chunks = [int(c) for _, c, _ in runs]
    n_chunks = [-(-n // c) for n, c in zip(sizes, chunks, strict=True)]
    owners = chunk_owners(n_chunks, [c * float(w) for _, c, w in runs], n_proc)
    counts = np.zeros((n_proc, len(runs)), int)
    local = []
    for i, ((members, chunk, _), n, owner) in enumerate(zip(runs, sizes, owners, strict=True)):
        for p in range(n_proc):
            counts[p, i] = _member_indices(owner, chunk, n, p).size
        idx = _member_indices(owner, chunk, n, me)
        # A process without a chunk here still needs the output's shapes for the gather: it runs
        # one padding chunk of the last member and keeps none of it.
        out = run(i, [np.asarray(a)[idx if idx.size else [-1]] for a in members])
        width = counts[:, i].max()
        local.append(jax.tree_util.tree_map(lambda a, k=idx.size, w=width: _pad(a[:k], w), out))
    from jax.experimental.multihost_utils import process_allgather

    every = process_allgather(local)  # each leaf gains a leading process axis
    return [
        jax.tree_util.tree_map(
            lambda a, i=i: np.concatenate([a[p, : counts[p, i]] for p in range(n_proc)]), out
        )
        for i, out in enumerate(every)
    ]


def _pad(a: np.ndarray, rows: int) -> np.ndarray:
    a = np.asarray(a)
    return np.concatenate([a, np.zeros((rows - a.shape[0],) + a.shape[1:], a.dtype)])


@contextlib.contextmanager
def _stdout_to_stderr():
    """Point file descriptor 1 (C and C++ stdout) at stderr for the block.

    Python's ``sys.stdout`` is flushed first and then shares the detour: stdout belongs to the
    one JSON object of ``--json``, printed after the block.
    """
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no usable stdout: nothing to protect
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()  # what Python printed in the block goes the same way
        os.dup2(saved, 1)
        os.close(saved)
