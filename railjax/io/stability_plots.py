"""Figures of the running-stability study: the bifurcation diagram and hunting time histories."""

from __future__ import annotations

import numpy as np

from railjax.io.figure_base import new_axes

_MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def _sorted_rows(result, k: int):
    """Speeds, amplitudes [mm] and sustained flags of disturbance ``k``, grid and refinement."""
    batches = [b for b in (result.grid, result.refinement) if b is not None]
    v = np.concatenate([b.speeds_kmh for b in batches])
    amp = np.concatenate([b.amplitude_m[:, k] for b in batches]) * 1e3
    sus = np.concatenate([b.sustained[:, k] for b in batches])
    order = np.argsort(v)
    return v[order], amp[order], sus[order]


def plot_bifurcation(result, ax=None):
    """Final-window amplitude against speed, one line per disturbance (a :class:`StabilityResult`).

    Filled markers: sustained motion; open: decayed or decaying. The linear critical speed (dashed),
    the non-linear one (solid) and the half clearance (dotted) are marked.
    """
    ax = new_axes(ax)
    for k, a in enumerate(result.amplitudes_m):
        v, amp, sus = _sorted_rows(result, k)
        m = _MARKERS[k % len(_MARKERS)]
        (line,) = ax.plot(v, amp, "-", lw=0.8, alpha=0.6, label=f"disturbance {a * 1e3:g} mm")
        c = line.get_color()
        ax.plot(v[sus], amp[sus], m, color=c, ms=5)
        ax.plot(v[~sus], amp[~sus], m, color=c, ms=5, mfc="none")
    half = result.settings["half_clearance_m"] * 1e3
    ax.axhline(half, color="0.4", ls=":", lw=1.0, label=f"half clearance {half:g} mm")
    if result.linear.found:
        ax.axvline(result.linear.speed_kmh, color="tab:red", ls="--", lw=1.0,
                   label=f"linear critical {result.linear.speed_kmh:.1f} km/h")  # fmt: skip
    v_nl = result.nonlinear_critical_speed_kmh
    if np.isfinite(v_nl):
        ax.axvline(v_nl, color="k", lw=1.0,
                   label=f"non-linear critical {v_nl:.1f} km/h ({result.bifurcation})")  # fmt: skip
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("amplitude, max |u| over the final window [mm]")
    ax.set_ylim(bottom=0.0)
    s = result.settings
    ax.set_title(
        f"Bifurcation diagram on ideal track ({s['creep_law']}, {s['contact_geometry']} "
        f"geometry; {s['duration_s']:g} s runs; filled: sustained)",
        fontsize="medium",
    )
    ax.grid(alpha=0.3)
    # Beside the axes: the branches fill the upper left (flange) and the lower right.
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return ax


def plot_hunting(runs, *, half_clearance_m: float, zoom_s: float = 1.0, axes=None):
    """Wheelset displacements against time for each ``(label, SimulationResult)`` of ``runs``.

    One row per run: the whole run (its envelope) and, beside it, its last ``zoom_s`` seconds
    (the waveform). ``axes``: ``(n_runs, 2)``.
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(len(runs), 2, figsize=(11, 2.8 * len(runs)), squeeze=False,
                               width_ratios=(3, 1), sharey=True, layout="constrained")  # fmt: skip
    half = half_clearance_m * 1e3
    for (ax, ax_zoom), (label, res) in zip(axes, runs, strict=True):
        t = np.asarray(res.series.time)
        u = np.asarray(res.series.u) * 1e3
        tail = t >= t[-1] - zoom_s
        for j in range(u.shape[1]):
            ax.plot(t, u[:, j], lw=0.6, label=f"wheelset {j + 1}")
            ax_zoom.plot(t[tail], u[tail, j], lw=1.0)
        for a in (ax, ax_zoom):
            for s in (1.0, -1.0):
                a.axhline(s * half, color="0.4", ls=":", lw=0.8)
            a.grid(alpha=0.3)
        ax.set_ylabel("u [mm]")
        ax.set_title(label, fontsize="medium")
        ax_zoom.set_title(f"last {zoom_s:g} s", fontsize="medium")
    axes[0, 0].figure.legend(*axes[0, 0].get_legend_handles_labels(), fontsize="small",
                             ncols=4, loc="outside lower center")  # fmt: skip
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    return axes


def plot_ramp(ramp, *, nonlinear_critical_kmh: float | None = None, ax=None):
    """The speed ramp's envelope against the falling speed, one line per rate (a ``RampResult``)."""
    ax = new_axes(ax)
    for i, a in enumerate(ramp.rates_kmh_s):
        est = ramp.estimate_kmh[i]
        tail = f": dies at {est:.1f} km/h" if np.isfinite(est) else ""
        (line,) = ax.plot(ramp.speed_kmh[i], ramp.envelope_m[i] * 1e3, lw=1.2,
                          label=f"{a:g} km/h per s{tail}")  # fmt: skip
        if np.isfinite(est):
            ax.axvline(est, color=line.get_color(), ls=":", lw=1.0)
    if nonlinear_critical_kmh is not None and np.isfinite(nonlinear_critical_kmh):
        ax.axvline(nonlinear_critical_kmh, color="k", lw=1.0,
                   label=f"brute force: {nonlinear_critical_kmh:.1f} km/h")  # fmt: skip
    dead = ramp.settings["dead_amplitude_mm"]
    ax.axhline(dead, color="0.4", ls="--", lw=0.8, label=f"hunting dead below {dead:g} mm")
    ax.invert_xaxis()  # the speed falls: time runs left to right
    ax.set_xlabel("speed [km/h] (falling)")
    ax.set_ylabel(f"envelope of max |u| over {ramp.settings['envelope_s']:g} s [mm]")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Speed ramp on ideal track from the flange", fontsize="medium")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def plot_stability_map(smap, axes=None):
    """The non-linear critical speed beside the linear one over a ``vary`` grid of 1 or 2 names.

    One parameter: both against it on one axes. Two: two heat maps (non-linear, linear) over
    the grid, each with its own colour scale and contours.
    ``smap``: a :class:`railjax.studies.stability.StabilityMap`.
    """
    import matplotlib.pyplot as plt

    from railjax.io.study_plots import plot_metric_map
    from railjax.model.names import DESIGN_UNITS

    design = smap.design
    names = design.dims
    nl = np.asarray(smap.nonlinear_critical_speed_kmh, float)
    lin = np.where(smap.linear.found, smap.linear.speed_kmh, np.nan)
    if len(names) == 1:
        ax = axes if axes is not None else plt.subplots(figsize=(8, 5), layout="constrained")[1]
        x = design.axes[names[0]]
        ax.plot(x, nl, "o-", label="non-linear (brute force, ideal track)")
        ax.plot(x, lin, "s--", label=f"linear ({smap.settings['creep_law']})")
        ax.set_xlabel(f"{names[0]} [{DESIGN_UNITS[names[0]]}]")
        ax.set_ylabel("critical speed [km/h]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
        return ax
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    x, y = design.axes[names[0]], design.axes[names[1]]
    units = (DESIGN_UNITS[names[0]], DESIGN_UNITS[names[1]])
    for ax, z, what in ((axes[0], nl, "non-linear"), (axes[1], lin, "linear")):
        plot_metric_map(x, y, z, names=tuple(names), units=units,
                        label=f"{what} critical speed [km/h]", ax=ax)  # fmt: skip
        ax.set_title(f"{what} critical speed", fontsize="medium")
    return axes
