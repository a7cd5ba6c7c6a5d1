"""Acceleration spectra: one-sided Welch PSD, peak identification, averages over realisations.

Post-processing on numpy arrays, outside ``jit``. Convention: the PSD ``G(f)`` is **one-sided**
and a **density**, in (m/s^2)^2/Hz for an acceleration in m/s^2, defined on ``0 <= f <= fs/2``
so that its integral over that range is the signal's variance (mean removed):
``integral G(f) df = var(a)`` (Parseval). A two-sided density ``S(f)`` on ``-fs/2..fs/2`` is
``G / 2`` at ``f != 0``. Welch's method (Hann window, 50 % overlap, each segment's mean removed)
averages the periodograms of overlapping segments.

Batching: signals carry any leading batch axes; the time axis is chosen by ``axis`` (default
last). Series from :class:`railjax.solve.integrate.Series` are ``(..., n_time, 3)``: pass
``axis=-2``.

Peaks are local maxima of the PSD inside a frequency band (default 0.3-20 Hz, the range of the
carbody and bogie modes) that stand out from their surroundings by a *prominence* measured in
decibels (``10 log10`` of the PSD ratio to the higher of the two flanking minima), so the rule is
the same for a spectrum at 1e-4 or at 1e-1 (m/s^2)^2/Hz; peaks far (default 30 dB) below the
band's maximum are dropped. The ``k`` highest are returned.

Example:
    >>> import numpy as np
    >>> fs = 100.0
    >>> t = np.arange(0, 60, 1 / fs)
    >>> a = 0.1 * np.sin(2 * np.pi * 1.2 * t)
    >>> f, g = welch_psd(a, fs)
    >>> round(float(find_peaks(f, g, k=1).frequency[0]), 2)
    1.25
"""

from __future__ import annotations

import dataclasses

import numpy as np

DEFAULT_SEGMENT_S = 8.0
"""Default Welch segment length [s]: 0.125 Hz resolution, a few segments on a 1 km run."""
DEFAULT_BAND_HZ = (0.3, 20.0)
"""Default frequency band [Hz] searched for peaks."""


@dataclasses.dataclass(frozen=True)
class Peaks:
    """Spectral peaks, highest first, padded with NaN where fewer than ``k`` were found.

    Attributes:
        frequency: (..., k) peak frequency [Hz].
        level: (..., k) PSD at the peak [(m/s^2)^2/Hz for accelerations].
        prominence_db: (..., k) how far the peak stands above its flanking minima [dB].
    """

    frequency: np.ndarray
    level: np.ndarray
    prominence_db: np.ndarray


def segment_length(n: int, fs: float, segment_s: float = DEFAULT_SEGMENT_S) -> int:
    """Samples per Welch segment: ``segment_s * fs`` rounded, at most the record length ``n``."""
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling rate must be positive, got {fs!r} Hz")
    if not (np.isfinite(segment_s) and segment_s > 0):
        raise ValueError(f"segment length must be positive, got {segment_s!r} s")
    return int(max(2, min(n, round(segment_s * fs))))


