"""EN 12299 ride comfort and Sperling's ride index of a stored acceleration series.

Post-processing of the saved series of :func:`railjax.solve.integrate.integrate`
(docs/assessment.md §2-§4). Filter *design* happens once on the host (numpy/scipy, static: it
depends on the sampling rate only); everything that runs on a series is pure JAX (``jit``, ``vmap``,
``grad``), except the Welch-based Sperling index and the host convenience :func:`assess_series`.

Frequency weightings (EN 12299, docs/assessment.md §2). :func:`wd_sections` / :func:`wb_sections`
give the analog sections, :func:`analog_response` their product. :func:`weighting_filter`
discretises at ``fs``. The classical bilinear transform is available as ``method="bilinear"``
(each section pre-warped at its own characteristic frequency, so its corner maps exactly; the
band-limiting low-pass dropped when ``f2 >= 0.9 fs/2``, where it cannot be placed). The bilinear
transform maps ``s = inf`` to Nyquist, so the a-v transition (one zero, two poles: a ``1/f`` roll-
off) loses magnitude as ``f`` nears Nyquist: at ``fs = 100`` Hz it is 2 % low at 8 Hz and 59 % low
at 40 Hz (13.5 % at 40 Hz for ``fs = 200``). The save rates here are 100-220 Hz, so the default
``method="matched"`` keeps the bilinear transform (pre-warped) for the sections that are flat at
high frequency (the high-pass, the upward step) and replaces the a-v transition times the
band-limiting low-pass by a **pole-matched** design: the analog poles mapped exactly
(``z = exp(p / fs)``) and a fourth-order minimum-phase numerator fitted to the analog magnitude
(least squares of the relative error of ``|H|^2`` on a log-frequency grid up to ``0.45 fs``).
The 100 Hz low-pass is thereby kept as a magnitude (its 1.3 % droop at 40 Hz) at every rate.
Magnitude error < 1 % (at most 0.7 %) from 0.1 Hz to ``0.4 fs`` for ``fs >= 100`` Hz (tested);
the phase is not matched (rms quantities depend on the magnitude only).

Ride comfort (docs/assessment.md §2): :func:`continuous_comfort` ``C_Cy(t)``, the trailing 5 s
rms of the Wd-weighted lateral acceleration [m/s^2]; :func:`nmv_lateral` the simplified mean
comfort ``N_MV = 6 a_YP95`` (lateral term only: this model has no vertical or longitudinal
motion, so ``a_XP95 = a_ZP95 = 0``). Sperling (docs/assessment.md §3): :func:`sperling_wz` from a
one-sided PSD.

References:
    EN 12299:2009, Railway applications - Ride comfort for passengers - Measurement and
    evaluation (weightings Wd, Wb; simplified mean comfort N_MV; continuous comfort C_C).
    ISO 2631-4:2001 / ISO 8041:2005 (the same weightings; ISO 8041 Table: Wb gain 1.024).
    Sperling, E., Betzhold, C. (1956) Beitrag zur Beurteilung des Fahrkomforts in
    Schienenfahrzeugen. Glasers Annalen 80 (ride index Wz, weighting B(f)).

Example:
    >>> import numpy as np, railjax
    >>> _ = railjax.configure()
    >>> fs = 200.0
    >>> t = np.arange(0.0, 30.0, 1 / fs)
    >>> a = 0.2 * np.sin(2 * np.pi * 1.0 * t)  # 1 Hz, 0.2 m/s^2 amplitude
    >>> aw = apply_weighting(weighting_filter("wd", fs), a)
    >>> round(float(nmv_lateral(aw[int(10 * fs):], fs)), 2)  # 6 * |Wd(1 Hz)| * 0.2 / sqrt(2)
    0.86
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis.spectra import welch_psd
from railjax.analysis.stats import percentile

# --- constants (docs/assessment.md §2-§4) -------------------------------------------------------

WD_PARAMETERS = {"f1": 0.4, "q1": 1 / math.sqrt(2), "f2": 100.0, "f3": 2.0, "f4": 2.0, "q4": 0.63}
"""EN 12299 Wd (lateral, longitudinal) [Hz, 1] (docs/assessment.md §2): band limits f1, f2 (both
Q1), a-v transition f3, f4, Q4."""
WB_PARAMETERS = {
    "f1": 0.4,
    "q1": 1 / math.sqrt(2),
    "f2": 100.0,
    "f3": 16.0,
    "f4": 16.0,
    "q4": 0.63,
    "f5": 2.5,
    "q5": 0.8,
    "f6": 4.0,
    "q6": 0.8,
    "k": 0.4,
}
"""EN 12299 Wb (vertical) [Hz, 1] (docs/assessment.md §2): Wd's band limits, f3 = f4 = 16 Hz, an
upward step."""

COMFORT_WINDOW_S = 5.0
"""Window of the continuous comfort and block length of the N_MV rms values [s]
(docs/assessment.md §2)."""
NMV_FACTOR = 6.0
"""N_MV = 6 sqrt(a_XP95^2 + a_YP95^2 + a_ZP95^2) (docs/assessment.md §2)."""
NMV_PERCENTILE = 95.0
"""Percentile of the 5 s rms values in N_MV [%] (docs/assessment.md §2)."""
NMV_SCALE = (
    (1.5, "very comfortable"),
    (2.5, "comfortable"),
    (3.5, "medium"),
    (4.5, "uncomfortable"),
    (math.inf, "very uncomfortable"),
)
"""EN 12299 mean-comfort scale (docs/assessment.md §2): ``(upper bound [1], class)``, N_MV below
the bound."""
SPERLING_EXPONENT = 0.15
"""Wz = [integral (100 B)^2 G df]^0.15 (docs/assessment.md §3); 0.15 ~ 1/6.67."""
SPERLING_LATERAL_FACTOR = 1.25
"""B_lateral(f) = 1.25 B_vertical(f) (docs/assessment.md §3)."""

_TWO_PI = 2.0 * math.pi


# --- EN 12299 analog weightings (docs/assessment.md §2) -------------------------------------------


class AnalogSection(NamedTuple):
    """One analog section ``H(s) = (b[0] s^2 + b[1] s + b[2]) / (a[0] s^2 + a[1] s + a[2])``.

    Attributes:
        name: ``"high_pass"``, ``"low_pass"``, ``"av_transition"`` or ``"upward_step"``.
        b: (3,) numerator coefficients in ``s`` [s^k], highest power first.
        a: (3,) denominator coefficients, highest power first.
        f_hz: characteristic frequency [Hz], where the bilinear transform is pre-warped.
    """

    name: str
    b: tuple[float, float, float]
    a: tuple[float, float, float]
    f_hz: float


def _high_pass(f1, q1) -> AnalogSection:
    w = _TWO_PI * f1
    return AnalogSection("high_pass", (1.0, 0.0, 0.0), (1.0, w / q1, w * w), f1)


def _low_pass(f2, q1) -> AnalogSection:
    w = _TWO_PI * f2
    return AnalogSection("low_pass", (0.0, 0.0, w * w), (1.0, w / q1, w * w), f2)


def _av_transition(f3, f4, q4) -> AnalogSection:
    w3, w4 = _TWO_PI * f3, _TWO_PI * f4
    return AnalogSection(
        "av_transition", (0.0, 1.0 / w3, 1.0), (1.0 / w4**2, 1.0 / (q4 * w4), 1.0), f4
    )


def _upward_step(f5, q5, f6, q6, k) -> AnalogSection:
    # Gain K at low frequency, K (f6/f5)^2 = 1.024 at high frequency: ISO 2631-4's Wb with K = 0.4,
    # the same curve as ISO 8041's tabled Wb (gain 1.024 on a step normalised to 1 at high f).
    w5, w6 = _TWO_PI * f5, _TWO_PI * f6
    g = k * (w6 / w5) ** 2
    return AnalogSection(
        "upward_step", (g, g * w5 / q5, g * w5 * w5), (1.0, w6 / q6, w6 * w6), math.sqrt(f5 * f6)
    )


def wd_sections() -> tuple[AnalogSection, ...]:
    """EN 12299 Wd (lateral/longitudinal) as analog sections (docs/assessment.md §2).

    High-pass ``s^2 / (s^2 + w1 s / Q1 + w1^2)``, low-pass ``w2^2 / (s^2 + w2 s / Q1 + w2^2)``,
    a-v transition ``(1 + s / w3) / (1 + s / (Q4 w4) + s^2 / w4^2)`` with ``w = 2 pi f`` and the
    values of :data:`WD_PARAMETERS` (f1 = 0.4 Hz, f2 = 100 Hz, Q1 = 1/sqrt 2, f3 = f4 = 2 Hz,
    Q4 = 0.63). ``|Wd| = 1`` in the pass band below 2 Hz, then ``~ 2 Hz / f``.
    """
    p = WD_PARAMETERS
    return (
        _high_pass(p["f1"], p["q1"]),
        _low_pass(p["f2"], p["q1"]),
        _av_transition(p["f3"], p["f4"], p["q4"]),
    )


def wb_sections() -> tuple[AnalogSection, ...]:
    """EN 12299 Wb (vertical) as analog sections (docs/assessment.md §2).

    Wd's band limits, the a-v transition at f3 = f4 = 16 Hz (Q4 = 0.63) and the upward step
    ``K (w6/w5)^2 (s^2 + w5 s / Q5 + w5^2) / (s^2 + w6 s / Q6 + w6^2)``, f5 = 2.5 Hz, Q5 = 0.8,
    f6 = 4 Hz, Q6 = 0.8, K = 0.4: ``|Wb| -> 0.4`` at low and ``-> 1.024`` at high frequency (the
    ISO 8041 Wb gain), EN 12299's values with ISO 2631-4's step. The step's characteristic
    (pre-warping) frequency is ``sqrt(f5 f6)``. Not used by the lateral assessment; provided for a
    vertical model.
    """
    p = WB_PARAMETERS
    return (
        _high_pass(p["f1"], p["q1"]),
        _low_pass(p["f2"], p["q1"]),
        _av_transition(p["f3"], p["f4"], p["q4"]),
        _upward_step(p["f5"], p["q5"], p["f6"], p["q6"], p["k"]),
    )


def weighting_sections(kind: str) -> tuple[AnalogSection, ...]:
    """The analog sections of weighting ``kind`` (``"wd"`` or ``"wb"``)."""
    table = {"wd": wd_sections, "wb": wb_sections}
    if kind not in table:
        raise ValueError(f"unknown weighting {kind!r}; expected one of {sorted(table)}")
    return table[kind]()


def analog_response(sections: Sequence[AnalogSection], f_hz) -> np.ndarray:
    """Complex frequency response of the product of analog sections (numpy).

    Args:
        sections: analog sections, e.g. :func:`wd_sections`.
        f_hz: (...) frequencies [Hz].

    Returns:
        (...) complex ``H(j 2 pi f)`` [1]; ``abs`` of it is the weighting's magnitude.
    """
    s = 1j * _TWO_PI * np.asarray(f_hz, dtype=float)
    h = np.ones_like(s)
    for sec in sections:
        h = h * np.polyval(sec.b, s) / np.polyval(sec.a, s)
    return h


# --- discretisation (host, static) ---------------------------------------------------------------


def bilinear_section(sec: AnalogSection, fs: float) -> np.ndarray:
    """(6,) SOS row of one analog section by the bilinear transform pre-warped at ``sec.f_hz``.

    ``s = c (1 - 1/z) / (1 + 1/z)`` with ``c = 2 pi f / tan(pi f / fs)``, so the section's
    characteristic frequency ``f`` maps to itself exactly (plain bilinear has ``c = 2 fs``).
    Requires ``f < fs / 2``.
    """
    f = sec.f_hz
    if not 0.0 < f < fs / 2:
        raise ValueError(f"cannot pre-warp at {f} Hz with fs = {fs} Hz (need 0 < f < fs/2)")
    c = _TWO_PI * f / math.tan(math.pi * f / fs)
    # Multiply through by (1 + 1/z)^2: s^2 -> c^2 (1 - 1/z)^2, s -> c (1 - 1/z^2), 1 -> (1 + 1/z)^2.
    basis = np.array([[1.0, -2.0, 1.0], [1.0, 0.0, -1.0], [1.0, 2.0, 1.0]]) * np.array(
        [[c * c], [c], [1.0]]
    )
    b = np.asarray(sec.b) @ basis
    a = np.asarray(sec.a) @ basis
    return np.concatenate([b, a]) / a[0]


def pole_matched_sections(
    sections: Sequence[AnalogSection], fs: float, *, n_zeros: int = 4, f_max_frac: float = 0.45
) -> np.ndarray:
    """SOS of a product of analog sections: exact poles, a fitted minimum-phase numerator.

    The analog poles ``p`` map to ``z = exp(p / fs)`` (impulse invariance of the poles), so the
    resonances sit where they should. The numerator ``B(z)`` of order ``n_zeros`` then fits the
    analog magnitude: ``|B(e^jw)|^2 = sum_k c_k cos(k w)`` is linear in ``c``, fitted in least
    squares to ``|H_analog|^2 |A(e^jw)|^2`` with relative weights on 4000 log-spaced frequencies
    from 0.01 Hz to ``f_max_frac * fs``, then spectrally factorised (the roots inside the unit
    circle: minimum phase, so the inverse is stable too).

    Returns:
        (n, 6) SOS (the poles in the first section, numerator-only sections after it).

    Raises:
        ValueError: the fitted ``|B|^2`` is not positive on the circle (no factorisation).
    """
    f = np.geomspace(0.01, f_max_frac * fs, 4000)
    w = _TWO_PI * f / fs
    poles = np.concatenate([np.roots(s.a) for s in sections])
    a_d = np.real(np.poly(np.exp(poles / fs)))
    ejw = np.exp(1j * w)
    target = np.abs(analog_response(sections, f)) ** 2 * np.abs(np.polyval(a_d, ejw)) ** 2
    basis = np.cos(np.outer(w, np.arange(n_zeros + 1)))
    # Rows divided by the target: least squares of the relative error of |B|^2.
    c, *_ = np.linalg.lstsq(basis / target[:, None], np.ones_like(target), rcond=None)
    # z^n |B|^2 as a polynomial in z: coefficients c_n/2 ... c_1/2, c_0, c_1/2 ... c_n/2.
    roots = np.roots(np.concatenate([c[:0:-1] / 2, c[:1], c[1:] / 2]))
    if np.any(np.abs(np.abs(roots) - 1.0) < 1e-7):
        raise ValueError(f"numerator fit at fs = {fs} Hz is not positive on the unit circle")
    zeros = roots[np.abs(roots) < 1.0]
    # The gain that best matches the magnitudes in the log sense (zpk2sos form k prod(z - z_i)).
    b_monic = np.abs(np.polyval(np.real(np.poly(zeros)), ejw))
    gain = np.exp(np.mean(0.5 * np.log(target) - np.log(b_monic)))
    from scipy import signal  # here, not at import: scipy.signal takes ~1 s to import

    return signal.zpk2sos(zeros, np.exp(poles / fs), gain)


def _weighting_sos(kind: str, fs: float, method: str) -> np.ndarray:
    secs = {s.name: s for s in weighting_sections(kind)}
    if method == "bilinear":
        # The band-limiting low-pass cannot be placed at or near Nyquist: dropped there.
        keep = [s for s in secs.values() if s.name != "low_pass" or s.f_hz < 0.45 * fs]
        return np.stack([bilinear_section(s, fs) for s in keep])
    if method == "matched":
        rows = [bilinear_section(secs["high_pass"], fs)[None]]
        rows.append(pole_matched_sections([secs["av_transition"], secs["low_pass"]], fs))
        if "upward_step" in secs:
            rows.append(bilinear_section(secs["upward_step"], fs)[None])
        return np.concatenate(rows)
    raise ValueError(f"unknown discretisation {method!r}; expected 'matched' or 'bilinear'")


@functools.lru_cache(maxsize=64)
def _weighting_sos_cached(kind: str, fs: float, method: str) -> tuple:
    return tuple(map(tuple, _weighting_sos(kind, fs, method)))


def weighting_filter(kind: str, fs: float, method: str = "matched") -> np.ndarray:
    """Digital EN 12299 weighting at sampling rate ``fs`` as second-order sections (host).

    Args:
        kind: ``"wd"`` (lateral, longitudinal) or ``"wb"`` (vertical).
        fs: sampling rate [Hz]; ``>= 100`` Hz for the stated accuracy (0.1 Hz to ``0.4 fs``).
        method: ``"matched"`` (default): high-pass and upward step by the pre-warped bilinear
            transform, a-v transition x band-limiting low-pass by :func:`pole_matched_sections`;
            magnitude within 1 % of :func:`analog_response` from 0.1 Hz to ``0.4 fs``.
            ``"bilinear"``: every section by :func:`bilinear_section` (the classical method; the
            low-pass dropped when ``f2 >= 0.9 fs/2``); accurate to 1 % only up to about
            ``0.06 fs`` for Wd (the a-v transition's roll-off is warped towards Nyquist).

    Returns:
        (n_sections, 6) numpy SOS ``[b0, b1, b2, 1, a1, a2]`` for :func:`apply_weighting`.
    """
    fs = float(fs)
    if not (math.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling rate must be positive, got {fs!r} Hz")
    return np.array(_weighting_sos_cached(kind, fs, method))


def apply_weighting(sos, x, axis: int = -1) -> jax.Array:
    """Run a cascade of second-order sections over ``x`` from rest (pure JAX, any SOS filter).

    Direct form II transposed per section, one ``jax.lax.scan`` over time; leading axes are
    batched inside the scan. Differentiable in ``x`` (and ``sos``); ``jit``/``vmap``-able.

    Args:
        sos: (n_sections, 6) ``[b0, b1, b2, a0 = 1, a1, a2]`` (e.g. :func:`weighting_filter`).
        x: (..., n, ...) signal, e.g. floor acceleration [m/s^2]; time along ``axis``.
        axis: the time axis.

    Returns:
        The filtered signal, shaped like ``x`` [unit of x].
    """
    sos = jnp.asarray(sos, dtype=jnp.float64)
    x = jnp.moveaxis(jnp.asarray(x, dtype=jnp.float64), axis, 0)
    n_sec = sos.shape[0]

    def step(z, xk):
        v, new = xk, []
        for i in range(n_sec):
            b0, b1, b2, _, a1, a2 = (sos[i, j] for j in range(6))
            y = b0 * v + z[i, 0]
            new.append(jnp.stack([b1 * v - a1 * y + z[i, 1], b2 * v - a2 * y]))
            v = y
        return jnp.stack(new), v

    z0 = jnp.zeros((n_sec, 2) + x.shape[1:], x.dtype)
    _, y = jax.lax.scan(step, z0, x)
    return jnp.moveaxis(y, 0, axis)


# --- EN 12299 comfort (docs/assessment.md §2) -----------------------------------------------------


def _samples(duration_s: float, fs: float, what: str) -> int:
    n = int(round(float(duration_s) * float(fs)))
    if n < 1:
        raise ValueError(f"{what} of {duration_s} s is shorter than one sample at {fs} Hz")
    return n


def continuous_comfort(a_weighted, fs: float, window_s: float = COMFORT_WINDOW_S, axis: int = -1):
    """Continuous comfort ``C_C(t)``: trailing running rms of a weighted acceleration.

    See docs/assessment.md §2.

    ``C_C(t_k) = sqrt(mean of a_w^2 over the last round(window_s fs) samples)`` [m/s^2], from
    cumulative sums. The first ``N - 1`` samples average over the samples so far (a growing
    window); take ``[N - 1:]`` for full windows only.

    Args:
        a_weighted: (..., n, ...) Wd-weighted acceleration [m/s^2], time along ``axis``.
        fs: sampling rate [Hz] (static).
        window_s: window length [s] (static), EN 12299: 5 s.
        axis: the time axis.

    Returns:
        Shaped like ``a_weighted`` [m/s^2].
    """
    x = jnp.moveaxis(jnp.asarray(a_weighted, dtype=jnp.float64), axis, -1)
    n, nw = x.shape[-1], _samples(window_s, fs, "comfort window")
    c = jnp.cumsum(x * x, axis=-1)
    lagged = jnp.concatenate([jnp.zeros(c.shape[:-1] + (nw,)), c], axis=-1)[..., :n]
    count = jnp.minimum(jnp.arange(1, n + 1), nw)
    # Cumulative-sum differences can round a hair below zero.
    out = jnp.sqrt(jnp.maximum(c - lagged, 0.0) / count)
    return jnp.moveaxis(out, -1, axis)


def block_rms(x, fs: float, block_s: float = COMFORT_WINDOW_S, axis: int = -1) -> jax.Array:
    """RMS of consecutive, non-overlapping blocks of ``round(block_s fs)`` samples.

    Args:
        x: (..., n, ...) signal, time along ``axis``.
        fs: sampling rate [Hz] (static).
        block_s: block length [s] (static); an incomplete last block is dropped.
        axis: the time axis.

    Returns:
        (..., n_blocks) block rms values [unit of x] (blocks on the last axis).

    Raises:
        ValueError: the record is shorter than one block.
    """
    x = jnp.moveaxis(jnp.asarray(x, dtype=jnp.float64), axis, -1)
    nb = _samples(block_s, fs, "block")
    n_blocks = x.shape[-1] // nb
    if n_blocks < 1:
        raise ValueError(f"{x.shape[-1]} samples make no block of {nb} ({block_s} s at {fs} Hz)")
    blocks = x[..., : n_blocks * nb].reshape(x.shape[:-1] + (n_blocks, nb))
    return jnp.sqrt(jnp.mean(blocks * blocks, axis=-1))


def nmv_lateral(
    a_weighted,
    fs: float,
    *,
    block_s: float = COMFORT_WINDOW_S,
    smooth: bool = False,
    axis: int = -1,
) -> jax.Array:
    """Simplified mean comfort, lateral term only: ``N_MV = 6 a_YP95`` [1] (docs/assessment.md §2).

    EN 12299's simplified method is ``N_MV = 6 sqrt(a_XP95^2 + a_YP95^2 + a_ZP95^2)``; this model is
    lateral only, so the longitudinal and vertical terms ``a_XP95``, ``a_ZP95`` are **zero** and
    ``N_MV`` is a lower bound of the full index. ``a_YP95`` is the 95th percentile of the rms
    values of consecutive non-overlapping ``block_s`` blocks (:func:`block_rms`) of the
    Wd-weighted lateral floor acceleration (the standard takes 60 blocks of 5 s, i.e. 5 minutes;
    here all blocks of the record given). Scale: < 1.5 very comfortable ... >= 4.5 very
    uncomfortable.

    Args:
        a_weighted: (..., n, ...) Wd-weighted lateral acceleration [m/s^2], time along ``axis``
            (e.g. ``apply_weighting(weighting_filter("wd", fs), series.acc, axis=-2)``).
        fs: sampling rate [Hz] (static).
        block_s: block length [s] (static); 5 s in the standard, shorter for short runs.
        smooth: Harrell-Davis percentile (see :func:`percentile`) for gradients.
        axis: the time axis.

    Returns:
        (...) N_MV [1] (the time axis removed).
    """
    blocks = block_rms(a_weighted, fs, block_s, axis)
    return NMV_FACTOR * percentile(blocks, NMV_PERCENTILE, smooth=smooth)


# --- Sperling ride index (docs/assessment.md §3) --------------------------------------------------


def sperling_weighting(f_hz, lateral: bool = True):
    """Sperling's weighting ``B(f)`` [1] (docs/assessment.md §3), x1.25 when ``lateral``.

    For vertical vibration, ``f`` [Hz]:
    ``B(f) = 0.588 sqrt((1.911 f^2 + (0.25 f^2)^2) / D(f))``,
    ``D(f) = (1 - 0.277 f^2)^2 + (1.563 f - 0.0368 f^3)^2``. Works on numpy and JAX arrays.
    """
    f2 = f_hz * f_hz
    num = 1.911 * f2 + (0.25 * f2) ** 2
    den = (1.0 - 0.277 * f2) ** 2 + (1.563 * f_hz - 0.0368 * f2 * f_hz) ** 2
    b = 0.588 * (num / den) ** 0.5
    return SPERLING_LATERAL_FACTOR * b if lateral else b


def sperling_wz(f_hz, psd, *, lateral: bool = True, band_hz: tuple[float, float] | None = None):
    """Sperling ride index from a one-sided acceleration PSD (docs/assessment.md §3).

    ``Wz = [sum_k (100 B(f_k))^2 G(f_k) df]^0.15``: ``G`` the **one-sided** PSD in
    (m/s^2)^2/Hz (integral over ``0..fs/2`` = variance; a two-sided ``S`` on ``-fs/2..fs/2``
    would need ``G = 2 S``), ``100`` converts m/s^2 to the cm/s^2 of Sperling's scale. The integral
    is the rectangle sum over the bins, which is Parseval-exact for periodogram/Welch bins
    (``B(0) = 0``). Scale: 1 very good ... 4.5 not acceptable. Works on numpy and JAX arrays.

    Args:
        f_hz: (n_f,) uniformly spaced frequencies [Hz] from 0.
        psd: (..., n_f) one-sided PSD [(m/s^2)^2/Hz].
        lateral: lateral weighting (x1.25) or vertical.
        band_hz: optional ``(lo, hi)`` [Hz] to integrate over (e.g. 0.5-30); default all bins.

    Returns:
        (...) Wz [1].
    """
    xp = jnp if isinstance(psd, jax.Array) or isinstance(f_hz, jax.Array) else np
    f = xp.asarray(f_hz, dtype=float)
    df = f[1] - f[0]
    w = (100.0 * sperling_weighting(f, lateral)) ** 2 * df
    if band_hz is not None:
        w = xp.where((f >= band_hz[0]) & (f <= band_hz[1]), w, 0.0)
    return xp.sum(w * psd, axis=-1) ** SPERLING_EXPONENT


def sperling_wz_welch(
    a,
    fs: float,
    *,
    lateral: bool = True,
    axis: int = -1,
    segment_s: float = 8.0,
    band_hz: tuple[float, float] | None = None,
):
    """Sperling Wz of an (unweighted) acceleration from its Welch PSD (host, numpy).

    :func:`railjax.analysis.spectra.welch_psd` (Hann, 50 % overlap) then :func:`sperling_wz`.

    Args:
        a: (..., n, ...) acceleration [m/s^2], time along ``axis``.
        fs: sampling rate [Hz].
        lateral: lateral (x1.25) or vertical weighting.
        axis: the time axis.
        segment_s: Welch segment length [s] (0.125 Hz bins at 8 s).
        band_hz: optional integration band [Hz] (see :func:`sperling_wz`).

    Returns:
        (...) numpy Wz [1].
    """
    f, g = welch_psd(np.asarray(a), fs, axis=axis, segment_s=segment_s)
    return sperling_wz(f, g, lateral=lateral, band_hz=band_hz)


def sperling_wz_periodogram(a, fs: float, *, lateral: bool = True, axis: int = -1) -> jax.Array:
    """Sperling Wz from the one-sided periodogram (rectangular window, mean removed), pure JAX.

    ``G_k = 2 |X_k|^2 / (fs n)`` (DC and Nyquist not doubled), which sums to the variance
    exactly; differentiable. Noisier than the Welch estimate for random signals, but Wz averages
    over the whole band; exact for a harmonic on a bin.

    Args:
        a: (..., n, ...) acceleration [m/s^2], time along ``axis``.
        fs: sampling rate [Hz] (static).
        lateral: lateral (x1.25) or vertical weighting.
        axis: the time axis.

    Returns:
        (...) Wz [1].
    """
    x = jnp.moveaxis(jnp.asarray(a, dtype=jnp.float64), axis, -1)
    n = x.shape[-1]
    x = x - jnp.mean(x, axis=-1, keepdims=True)
    g = jnp.abs(jnp.fft.rfft(x, axis=-1)) ** 2 / (fs * n)
    double = np.full(n // 2 + 1, 2.0)
    double[0] = 1.0
    if n % 2 == 0:
        double[-1] = 1.0
    f = jnp.asarray(np.fft.rfftfreq(n, 1.0 / fs))
    return sperling_wz(f, g * jnp.asarray(double), lateral=lateral)
