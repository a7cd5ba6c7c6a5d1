"""What every railjax figure shares: a figure with its axes, and a save that closes it."""

from __future__ import annotations

from pathlib import Path

from railjax.common.safeio import write_figure

POINT_LABELS = ("carbody centre", "above front bogie", "above rear bogie")


def new_axes(ax):
    """``(figure, axes)``: those of ``ax`` when given, else a new figure with one axes."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots()
    return ax


def save_and_close(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` atomically at 120 dpi and close it; returns the path."""
    return write_figure(fig, path, dpi=120)
