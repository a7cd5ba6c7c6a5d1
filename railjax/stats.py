"""Statistics over Monte Carlo members: the percentile band reported for every sweep cell.

One rule for members that have no value, used by every summary (``railjax simulate --json``,
:func:`railjax.results.summarise`, the paper study): a member is left out when it is masked out
by ``where`` (the caller passes ``~diverged``) or when its value is not finite (NaN, +-inf)
(:func:`finite_members`); a statistic over no members is ``None``. Percentiles are numpy's
default (linear interpolation).
"""

from __future__ import annotations

import numpy as np

BAND_PERCENTILES = (5.0, 50.0, 95.0)
"""The percentiles of a band: ``p5``, ``median``, ``p95``."""


def finite_members(x, where=None) -> np.ndarray:
    """The values of ``x (n,)`` a statistic uses: those selected by ``where (n,)``, if finite.

    Example:
        >>> finite_members([1.0, float("nan"), 3.0, 4.0], where=[True, True, True, False])
        array([1., 3.])
    """
    x = np.asarray(x, dtype=float).ravel()
    keep = np.isfinite(x)
    if where is not None:
        keep &= np.asarray(where, dtype=bool).ravel()
    return x[keep]


def percentile_band(x, where=None) -> dict[str, float | None]:
    """Median and 5-95 % band of the members of a 1-D sample.

    Args:
        x: (n,) one value per member.
        where: (n,) bool, the members to use (e.g. ``~diverged``); all when ``None``.

    Returns:
        ``{"median", "p5", "p95"}`` over the finite values of the selected members; each ``None``
        when there is none.

    Example:
        >>> percentile_band([1.0, 2.0, float("nan"), 3.0, 100.0], where=[1, 1, 1, 1, 0])
        {'median': 2.0, 'p5': 1.1, 'p95': 2.9}
        >>> percentile_band([float("nan")])
        {'median': None, 'p5': None, 'p95': None}
    """
    x = finite_members(x, where)
    if x.size == 0:
        return {"median": None, "p5": None, "p95": None}
    p5, med, p95 = np.percentile(x, BAND_PERCENTILES)
    return {"median": float(med), "p5": float(p5), "p95": float(p95)}
