"""Checkpoints of a sweep: its finished chunks on disk, so that a killed sweep resumes.

A checkpoint is a directory holding ``manifest.json`` and one ``chunk-NNNNNN.npz`` per finished
chunk of :func:`railjax.solve.sweep.sweep` (the chunk's outputs, every leaf of its ``(Metrics,
Series | None)`` pytree, exactly as computed). Each file is written atomically
(:func:`railjax.common.safeio.atomic_path`), so a kill leaves whole chunks or none; a chunk file
that cannot be read is recomputed.

The manifest holds a SHA-256 key of everything that determines the results: the members'
seeds, levels, speeds and instability-band centres, every leaf of the prepared model(s) (all
parameter values, varied sets included), the run plan, the track synthesis, the chunk size,
the device count and the versions of railjax, JAX and jaxlib. A sweep that finds a checkpoint
with another key refuses it (:class:`CheckpointMismatch`, naming the settings that differ)
instead of mixing results; one with the same key loads the chunks present and computes the
rest, and since each chunk is the same compiled program on the same inputs, the result is
bitwise that of an uninterrupted sweep.

Example:
    >>> import pathlib, tempfile, numpy as np
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "ck"
    >>> ck = SweepCheckpoint.open(d, "k1", {"n_seeds": 2}, n_chunks=2)
    >>> ck.save(0, [np.arange(3.0)])
    >>> [a.tolist() for a in SweepCheckpoint.open(d, "k1", {"n_seeds": 2}, n_chunks=2).load(0)]
    [[0.0, 1.0, 2.0]]
    >>> try:
    ...     SweepCheckpoint.open(d, "k2", {"n_seeds": 4}, n_chunks=2)
    ... except CheckpointMismatch as exc:
    ...     print(str(exc).split("sweep ")[1])
    (n_seeds: 2 there, 4 here); delete it to start afresh
    >>> ck.remove(); d.exists()
    False
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from railjax.common import jsonio, safeio
from railjax.common.errors import ConfigError

__all__ = [
    "CheckpointMismatch",
    "SweepCheckpoint",
    "remove_checkpoint",
    "sweep_key",
]


FORMAT = "railjax sweep checkpoint 1"
MANIFEST = "manifest.json"


class CheckpointMismatch(ConfigError):
    """A checkpoint written by a different sweep (other settings, parameters or versions)."""


def _versions() -> dict[str, str]:
    import jax
    import jaxlib

    from railjax import __version__

    return {"railjax": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__}


def sweep_key(*, arrays, texts) -> str:
    """SHA-256 hex digest of numpy ``arrays`` (dtype, shape and bytes) and strings ``texts``."""
    h = hashlib.sha256()
    for t in texts:
        h.update(str(t).encode())
        h.update(b"\0")
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _differences(there: dict, here: dict) -> str:
    keys = [k for k in dict.fromkeys([*there, *here]) if there.get(k) != here.get(k)]
    if not keys:
        return "the parameter values or the layout differ"
    return ", ".join(
        f"{k}: {jsonio.dumps(there.get(k))} there, {jsonio.dumps(here.get(k))} here"
        for k in keys[:4]
    ) + ("" if len(keys) <= 4 else f", and {len(keys) - 4} more")


class SweepCheckpoint:
    """The chunk store of one sweep (use :meth:`open`)."""

    def __init__(self, directory: Path, n_chunks: int):
        self.directory = Path(directory)
        self.n_chunks = int(n_chunks)

    @classmethod
    def open(
        cls, directory: str | os.PathLike, key: str, description: dict[str, Any], n_chunks: int
    ) -> SweepCheckpoint:
        """The checkpoint in ``directory`` for the sweep ``key`` (created if missing).

        Args:
            directory: the checkpoint's directory (its parent must exist).
            key: the sweep's key (:func:`sweep_key`).
            description: the sweep's settings, in plain values, to say what differs.
            n_chunks: the sweep's number of chunks.

        Raises:
            CheckpointMismatch: the directory holds the checkpoint of a different sweep.
            ConfigError: it is not a checkpoint (a file, or a directory without a manifest
                that is not empty).
            OSError: it cannot be created.
        """
        directory = Path(directory)
        manifest = directory / MANIFEST
        description = {**description, "n_chunks": int(n_chunks), **_versions()}
        if directory.exists() and not directory.is_dir():
            raise ConfigError(f"checkpoint {directory} is a file, not a checkpoint directory")
        if manifest.exists():
            try:
                found = json.loads(manifest.read_text())
                if found.get("format") != FORMAT:
                    raise ValueError(found.get("format"))
            except (ValueError, OSError, AttributeError):
                raise ConfigError(
                    f"checkpoint {directory}: unreadable manifest; delete the directory"
                ) from None
            if found.get("key") != key:
                raise CheckpointMismatch(
                    f"checkpoint {directory} was written by a different sweep "
                    f"({_differences(found.get('description', {}), description)}); "
                    "delete it to start afresh"
                )
            return cls(directory, n_chunks)
        if directory.exists() and any(not p.name.startswith(".") for p in directory.iterdir()):
            raise ConfigError(f"{directory} is not empty and holds no checkpoint manifest")
        directory.mkdir(exist_ok=True)
        doc = {"format": FORMAT, "key": key, "description": description}
        with safeio.atomic_path(manifest) as tmp:
            tmp.write_text(jsonio.dumps(doc, indent=1) + "\n")
        return cls(directory, n_chunks)

    def path(self, index: int) -> Path:
        """The file of chunk ``index``."""
        return self.directory / f"chunk-{index:06d}.npz"

    def done(self) -> list[int]:
        """Indices of the chunks on disk."""
        return [i for i in range(self.n_chunks) if self.path(i).exists()]

    def load(self, index: int) -> list[np.ndarray] | None:
        """The leaves of chunk ``index``, or ``None`` if it is missing or unreadable."""
        path = self.path(index)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                return [z[f"leaf_{i}"] for i in range(int(z["n_leaves"]))]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None  # recomputed (and rewritten) by the caller

    def save(self, index: int, leaves) -> None:
        """Write the leaves of chunk ``index`` (atomically)."""
        arrays = {f"leaf_{i}": np.asarray(a) for i, a in enumerate(leaves)}
        with safeio.atomic_path(self.path(index)) as tmp:
            with open(tmp, "wb") as fh:  # a file object: np.savez would append ".npz"
                np.savez(fh, n_leaves=np.int64(len(arrays)), **arrays)

    def remove(self) -> None:
        """Delete the checkpoint (after the sweep's results are safe elsewhere)."""
        remove_checkpoint(self.directory)


def remove_checkpoint(directory: str | os.PathLike) -> bool:
    """Delete the checkpoint in ``directory`` (only a directory with a checkpoint manifest).

    Returns:
        Whether a checkpoint was deleted.
    """
    directory = Path(directory)
    if not (directory / MANIFEST).is_file():
        return False
    with safeio.critical():  # a signal waits for the deletion to end
        # The manifest last: a deletion cut short (SIGKILL) leaves a valid, smaller checkpoint.
        for p in directory.iterdir():
            if p.name != MANIFEST:
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        (directory / MANIFEST).unlink()
        directory.rmdir()
    return True
