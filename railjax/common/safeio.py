"""Files that are whole or absent: atomic writes through recognisable temporaries.

Every file railjax writes (results, checkpoints, presets, figures, tracks) goes through
:func:`atomic_path`: the content goes to ``.NAME.PID.tmp`` beside the target, is flushed to disk
and renamed over the target (:func:`os.replace`), so a reader, or the next run, sees either the
previous file or the whole new one. A temporary left by a killed writer (its process gone) is
deleted by the next write of the same target (:func:`remove_stale`) and never read.

The write holds :func:`critical`, a process-wide lock: the command line's signal handling
(:mod:`railjax.cli.signals`) takes it before ending the process, so a signal never stops a
write between its temporary and its rename.

Example:
    >>> import pathlib, tempfile
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_path(target) as tmp:
    ...     _ = tmp.write_text("whole")
    ...     tmp.name.startswith(".a.txt.") and tmp.name.endswith(".tmp")
    True
    >>> target.read_text(), sorted(p.name for p in target.parent.iterdir())
    ('whole', ['a.txt'])
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "atomic_path",
    "critical",
    "live_temporaries",
    "remove_stale",
    "temporary_name",
    "write_figure",
    "write_text",
]


_LOCK = threading.RLock()
_LIVE: set[Path] = set()


def critical() -> threading.RLock:
    """The lock every write holds; hold it too to keep a signal from ending a step halfway."""
    return _LOCK


def live_temporaries() -> list[Path]:
    """The temporaries being written now in this process (for a hard exit to remove)."""
    return list(_LIVE)


def temporary_name(path: str | os.PathLike, pid: int | None = None) -> Path:
    """``.NAME.PID.tmp`` beside ``path``: the temporary of process ``pid`` (default this one)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid() if pid is None else pid}.tmp")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return pid > 0  # someone else's live process (or a pid we cannot ask about)
    return True


def remove_stale(path: str | os.PathLike) -> list[Path]:
    """Delete the temporaries of ``path`` left by writers whose process is gone.

    Temporaries of live processes (a concurrent writer) are left alone. Returns the paths
    removed.
    """
    path = Path(path)
    head, tail = f".{path.name}.", ".tmp"
    removed = []
    try:
        names = os.listdir(path.parent if str(path.parent) else ".")
    except OSError:
        return removed
    for name in names:
        pid = name[len(head) : -len(tail)]
        if not (name.startswith(head) and name.endswith(tail) and pid.isdigit()):
            continue
        if not _alive(int(pid)):
            with contextlib.suppress(OSError):
                os.unlink(path.with_name(name))
                removed.append(path.with_name(name))
    return removed


def _fsync(path: Path, directory: bool = False) -> None:
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        if directory:  # not every platform opens directories: the rename is still atomic
            return
        raise
    try:
        os.fsync(fd)
    except OSError:
        if not directory:
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, durable: bool = True) -> Iterator[Path]:
    """Write ``path`` atomically: yield its temporary, then rename it over ``path``.

    Write the content to the yielded path (it does not exist yet). On leaving the block the
    temporary is flushed to disk (``durable``) and renamed over ``path``; on an exception it is
    deleted and the exception propagates. Stale temporaries of ``path`` (dead writers) are
    deleted first. The whole block holds :func:`critical`.

    Raises:
        OSError: the directory is missing or not writable (or the content's own errors).
    """
    path = Path(path)
    remove_stale(path)
    tmp = temporary_name(path)
    with _LOCK:
        _LIVE.add(tmp)
        try:
            yield tmp
            if durable:
                _fsync(tmp)
            os.replace(tmp, path)
            if durable:
                _fsync(path.parent if str(path.parent) else Path("."), directory=True)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise
        finally:
            _LIVE.discard(tmp)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`); return the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def write_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """``fig.savefig`` to ``path`` atomically, the format from its extension (default png).

    A name without an extension gets ``.png``, as matplotlib would give it. Returns the path.
    """
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix[1:].lower(), **savefig_kwargs)
    return path
