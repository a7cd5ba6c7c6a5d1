"""Summaries of results: per-cell percentile bands and spectral peaks as JSON-ready dicts."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from railjax.analysis import spectra
from railjax.analysis.stats import finite_members, percentile_band
from railjax.io.results import N_PEAKS, sweep_psd
from railjax.model.vary import nest_by_design
from railjax.solve.integrate import POINTS, STATUS_NAMES

# --- summary -----------------------------------------------------------------------------------

SUMMARY_UNITS: dict[str, str] = {
    "max": "m/s^2",  # points.<point>.max: floor lateral acceleration, max over the stretch
    "rms": "m/s^2",  # points.<point>.rms: its rms
    "level": "(m/s^2)^2/Hz",  # spectral_peaks.<point>[].level: PSD at the peak
    "nmv_y": "1",  # comfort.<point>: EN 12299 simplified lateral mean comfort N_MV
    "cc_y_max": "m/s^2",  # comfort.<point>: max continuous comfort C_Cy
    "wz_y": "1",  # comfort.<point>: Sperling's lateral ride index
    "y_over_q_2m_max": "1",  # safety: derailment quotient, 2 m sliding mean
    "y_over_q_limit": "1",
    "n_seeds": "1",
    "n_flange_contact": "1",
    "n_failed": "1",
}
"""Units of the summary's keys that do not carry their unit in their name (SI, or 1 for a
count or an index); every other quantity ends in its unit: ``_mm``, ``_kn``, ``_hz``, ``_kmh``."""


def _peaks(f, g) -> tuple[list[float], dict[str, list]]:
    """Peaks of the summed (3, nf) PSD ``g`` [Hz], and each point's peaks with their levels."""
    total = spectra.find_peaks(f, np.sum(g, axis=0), k=N_PEAKS)
    peaks_hz = sorted(round(float(x), 4) for x in total.frequency if math.isfinite(x))
    pk = spectra.find_peaks(f, g, k=N_PEAKS)
    per_point = {
        p: [
            {"frequency_hz": round(float(fr), 4), "level": float(lv)}
            for fr, lv in zip(pk.frequency[ip], pk.level[ip], strict=True)
            if math.isfinite(fr)
        ]
        for ip, p in enumerate(POINTS)
    }
    return peaks_hz, per_point


