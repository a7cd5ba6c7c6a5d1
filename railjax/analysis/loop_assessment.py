"""The assessment by the standards inside the time loop, at constant memory (docs/assessment.md).

:mod:`railjax.analysis.series_assessment` evaluates EN 12299 comfort, Sperling's Wz and the EN 14363
quantities on
*stored* series. This module computes the same quantities from running state carried through the
integrator's ``scan`` (:func:`railjax.solve.integrate.integrate` with ``RunConfig(assess=True)``),
one update per integration step, so that a sweep of any length reports them without keeping its
history. Everything is pure JAX: ``jit``, ``vmap``, ``grad`` and ``jvp`` go through it (N_MV has
a smooth variant for gradients).

Sampling: every integration step, ``fs = speed / step_m`` (555-1111 Hz for the default step at
100-200 km/h; never below about 440 Hz with the default steps). At that rate the plain
bilinear transform, pre-warped per section, is accurate over the whole band that matters (Wd
within 1 % to ``0.06 fs``, i.e. >= 27 Hz), so the filter coefficients are computed *inside* the
computation from the traced speed: no host design per speed, and a new speed never recompiles.

What is carried, per member (the sizes are fixed by the plan, never by the record length):

* **Wd filter** (EN 12299, docs/assessment.md §2): 3 second-order sections x 3 points, 2 states
  each. The band-limiting 100 Hz low-pass is replaced by unity where it cannot be placed (``f2 >=
  0.45 fs``: only for user steps much coarser than the default).
* **C_Cy** (5 s running rms): sums of squares over sub-blocks of :data:`CC_HOP_S` (0.25 s) in a
  ring of 20; the 5 s rms is evaluated at each sub-block boundary, so ``cc_y_max`` is the max of
  C_Cy sampled every 0.25 s (the continuous maximum can exceed it by the change of a 5 s rms over
  0.25 s: < 1 % for these signals, tested against the stored-series value).
* **N_MV**: the rms of consecutive 5 s blocks (20 sub-blocks each) in a list of
  :attr:`RunPlan.n_comfort_blocks` entries, sized at plan time from the lowest speed of the run.
  This is the one quantity that needs a (small) stored record: a percentile needs all its values,
  one number per 5 s and point (72 numbers per point for 10 km at 100 km/h), never the series.
* **Sperling Wz** (docs/assessment.md §3) in the time domain: ``B(f)`` (x1.25 lateral) is the
  magnitude of a rational transfer function of third order (see :func:`sperling_sections`), so by
  Parseval ``integral (100 B)^2 G df = 10^4 mean((B * a)^2)`` for the one-sided PSD ``G``: a running
  mean square of the B-filtered acceleration. It equals the Welch form of
  :func:`railjax.analysis.series_assessment. sperling_wz_welch` up to the Welch estimate's leakage
  and variance (tested to 2 %).
* **sum Y_2m, (Y/Q)_2m** (EN 14363, docs/assessment.md §4): a ring of the last
  ``2 m / step_m + 1`` samples of the 4 guiding forces and 8 quotients, the trapezoidal 2 m mean
  (:func:`railjax.analysis.series_assessment. sliding_kernel`) every step, its max: exact, as on a
  stored series at the step spacing.
* **Instability rms**: sum Y band-passed by a fourth-order Butterworth ``f_h +- 2`` Hz (designed
  in-graph exactly as ``scipy.signal.butter``: edges pre-warped, low-pass to band-pass, bilinear),
  squares summed over sub-blocks of :data:`INSTABILITY_HOP_M` (1 m) in a ring of 100: the 100 m
  rms every metre, its max. ``f_h`` (the hunting frequency of :mod:`railjax.analysis.modes`) is an
  input.

Windows count only when they lie wholly in the evaluated stretch ``[i_start, i_end)``; the
filters run from the first step, so their transients settle over the lead-in. A quantity with no
complete window (a stretch shorter than 5 s, 2 m or 100 m; no usable hunting frequency) is NaN;
a diverged member's values are all NaN.

Cost, only when the run asks for it (``benchmarks/assessment.py``): a sweep of 16 seeds x 500 m
at 200 km/h (0.25 m steps, Polach) took 1.55x the time of the same sweep without it, the modal
analysis for the band centre included; its XLA temporaries do not grow with the length (0.95 MB
at 500 m, 3.71 MB at 2000 m for 4 members, the same as without it but for 0.02-0.03 MB; the
growth is the synthesised tracks), against 4.2 and 14.5 MB with the series kept.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis import safety
from railjax.analysis.comfort import (
    COMFORT_WINDOW_S,
    NMV_FACTOR,
    NMV_PERCENTILE,
    SPERLING_EXPONENT,
    SPERLING_LATERAL_FACTOR,
    wd_sections,
)

CC_HOP_S = 0.25
"""Sub-block [s] of the running 5 s rms: C_Cy is evaluated every this often."""
CC_RING = round(COMFORT_WINDOW_S / CC_HOP_S)
"""Sub-blocks in one 5 s comfort window (and in one N_MV block)."""
INSTABILITY_HOP_M = 1.0
"""Sub-block [m] of the 100 m instability window: its rms is evaluated every this far."""
_BOUNDARY_EPS = 1e-9  # a sample exactly on a sub-block boundary (in floating point) starts it
_TWO_PI = 2.0 * math.pi


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RunningAssessment:
    """The assessment of one run computed in the time loop (batch axes first; NaN: not computed).

    Attributes:
        nmv_y: (..., 3) EN 12299 simplified mean comfort N_MV = 6 a_YP95, lateral term only [1],
            per floor point centre/front/rear (95th percentile by linear interpolation).
        nmv_y_smooth: (..., 3) the same with the Harrell-Davis percentile (for gradients).
        cc_y_max: (..., 3) max of the continuous comfort C_Cy (5 s rms of the Wd-weighted
            acceleration, evaluated every 0.25 s) [m/s^2].
        wz_y: (..., 3) Sperling ride index Wz, lateral [1] (time-domain B filter).
        sum_y_2m_max: (..., 4) max |2 m sliding mean of sum Y| per wheelset [N].
        y_over_q_2m_max: (..., 4, 2) max |2 m sliding mean of Y/Q| per wheel [1].
        instability_rms: (..., 4) max 100 m rms of sum Y band-passed at ``f_h +- 2`` Hz [N].
        n_comfort_blocks: (...) number of complete 5 s blocks behind N_MV.
        hunting_hz: (...) centre of the instability band used [Hz] (NaN: none).
    """

    nmv_y: jax.Array
    nmv_y_smooth: jax.Array
    cc_y_max: jax.Array
    wz_y: jax.Array
    sum_y_2m_max: jax.Array
    y_over_q_2m_max: jax.Array
    instability_rms: jax.Array
    n_comfort_blocks: jax.Array
    hunting_hz: jax.Array


# --- filter design inside the computation (traced sampling rate) -------------------------------


def bilinear_sos(b, a, f_warp_hz, fs) -> jax.Array:
    """(6,) SOS row of an analog section of order <= 2, bilinear transform pre-warped at ``f``.

    ``H(s) = (b0 s^2 + b1 s + b2) / (a0 s^2 + a1 s + a2)`` (numpy constants; a first-order section
    has ``a0 = b0 = 0`` and is mapped as first order, with no pole at ``z = -1``), ``s = c (1 -
    1/z) / (1 + 1/z)``, ``c = 2 pi f / tan(pi f / fs)``. ``fs`` may be traced; requires
    ``f < fs / 2``. Same coefficients as :func:`railjax.analysis.comfort.bilinear_section`.
    """
    b, a = np.asarray(b, float), np.asarray(a, float)
    c = _TWO_PI * f_warp_hz / jnp.tan(math.pi * f_warp_hz / fs)
    if a[0] == 0.0 and b[0] == 0.0:  # first order: multiply through by (1 + 1/z) only
        num = jnp.stack([b[1] * c + b[2], b[2] - b[1] * c, jnp.zeros_like(c)])
        den = jnp.stack([a[1] * c + a[2], a[2] - a[1] * c, jnp.zeros_like(c)])
    else:
        basis = jnp.stack(
            [c * c * jnp.array([1.0, -2.0, 1.0]), c * jnp.array([1.0, 0.0, -1.0]),
             jnp.array([1.0, 2.0, 1.0]) * jnp.ones_like(c)]
        )  # fmt: skip
        num, den = jnp.asarray(b) @ basis, jnp.asarray(a) @ basis
    return (jnp.concatenate([num, den]) / den[0]).at[3].set(1.0)  # a0 = 1 exactly, not x / x


def wd_sos(fs) -> jax.Array:
    """(3, 6) EN 12299 Wd at a traced rate ``fs`` [Hz]: high-pass, low-pass, a-v transition.

    Every section of :func:`railjax.analysis.comfort.wd_sections` by :func:`bilinear_sos` at its own
    characteristic frequency; the 100 Hz band-limiting low-pass becomes unity when
    ``f2 >= 0.45 fs`` (it cannot be placed there, and it is flat below 40 Hz anyway).
    """
    rows = []
    for sec in wd_sections():
        if sec.name == "low_pass":
            f = sec.f_hz
            fits = f < 0.45 * fs
            safe_fs = jnp.where(fits, fs, 4.0 * f)  # a harmless rate where it does not fit
            row = bilinear_sos(sec.b, sec.a, f, safe_fs)
            rows.append(jnp.where(fits, row, jnp.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])))
        else:
            rows.append(bilinear_sos(sec.b, sec.a, sec.f_hz, fs))
    return jnp.stack(rows)


def sperling_sections() -> tuple[tuple[tuple, tuple, float], ...]:
    """Sperling's lateral weighting ``1.25 B(f)`` as analog sections ``(b, a, f_warp_hz)``.

    With ``p = s / (2 pi)`` (so that ``p = j f``), docs/assessment.md §3's
    ``B(f)^2 = 0.588^2 (1.911 f^2 + (0.25 f^2)^2) / ((1 - 0.277 f^2)^2 + (1.563 f - 0.0368 f^3)^2)``
    is ``|B(jf)|^2`` of ``B(p) = 0.588 p (sqrt(1.911) + 0.25 p) / (1 + 1.563 p + 0.277 p^2 +
    0.0368 p^3)``: stable (Routh: 0.277 * 1.563 > 0.0368) and minimum phase. The cubic splits
    into a real pole (a first-order section with the zero at ``p = 0``) and a complex pair (a
    second-order section with the zero at ``p = -sqrt(1.911) / 0.25``), each pre-warped at its
    pole's frequency. Coefficients are in ``s``.
    """
    den = np.array([0.0368, 0.277, 1.563, 1.0])  # in p, highest power first
    roots = np.roots(den)
    real = roots[np.argmin(np.abs(roots.imag))].real
    pair = roots[np.abs(roots.imag) > 1e-12]
    w = _TWO_PI
    # First order: p / (1 - p / real); second order: (sqrt 1.911 + 0.25 p) / ((1 - p/r)(1 - p/r*)).
    r2 = np.real(pair[0] * pair[1])
    r1 = np.real(pair[0] + pair[1])
    first = ((0.0, 1.0 / w, 0.0), (0.0, -1.0 / (real * w), 1.0), abs(real))
    gain = SPERLING_LATERAL_FACTOR * 0.588
    second = (
        (0.0, gain * 0.25 / w, gain * math.sqrt(1.911)),
        (1.0 / (r2 * w * w), -r1 / (r2 * w), 1.0),
        float(np.sqrt(r2)),
    )
    return first, second


def sperling_sos(fs) -> jax.Array:
    """(2, 6) Sperling's lateral weighting ``1.25 B(f)`` at a traced rate ``fs`` [Hz]."""
    return jnp.stack([bilinear_sos(b, a, f, fs) for b, a, f in sperling_sections()])


