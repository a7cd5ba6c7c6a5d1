"""Assessment of one stored run by the standards: comfort, Sperling and running safety together.

Conventions and units (SI throughout; a non-SI unit is in the name, ``_kn``, ``_hz``):

* Accelerations ``a`` [m/s^2], forces ``sum_y``, ``y``, ``q`` [N], frequencies [Hz], sampling
  rate ``fs`` [Hz], distances and spacings [m]. Time is the **last** axis by default (``axis``
  argument); leading axes are batch axes. Series from :class:`railjax.solve.integrate.Series` are
  ``acc (..., n, 3)`` (centre, front, rear), ``sum_y (..., n, 4)``, ``y, q (..., n, 4, 2)``: the
  EN 14363 functions default to that layout (``axis=-2`` or ``-3``); the filter and comfort
  functions default to ``axis=-1`` (pass ``axis=-2`` for ``Series.acc``).
* Filters are cascades of second-order sections, numpy ``(n_sections, 6)`` rows
  ``[b0, b1, b2, 1, a1, a2]`` (scipy's ``sos`` layout), run by :func:`apply_weighting` (direct
  form II transposed in a ``jax.lax.scan``) from rest: the first seconds carry the filter's start
  transient (the 0.4 Hz high-pass settles in about 3 s), so evaluate after a lead-in.
* PSDs are one-sided densities, integral over ``0..fs/2`` = variance, as in
  :mod:`railjax.analysis.spectra`.
* Sliding means are **in distance** and trailing: the value at a sample is the mean of the
  piecewise-linear signal over the preceding ``window_m`` metres; the save grid is uniform in
  distance and its spacing is an explicit argument, so the same force-vs-distance gives the same
  result at any speed.

Running (constant-memory) forms for a later move into the integrator's scan carry:

* IIR filter states (Wd, Wb, the instability band-pass): 2 numbers per section and channel;
* the running 5 s rms (C_Cy) and the 100 m sliding rms: a ring buffer of the window's squared
  samples (or the running sum plus the buffer to subtract), max kept in the carry;
* the 2 m sliding means of ``sum_y`` and ``Y/Q``: a ring buffer of ``window_m / spacing + 2``
  samples per channel, max in the carry;
* the block rms values for the N_MV percentile: one sum of squares per block, and the *list* of
  block rms values (one number per 5 s, small but growing: the percentile needs them all);
* Sperling's Wz needs the spectrum: the stored series, or a running periodogram (a bank of
  running Fourier sums, one complex number per frequency bin).

:func:`assess_series` is the stored-series form; :mod:`railjax.analysis.loop_assessment` computes
the same quantities inside the time loop at constant memory.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from railjax.analysis.comfort import (
    COMFORT_WINDOW_S,
    apply_weighting,
    continuous_comfort,
    nmv_lateral,
    sperling_wz_welch,
    weighting_filter,
)
from railjax.analysis.modes import hunting_frequency
from railjax.analysis.safety import (
    INSTABILITY_WINDOW_M,
    YQ_LIMIT,
    instability_limit,
    instability_rms,
    prudhomme_limit,
    sliding_kernel,
    sum_y_2m_max,
    y_over_q_2m_max,
)
from railjax.model.params import VehicleParams

# --- one run (host convenience) ------------------------------------------------------------------


def assess_series(
    series,
    params: VehicleParams,
    speed_kmh: float,
    fs: float | None = None,
    hunting_hz: float | None = None,
    *,
    start_m: float = 0.0,
    block_s: float = COMFORT_WINDOW_S,
) -> dict:
    """Comfort and running-safety quantities of one saved run (host; numpy results).

    Filters run over the whole series (so their transients settle over the lead-in); statistics
    use the samples from ``start_m`` on (e.g. the plan's lead-in). A quantity whose window does
    not fit in the evaluated stretch (5 s for comfort, 100 m for instability) is NaN.

    Args:
        series: :class:`railjax.solve.integrate.Series` of one run, or of a batch sharing its save
            grid (one speed): ``acc (..., n, 3)``, ``sum_y (..., n, 4)``, ``y, q (..., n, 4, 2)``.
        params: the vehicle parameters (for ``Q0`` and, if needed, the hunting frequency).
        speed_kmh: running speed [km/h].
        fs: sampling rate [Hz]; default from ``series.time``.
        hunting_hz: centre of the instability band [Hz]; default :func:`hunting_frequency`.
        start_m: distance [m] where the evaluated stretch begins.
        block_s: N_MV block length [s].

    Returns:
        A dict (numpy values): ``nmv_y (..., 3)`` [1], ``cc_y_max (..., 3)`` [m/s^2] (max of the
        5 s continuous comfort), ``wz_y (..., 3)`` [1] (Sperling lateral, Welch, unweighted
        acceleration), per floor point centre/front/rear; ``fs_hz``, ``spacing_m``,
        ``hunting_hz``; and ``safety``: ``sum_y_2m_max_kn (..., 4)``, ``prudhomme_limit_kn``,
        ``sum_y_2m_margin_kn (..., 4)`` (limit minus value; negative fails),
        ``y_over_q_2m_max (..., 4, 2)``, ``y_over_q_limit``, ``y_over_q_margin (..., 4, 2)``,
        ``instability_rms_kn (..., 4)``, ``instability_limit_kn``,
        ``instability_margin_kn (..., 4)``.
    """
    time = np.asarray(series.time)
    dist = np.asarray(series.distance)
    t0, d0 = time.reshape(-1, time.shape[-1]), dist.reshape(-1, dist.shape[-1])
    if not (np.allclose(t0, t0[:1]) and np.allclose(d0, d0[:1])):
        raise ValueError("assess_series needs one save grid (one speed) for the whole batch")
    t0, d0 = t0[0], d0[0]
    fs = float(1.0 / (t0[1] - t0[0])) if fs is None else float(fs)
    spacing = float(d0[1] - d0[0])
    if hunting_hz is None:
        hunting_hz = hunting_frequency(params, speed_kmh)
    start = int(np.searchsorted(d0, start_m - 1e-9 * spacing))
    n_eval = len(d0) - start

    acc = jnp.asarray(series.acc)
    aw = np.asarray(apply_weighting(weighting_filter("wd", fs), acc, axis=-2))[..., start:, :]
    nan3 = np.full(acc.shape[:-2] + (3,), np.nan)
    n_win = int(round(COMFORT_WINDOW_S * fs))
    if n_eval >= max(n_win, int(round(block_s * fs))):
        nmv = np.asarray(nmv_lateral(aw, fs, block_s=block_s, axis=-2))
        cc = np.asarray(continuous_comfort(aw, fs, axis=-2))[..., n_win - 1 :, :].max(axis=-2)
    else:
        nmv, cc = nan3, nan3
    wz = sperling_wz_welch(np.asarray(series.acc)[..., start:, :], fs, axis=-2)

    lim, inst_lim = float(prudhomme_limit(params)), float(instability_limit(params))
    sy = np.asarray(sum_y_2m_max(jnp.asarray(series.sum_y)[..., start:, :], spacing))
    y, q = jnp.asarray(series.y)[..., start:, :, :], jnp.asarray(series.q)[..., start:, :, :]
    yq = np.asarray(y_over_q_2m_max(y, q, spacing))
    if n_eval >= len(sliding_kernel(spacing, INSTABILITY_WINDOW_M)):
        inst = np.asarray(instability_rms(series.sum_y, fs, hunting_hz, spacing, start=start))
    else:
        inst = np.full(acc.shape[:-2] + (4,), np.nan)
    return {
        "nmv_y": nmv,
        "cc_y_max": cc,
        "wz_y": np.asarray(wz),
        "fs_hz": fs,
        "spacing_m": spacing,
        "hunting_hz": float(hunting_hz),
        "safety": {
            "sum_y_2m_max_kn": sy / 1e3,
            "prudhomme_limit_kn": lim / 1e3,
            "sum_y_2m_margin_kn": (lim - sy) / 1e3,
            "y_over_q_2m_max": yq,
            "y_over_q_limit": YQ_LIMIT,
            "y_over_q_margin": YQ_LIMIT - yq,
            "instability_rms_kn": inst / 1e3,
            "instability_limit_kn": inst_lim / 1e3,
            "instability_margin_kn": (inst_lim - inst) / 1e3,
        },
    }
