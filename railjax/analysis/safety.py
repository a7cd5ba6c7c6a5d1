"""EN 14363 running safety and the instability criterion of stored force series.

docs/assessment.md §4: :func:`sliding_mean_distance` (trailing means **in distance**, so the
same force-vs-distance gives the same result at any speed), :func:`sum_y_2m_max` against
:func:`prudhomme_limit`, :func:`y_over_q_2m_max` against :data:`YQ_LIMIT`,
:func:`instability_rms` against half the Prud'homme limit. Forces ``sum_y``, ``y``, ``q`` [N],
distances [m]; series layout as :class:`railjax.solve.integrate.Series` (``sum_y (..., n, 4)``,
``y, q (..., n, 4, 2)``), so the functions default to ``axis=-2`` or ``-3``.

References:
    EN 14363:2016, Railway applications - Testing and simulation for the acceptance of running
    characteristics of railway vehicles (sum of guiding forces, Y/Q, instability criterion);
    UIC 518 (instability band f0 +- 2 Hz).
"""

from __future__ import annotations

import functools
import math
import sys

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis.comfort import apply_weighting
from railjax.model.params import VehicleParams, static_wheel_load

SLIDING_WINDOW_M = 2.0
"""Length of the EN 14363 sliding mean of sum Y and Y/Q [m] (docs/assessment.md §4)."""
YQ_LIMIT = 0.8
"""Derailment quotient limit on (Y/Q)_2m [1] (docs/assessment.md §4)."""
PRUDHOMME_BASE_N = 10.0e3
"""Constant term of the Prud'homme limit (sum Y_2m)_lim = 10 kN + 2 Q0 / 3 [N]
(docs/assessment.md §4)."""
INSTABILITY_WINDOW_M = 100.0
"""Sliding window of the instability rms [m] (docs/assessment.md §4)."""
INSTABILITY_HALF_BAND_HZ = 2.0
"""Half width of the instability band-pass around the hunting frequency [Hz] (UIC 518 f0 +- 2)."""
INSTABILITY_FILTER_ORDER = 4
"""Butterworth prototype order of the instability band-pass (scipy ``N``: an 8th-order band-pass,
4 sections, -3 dB at f0 +- 2 Hz)."""
INSTABILITY_LIMIT_FRACTION = 0.5
"""Instability limit = this fraction of the Prud'homme limit (docs/assessment.md §4)."""


# --- EN 14363 running safety (docs/assessment.md §4) ----------------------------------------------


def sliding_kernel(spacing_m: float, window_m: float) -> np.ndarray:
    """(L,) weights of the trailing distance-window mean, lag 0 (current sample) first.

    The mean over ``[d - window_m, d]`` of the piecewise-linear interpolant of samples spaced
    ``spacing_m``: ``m = window / spacing = N + r`` (``0 <= r < 1``); trapezoid weights
    ``1/2, 1, ..., 1, 1/2`` over the ``N`` whole intervals plus the part ``r`` of the next one,
    all times ``spacing / window`` (they sum to 1). ``L = N + 1`` (``r = 0``) or ``N + 2``.
    """
    s, win = float(spacing_m), float(window_m)
    if not (math.isfinite(s) and s > 0 and math.isfinite(win) and win >= s):
        raise ValueError(f"need 0 < spacing <= window, got spacing {s} m, window {win} m")
    m = win / s
    n_int = int(math.floor(m + 1e-9))
    r = max(m - n_int, 0.0)
    if r < 1e-9:
        r = 0.0
    w = np.ones(n_int + 2)
    w[0] = 0.5
    w[n_int] = 0.5 + r * (2.0 - r) / 2.0
    w[n_int + 1] = r * r / 2.0
    if r == 0.0:
        w = w[:-1]
    return w * s / win