def welch_psd(
    x,
    fs: float,
    *,
    axis: int = -1,
    segment_s: float = DEFAULT_SEGMENT_S,
    window: str = "hann",
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch power spectral density (density scaling).

    Args:
        x: (..., n, ...) signal, e.g. acceleration [m/s^2]; ``n`` samples along ``axis``.
        fs: sampling rate [Hz].
        axis: the time axis of ``x``.
        segment_s: segment length [s] (shortened to the record if longer); 50 % overlap.
        window: window name for :func:`scipy.signal.get_window`.

    Returns:
        ``(f, psd)``: ``f`` (n_f,) frequencies [Hz] from 0 to ``fs/2``; ``psd`` shaped like ``x``
        with ``axis`` replaced by ``n_f``, moved to the **last** position: (..., n_f), one-sided,
        [unit of x]^2/Hz, integrating over ``f`` to the variance of ``x``.
    """
    x = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    n = x.shape[-1]
    if n < 2:
        raise ValueError(f"need at least 2 samples for a spectrum, got {n}")
    nperseg = segment_length(n, fs, segment_s)
    from scipy import signal  # here, not at import: scipy.signal takes ~1 s to import

    f, psd = signal.welch(
        x,
        fs=fs,
        window=window,
        nperseg=nperseg,
        noverlap=nperseg // 2,
        detrend="constant",
        return_onesided=True,
        scaling="density",
        axis=-1,
    )
    return f, psd


def find_peaks(
    f,
    psd,
    *,
    band_hz: tuple[float, float] = DEFAULT_BAND_HZ,
    prominence_db: float = 3.0,
    floor_db: float = 30.0,
    k: int = 5,
) -> Peaks:
    """The ``k`` highest prominent peaks of a PSD inside a band.

    Args:
        f: (n_f,) frequencies [Hz], increasing.
        psd: (..., n_f) PSD on ``f``; NaN entries (e.g. above a Nyquist limit) are ignored.
        band_hz: ``(f_min, f_max)`` band searched [Hz], inclusive.
        prominence_db: least prominence [dB] of a peak above the higher of its flanking minima
            within the band (3 dB: twice the surrounding level).
        floor_db: peaks more than this many dB below the highest PSD value in the band are
            dropped (ripples of the high-frequency tail carry no vibration energy worth naming).
        k: number of peaks returned.

    Returns:
        :class:`Peaks` with arrays (..., k), highest level first.
    """
    from scipy.signal import find_peaks as scipy_find_peaks  # here: ~1 s to import

    f = np.asarray(f, dtype=float)
    psd = np.asarray(psd, dtype=float)
    if psd.shape[-1] != f.size:
        raise ValueError(f"psd has {psd.shape[-1]} frequencies, f has {f.size}")
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    lead = psd.shape[:-1]
    freq = np.full(lead + (k,), np.nan)
    level = np.full(lead + (k,), np.nan)
    prom = np.full(lead + (k,), np.nan)
    in_band = (f >= band_hz[0]) & (f <= band_hz[1])
    fb = f[in_band]
    for idx in np.ndindex(*lead):
        g = psd[idx][in_band]
        ok = np.isfinite(g) & (g > 0)
        if ok.sum() < 3:
            continue
        # Work in dB so that the prominence rule does not depend on the absolute level.
        db = 10.0 * np.log10(np.where(ok, g, np.nan))
        fin = np.flatnonzero(ok)
        i_pk, props = scipy_find_peaks(db[fin], prominence=prominence_db)
        keep = db[fin][i_pk] >= np.nanmax(db) - floor_db
        i_pk, proms = i_pk[keep], props["prominences"][keep]
        if i_pk.size == 0:
            continue
        order = np.argsort(g[fin][i_pk])[::-1][:k]
        sel = fin[i_pk[order]]
        m = sel.size
        freq[idx][:m] = fb[sel]
        level[idx][:m] = g[sel]
        prom[idx][:m] = proms[order]
    return Peaks(frequency=freq, level=level, prominence_db=prom)


def average_psd(psd, *, axis: int = 0, where=None) -> np.ndarray:
    """Ensemble average of PSDs over realisations (e.g. track seeds).

    Args:
        psd: (..., n_f) PSDs with the realisation axis ``axis`` among the leading axes.
        axis: the axis averaged over.
        where: optional boolean mask broadcastable to ``psd`` without its frequency axis, i.e.
            shaped like ``psd.shape[:-1]``: ``True`` for members to include (e.g. not diverged).
            Where no member is included the result is NaN.

    Returns:
        The mean PSD with ``axis`` removed, same unit as ``psd``.
    """
    psd = np.asarray(psd, dtype=float)
    if where is None:
        return np.mean(psd, axis=axis)
    w = np.broadcast_to(np.asarray(where, dtype=bool), psd.shape[:-1])[..., None]
    n = np.sum(w, axis=axis)
    total = np.sum(np.where(w, psd, 0.0), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def common_grid(freqs: list[np.ndarray]) -> np.ndarray:
    """A frequency grid [Hz] covering several grids: the finest spacing up to the highest limit."""
    if not freqs:
        raise ValueError("no frequency grids given")
    df = min(float(f[1] - f[0]) for f in freqs)
    f_top = max(float(f[-1]) for f in freqs)
    return np.arange(int(np.floor(f_top / df + 1e-9)) + 1) * df


def interpolate_psd(f, psd, f_new) -> np.ndarray:
    """Resample PSDs ``(..., n_f)`` from ``f`` onto ``f_new`` linearly; NaN beyond ``f[-1]``.

    Linear interpolation of a density keeps its integral over a band to within the resolution.
    """
    f = np.asarray(f, dtype=float)
    psd = np.asarray(psd, dtype=float)
    f_new = np.asarray(f_new, dtype=float)
    # A new point equal to f[-1] up to rounding is inside the grid, not beyond it.
    tol = 1e-9 * max(abs(float(f[-1])), 1.0)
    f_new = np.where(np.abs(f_new - f[-1]) <= tol, f[-1], f_new)
    flat = psd.reshape(-1, f.size)
    out = np.stack([np.interp(f_new, f, row, left=np.nan, right=np.nan) for row in flat])
    return out.reshape(psd.shape[:-1] + (f_new.size,))


def band_variance(f, psd, band_hz: tuple[float, float] | None = None) -> np.ndarray:
    """Integral of a one-sided PSD over a band (trapezoid) [unit^2]; the whole grid if ``None``.

    NaN entries count as zero (they mark frequencies above a record's Nyquist limit).
    """
    f = np.asarray(f, dtype=float)
    g = np.nan_to_num(np.asarray(psd, dtype=float), nan=0.0)
    if band_hz is not None:
        sel = (f >= band_hz[0]) & (f <= band_hz[1])
        f, g = f[sel], g[..., sel]
    return np.trapezoid(g, f, axis=-1)