def butterworth_bandpass_sos(lo_hz, hi_hz, fs, order: int = safety.INSTABILITY_FILTER_ORDER):
    """(order, 6) Butterworth band-pass ``lo..hi`` [Hz] at rate ``fs`` (all may be traced).

    As ``scipy.signal.butter(order, [lo, hi], "bandpass", fs=fs, output="sos")``: edges
    pre-warped (``W = 2 fs tan(pi f / fs)``), the low-pass prototype poles ``p_k`` mapped to the
    band (``s^2 - p_k B s + w0^2 = 0``, ``B = W_hi - W_lo``, ``w0^2 = W_lo W_hi``), then the
    bilinear transform ``c = 2 fs``. Each section holds one band-pass pole and its conjugate and
    the numerator ``B s``, mapped to ``B c (1 - z^-2)``: unit gain at the centre. Same response
    as scipy's to rounding (tested), differentiable in the band and the rate.
    """
    c = 2.0 * fs
    w_lo, w_hi = c * jnp.tan(math.pi * lo_hz / fs), c * jnp.tan(math.pi * hi_hz / fs)
    bw, w0sq = w_hi - w_lo, w_lo * w_hi
    k = np.arange(order // 2)
    proto = np.exp(1j * math.pi * (2 * k + order + 1) / (2 * order))  # upper half-plane poles
    rows = []
    for p in proto:
        half = p * bw / 2.0
        disc = jnp.sqrt(half * half - w0sq + 0j)
        for s in (half + disc, half - disc):
            re, mag2 = jnp.real(s), jnp.abs(s) ** 2
            # (s^2 - 2 re s + |s|^2) with s -> c (1 - 1/z) / (1 + 1/z), times (1 + 1/z)^2.
            den = jnp.stack([c * c - 2 * re * c + mag2, 2 * mag2 - 2 * c * c,
                             c * c + 2 * re * c + mag2])  # fmt: skip
            num = bw * c * jnp.stack([jnp.ones_like(c), jnp.zeros_like(c), -jnp.ones_like(c)])
            rows.append((jnp.concatenate([num, den]) / den[0]).at[3].set(1.0))
    return jnp.stack(rows)


def sos_step(sos, z, x):
    """One sample of a cascade of sections (direct form II transposed), batched over channels.

    Args:
        sos: (n_sections, 6) ``[b0, b1, b2, 1, a1, a2]``.
        z: (n_sections, 2, ...) section states.
        x: (...) input sample.

    Returns:
        ``(z_next, y)``.
    """
    v, new = x, []
    for i in range(sos.shape[0]):
        b0, b1, b2, _, a1, a2 = (sos[i, j] for j in range(6))
        y = b0 * v + z[i, 0]
        new.append(jnp.stack([b1 * v - a1 * y + z[i, 1], b2 * v - a2 * y]))
        v = y
    return jnp.stack(new), v


# --- the running state -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Layout:
    """Static sizes of the running assessment (from the plan).

    Attributes:
        step_m: integration step [m].
        i_start, i_end: the evaluated steps ``[i_start, i_end)``.
        n_blocks: capacity of the N_MV block list (>= the 5 s blocks at the lowest speed).
    """

    step_m: float
    i_start: int
    i_end: int
    n_blocks: int

    @property
    def kernel_2m(self) -> np.ndarray:
        """(L,) trapezoid weights of the 2 m mean at the step spacing, lag 0 first."""
        window = max(safety.SLIDING_WINDOW_M, self.step_m)
        return safety.sliding_kernel(self.step_m, window)

    @property
    def inst_sub(self) -> int:
        """Steps per instability sub-block (about :data:`INSTABILITY_HOP_M`)."""
        return max(1, round(INSTABILITY_HOP_M / self.step_m))

    @property
    def inst_ring(self) -> int:
        """Sub-blocks in one 100 m instability window."""
        return max(1, round(safety.INSTABILITY_WINDOW_M / (self.inst_sub * self.step_m)))


class Assessor:
    """``init() -> state``, ``update(state, k, a, sum_y, y, q) -> state``, ``finish(state)``.

    Args:
        layout: static sizes.
        dt: time step [s] (traced: ``step_m / speed``).
        hunting_hz: centre of the instability band [Hz] (traced; NaN, or at or below the half
            band of 2 Hz: the instability rms is NaN).
    """

    def __init__(self, layout: Layout, dt, hunting_hz):
        self.layout = lay = layout
        self.dt = dt
        fs = 1.0 / dt
        self.wd = wd_sos(fs)
        self.sperling = sperling_sos(fs)
        half = safety.INSTABILITY_HALF_BAND_HZ
        f_h = jnp.asarray(hunting_hz, dtype=jnp.float64)
        self.band_ok = jnp.isfinite(f_h) & (f_h - half > 0.05) & (f_h + half < 0.45 * fs)
        f_safe = jnp.where(self.band_ok, f_h, 2.0 * half)  # any valid band: NaN-free coefficients
        self.hunting_hz = jnp.where(self.band_ok, f_h, jnp.nan)
        self.band = butterworth_bandpass_sos(f_safe - half, f_safe + half, fs)
        self.w2 = jnp.asarray(lay.kernel_2m)

    def init(self):
        """The state before the first step: filters at rest, empty windows."""
        lay = self.layout
        z3, z4 = jnp.zeros(3), jnp.zeros(4)
        return {
            "wd": jnp.zeros((3, 2, 3)),
            "sp": jnp.zeros((2, 2, 3)),
            "band": jnp.zeros((self.band.shape[0], 2, 4)),
            "sp_sq": z3,
            "n_in": jnp.zeros(()),
            # 5 s windows from 0.25 s sub-blocks: current sums, ring (newest first), count.
            "cc_sum": z3,
            "cc_n": jnp.zeros(()),
            "cc_ring": jnp.zeros((CC_RING, 3)),
            "cc_ring_n": jnp.zeros(CC_RING),
            "cc_done": jnp.zeros((), jnp.int32),
            "cc_max": jnp.full(3, -jnp.inf),
            "blocks": jnp.zeros((lay.n_blocks, 3)),
            # 2 m means: the last L samples of the 4 sum Y and 8 Y/Q channels.
            "ring_2m": jnp.zeros((len(lay.kernel_2m), 12)),
            "max_2m": jnp.full(12, -jnp.inf),
            # 100 m instability windows from 1 m sub-blocks.
            "inst_sum": z4,
            "inst_ring": jnp.zeros((lay.inst_ring, 4)),
            "inst_done": jnp.zeros((), jnp.int32),
            "inst_max": jnp.full(4, -jnp.inf),
        }

    def update(self, s, k, a, sum_y, y_wheel, q_wheel):
        """The state after the outputs of step ``k`` (the unbatched step index).

        ``a`` (3,) floor accelerations [m/s^2], ``sum_y`` (4,) guiding forces [N], ``y_wheel``,
        ``q_wheel`` (4, 2) lateral and vertical wheel forces [N].
        """
        lay = self.layout
        inside = (k >= lay.i_start) & (k < lay.i_end)
        w = inside.astype(a.dtype)
        wd, aw = sos_step(self.wd, s["wd"], a)
        sp, ab = sos_step(self.sperling, s["sp"], a)
        band, yb = sos_step(self.band, s["band"], sum_y)
        out = dict(s, wd=wd, sp=sp, band=band)
        out["sp_sq"] = s["sp_sq"] + w * ab * ab
        out["n_in"] = s["n_in"] + w
        out.update(self._comfort(s, k, inside, aw))
        out.update(self._two_metre(s, k, sum_y, y_wheel, q_wheel))
        out.update(self._instability(s, k, inside, yb))
        return out

    def _comfort(self, s, k, inside, aw):
        """Sub-block sums of ``aw^2``; when one closes, the 5 s rms and the N_MV blocks."""
        lay = self.layout
        rel = (k - lay.i_start).astype(jnp.float64)
        w = inside.astype(aw.dtype)
        cur = s["cc_sum"] + w * aw * aw
        cur_n = s["cc_n"] + w

        def block_of(r):
            return jnp.floor(r * self.dt / CC_HOP_S + _BOUNDARY_EPS)

        # Step k is the last of its sub-block when the next step starts a new one (time-based:
        # the sub-block length in steps depends on the traced speed, so this is a select).
        close = inside & (block_of(rel + 1.0) > block_of(rel))
        ring = jnp.where(close, jnp.roll(s["cc_ring"], 1, axis=0).at[0].set(cur), s["cc_ring"])
        ring_n = jnp.where(close, jnp.roll(s["cc_ring_n"], 1).at[0].set(cur_n), s["cc_ring_n"])
        done = s["cc_done"] + close.astype(jnp.int32)
        full = close & (done >= CC_RING)
        rms = jnp.sqrt(jnp.sum(ring, axis=0) / jnp.maximum(jnp.sum(ring_n), 1.0))
        cc_max = jnp.where(full, jnp.maximum(s["cc_max"], rms), s["cc_max"])
        # Every CC_RING-th sub-block closes a 5 s block: its rms is the window's.
        new_block = full & (done % CC_RING == 0)
        slot = jnp.arange(lay.n_blocks) == done // CC_RING - 1
        blocks = jnp.where(new_block & slot[:, None], rms, s["blocks"])
        keep = 1.0 - close.astype(aw.dtype)
        return {
            "cc_sum": keep * cur,
            "cc_n": keep * cur_n,
            "cc_ring": ring,
            "cc_ring_n": ring_n,
            "cc_done": done,
            "cc_max": cc_max,
            "blocks": blocks,
        }

    def _two_metre(self, s, k, sum_y, y_wheel, q_wheel):
        """The trapezoidal 2 m mean of sum Y and Y/Q over the last L samples, and its max."""
        lay = self.layout
        n = len(lay.kernel_2m)
        q_safe = jnp.where(q_wheel > 0.0, q_wheel, 1.0)  # Q <= 0 marks the run diverged anyway
        x = jnp.concatenate([sum_y, (y_wheel / q_safe).reshape(-1)])
        ring = jax.lax.dynamic_update_index_in_dim(s["ring_2m"], x, k % n, axis=0)
        # Slot j holds the sample of lag (k - j) mod L.
        weights = jnp.take(self.w2, (k - jnp.arange(n)) % n)
        mean = weights @ ring
        full = (k - (n - 1) >= lay.i_start) & (k < lay.i_end)
        return {
            "ring_2m": ring,
            "max_2m": jnp.where(full, jnp.maximum(s["max_2m"], jnp.abs(mean)), s["max_2m"]),
        }

    def _instability(self, s, k, inside, yb):
        """Sub-block sums of the band-passed sum Y squared; the 100 m rms at each boundary."""
        lay = self.layout
        acc = s["inst_sum"] + inside.astype(yb.dtype) * yb * yb
        # The step count decides the boundaries: unbatched, so this stays a real branch in vmap.
        closes = inside & ((k - lay.i_start + 1) % lay.inst_sub == 0)

        def close(args):
            acc, ring, done, mx = args
            ring = jnp.roll(ring, 1, axis=0).at[0].set(acc)
            done = done + 1
            ms = jnp.sum(ring, axis=0) / (lay.inst_ring * lay.inst_sub)
            mx = jnp.where(done >= lay.inst_ring, jnp.maximum(mx, ms), mx)
            return jnp.zeros_like(acc), ring, done, mx

        acc, ring, done, mx = jax.lax.cond(
            closes, close, lambda args: args,
            (acc, s["inst_ring"], s["inst_done"], s["inst_max"]),
        )  # fmt: skip
        return {"inst_sum": acc, "inst_ring": ring, "inst_done": done, "inst_max": mx}

    def finish(self, s, diverged) -> RunningAssessment:
        """The quantities from the final state; all NaN for a diverged member."""
        lay = self.layout
        nan = jnp.nan
        n_blk = jnp.minimum(s["cc_done"] // CC_RING, lay.n_blocks)
        blocks = s["blocks"].T  # (3, n_blocks)
        nmv = NMV_FACTOR * _percentile_first(blocks, n_blk, NMV_PERCENTILE)
        nmv_s = NMV_FACTOR * _hd_percentile_first(blocks, n_blk, NMV_PERCENTILE)
        has_blk = n_blk >= 1
        wz = (1e4 * s["sp_sq"] / jnp.maximum(s["n_in"], 1.0)) ** SPERLING_EXPONENT
        inst = jnp.sqrt(jnp.maximum(s["inst_max"], 0.0))
        inst_ok = self.band_ok & (s["inst_done"] >= lay.inst_ring)
        max_2m = s["max_2m"]
        ok_2m = jnp.isfinite(max_2m[0])  # -inf: no complete 2 m window

        def keep(ok, x):
            return jnp.where(ok & ~diverged, x, nan)

        return RunningAssessment(
            nmv_y=keep(has_blk, nmv),
            nmv_y_smooth=keep(has_blk, nmv_s),
            cc_y_max=keep(jnp.isfinite(s["cc_max"][0]), s["cc_max"]),
            wz_y=keep(s["n_in"] > 0, wz),
            sum_y_2m_max=keep(ok_2m, max_2m[:4]),
            y_over_q_2m_max=keep(ok_2m, max_2m[4:].reshape(4, 2)),
            instability_rms=keep(inst_ok, inst),
            n_comfort_blocks=n_blk,
            hunting_hz=self.hunting_hz,
        )


def _sorted_first(v, n):
    """``v`` (..., m) sorted with the entries from ``n`` on (traced) pushed last, and the mask."""
    valid = jnp.arange(v.shape[-1]) < n
    big = jnp.finfo(jnp.float64).max
    return jnp.sort(jnp.where(valid, v, big), axis=-1), valid


def _percentile_first(v, n, q_percent: float):
    """Linear-interpolation percentile (numpy's default) of the first ``n`` values of ``v``."""
    srt, _ = _sorted_first(v, n)
    pos = q_percent / 100.0 * (jnp.maximum(n, 1) - 1).astype(jnp.float64)
    lo = jnp.floor(pos).astype(jnp.int32)
    hi = jnp.minimum(lo + 1, jnp.maximum(n, 1) - 1)
    frac = pos - lo
    v_lo, v_hi = jnp.take(srt, lo, axis=-1), jnp.take(srt, hi, axis=-1)
    return v_lo + frac * (v_hi - v_lo)


def _hd_percentile_first(v, n, q_percent: float):
    """Harrell-Davis percentile of the first ``n`` (smooth; :func:`~.stats.percentile`)."""
    srt, valid = _sorted_first(v, n)
    q = q_percent / 100.0
    nf = jnp.maximum(n, 1).astype(jnp.float64)
    grid = jnp.minimum(jnp.arange(v.shape[-1] + 1) / nf, 1.0)
    cdf = jax.scipy.special.betainc(q * (nf + 1.0), (1.0 - q) * (nf + 1.0), grid)
    weights = jnp.where(valid, jnp.diff(cdf), 0.0)
    return jnp.where(valid, srt, 0.0) @ weights


def comfort_block_capacity(length_m: float, v_min_ms: float) -> int:
    """N_MV block-list size for an evaluated length [m] at the lowest speed [m/s].

    The 5 s blocks that fit, plus one for rounding, rounded up to a power of two: the plan (a
    compile key) then changes only when the count doubles.
    """
    n = int(length_m / (v_min_ms * COMFORT_WINDOW_S)) + 1
    return 1 << max(0, (n - 1).bit_length())
