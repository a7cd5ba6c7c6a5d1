"""Statistics over Monte Carlo members: the percentile band reported for every sweep cell.

One rule for members that have no value, used by every summary (``railjax simulate --json``,
:func:`railjax.io.summary.summarise`, the paper study): a member is left out when it is masked out
by ``where`` (the caller passes ``~diverged``) or when its value is not finite (NaN, +-inf)
(:func:`finite_members`); a statistic over no members is ``None``. Percentiles are numpy's
default (linear interpolation).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy import special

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


@functools.lru_cache(maxsize=256)
def harrell_davis_weights(n: int, q: float) -> np.ndarray:
    """(n,) Harrell-Davis weights of the ``q``-quantile (``0 < q < 1``) of ``n`` sorted values.

    ``w_i = I_{i/n}(a, b) - I_{(i-1)/n}(a, b)``, ``a = q (n + 1)``, ``b = (1 - q)(n + 1)``
    (regularised incomplete beta function): the expected weight of each order statistic.

    References:
        Harrell, F. E., Davis, C. E. (1982) A new distribution-free quantile estimator.
        Biometrika 69(3), 635-640.
    """
    cdf = special.betainc(q * (n + 1), (1.0 - q) * (n + 1), np.arange(n + 1) / n)
    return np.diff(cdf)


def percentile(v, q_percent: float, *, smooth: bool = False) -> jax.Array:
    """Percentile of the values on the last axis (batched over leading axes).

    ``smooth=False``: sorting and linear interpolation between the two closest ranks
    (``jnp.quantile(method="linear")``, numpy's default; the standard's value). Piecewise linear in
    ``v``: differentiable almost everywhere, the gradient reaches only the two bracketing values and
    jumps to others when the ranking changes. ``smooth=True``: the Harrell-Davis estimator, a fixed
    Beta-weighted sum of *all* sorted values (:func:`harrell_davis_weights`). It estimates the
    same quantile (the two differ by O(1/n): 2 % for 20 evenly spread values, the HD value the
    higher) and spreads the gradient over the neighbouring ranks
    with weights that vary slowly with rank, so a change of ranking moves the gradient by a small
    step instead of switching it between values (what a gradient-based tuner needs); it is
    continuous and differentiable wherever no two values tie.

    Args:
        v: (..., n) values.
        q_percent: percentile [%], ``0 < q < 100`` (static).
        smooth: use the Harrell-Davis estimator.

    Returns:
        (...) the percentile [unit of v].
    """
    v = jnp.asarray(v, dtype=jnp.float64)
    q = float(q_percent) / 100.0
    if not 0.0 < q < 1.0:
        raise ValueError(f"percentile must be in (0, 100), got {q_percent!r}")
    if not smooth:
        return jnp.quantile(v, q, axis=-1, method="linear")
    return jnp.sort(v, axis=-1) @ jnp.asarray(harrell_davis_weights(v.shape[-1], q))