def sliding_mean_distance(x, spacing_m: float, window_m: float = SLIDING_WINDOW_M, axis: int = -1):
    """Trailing sliding mean over a window in distance (docs/assessment.md §4, EN 14363).

    Output ``[i]`` is the mean of the piecewise-linear ``x`` over the ``window_m`` metres ending at
    input sample ``i + L - 1``, ``L = len(sliding_kernel(spacing_m, window_m))`` ("valid" part
    only: every window lies inside the record). For ``x`` sampled in distance the result does not
    depend on the speed; a ramp's mean lags it by ``window_m / 2``, a step's mean ramps over
    ``window_m``. Computed with cumulative sums (exact up to rounding), pure JAX, as one compiled
    program per shape (called eagerly, each of its operations was a program of its own).

    Args:
        x: (..., n, ...) signal on a grid uniform in distance, e.g. a force [N].
        spacing_m: grid spacing [m] (static).
        window_m: window length [m] (static), EN 14363: 2 m.
        axis: the distance (time) axis.

    Returns:
        (..., n - L + 1, ...) [unit of x].
    """
    return _sliding_mean(x, float(spacing_m), float(window_m), int(axis))


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _sliding_mean(x, spacing_m: float, window_m: float, axis: int):
    """:func:`sliding_mean_distance` with the spacing, window and axis static."""
    w = sliding_kernel(spacing_m, window_m)
    x = jnp.moveaxis(jnp.asarray(x, dtype=jnp.float64), axis, -1)
    n, nl = x.shape[-1], len(w)
    if n < nl:
        raise ValueError(f"record of {n} samples is shorter than the {window_m} m window ({nl})")
    # A box sum of all L samples at the interior weight s/W (cumulative sums), plus corrections
    # at the (at most three) lags whose weight differs: the trapezoid ends and the partial interval.
    u = float(spacing_m) / float(window_m)
    c = jnp.concatenate([jnp.zeros(x.shape[:-1] + (1,)), jnp.cumsum(x, axis=-1)], axis=-1)
    out = u * (c[..., nl:] - c[..., : n - nl + 1])
    for j in np.flatnonzero(w != u):
        out = out + (w[j] - u) * x[..., nl - 1 - j : n - j]
    return jnp.moveaxis(out, -1, axis)


def prudhomme_limit(params: VehicleParams) -> jax.Array:
    """Prud'homme limit ``(sum Y_2m)_lim = 10 kN + 2 Q0 / 3`` [N] (docs/assessment.md §4, EN 14363).

    ``Q0`` the static wheel load (:func:`railjax.model.params.static_wheel_load`), so ``2 Q0`` is
    the static axle load: EN 14363's ``10 + 2Q0/3`` with ``2Q0`` in kN. 48.4 kN for the reference
    car.
    """
    return PRUDHOMME_BASE_N + 2.0 * static_wheel_load(params) / 3.0


def instability_limit(params: VehicleParams) -> jax.Array:
    """Instability limit: half the Prud'homme limit [N] (docs/assessment.md §4).

    24.2 kN for the reference car.
    """
    return INSTABILITY_LIMIT_FRACTION * prudhomme_limit(params)


def sum_y_2m_max(sum_y, spacing_m: float, *, window_m: float = SLIDING_WINDOW_M, axis: int = -2):
    """Max over the record of ``|2 m sliding mean of sum Y|`` per wheelset [N].

    See docs/assessment.md §4.

    Args:
        sum_y: (..., n, 4) guiding force ``Y_1 + Y_2 - Y_flange`` per wheelset [N]
            (:attr:`railjax.solve.integrate.Series.sum_y`), time along ``axis``.
        spacing_m: save spacing [m] (static).
        window_m: sliding window [m] (static).
        axis: the time axis (default ``-2``, the Series layout).

    Returns:
        (..., 4) [N]; compare with :func:`prudhomme_limit`.
    """
    m = sliding_mean_distance(sum_y, spacing_m, window_m, axis)
    return jnp.max(jnp.abs(m), axis=axis)


def y_over_q_2m_max(y, q, spacing_m: float, *, window_m: float = SLIDING_WINDOW_M, axis: int = -3):
    """Max over the record of ``|2 m sliding mean of Y/Q|`` per wheel [1] (docs/assessment.md §4).

    The signed quotient is averaged (EN 14363 evaluates both tails of ``(Y/Q)_2m``), then the
    largest magnitude is taken; compare with :data:`YQ_LIMIT`. ``Q > 0`` is assumed: a run in which
    a wheel lifts is marked diverged by the integrator.

    Args:
        y: (..., n, 4, 2) lateral wheel force per wheel [N]
            (:attr:`railjax.solve.integrate.Series.y`).
        q: (..., n, 4, 2) vertical wheel load per wheel [N].
        spacing_m: save spacing [m] (static).
        window_m: sliding window [m] (static).
        axis: the time axis (default ``-3``, the Series layout).

    Returns:
        (..., 4, 2) [1].
    """
    m = sliding_mean_distance(jnp.asarray(y) / jnp.asarray(q), spacing_m, window_m, axis)
    return jnp.max(jnp.abs(m), axis=axis)


