"""A sweep's members in chunks: the chunk size, the loop over chunks, and its checkpoint.

Every chunk has the same shape (the last one padded by repeating its last member), so one compiled
program serves the whole sweep; finished chunks go to the checkpoint at once.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common import jsonio, resources
from railjax.common.errors import ConfigError
from railjax.common.progress import progress_bar
from railjax.solve import distributed
from railjax.solve.integrate import (
    Metrics,
    Series,
)
from railjax.solve.plan import (
    RunPlan,
)
from railjax.solve.simulate import shard_batch, sweep_chunk, sweep_members

__all__ = [
    "CHUNK_MEMORY_BYTES",
    "DEFAULT_CHUNK_SIZE",
    "default_chunk_size",
]


DEFAULT_CHUNK_SIZE = 128
"""Most members per compiled call of a sweep left to choose (``chunk_size=None``). In a long
sweep chunks of 128 or 256 cost 10-20 % less per trajectory-step than chunks of 32, and 512
about 15 % more (``benchmarks/README.md``, ``chunk_size.py``); 128 keeps the checkpoint and the
progress bar twice as fine as 256 for the same gain."""

CHUNK_MEMORY_BYTES = 512e6
"""Most memory [B] a chunk chosen by :func:`default_chunk_size` takes by the estimate of
:mod:`railjax.common.resources` (its tracks' synthesis, states and series): series at the CLI's
default rate and length (100 Hz, 1 km) bring the chunk down to about 60 members, as do 10 km
tracks without series."""


def default_chunk_size(plan: RunPlan, n_members: int, dx_m: float | None = None) -> int:
    """Members per compiled call for ``n_members`` members of ``plan`` (``sweep(chunk_size=None)``).

    The fewest chunks of at most :data:`DEFAULT_CHUNK_SIZE` members whose estimated memory stays
    within :data:`CHUNK_MEMORY_BYTES` (at least one member), as many per process of a
    distributed run, then the members spread evenly over them: the padding of the last chunk
    stays below one member per chunk (before the rounding up to the device count) instead of up
    to a whole chunk. Depends only on the arguments and the process count (not on the machine's
    memory): a checkpointed sweep resumes with the same chunks.

    Args:
        plan: the members' run layout.
        n_members: members run with ``plan``.
        dx_m: grid step [m] of the tracks synthesised in the chunk (``None``: none).
    """
    n_members = max(1, int(n_members))
    one = resources.run_estimate(plan, what="sweep", n_members=1, chunk=1, dx_m=dx_m,
                                 keep_series=False)  # fmt: skip
    per_member = sum(one.parts.get(k, 0.0) for k in ("tracks", "state", "series"))
    cap = max(1, min(DEFAULT_CHUNK_SIZE, int(CHUNK_MEMORY_BYTES // max(per_member, 1.0))))
    n_proc = distributed.process_count()
    n_chunks = math.ceil(math.ceil(n_members / cap) / n_proc) * n_proc
    return math.ceil(n_members / min(n_chunks, n_members))


def run_chunks(
    plan, spec, model, flat, chunk, progress, store=None, first_chunk: int = 0
) -> tuple[Metrics, Series | None]:
    """Run the flat member arrays through :data:`sweep_chunk`, ``chunk`` at a time.

    ``flat`` is ``[set index, seed, sigma, speed, hunting frequency]`` per member; ``model`` is
    one shared :class:`PreparedModel`, or numpy leaves with a leading set axis that the set
    indices pick from. ``store`` (a :class:`railjax.solve.checkpoint.SweepCheckpoint`) gives the
    chunks already computed and keeps each new one as soon as it is finished, numbered from
    ``first_chunk`` (the chunks of earlier speed groups come first).
    """
    sets, *members = flat
    total = sets.size
    per_set = jnp.ndim(model.params.bodies.m_c) == 1
    outs, treedef = [], None

    def chunk_args(start):
        # Pad the last chunk by repeating its last member: one compiled shape for all.
        idx = np.minimum(np.arange(start, start + chunk), total - 1)
        args = [jnp.asarray(a[idx]) for a in members]
        if per_set:  # each member's own prepared model, split over devices like the rest
            pick = sets[idx]
            return shard_batch((jax.tree_util.tree_map(lambda a, i=pick: a[i], model), args), chunk)
        return model, shard_batch(args, chunk)

    def one_speed(start):
        # Members of one speed and one model share the exponential integrator's operators (a
        # static flag: only where it changes the program, so RK4 chunks compile once).
        if per_set or plan.integrator != "etdrk4":
            return False
        speeds = flat[3][np.minimum(np.arange(start, start + chunk), total - 1)]
        return bool(np.all(speeds == speeds[0]))

    with progress_bar(progress, total=total, unit="run", desc="sweep") as bar:
        for k, start in enumerate(range(0, total, chunk)):
            n_real = min(chunk, total - start)
            leaves = None if store is None else store.load(first_chunk + k)
            if leaves is None:
                m, args = chunk_args(start)
                res = sweep_chunk(plan, spec, m, *args, shared_speed=one_speed(start))
                res = jax.tree_util.tree_map(np.asarray, res)
                leaves, treedef = jax.tree_util.tree_flatten(
                    jax.tree_util.tree_map(lambda a, n=n_real: a[:n], res)
                )
                if store is not None:
                    store.save(first_chunk + k, leaves)
            outs.append(leaves)
            bar.update(n_real)
    if treedef is None:  # every chunk came from the checkpoint: the structure, without running
        m, args = chunk_args(0)
        shapes = jax.eval_shape(functools.partial(sweep_members, plan, spec), m, *args)
        treedef = jax.tree_util.tree_structure(shapes)
    if any(len(leaves) != treedef.num_leaves for leaves in outs):
        raise ConfigError("the checkpoint's chunks do not have this sweep's outputs")
    joined = [np.concatenate(a, axis=0) for a in zip(*outs, strict=True)]
    return jax.tree_util.tree_unflatten(treedef, joined)


def open_checkpoint(path, model, plan, spec, flat, chunk, settings, n_chunks: int):
    """The sweep's :class:`~.checkpoint.SweepCheckpoint` in ``path``, keyed by its inputs.

    ``plan`` and ``chunk`` are those of every speed group; ``n_chunks`` counts all groups'.
    """
    from railjax.solve.checkpoint import SweepCheckpoint, sweep_key

    n_dev = jax.local_device_count()
    key = sweep_key(
        arrays=[*flat, *(np.asarray(a) for a in jax.tree_util.tree_leaves(model))],
        texts=[repr(plan), repr(spec), chunk, n_dev, sorted(settings.items())],
    )
    description = {**settings, "chunk": chunk, "devices": n_dev}
    return SweepCheckpoint.open(path, key, jsonio.to_jsonable(description), n_chunks)
