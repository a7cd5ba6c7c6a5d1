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
import sys
from collections.abc import Iterator

__all__ = [
    "progress_bar",
]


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
        from tqdm.auto import tqdm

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


@contextlib.contextmanager
def progress_bar(enabled: bool, *, total: int, unit: str, desc: str) -> Iterator[_Bar | _Silent]:
    """A progress bar on stderr over ``total`` ``unit``s labelled ``desc``, or a silent one.

    Args:
        enabled: show the bar (``False``: the yielded object's methods do nothing).
        total: how many units the work has.
        unit: the unit's name (``"run"``, ``"step"``, ...).
        desc: the bar's label.

    Yields:
        An object with ``update(n=1)``, ``set_postfix(**values)`` and ``write(message)``; the
        bar is closed (and removed from the terminal) when the block ends, by error too.
    """
    if not enabled:
        yield _Silent()
        return
    bar = _Bar(total, unit, desc)
    try:
        yield bar
    finally:
        bar.close()
