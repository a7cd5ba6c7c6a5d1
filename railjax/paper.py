"""The published study as a Monte Carlo: the reference car on QN1/QN2 track at 100 and 200 km/h.

The paper (Dumitriu 2016, Part II) runs the reference car over *one* synthetic alignment scaled to
QN2 for the 200 km/h class, at 100 and 200 km/h, and reports in its Table 2 the maximum and rms
floor lateral acceleration at the carbody centre and above each bogie. :func:`run_paper_study`
reproduces that scenario over many track realisations and reports, for each Table-2 cell, the
distribution over seeds (median and 5-95 % band) beside the paper's value:

1. one :func:`railjax.engine.sweep` over ``("QN1", "QN2") x (100, 200) km/h x seeds`` with time
   series kept (for the spectra and the displacement figures), with the **unmodified** preset;
2. the modal analysis of the linearised car (linear Kalker tangent, see :mod:`railjax.modes`) at
   both speeds and the linear critical speed, used to label the spectral peaks by the nearest mode;
3. optionally, a **sensitivity study**: QN2, both speeds, the first few seeds of the same
   realisations (common random numbers), changing one modelling choice or unknown at a time
   (equivalent conicity, friction, floor depth, accelerometer gravity term, creep law, a shorter
   evaluated record, the synthesised wavelength band). Each variant is compared with the
   reference on the *same seeds*. Nothing is tuned: the reference results stay those of the preset.

Outputs in ``out_dir``: ``report.md`` (tables beside the paper, the paper's qualitative claim
checked, one discussion line per Table-2 cell whose paper value lies outside the 5-95 % band),
``report.json`` (the same numbers, strict JSON: NaN written as ``null``), ``results.nc`` (the
reference sweep, :func:`railjax.results.save_dataset`) and PNG figures in the kind of the paper's
Figs 4-7 plus the Monte Carlo distributions of the Table-2 cells.

Sizes: the default (24 seeds x 1000 m, 8 seeds per sensitivity variant) takes a few minutes on two
CPU cores; ``small=True`` or the environment variable ``RAILJAX_SMALL=1`` selects 2 seeds x 60 m
for tests and the notebook.

Example:
    >>> from railjax.paper import run_paper_study
    >>> report = run_paper_study("report", small=True)  # doctest: +SKIP
    >>> report["acceleration"]["QN2"]["200"]["centre"]["rms"]["median"]  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from railjax import engine, spectra
from railjax.engine import POINTS
from railjax.options import ModelOptions
from railjax.params import VehicleParams, load_preset, to_dict, with_values
from railjax.track import D1_BAND_M

PRESET = "dumitriu2016"
QUALITIES = ("QN1", "QN2")
SPEEDS_KMH = (100.0, 200.0)
VMAX_KMH = 200.0
"""Speed class of the track quality levels (the paper: QN2 for a maximum speed of 200 km/h)."""
STATISTICS = ("max", "rms")
POINT_NAMES = {"centre": "carbody centre", "front": "above front bogie", "rear": "above rear bogie"}

DEFAULT_N_SEEDS = 24
DEFAULT_LENGTH_M = 1000.0
SMALL_N_SEEDS = 2
SMALL_LENGTH_M = 60.0
SENSITIVITY_SEEDS = 8
"""Seeds per sensitivity variant (the first seeds of the reference sweep)."""
SHORT_RECORD_M = 300.0
"""Evaluated length of the record-length variant [m] (half the length if that is shorter)."""
SAVE_RATE_HZ = 100.0
"""Least rate of the kept time series [Hz] (the 200 km/h runs get about twice that)."""
DX_M = 0.25
"""Track grid step [m] (the sweep's default)."""
MODE_MAX_HZ = 25.0
"""Modes above this frequency are not used to label spectral peaks (wheelset/creep modes)."""

PAPER_TABLE2: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "QN2": {
        "100": {
            "centre": {"max": 0.29, "rms": 0.08},
            "front": {"max": 0.28, "rms": 0.10},
            "rear": {"max": 0.38, "rms": 0.12},
        },
        "200": {
            "centre": {"max": 0.32, "rms": 0.09},
            "front": {"max": 0.40, "rms": 0.14},
            "rear": {"max": 0.44, "rms": 0.12},
        },
    }
}
"""Paper, Table 2: carbody lateral acceleration on QN2 track [m/s^2] (one realisation)."""
PAPER_SOURCE = (
    "M. Dumitriu, 'Numerical synthesis of the track alignment and applications. Part II', "
    "Transport Problems 11(2), 2016, Table 2"
)
PAPER_CLAIM = "the vibration level is lower at the carbody centre than above the bogies"


def _speed_key(v: float) -> str:
    return f"{float(v):g}"


def is_small() -> bool:
    """Whether the environment asks for the reduced size (``RAILJAX_SMALL=1``)."""
    return os.environ.get("RAILJAX_SMALL") == "1"


def study_size(
    n_seeds: int | None = None, length_m: float | None = None, *, small: bool = False
) -> tuple[int, float]:
    """``(n_seeds, length_m)`` of the study: explicit values win, else the default or small size."""
    small = small or is_small()
    if n_seeds is None:
        n_seeds = SMALL_N_SEEDS if small else DEFAULT_N_SEEDS
    if length_m is None:
        length_m = SMALL_LENGTH_M if small else DEFAULT_LENGTH_M
    return int(n_seeds), float(length_m)


