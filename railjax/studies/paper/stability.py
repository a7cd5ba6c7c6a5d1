"""The paper study's running stability: the non-linear critical speed of its linear-geometry cars.

:func:`stability_section` runs :func:`railjax.studies.stability.stability` (brute force on ideal
track, docs/stability.md §2) for the reference car and, with it, the identified preset, over
:data:`SPEEDS_KMH` x :data:`AMPLITUDES_M` (one compiled program for both cars): the non-linear
critical speed, the linear one with the same creep law (Polach), the kind of bifurcation and the
cycle at the onset (``report["stability"]``, the section "Running stability" of ``report.md``).
The profile car is left out: its linear critical speed is near 80 km/h, where the stable step is a
quarter of this one's and each run four times the cost.
"""

from __future__ import annotations

import numpy as np

from railjax.studies.paper.config import StudyConfig
from railjax.studies.stability import stability

__all__ = ["AMPLITUDES_M", "SPEEDS_KMH", "stability_markdown", "stability_section"]

SPEEDS_KMH = tuple(np.linspace(200.0, 320.0, 25))
"""Speeds of the diagram [km/h], 5 km/h apart: around both cars' linear critical speeds (234 and
267 km/h with Polach), one grid so that both run through one compiled program."""
AMPLITUDES_M = (1e-3, 3e-3, 6e-3)
"""Disturbances [m]; 6 mm reaches the flange."""
DURATION_S = 20.0
"""Run length at the highest speed [s]."""
SMALL = {"speeds": (240.0, 300.0), "amplitudes": (1e-3, 6e-3), "duration_s": 5.0}
"""The test size: the reference car alone, two speeds, no refinement."""

_KEEP = (
    "nonlinear_critical_speed_kmh",
    "onset_bracket_kmh",
    "linear_critical_speed_kmh",
    "linear_critical_frequency_hz",
    "bifurcation",
    "cycle",
    "small_disturbance_onset_kmh",
)


def stability_section(cfg: StudyConfig) -> dict:
    """``report["stability"]``: per car, the critical speeds, the bifurcation and its cycle."""
    speeds = SMALL["speeds"] if cfg.small else SPEEDS_KMH
    amps = SMALL["amplitudes"] if cfg.small else AMPLITUDES_M
    duration = SMALL["duration_s"] if cfg.small else DURATION_S
    cars = {cfg.preset: cfg.params}
    if cfg.identified is not None and not cfg.small:
        cars[cfg.identified] = cfg.identified_params
    out = {}
    runs = {}
    for name, car in cars.items():
        cfg.log(f"paper: running stability of {name} ({len(speeds)} speeds x {len(amps)} "
                f"disturbances x {duration:g} s on ideal track)")  # fmt: skip
        res = stability(car, speeds, amps, duration_s=duration, refine=not cfg.small,
                        progress=False)  # fmt: skip
        doc = res.to_dict()
        out[name] = {k: doc[k] for k in _KEEP}
        # The decay test's text states its tolerance; the ratio itself is left out.
        runs = {k: r for k, r in doc["runs"].items() if k != "settle_tol"}
    return {
        "cars": out,
        "refined": not cfg.small,
        "speeds_kmh": [float(v) for v in speeds],
        "disturbances_mm": [float(np.round(a * 1e3, 9)) for a in amps],
        "runs": runs,
    }


def stability_markdown(report: dict) -> list[str]:
    """The section "Running stability" of ``report.md`` (none without ``report["stability"]``)."""
    sec = report.get("stability")
    if not sec:
        return []
    v = sec["speeds_kmh"]
    runs = sec["runs"]
    out = [
        "## Running stability (non-linear critical speed)\n",
        f"Brute force on ideal track (docs/stability.md §2): {len(v)} speeds from {v[0]:g} to "
        f"{v[-1]:g} km/h x disturbances of {', '.join(f'{a:g}' for a in sec['disturbances_mm'])} "
        f"mm (wheelsets and bogies displaced laterally), {runs['duration_s']:g} s runs, "
        f"{runs['creep_law']} creep law"
        + (", then a refinement batch below the first sustained motion" if sec["refined"] else "")
        + f". {runs['decay_test'][0].upper()}{runs['decay_test'][1:]}. The linear critical "
        "speed is the same creep law's at the centred state (Polach's one-sided slopes: "
        "docs/stability.md §4).\n",
        "| car | non-linear critical [km/h] | bracket [km/h] | linear critical [km/h] | kind | "
        "motion at the onset |",
        "|---|---|---|---|---|---|",
    ]
    for name, c in sec["cars"].items():
        lo, hi = c["onset_bracket_kmh"]
        v_nl = c["nonlinear_critical_speed_kmh"]
        v_lin = c["linear_critical_speed_kmh"]
        cyc = c["cycle"]
        bracket = "-" if hi is None else f"{'-' if lo is None else f'{lo:.1f}'}-{hi:.1f}"
        motion = (
            "-"
            if cyc is None
            else (f"{cyc['outcome']}, {cyc['amplitude_mm']:.2f} mm, {cyc['frequency_hz']:.2f} Hz")
        )
        out.append(
            f"| {name} | {'none' if v_nl is None else f'{v_nl:.1f}'} | {bracket} | "
            f"{'none' if v_lin is None else f'{v_lin:.1f}'} | {c['bifurcation'] or '-'} | "
            f"{motion} |"
        )
    return out + [""]
