"""Files that are whole or absent: atomic writes through recognisable temporaries.

Every file railjax writes (results, checkpoints, presets, figures, tracks) goes through
:func:`atomic_path`: the content goes to ``.NAME.PID.tmp`` beside the target, is flushed to disk
and renamed over the target (:func:`os.replace`), so a reader, or the next run, sees either the
previous file or the whole new one. A temporary left by a killed writer (its process gone) is
deleted by the next write of the same target (:func:`remove_stale`) and never read.

:func:`check_writable` proves, before a job starts, that a file or a directory can be written
there: it creates and removes a temporary in the target's directory, which catches what the
permission bits do not say (a read-only or full file system, ``/proc``, a root process on a
read-only mount).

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
import errno
import os
import threading
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "NotWritableError",
    "atomic_path",
    "check_writable",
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


class NotWritableError(OSError):
    """:func:`check_writable`'s probe failed: no file can be written in ``filename`` (a directory).

    ``errno`` and ``strerror`` are the probe's (``EACCES``, ``EROFS``, ``ENOSPC``, ...).
    """


def _existing_ancestor(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (``.`` for a relative path's top)."""
    while not path.exists() and path != path.parent:
        path = path.parent if str(path.parent) else Path(".")
    return path


def _probe(directory: Path, name: str) -> None:
    """Create ``directory/name``, write and flush one byte, and remove it (errors: OSError)."""
    tmp = directory / name
    with _LOCK:  # a signal does not end the process between the creation and the removal
        _LIVE.add(tmp)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            try:
                os.write(fd, b"\0")  # a full file system may accept the creation, not a block
                os.fsync(fd)
            finally:
                os.close(fd)
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
        finally:
            _LIVE.discard(tmp)


def check_writable(path: str | os.PathLike, *, directory: bool = False) -> Path:
    """Prove that ``path`` can be written, before any work: create and remove a temporary there.

    A file (the default) is written in its directory, which must exist; an existing ``path``
    must be a writable file. A ``directory`` is written into, and made (with its parents) when
    missing: an existing ``path`` must be a directory, else its nearest existing ancestor is
    where it would be made. The probe, a temporary file named as :func:`temporary_name` names
    them, is created, one byte written and flushed to disk, and removed; it fails where the
    permission bits would pass: a read-only or full file system, ``/proc``, a root process on a
    read-only mount.

    Returns:
        The directory the probe was written in.

    Raises:
        IsADirectoryError: a file ``path`` that is a directory.
        NotADirectoryError: a ``directory`` that is a file, or a file on the way to it.
        FileNotFoundError: a file's directory that does not exist.
        PermissionError: an existing file that is not writable.
        NotWritableError: (an OSError) the probe failed; ``filename`` is the directory.

    Example:
        >>> import pathlib, tempfile
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> check_writable(d / "out" / "figs", directory=True) == d, list(d.iterdir())
        (True, [])
    """
    path = Path(path)
    if directory:
        where = _existing_ancestor(path)
        if not where.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, "not a directory", str(where))
        name = ".railjax-probe" if where == path else path.relative_to(where).parts[0]
    else:
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
        where = path.parent if str(path.parent) else Path(".")
        if not where.exists():
            raise FileNotFoundError(errno.ENOENT, "no such directory", str(where))
        if not where.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, "not a directory", str(where))
        if path.exists() and not os.access(path, os.W_OK):
            raise PermissionError(errno.EACCES, "file not writable", str(path))
        name = path.name
    try:
        _probe(where, temporary_name(where / name).name)
    except OSError as exc:
        raise NotWritableError(exc.errno, exc.strerror or str(exc), str(where)) from None
    return where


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