def summarise(
    result, *, segment_s: float = spectra.DEFAULT_SEGMENT_S, assessment=None
) -> dict[str, Any]:
    """Per-(quality, speed) statistics over seeds, as printed by ``railjax simulate --json``.

    Statistics are over the **non-diverged** seeds (``n_failed`` counts the others): median, 5th
    and 95th percentiles (numpy's linear interpolation) of the max and rms floor accelerations
    [m/s^2] at each point (:func:`railjax.analysis.stats.percentile_band`: non-finite values are
    left out too), and the median and 95th percentile of the max |u| per wheelset [mm] (same rule).
    ``spectral_peaks_hz`` lists, by increasing frequency, the peaks (0.3-20 Hz, 3 dB prominence,
    within 30 dB of the band's maximum, at most 5; rounded to 1e-4 Hz) of the seed-averaged PSD
    summed over the three points (the total floor vibration power); ``spectral_peaks`` gives each
    point's peaks with their levels [(m/s^2)^2/Hz]. Both are empty without series. Values that
    cannot be computed (every seed diverged) are ``None``.

    A sweep with varied parameters (``vary=``) adds ``"parameters": {name: value}`` [SI] to each
    run, ``"vary"`` (the design: kind, dims, values, units) and ``"grid"``
    (:func:`railjax.model.vary.nest_by_design`): one nesting level per varied parameter, keyed by
    the parameter's name and then by its value (shortest decimal), down to ``{"runs": [...]}`` of
    that set, e.g. ``grid["c_yc"]["15000"]["c_xc"]["25000"]["runs"]``; a list design gives a
    list of ``{name: value, ..., "runs": [...]}``.

    With ``assessment`` (:func:`railjax.studies.sweep_assessment.assess_sweep` of the same sweep),
    each run also has ``"comfort": {point: {"nmv_y", "cc_y_max", "wz_y"}}`` and ``"safety":
    {"sum_y_2m_max_kn", "prudhomme_limit_kn", "y_over_q_2m_max", "y_over_q_limit",
    "instability_rms_kn", "instability_limit_kn", "hunting_hz"}``, each quantity a band over the
    non-diverged seeds by the same rule
    (:meth:`railjax.studies.sweep_assessment.SweepAssessment.cell`; ``None`` where a window does not
    fit in the evaluated stretch), and the summary has ``"assessment_notes"`` (why quantities are
    missing).

    Returns:
        ``{"runs": [{"quality", "sigma_mm", "speed_kmh", "n_seeds", "points": {point: {"max":
        {"median", "p5", "p95"}, "rms": {...}}}, "wheelset_max_u_mm": {"median": [4], "p95":
        [4]}, "spectral_peaks_hz": [...], "spectral_peaks": {point: [{"frequency_hz",
        "level"}]}, "n_flange_contact", "n_failed", "status": ["ok" | "flange contact" |
        "diverged", one per seed]}, ...], "units": SUMMARY_UNITS}``, (set-,) quality-major
        order; ``units`` names the unit of every key without one in its name.
    """
    psd = None
    if result.series is not None:
        try:
            f, psd, _ = sweep_psd(result, segment_s=segment_s)
        except ValueError:
            psd = None
    design = getattr(result, "design", None)
    set_indices = list(np.ndindex(design.shape)) if design is not None else [()]
    runs, by_set = [], []
    for k, index in enumerate(set_indices):
        block = []
        for iq in range(len(result.qualities)):
            for iv in range(len(result.speeds_kmh)):
                cell = index + (iq, iv)
                run = _run_summary(result, cell, None if psd is None else (f, psd[cell]))
                if assessment is not None:
                    ok = ~np.asarray(result.metrics.diverged, bool)[cell]
                    run.update(assessment.cell(cell, where=ok))
                if design is not None:
                    run = {"parameters": design.set_values(k), **run}
                block.append(run)
        runs.extend(block)
        by_set.append(block)
    out: dict[str, Any] = {"runs": runs, "units": dict(SUMMARY_UNITS)}
    if assessment is not None:
        out["assessment_notes"] = list(assessment.notes)
    if design is not None:
        out["vary"] = design.settings()
        out["grid"] = nest_by_design(design, [{"runs": runs} for runs in by_set])
    return out


def _run_summary(result, cell: tuple[int, ...], spectrum) -> dict[str, Any]:
    """Statistics over the seeds of one (set..., quality, speed) cell."""
    m = result.metrics
    acc_max, acc_rms = np.asarray(m.acc_max, float)[cell], np.asarray(m.acc_rms, float)[cell]
    u_max = np.asarray(m.u_max, float)[cell]
    diverged = np.asarray(m.diverged, bool)[cell]
    ok = ~diverged
    points = {
        p: {
            "max": percentile_band(acc_max[:, ip], where=ok),
            "rms": percentile_band(acc_rms[:, ip], where=ok),
        }
        for ip, p in enumerate(POINTS)
    }
    u_mm = [finite_members(u_max[:, j] * 1e3, ok) for j in range(u_max.shape[-1])]
    peaks_hz, per_point = ([], {p: [] for p in POINTS}) if spectrum is None else _peaks(*spectrum)
    iq, iv = cell[-2], cell[-1]
    return {
        "quality": str(result.qualities[iq]),
        "sigma_mm": float(np.asarray(result.sigmas_m)[iq]) * 1e3,
        "speed_kmh": float(np.asarray(result.speeds_kmh, float)[iv]),
        "n_seeds": int(diverged.shape[-1]),
        "points": points,
        "wheelset_max_u_mm": {
            "median": [float(np.median(u)) if u.size else None for u in u_mm],
            "p95": [float(np.percentile(u, 95.0)) if u.size else None for u in u_mm],
        },
        "spectral_peaks_hz": peaks_hz,
        "spectral_peaks": per_point,
        "n_flange_contact": int(np.sum(np.asarray(m.flange_contact, bool)[cell])),
        "n_failed": int(np.sum(diverged)),
        "status": [STATUS_NAMES[int(k)] for k in np.asarray(m.status)[cell]],
    }