def instability_filter(
    fs: float,
    f_hunting_hz: float,
    *,
    half_band_hz: float = INSTABILITY_HALF_BAND_HZ,
    order: int = INSTABILITY_FILTER_ORDER,
) -> np.ndarray:
    """Butterworth band-pass ``f_h +- half_band_hz`` as SOS (host, scipy ``butter``).

    -3 dB at the band edges (pre-warped by scipy), unit gain at the band's geometric centre; at
    ``f_h`` itself the prototype frequency is ``half_band / (2 f_h)`` (``1 / f_h`` for +- 2 Hz),
    so the gain is ``1 - (half_band / (2 f_h))^8 / 2`` for order 4: 1 - 3e-4 at 2.5 Hz, 1 - 8e-6
    at 4 Hz.

    Raises:
        ValueError: the band does not fit in ``(0, fs/2)``: a hunting frequency at or below
            ``half_band_hz`` (e.g. carbody hunting near 1 Hz) needs a narrower band.
    """
    lo, hi = float(f_hunting_hz) - half_band_hz, float(f_hunting_hz) + half_band_hz
    if not (0.0 < lo and hi < fs / 2):
        raise ValueError(
            f"instability band {lo:g}-{hi:g} Hz must lie inside (0, fs/2 = {fs / 2:g}) Hz"
        )
    from scipy import signal  # here, not at import: scipy.signal takes ~1 s to import

    return signal.butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")


def instability_rms(
    sum_y,
    fs: float,
    f_hunting_hz: float,
    spacing_m: float,
    *,
    window_m: float = INSTABILITY_WINDOW_M,
    half_band_hz: float = INSTABILITY_HALF_BAND_HZ,
    start: int = 0,
    axis: int = -2,
) -> jax.Array:
    """Instability criterion: max sliding rms of the band-passed ``sum Y`` per wheelset [N].

    ``sum Y`` is band-passed around the hunting frequency, ``f_h +- 2`` Hz by default (UIC 518's
    ``f0 +- 2`` Hz; :func:`instability_filter`, an IIR run by :func:`apply_weighting` from rest),
    its square averaged over sliding ``window_m`` (100 m) windows in distance
    (:func:`sliding_mean_distance`), and the largest root taken (docs/assessment.md §4). Limit:
    half the Prud'homme limit (:data:`INSTABILITY_LIMIT_FRACTION`). A harmonic
    ``A sin(2 pi f_h t)`` gives ``A / sqrt 2``.

    Args:
        sum_y: (..., n, 4) guiding force per wheelset [N], time along ``axis``.
        fs: sampling rate [Hz] (static).
        f_hunting_hz: hunting frequency [Hz] (static), e.g. from :func:`hunting_frequency`.
        spacing_m: save spacing [m] (static).
        window_m: rms window [m] (static).
        half_band_hz: half width of the band [Hz] (static).
        start: first sample (static) whose window counts: the filter runs from sample 0, so its
            start transient can settle over a lead-in; windows begin at or after ``start``.
        axis: the time axis (default ``-2``, the Series layout).

    Returns:
        (..., 4) [N].
    """
    sos = instability_filter(fs, f_hunting_hz, half_band_hz=half_band_hz)
    yb = apply_weighting(sos, sum_y, axis=axis)
    yb = jax.lax.slice_in_dim(yb, start, yb.shape[axis], axis=axis % yb.ndim)
    ms = sliding_mean_distance(yb * yb, spacing_m, window_m, axis)
    return jnp.sqrt(jnp.max(ms, axis=axis))


def window_samples(spacing_m: float, window_m: float) -> int:
    """Samples of a sliding distance window (:func:`railjax.analysis.sliding_kernel`).

    A grid coarser than the window (``spacing_m > window_m``) holds no window: a count larger
    than any record is returned, so the quantity is not computed.
    """
    if float(spacing_m) > float(window_m):
        return sys.maxsize
    return len(sliding_kernel(spacing_m, window_m))
