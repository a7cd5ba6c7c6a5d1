"""Progress bars on stderr: one helper for the sweeps, the optimisers and the studies.

:func:`progress_bar` opens a ``tqdm`` bar (imported only when one is shown) or, when progress is
off, an object with the same methods that does nothing, and closes it however the block ends, so
a caller writes its loop once::

    with progress_bar(progress, total=n, unit="run", desc="sweep") as bar:
        for ...:
            bar.update(1)
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np

from railjax.common.checks import describe
from railjax.common.errors import ConfigError

__all__ = [
    "LINE_INTERVAL_S",
    "check_progress",
    "progress_bar",
]

LINE_INTERVAL_S = 30.0
"""Longest wait [s] between two progress lines when stderr is not a terminal."""


def check_progress(value, name: str = "progress") -> bool | None:
    """A progress switch: ``None``, ``True`` or ``False``; anything else is refused.

    ``None`` (the API's default): a bar when stderr is a terminal, nothing otherwise; ``True``: a
    bar on a terminal, lines in a log; ``False``: nothing.
    """
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ConfigError(f"{name} must be True, False or None (automatic), got {describe(value)}")


def _duration(seconds: float) -> str:
    seconds = max(0, round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s" if m else f"{s}s"


class _Silent:
    """What :func:`progress_bar` yields when progress is off: every method does nothing."""

    def update(self, n: int = 1) -> None:
        """Advance by ``n`` (nothing shown)."""

    def set_postfix(self, **values) -> None:
        """Values shown after the bar (nothing shown)."""

    def write(self, message: str) -> None:
        """A line above the bar (nothing shown)."""


class _Bar:
    """A ``tqdm`` bar on stderr, with :meth:`write` printing above it."""

    def __init__(self, total: int, unit: str, desc: str) -> None:
        # A notebook's widget when ipywidgets is there, else the text bar (tqdm.auto would warn).
        if importlib.util.find_spec("ipywidgets") is not None:
            from tqdm.auto import tqdm
        else:
            from tqdm.std import tqdm

        self._tqdm = tqdm
        self._bar = tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, leave=False)

    def update(self, n: int = 1) -> None:
        """Advance by ``n``."""
        self._bar.update(n)

    def set_postfix(self, **values) -> None:
        """Values shown after the bar (``name=text``)."""
        self._bar.set_postfix(**values)

    def write(self, message: str) -> None:
        """A line on stderr above the bar (a plain ``print`` would break the bar's line)."""
        self._tqdm.write(message, file=sys.stderr)

    def close(self) -> None:
        self._bar.close()


class _Lines:
    """Progress as plain lines on stderr, at the start, at least every ``interval`` s, at the end.

    A daemon thread writes the line, so a long step (one compiled chunk) does not hold it back.
    """

    def __init__(self, total: int, unit: str, desc: str, interval: float | None = None):
        interval = LINE_INTERVAL_S if interval is None else interval
        self._total, self._unit, self._desc, self._done = total, unit, desc, 0
        self._start = time.monotonic()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._print(f"{desc}: {total} {unit}s to do")
        self._thread = threading.Thread(target=self._loop, args=(interval,), daemon=True)
        self._thread.start()

    def _print(self, message: str) -> None:
        with self._lock:
            print(message, file=sys.stderr, flush=True)

    def _status(self) -> str:
        elapsed = time.monotonic() - self._start
        text = f"{self._desc}: {self._done}/{self._total} {self._unit}s, {_duration(elapsed)}"
        if 0 < self._done < self._total:
            text += f", about {_duration(elapsed * (self._total / self._done - 1))} left"
        return text

    def _loop(self, interval: float) -> None:
        while not self._stop.wait(interval):
            self._print(self._status())

    def update(self, n: int = 1) -> None:
        """Advance by ``n``."""
        self._done += n

    def set_postfix(self, **values) -> None:
        """Values of the last step (shown in the bar only)."""

    def write(self, message: str) -> None:
        """A line on stderr."""
        self._print(message)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._print(self._status())


def _in_notebook() -> bool:
    """Whether this process is a notebook's kernel (its cell outputs show a bar as a terminal)."""
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    return getattr(shell, "kernel", None) is not None


@contextlib.contextmanager
def progress_bar(
    enabled: bool | None, *, total: int, unit: str, desc: str
) -> Iterator[_Bar | _Lines | _Silent]:
    """Progress on stderr over ``total`` ``unit``s labelled ``desc``: a bar, lines, or nothing.

    Args:
        enabled: ``True``: a bar when stderr is a terminal, else a line at the start, every
            :data:`LINE_INTERVAL_S` and at the end; ``None``: the bar on a terminal, nothing
            otherwise; ``False``: nothing (the yielded object's methods do nothing).
        total: how many units the work has.
        unit: the unit's name (``"run"``, ``"step"``, ...).
        desc: the bar's label.

    Yields:
        An object with ``update(n=1)``, ``set_postfix(**values)`` and ``write(message)``; it is
        closed (the bar removed from the terminal, the lines' thread stopped) when the block
        ends, by error too.
    """
    terminal = sys.stderr.isatty() or _in_notebook()
    if enabled is False or (enabled is None and not terminal):
        yield _Silent()
        return
    bar = _Bar(total, unit, desc) if terminal else _Lines(total, unit, desc)
    try:
        yield bar
    finally:
        bar.close()