# --- statistics -----------------------------------------------------------------------------


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def band(x) -> dict[str, float | None]:
    """Median, 5th and 95th percentile (numpy's linear rule) of a 1-D sample; None if empty."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": None, "p5": None, "p95": None}
    p5, med, p95 = np.percentile(x, [5.0, 50.0, 95.0])
    return {"median": float(med), "p5": float(p5), "p95": float(p95)}


def _cells(acc_max, acc_rms, ok) -> dict[str, dict[str, dict]]:
    """``{point: {stat: band}}`` from (n_seed, 3) arrays over the members ``ok`` (n_seed,)."""
    return {
        p: {"max": band(acc_max[ok, i]), "rms": band(acc_rms[ok, i])} for i, p in enumerate(POINTS)
    }


def _json_clean(obj: Any) -> Any:
    """Numpy scalars/arrays to Python, NaN/inf to None, tuples to lists (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_clean(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer | int):
        return int(obj)
    if isinstance(obj, np.floating | float):
        return _finite(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


# --- modal analysis and peak labels ---------------------------------------------------------


def _modal(params: VehicleParams, speeds_kmh) -> tuple[dict, dict]:
    from railjax.modes import find_critical_speed, modes_vs_speed

    res = modes_vs_speed(params, speeds_kmh)
    out = {}
    for v, ms in zip(speeds_kmh, res.mode_sets, strict=True):
        out[_speed_key(v)] = [
            {
                "frequency_hz": r["frequency_hz"],
                "damping_ratio": r["damping_ratio"],
                "dominant": r["dominant"],
                "dominant_dof": r["dominant_dof"],
            }
            for r in ms.records()
        ]
    cs = find_critical_speed(params)
    crit = {
        "speed_kmh": _finite(cs.speed_kmh) if cs.found else None,
        "found": bool(cs.found),
        "mode": cs.mode,
        "frequency_hz": _finite(cs.frequency_hz),
        "creep_law": "kalker (linear tangent at the centred point)",
    }
    return out, crit


def label_peaks(peaks_hz, mode_records: list[dict]) -> list[dict]:
    """Label each spectral peak [Hz] by the nearest (in frequency) mode below ``MODE_MAX_HZ``."""
    cand = [m for m in mode_records if m["frequency_hz"] <= MODE_MAX_HZ]
    out = []
    for f in peaks_hz:
        rec: dict[str, Any] = {"frequency_hz": float(f)}
        if cand:
            m = min(cand, key=lambda r: abs(r["frequency_hz"] - f))
            rec.update(
                mode=m["dominant"],
                mode_frequency_hz=m["frequency_hz"],
                mode_damping_ratio=m["damping_ratio"],
            )
        else:
            rec.update(mode=None, mode_frequency_hz=None, mode_damping_ratio=None)
        out.append(rec)
    return out


# --- sensitivity ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Variant:
    """One sensitivity variant: a single change from the reference run.

    Attributes:
        name: identifier (JSON key).
        label: short human label.
        values: parameter overrides by name (SI).
        include_gravity: floor acceleration as an accelerometer reads it.
        creep_law: ``"polach"`` (reference) or ``"kalker"``.
        short_record: evaluate a shorter stretch (:data:`SHORT_RECORD_M`).
        d1_band_only: synthesise only the D1 wavelengths (3-25 m) instead of the sweep's band.
        mechanism: why this change moves the accelerations (the physics, not the numbers).
    """

    name: str
    label: str
    values: tuple[tuple[str, float], ...] = ()
    include_gravity: bool = False
    creep_law: str = "polach"
    short_record: bool = False
    d1_band_only: bool = False
    mechanism: str = ""


VARIANTS = (
    Variant(
        "conicity_0.10", "conicity 0.10", (("conicity", 0.10),),
        mechanism="a lower equivalent conicity lengthens the kinematic wavelength and softens "
        "the bogie's guidance: less bogie-frequency input to the carbody, but larger wheelset "
        "excursions (other contact coefficients held at the preset)",
    ),
    Variant(
        "conicity_0.20", "conicity 0.20", (("conicity", 0.20),),
        mechanism="a higher equivalent conicity stiffens the guidance and brings the bogie "
        "hunting mode closer to instability (lower critical speed, less damping at 200 km/h)",
    ),
    Variant(
        "mu_0.25", "mu 0.25", (("mu", 0.25),),
        mechanism="lower friction saturates the Polach creep forces earlier, so large creepages "
        "(flange approach) transmit less force",
    ),
    Variant(
        "mu_0.45", "mu 0.45", (("mu", 0.45),),
        mechanism="higher friction keeps the creep forces nearer the linear (Kalker) slope",
    ),
    Variant(
        "h_floor_0", "h_floor 0 m", (("h_floor", 0.0),),
        mechanism="reading the acceleration at the centre-of-mass height removes the roll term "
        "h_floor * ddroll_c (the paper does not say at which height it reads)",
    ),
    Variant(
        "gravity", "with g*roll_c", include_gravity=True,
        mechanism="an accelerometer fixed to the floor also reads g * roll_c; with the "
        "carbody's roll in sway this component is of the same order as the kinematic one",
    ),
    Variant(
        "kalker", "linear Kalker", creep_law="kalker",
        mechanism="linear Kalker creep (no saturation, no spin reduction) instead of Polach",
    ),
    Variant(
        "short_record", "short record", short_record=True,
        mechanism="the maximum of a random signal grows with the record length (more cycles, "
        "more chances of a large peak); the mean square does not in expectation, but over a short "
        "record the long-wavelength (carbody) content is sampled by few cycles, so the spread "
        "of the rms grows and its median falls. The paper's record length is unknown",
    ),
    Variant(
        "d1_band", "3-25 m band", d1_band_only=True,
        mechanism="the track is synthesised only in the D1 band 3-25 m (same sigma): the long "
        "wavelengths 25-120 m that excite the carbody sway and yaw modes (0.5-1.2 Hz: 25-120 m "
        "at 100-200 km/h) are removed. The carbody yaw (0.78 Hz: 36-71 m) is read only above "
        "the bogies (x * ddyaw_c), hence the larger effect there than at the centre. The "
        "paper's synthesised band is unknown",
    ),
)  # fmt: skip
"""The sensitivity variants, one change each."""


def _run_variant(var: Variant, params, seeds, length_m, short_m, progress) -> engine.Metrics:
    """Metrics shaped (n_speed, n_seed, ...) for QN2 at both speeds."""
    p = with_values(params, **dict(var.values)) if var.values else params
    options = ModelOptions(creep_law=var.creep_law)
    length = short_m if var.short_record else length_m
    band = D1_BAND_M if var.d1_band_only else (1.0, 120.0)
    res = engine.sweep(
        p,
        speeds_kmh=SPEEDS_KMH,
        qualities=("QN2",),
        vmax_kmh=VMAX_KMH,
        n_seeds=len(seeds),
        seed0=int(seeds[0]),
        length_m=length,
        dx_m=DX_M,
        lambda_min_m=band[0],
        lambda_max_m=band[1],
        options=options,
        include_gravity=var.include_gravity,
        progress=progress,
    )
    return jax.tree_util.tree_map(lambda a: a[0], res.metrics)


def _metrics_summary(m, iv_axis=True) -> dict:
    """``{speed: {"cells": {point: {stat: band}}, "n_flange_contact", "n_failed"}}``."""
    out = {}
    for iv, v in enumerate(SPEEDS_KMH):
        ok = ~np.asarray(m.diverged[iv], bool)
        out[_speed_key(v)] = {
            "cells": _cells(np.asarray(m.acc_max[iv]), np.asarray(m.acc_rms[iv]), ok),
            "n_flange_contact": int(np.sum(m.flange_contact[iv])),
            "n_failed": int(np.sum(m.diverged[iv])),
            "u_max_mm_median": np.median(np.asarray(m.u_max[iv])[ok], axis=0) * 1e3
            if ok.any()
            else [None] * 4,
        }
    return out


def _sensitivity(params, ref_metrics, n_seeds, length_m, short_m, progress, log) -> dict:
    """Run every variant on the first ``n_seeds`` seeds of QN2; baseline from the reference."""
    iq = QUALITIES.index("QN2")
    seeds = np.arange(n_seeds)
    base = jax.tree_util.tree_map(lambda a: np.asarray(a)[iq, :, :n_seeds], ref_metrics)
    out = {
        "quality": "QN2",
        "n_seeds": int(n_seeds),
        "seeds": seeds.tolist(),
        "length_m": float(length_m),
        "short_record_m": float(short_m),
        "note": "one change at a time from the unmodified preset; the baseline is the reference "
        "sweep restricted to the same seeds (common random numbers)",
        "baseline": _metrics_summary(base),
        "variants": [],
    }
    for var in VARIANTS:
        t0 = time.perf_counter()
        log(f"paper: sensitivity {var.label}")
        m = _run_variant(var, params, seeds, length_m, short_m, progress)
        change: dict[str, Any] = dict(var.values)
        if var.include_gravity:
            change["include_gravity"] = True
        if var.creep_law != "polach":
            change["creep_law"] = var.creep_law
        if var.short_record:
            change["length_m"] = float(short_m)
        if var.d1_band_only:
            change["lambda_band_m"] = list(D1_BAND_M)
        out["variants"].append(
            {
                "name": var.name,
                "label": var.label,
                "change": change,
                "mechanism": var.mechanism,
                "results": _metrics_summary(m),
                "elapsed_s": time.perf_counter() - t0,
            }
        )
    return out


# --- comparison with the paper --------------------------------------------------------------


def compare_with_paper(acceleration: dict) -> list[dict]:
    """One record per Table-2 cell: the paper's value against the Monte Carlo band."""
    rows = []
    for q, by_speed in PAPER_TABLE2.items():
        for v, by_point in by_speed.items():
            for p in POINTS:
                for s in STATISTICS:
                    paper = by_point[p][s]
                    b = acceleration[q][v][p][s]
                    if b["median"] is None:
                        position = "unknown"
                    elif paper < b["p5"]:
                        position = "below"
                    elif paper > b["p95"]:
                        position = "above"
                    else:
                        position = "inside"
                    rows.append(
                        {
                            "quality": q,
                            "speed": v,
                            "point": p,
                            "statistic": s,
                            "paper": paper,
                            **b,
                            "position": position,
                            "inside": position == "inside",
                            "median_over_paper": None
                            if b["median"] is None
                            else b["median"] / paper,
                        }
                    )
    return rows


def check_claim(acceleration: dict, metrics, iq: int) -> dict:
    """The paper's claim (centre lower than above both bogies) in medians and per seed."""
    out = {"claim": PAPER_CLAIM, "by_speed": {}}
    for iv, v in enumerate(SPEEDS_KMH):
        key = _speed_key(v)
        ok = ~np.asarray(metrics.diverged[iq, iv], bool)
        rec = {}
        for s, field in (("max", "acc_max"), ("rms", "acc_rms")):
            a = np.asarray(getattr(metrics, field))[iq, iv, ok]  # (n_ok, 3)
            cells = acceleration["QN2"][key]
            med = [cells[p][s]["median"] for p in POINTS]
            holds = None if None in med else bool(med[0] < med[1] and med[0] < med[2])
            frac = float(np.mean((a[:, 0] < a[:, 1]) & (a[:, 0] < a[:, 2]))) if a.size else None
            paper = PAPER_TABLE2["QN2"][key]
            rec[s] = {
                "holds_for_medians": holds,
                "fraction_of_seeds": frac,
                "holds_in_paper_table": bool(
                    paper["centre"][s] < paper["front"][s] and paper["centre"][s] < paper["rear"][s]
                ),
            }
        out["by_speed"][key] = rec
    return out


def _variant_effects(sens: dict, cell: dict) -> list[dict]:
    """Effect of each variant on one cell, sorted by how close it brings the median to the paper."""
    v, p, s, paper = cell["speed"], cell["point"], cell["statistic"], cell["paper"]
    base = sens["baseline"][v]["cells"][p][s]
    effects = []
    for var in sens["variants"]:
        b = var["results"][v]["cells"][p][s]
        if b["median"] is None or base["median"] is None:
            continue
        err_base = abs(math.log(base["median"] / paper))
        err_var = abs(math.log(b["median"] / paper))
        effects.append(
            {
                "name": var["name"],
                "label": var["label"],
                "median": b["median"],
                "p5": b["p5"],
                "p95": b["p95"],
                "change_pct": 100.0 * (b["median"] / base["median"] - 1.0),
                "toward_paper": err_var < err_base,
                "closes_gap_pct": 100.0 * (1.0 - err_var / err_base) if err_base > 0 else 0.0,
                "paper_inside": bool(b["p5"] <= paper <= b["p95"]),
                "mechanism": var["mechanism"],
            }
        )
    effects.sort(key=lambda e: -e["closes_gap_pct"])
    return effects


# --- figures --------------------------------------------------------------------------------


def _figures(result, report, params, out_dir: Path) -> dict[str, str]:
    from matplotlib.figure import Figure

    from railjax import plotting
    from railjax.results import evaluated_samples, sweep_psd

    files = {}
    clearance = float(np.asarray(params.track.clearance))
    m, s = result.metrics, result.series
    iq = list(result.qualities).index("QN2")
    speeds = [float(v) for v in result.speeds_kmh]
    iv200 = speeds.index(200.0)
    keep = evaluated_samples(result.plan, np.asarray(s.acc).shape[3])
    div = np.asarray(m.diverged, bool)

    def first_ok(iq_, iv_):
        ok = np.flatnonzero(~div[iq_, iv_])
        return int(ok[0]) if ok.size else 0

    def save(fig, name):
        path = out_dir / name
        fig.savefig(path, dpi=110)
        files[name[:-4]] = str(path)

    # Fig 4: wheelset displacement at 200 km/h (QN2, first seed).
    n = first_ok(iq, iv200)
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = plotting.plot_wheelset_displacement(
        np.asarray(s.distance)[iq, iv200, n], np.asarray(s.u)[iq, iv200, n],
        clearance_m=clearance, ax=fig.add_subplot(),
    )  # fmt: skip
    d = np.asarray(s.distance)[iq, iv200, n]
    ax.axvspan(d[keep][0], d[keep][-1], color="0.92", zorder=0)
    ax.set_title(f"QN2, 200 km/h, seed {int(result.seeds[n])}: wheelset/track displacement")
    save(fig, "fig4_wheelset_displacement_200kmh.png")

    # Fig 6 (paper's order kept by name): max displacement per wheelset, both qualities/speeds.
    fig = Figure(figsize=(9, 6), layout="constrained")
    axes = fig.subplots(len(result.qualities), len(speeds), squeeze=False, sharey=True)
    for a, q in enumerate(result.qualities):
        for b, v in enumerate(speeds):
            ax = plotting.plot_max_displacement(
                np.asarray(m.u_max)[a, b][~div[a, b]], clearance_m=clearance, ax=axes[a, b]
            )
            ax.set_title(f"{q}, {v:g} km/h", fontsize="medium")
    save(fig, "fig6_max_wheelset_displacement.png")

    # Fig 5: floor accelerations at both speeds (QN2, first seed of each).
    fig = Figure(figsize=(9, 6), layout="constrained")
    axes = fig.subplots(len(speeds), 1, squeeze=False)[:, 0]
    for b, v in enumerate(speeds):
        n = first_ok(iq, b)
        ax = plotting.plot_floor_acceleration(
            np.asarray(s.time)[iq, b, n][keep], np.asarray(s.acc)[iq, b, n][keep], ax=axes[b]
        )
        ax.set_title(f"QN2, {v:g} km/h, seed {int(result.seeds[n])}", fontsize="medium")
    save(fig, "fig5_floor_acceleration.png")

    # Fig 7: spectra at 200 km/h, peaks labelled by the nearest mode.
    f, psd, _ = sweep_psd(result)
    fig = Figure(figsize=(10, 4.5 * len(result.qualities)), layout="constrained")
    axes = fig.subplots(len(result.qualities), 1, squeeze=False)[:, 0]
    for a, q in enumerate(result.qualities):
        ax = axes[a]
        g = psd[a, iv200]
        if not np.any(np.isfinite(g)):
            ax.set_title(f"{q}, 200 km/h: no spectrum")
            continue
        plotting.plot_spectrum(f, g, ax=ax)
        for pk in report["spectral_peaks_hz"][q]["200"]:
            ax.axvline(pk["frequency_hz"], color="0.5", ls=":", lw=0.8)
            ax.text(
                pk["frequency_hz"], 0.98, f" {pk['frequency_hz']:.2f} Hz: {pk['mode'] or '?'}",
                rotation=90, va="top", ha="left", fontsize="x-small",
                transform=ax.get_xaxis_transform(),
            )  # fmt: skip
        ax.set_xscale("log")
        n_ok = int((~div[a, iv200]).sum())
        ax.set_title(f"{q}, 200 km/h: PSD averaged over {n_ok} seeds (peaks: nearest mode)")
    save(fig, "fig7_spectra_200kmh.png")

    # Monte Carlo distributions of the Table-2 cells with the paper's value.
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, len(speeds), squeeze=False)
    for r, (stat, field) in enumerate((("max", "acc_max"), ("rms", "acc_rms"))):
        for b, v in enumerate(speeds):
            ax = axes[r, b]
            ok = ~div[iq, b]
            data = np.asarray(getattr(m, field))[iq, b][ok]  # (n_ok, 3)
            pos = np.arange(1, len(POINTS) + 1)
            if data.shape[0]:
                ax.boxplot(data, positions=pos, widths=0.5, whis=(5, 95))
                for i in range(len(POINTS)):
                    jitter = pos[i] + 0.12 * (np.linspace(-1, 1, data.shape[0]))
                    ax.plot(jitter, data[:, i], ".", color="C0", ms=3, alpha=0.6)
            paper = [PAPER_TABLE2["QN2"][_speed_key(v)][p][stat] for p in POINTS]
            ax.plot(pos, paper, "rX", ms=10, label="paper, Table 2")
            ax.set_xticks(pos, [POINT_NAMES[p] for p in POINTS], fontsize="small")
            ax.set_ylabel(f"{stat} lateral acceleration [m/s²]")
            ax.set_ylim(bottom=0)
            ax.set_title(f"QN2, {v:g} km/h: {stat} over {int(ok.sum())} seeds (whiskers 5-95 %)")
            ax.legend(loc="lower right", fontsize="small")
    save(fig, "fig_table2_distributions.png")

    # Sensitivity: median of each cell per variant, relative to the same-seed baseline.
    sens = report.get("sensitivity")
    if sens:
        fig = Figure(figsize=(11, 5), layout="constrained")
        ax = fig.add_subplot()
        cells = [(v, p, st) for v in ("100", "200") for st in STATISTICS for p in POINTS]
        x = np.arange(len(cells))
        for k, var in enumerate(sens["variants"]):
            y = [
                _ratio(var["results"][v]["cells"][p][st], sens["baseline"][v]["cells"][p][st])
                for v, p, st in cells
            ]
            ax.plot(x, y, "o-", lw=0.8, ms=4, label=var["label"], color=f"C{k % 10}")
        paper = [
            _ratio({"median": PAPER_TABLE2["QN2"][v][p][st]}, sens["baseline"][v]["cells"][p][st])
            for v, p, st in cells
        ]
        ax.plot(x, paper, "kX", ms=10, label="paper")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xticks(x, [f"{v} {st}\n{p}" for v, p, st in cells], fontsize="x-small")
        ax.set_ylabel("median / reference median (same seeds)")
        ax.set_title(f"QN2 sensitivity, {sens['n_seeds']} seeds per variant")
        ax.legend(fontsize="x-small", ncol=3)
        save(fig, "fig_sensitivity.png")
    return files


def _ratio(b, base) -> float:
    if b.get("median") is None or base.get("median") in (None, 0.0):
        return math.nan
    return b["median"] / base["median"]


# --- report.md ------------------------------------------------------------------------------


def _f(x, nd: int = 3) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _bandstr(b: dict) -> str:
    if b["median"] is None:
        return "(all failed)"
    return f"{b['median']:.3f} [{b['p5']:.3f}, {b['p95']:.3f}]"


def cell_name(c: dict) -> str:
    """``"QN2 100 km/h, carbody centre, max"``: the name of a Table-2 cell record."""
    return f"{c['quality']} {c['speed']} km/h, {POINT_NAMES[c['point']]}, {c['statistic']}"


def render_markdown(report: dict) -> str:
    """The report as Markdown (the tables beside the paper and the discussion)."""
    st = report["settings"]
    acc = report["acceleration"]
    L = []
    w = L.append
    w("# The published study (Dumitriu 2016, Part II) as a Monte Carlo\n")
    w(
        f"Reference car (preset `{st['preset']}`, unmodified), tangent track with the ORE B176 "
        f"alignment scaled to UIC 518 levels for the {st['vmax_kmh']:g} km/h class "
        f"(QN1 sigma = {st['sigmas_mm']['QN1']:.2f} mm, QN2 sigma = {st['sigmas_mm']['QN2']:.2f} "
        f"mm in the D1 band 3-25 m; synthesised wavelengths {st['lambda_band_m'][0]:g}-"
        f"{st['lambda_band_m'][1]:g} m), {st['n_seeds']} track realisations x "
        f"{st['length_m']:g} m evaluated after a {st['lead_in_m']:g} m lead-in, at "
        f"{', '.join(f'{v:g}' for v in st['speeds_kmh'])} km/h. Creep law "
        f"{st['options']['creep_law']}, floor depth h_floor = {st['preset_values']['h_floor']:g} m "
        f"below the carbody centre of mass, kinematic floor acceleration "
        f"(gravity term g*roll_c {'included' if st['include_gravity'] else 'not included'}). "
        f"Conicity {st['preset_values']['conicity']:g}, mu {st['preset_values']['mu']:g}. "
        f"Statistics over the non-diverged seeds: median [5 %, 95 %] (numpy linear percentiles).\n"
    )
    w(
        "The paper's values come from one track realisation of unstated length, so each of them "
        "is one draw from a distribution like the bands below. The reference results are those "
        "of the unmodified preset; no parameter was changed to fit the paper. The sensitivity "
        "runs change one thing at a time and are reported as such.\n"
    )
    w("## Floor lateral acceleration on QN2 track beside the paper's Table 2 [m/s²]\n")
    w(
        "Each cell: paper | Monte Carlo median [p5, p95]; `*` marks a paper value outside "
        "the band.\n"
    )
    w("| speed | quantity | " + " | ".join(POINT_NAMES[p] for p in POINTS) + " |")
    w("|---|---|" + "---|" * len(POINTS))
    comp = {(c["speed"], c["point"], c["statistic"]): c for c in report["comparison"]}
    for v in PAPER_TABLE2["QN2"]:
        for s in STATISTICS:
            cells = []
            for p in POINTS:
                c = comp[(v, p, s)]
                mark = "" if c["inside"] else " *"
                cells.append(f"{c['paper']:.2f}{mark} \\| {_bandstr(acc['QN2'][v][p][s])}")
            w(f"| {v} km/h | {'maximum' if s == 'max' else 'rms'} | " + " | ".join(cells) + " |")
    n_out = sum(not c["inside"] for c in report["comparison"])
    w(f"\n{n_out} of {len(report['comparison'])} paper values lie outside the 5-95 % band.\n")

    w("## QN1 track [m/s²] (no Table-2 values to compare)\n")
    w("| speed | quantity | " + " | ".join(POINT_NAMES[p] for p in POINTS) + " |")
    w("|---|---|" + "---|" * len(POINTS))
    for v in acc["QN1"]:
        for s in STATISTICS:
            row = [_bandstr(acc["QN1"][v][p][s]) for p in POINTS]
            w(f"| {v} km/h | {'maximum' if s == 'max' else 'rms'} | " + " | ".join(row) + " |")
    w("")

    w("## Wheelset displacement and run status\n")
    w(
        f"Max |u| per wheelset [mm], median (p95); flange contact at |u| = sigma/2 = "
        f"{report['half_clearance_mm']:g} mm.\n"
    )
    w("| quality | speed | wheelset 1 | 2 | 3 | 4 | flange contact | failed |")
    w("|---|---|---|---|---|---|---|---|")
    for q in acc:
        for v in acc[q]:
            u = report["wheelset_max_u_mm"][q][v]
            cols = [f"{_f(a, 2)} ({_f(b, 2)})" for a, b in zip(u["median"], u["p95"], strict=True)]
            w(
                f"| {q} | {v} km/h | " + " | ".join(cols) + f" | {report['n_flange_contact'][q][v]}"
                f"/{report['n_seeds']} | {report['n_failed'][q][v]}/{report['n_seeds']} |"
            )
    w("")

    w("## The paper's claim: lower vibration at the carbody centre than above the bogies\n")
    w(
        f"The paper states that, in this scenario, {PAPER_CLAIM}. Checked on the medians and "
        "seed by seed (centre below both bogie points):\n"
    )
    for v, rec in report["claim_centre_lower"]["by_speed"].items():
        for s in STATISTICS:
            r = rec[s]
            verdict = {True: "holds", False: "does not hold", None: "cannot be checked"}[
                r["holds_for_medians"]
            ]
            frac = (
                "-" if r["fraction_of_seeds"] is None else f"{100 * r['fraction_of_seeds']:.0f} %"
            )
            w(
                f"- QN2, {v} km/h, {s}: {verdict} for the medians; centre below both bogie points "
                f"in {frac} of the seeds; in the paper's own table: "
                f"{'yes' if r['holds_in_paper_table'] else 'no'}."
            )
    w("")

    w("## Modes of the linearised car and spectral peaks\n")
    cs = report["critical_speed_kmh"]
    cm = report["critical_mode"]
    if cs is None:
        w("No linear critical speed found up to 600 km/h.\n")
    else:
        w(
            f"Linear critical speed {cs:.0f} km/h ({cm['mode']}, {cm['frequency_hz']:.2f} Hz; "
            f"linear Kalker tangent at the centred point).\n"
        )
    w("| speed | f [Hz] | damping ratio | mode |")
    w("|---|---|---|---|")
    for v, recs in report["modes"].items():
        for r in recs:
            if r["frequency_hz"] <= MODE_MAX_HZ:
                w(f"| {v} km/h | {r['frequency_hz']:.3f} | {r['damping_ratio']:.3f} | "
                  f"{r['dominant']} |")  # fmt: skip
    w("\nPeaks of the seed-averaged floor-acceleration PSD (sum of the three points), labelled by "
      "the nearest mode in frequency (a peak can also be a track-input or wheelbase-filter "
      "feature):\n")  # fmt: skip
    for q, by_v in report["spectral_peaks_hz"].items():
        for v, pks in by_v.items():
            txt = "; ".join(
                f"{p['frequency_hz']:.2f} Hz ({p['mode']} {_f(p['mode_frequency_hz'], 2)} Hz)"
                for p in pks
            )
            w(f"- {q}, {v} km/h: {txt or 'none found'}")
    w("")

    sens = report.get("sensitivity")
    if sens:
        w("## Sensitivity runs (QN2)\n")
        w(
            f"{sens['n_seeds']} seeds per variant (the first seeds of the reference sweep, same "
            f"track realisations), one change each; `ref` is the reference on the same seeds. "
            f"Medians [m/s²]; the record-length variant evaluates {sens['short_record_m']:g} m.\n"
        )
        cells = [(v, p, s) for v in ("100", "200") for s in STATISTICS for p in POINTS]
        head = [f"{v} {s} {p}" for v, p, s in cells]
        w("| variant | " + " | ".join(head) + " | flange (100/200) |")
        w("|---|" + "---|" * (len(cells) + 1))
        rows = [("ref", sens["baseline"])] + [(x["label"], x["results"]) for x in sens["variants"]]
        rows.insert(0, ("paper", None))
        for name, res in rows:
            if res is None:
                vals = [f"{PAPER_TABLE2['QN2'][v][p][s]:.2f}" for v, p, s in cells]
                w(f"| {name} | " + " | ".join(vals) + " | - |")
                continue
            vals = [_f(res[v]["cells"][p][s]["median"]) for v, p, s in cells]
            fl = f"{res['100']['n_flange_contact']}/{res['200']['n_flange_contact']}"
            w(f"| {name} | " + " | ".join(vals) + f" | {fl} |")
        w("\nWhat each variant changes and why it matters:\n")
        for x in sens["variants"]:
            w(f"- **{x['label']}** (`{json.dumps(x['change'])}`): {x['mechanism']}.")
        w("")

    w("## Discussion of the paper values outside the 5-95 % band\n")
    outside = [c for c in report["comparison"] if not c["inside"]]
    if not outside:
        w("Every paper value of Table 2 lies inside the Monte Carlo 5-95 % band.\n")
    for c in outside:
        w(_discussion_line(c, sens))
    w("")
    w(
        "General remarks. The bands are those of single realisations of "
        f"{st['length_m']:g} m; a value just outside them is what one realisation of another "
        "length or band would give, so the comparison is about systematic offsets (several "
        "cells off in the same direction), which point to a modelling choice or an unknown of "
        "the paper (conicity, floor height, accelerometer gravity term, synthesised wavelength "
        "band and record length), not to a single cell.\n"
    )
    return "\n".join(L) + "\n"


def _discussion_line(c: dict, sens: dict | None) -> str:
    head = (
        f"- **{cell_name(c)}**: paper {c['paper']:.2f} m/s² is {c['position']} the band "
        f"[{_f(c['p5'])}, {_f(c['p95'])}] (median {_f(c['median'])}, median/paper "
        f"{_f(c['median_over_paper'], 2)})."
    )
    if not sens:
        return head + " No sensitivity runs were made (run with sensitivity to attribute it)."
    effects = _variant_effects(sens, c)
    toward = [e for e in effects if e["toward_paper"]]
    if not toward:
        return head + (
            " None of the variants moves the median toward the paper; the gap is not explained "
            "by the choices tested (it may be the paper's single realisation or a model difference "
            "not swept here)."
        )
    best = toward[0]
    parts = [
        f"{e['label']} {e['change_pct']:+.0f} % (median {e['median']:.3f}"
        + (", paper inside its band)" if e["paper_inside"] else ")")
        for e in toward[:3]
    ]
    away = [e for e in effects if not e["toward_paper"] and abs(e["change_pct"]) >= 5.0][:2]
    txt = head + " Toward the paper (vs the same-seed reference): " + "; ".join(parts) + "."
    txt += f" Largest effect: {best['label']}, closing {best['closes_gap_pct']:.0f} % of the "
    txt += f"(log) gap: {best['mechanism']}."
    if away:
        txt += " Away from it: " + "; ".join(f"{e['label']} {e['change_pct']:+.0f} %" for e in away)
        txt += "."
    return txt


# --- the study ------------------------------------------------------------------------------


def run_paper_study(
    out_dir: str | os.PathLike = "report",
    *,
    n_seeds: int | None = None,
    length_m: float | None = None,
    params: VehicleParams | None = None,
    sensitivity: bool = True,
    progress: bool = False,
    small: bool = False,
    figures: bool = True,
) -> dict:
    """Run the paper's scenario as a Monte Carlo and write the report files.

    Args:
        out_dir: directory for ``report.md``, ``report.json``, ``results.nc`` and the figures
            (created if missing).
        n_seeds: track realisations (default 24; 2 with ``small``).
        length_m: evaluated length per run [m] (default 1000; 60 with ``small``).
        params: vehicle parameters (default: the unmodified ``dumitriu2016`` preset).
        sensitivity: also run the one-change-at-a-time sensitivity variants (QN2, both speeds,
            ``min(8, n_seeds)`` seeds; 2 with ``small``).
        progress: stage lines and progress bars on stderr.
        small: test size (also selected by the environment variable ``RAILJAX_SMALL=1``).
        figures: write the PNG figures.

    Returns:
        The report dict (also written to ``report.json``; see the module docstring), with
        ``files`` naming the paths written.

    Raises:
        railjax.engine.ConfigError: invalid size (``n_seeds < 1``, ``length_m <= 0``).
    """
    t_start = time.perf_counter()
    small = small or is_small()
    n_seeds, length_m = study_size(n_seeds, length_m, small=small)
    if n_seeds < 1:
        raise engine.ConfigError(f"n_seeds must be at least 1, got {n_seeds}")
    if not (math.isfinite(length_m) and length_m > 0):
        raise engine.ConfigError(f"length_m must be positive, got {length_m:g}")
    params = load_preset(PRESET) if params is None else params
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        if progress:
            print(msg, file=sys.stderr, flush=True)

    timing: dict[str, float] = {}
    from railjax.results import save_dataset, summarise, sweep_to_dataset

    # 1. The reference Monte Carlo, one sweep.
    t0 = time.perf_counter()
    log(f"paper: sweep {len(QUALITIES)} x {len(SPEEDS_KMH)} x {n_seeds} seeds x {length_m:g} m")
    result = engine.sweep(
        params,
        speeds_kmh=SPEEDS_KMH,
        qualities=QUALITIES,
        vmax_kmh=VMAX_KMH,
        n_seeds=n_seeds,
        length_m=length_m,
        dx_m=DX_M,
        save_rate_hz=SAVE_RATE_HZ,
        progress=progress,
    )
    timing["sweep_s"] = time.perf_counter() - t0

    # 2. Modal analysis at both speeds and the linear critical speed.
    t0 = time.perf_counter()
    log("paper: modal analysis")
    modes_by_speed, crit = _modal(params, SPEEDS_KMH)
    timing["modes_s"] = time.perf_counter() - t0

    summary = summarise(result)
    m = result.metrics
    acceleration: dict = {}
    peaks: dict = {}
    u_max: dict = {}
    n_flange: dict = {}
    n_failed: dict = {}
    for run in summary["runs"]:
        q, v = run["quality"], _speed_key(run["speed_kmh"])
        acceleration.setdefault(q, {})[v] = run["points"]
        peaks.setdefault(q, {})[v] = label_peaks(run["spectral_peaks_hz"], modes_by_speed[v])
        u_max.setdefault(q, {})[v] = run["wheelset_max_u_mm"]
        n_flange.setdefault(q, {})[v] = run["n_flange_contact"]
        n_failed.setdefault(q, {})[v] = run["n_failed"]

    settings = {
        "preset": PRESET,
        "n_seeds": n_seeds,
        "seed0": 0,
        "length_m": length_m,
        "lead_in_m": result.settings["lead_in_m"],
        "step_m": result.plan.step_m,
        "dx_m": DX_M,
        "save_rate_hz": SAVE_RATE_HZ,
        "speeds_kmh": list(SPEEDS_KMH),
        "qualities": list(QUALITIES),
        "vmax_kmh": VMAX_KMH,
        "sigmas_mm": {q: s * 1e3 for q, s in zip(QUALITIES, result.sigmas_m, strict=True)},
        "lambda_band_m": [result.settings["lambda_min_m"], result.settings["lambda_max_m"]],
        "psd_segment_s": spectra.DEFAULT_SEGMENT_S,
        "options": result.settings["options"],
        "include_gravity": result.settings["include_gravity"],
        "small": bool(small),
        "preset_values": to_dict(params),
    }
    report: dict[str, Any] = {
        "title": "railjax paper study: Dumitriu 2016 Part II as a Monte Carlo",
        "acceleration": acceleration,
        "comparison": compare_with_paper(acceleration),
        "claim_centre_lower": check_claim(acceleration, m, QUALITIES.index("QN2")),
        "spectral_peaks_hz": peaks,
        "wheelset_max_u_mm": u_max,
        "half_clearance_mm": 0.5 * float(np.asarray(params.track.clearance)) * 1e3,
        "n_seeds": n_seeds,
        "n_flange_contact": n_flange,
        "n_failed": n_failed,
        "modes": modes_by_speed,
        "critical_speed_kmh": crit["speed_kmh"],
        "critical_mode": crit,
        "paper": {
            "source": PAPER_SOURCE,
            "table2": PAPER_TABLE2,
            "units": "m/s^2",
            "claim": PAPER_CLAIM,
            "note": "one track realisation of unstated length",
        },
        "sensitivity": None,
        "settings": settings,
    }

    # 3. Sensitivity variants on the first seeds.
    if sensitivity:
        t0 = time.perf_counter()
        n_sens = min(SMALL_N_SEEDS if small else SENSITIVITY_SEEDS, n_seeds)
        short_m = min(SHORT_RECORD_M, 0.5 * length_m)
        report["sensitivity"] = _sensitivity(params, m, n_sens, length_m, short_m, progress, log)
        timing["sensitivity_s"] = time.perf_counter() - t0

    # 4. Files.
    t0 = time.perf_counter()
    files = {
        "report_md": str(out_dir / "report.md"),
        "report_json": str(out_dir / "report.json"),
        "results_nc": str(out_dir / "results.nc"),
    }
    save_dataset(sweep_to_dataset(result, params), out_dir / "results.nc")
    if figures:
        files.update(_figures(result, report, params, out_dir))
    timing["files_s"] = time.perf_counter() - t0
    timing["total_s"] = time.perf_counter() - t_start
    report["timing_s"] = timing
    report["files"] = files
    report = _json_clean(report)
    (out_dir / "report.md").write_text(render_markdown(report))
    text = json.dumps(report, indent=1, allow_nan=False)
    tmp = out_dir / ".report.json.tmp"
    tmp.write_text(text + "\n")
    os.replace(tmp, out_dir / "report.json")
    log(f"paper: wrote {out_dir} in {timing['total_s']:.0f} s")
    return report
