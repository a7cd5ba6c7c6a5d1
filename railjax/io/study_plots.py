"""Figures of studies: parameter maps, Campbell diagram, critical-speed maps, tuning, fits."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from railjax.io.figure_base import new_axes, save_and_close


def _worst_point_rms(result) -> np.ndarray:
    """Rms floor acceleration at the worst point [m/s^2], NaN for diverged members.

    Shaped ``(*design.shape, quality, speed, seed)``.
    """
    rms = np.max(np.asarray(result.metrics.acc_rms, float), axis=-1)
    return np.where(np.asarray(result.metrics.diverged, bool), np.nan, rms)


def plot_metric_vs_parameter(values, median, p5, p95, *, name: str, unit: str, ax=None):
    """Median and 5-95 % band of a metric (n,) against one parameter's values (n,) [SI]."""
    ax = new_axes(ax)
    ax.fill_between(values, p5, p95, alpha=0.25, label="5-95 % over seeds")
    ax.plot(values, median, "o-", label="median")
    ax.set_xlabel(f"{name} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def cell_edges(values) -> tuple[np.ndarray, bool]:
    """Cell edges of a heat map's grid ``values`` and whether the axis is logarithmic.

    A positive grid spanning a factor 4 or more (log-spaced dampers, springs) gets log edges,
    the geometric midpoints; otherwise the arithmetic midpoints. The outer edges extend by half a
    cell, in the axis' own scale, so that they never cross zero for a positive grid (a linear
    half-cell below a log-spaced first value would draw negative dampers).
    """
    v = np.asarray(values, dtype=float)
    log = bool(v.size > 1 and np.all(v > 0) and v.max() >= 4 * v.min())
    w = np.log(v) if log else v
    if w.size == 1:
        edges = np.array([w[0] - 0.5, w[0] + 0.5]) if not log else w[0] + np.array([-0.1, 0.1])
    else:
        mid = 0.5 * (w[1:] + w[:-1])
        edges = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    if log:
        return np.exp(edges), True
    if np.all(v >= 0):
        edges[0] = max(edges[0], 0.0)
    return edges, False


def _grid_axes(ax, x, y) -> tuple[np.ndarray, np.ndarray]:
    """Cell edges for ``pcolormesh(shading="flat")``; log scales as :func:`cell_edges` says."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, StrMethodFormatter

    (xe, x_log), (ye, y_log) = cell_edges(x), cell_edges(y)
    for axis, log, values in ((ax.xaxis, x_log, x), (ax.yaxis, y_log, y)):
        if log:
            (ax.set_xscale if axis is ax.xaxis else ax.set_yscale)("log")
            # Ticks at the grid's own values: a log axis within one decade has no decade tick
            # (15e3-60e3 showed no label at all).
            axis.set_major_locator(FixedLocator(np.asarray(values, float)))
            axis.set_major_formatter(StrMethodFormatter("{x:g}"))
            axis.set_minor_locator(NullLocator())
            axis.set_minor_formatter(NullFormatter())
    return xe, ye


def plot_metric_map(x, y, z, *, names: tuple[str, str], units: tuple[str, str], label: str,
                    ax=None):  # fmt: skip
    """Heat map with contour lines of ``z (len(x), len(y))`` over two parameters [SI]."""
    ax = new_axes(ax)
    xe, ye = _grid_axes(ax, x, y)
    mesh = ax.pcolormesh(xe, ye, np.asarray(z).T, shading="flat", cmap="viridis")
    if len(x) > 1 and len(y) > 1 and np.isfinite(z).sum() > 3:
        lines = ax.contour(x, y, np.asarray(z).T, colors="w", linewidths=0.8)
        ax.clabel(lines, fontsize="x-small", fmt="%.3g")
    ax.figure.colorbar(mesh, ax=ax, label=label)
    ax.set_xlabel(f"{names[0]} [{units[0]}]")
    ax.set_ylabel(f"{names[1]} [{units[1]}]")
    return ax


def plot_parameter_study(result, outdir) -> list[Path]:
    """Figures of a sweep over a parameter grid: one per (quality, speed).

    One varied parameter: ``vary_<q>_<v>kmh.png``, the median and 5-95 % band over seeds of the
    rms floor acceleration at the worst point against the parameter. Two: a heat map with
    contour lines of its median (the first parameter along x). Other designs draw nothing.
    """
    from matplotlib.figure import Figure

    from railjax.model.names import DESIGN_UNITS

    design = result.design
    if not design.is_grid or len(design.names) > 2:
        return []
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    worst = _worst_point_rms(result)
    written = []
    for iq, q in enumerate(result.qualities):
        for iv, v in enumerate(np.asarray(result.speeds_kmh, float)):
            cell = worst[..., iq, iv, :]  # (*design.shape, seed)
            fig = Figure(figsize=(7, 4.5), layout="constrained")
            ax = fig.add_subplot()
            names = design.names
            label = "rms floor acceleration, worst point, median [m/s^2]"
            if len(names) == 1:
                lo, med, hi = np.nanpercentile(cell, [5.0, 50.0, 95.0], axis=-1)
                plot_metric_vs_parameter(
                    design.axes[names[0]], med, lo, hi, name=names[0], unit=DESIGN_UNITS[names[0]],
                    ax=ax,
                )  # fmt: skip
                ax.set_ylabel("rms floor acceleration, worst point [m/s^2]")
            else:
                plot_metric_map(
                    design.axes[names[0]], design.axes[names[1]], np.nanmedian(cell, axis=-1),
                    names=names, units=(DESIGN_UNITS[names[0]], DESIGN_UNITS[names[1]]),
                    label=label, ax=ax,
                )  # fmt: skip
            ax.set_title(f"{q}, {v:g} km/h, {cell.shape[-1]} seeds")
            tag = f"{q}_{v:g}kmh".replace("=", "").replace("/", "_")
            written.append(save_and_close(fig, outdir / f"vary_{tag}.png"))
    return written


def plot_campbell(result, axes=None, *, max_frequency_hz: float | None = 20.0):
    """Campbell diagram: damped frequency and damping ratio vs speed, coloured by mode label.

    Args:
        result: a :class:`railjax.analysis.modes.ModesVsSpeed` (from
            :func:`railjax.analysis.modes.modes_vs_speed`).
        axes: two Matplotlib Axes (frequency, damping ratio); new ones if ``None``.
        max_frequency_hz: leave out modes above this frequency (the stiff wheelset/creep modes);
            ``None`` keeps all.

    Returns:
        The two Axes.
    """
    import matplotlib

    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True, layout="constrained")
    ax_f, ax_z = axes
    labels = sorted({d for ms in result.mode_sets for d in ms.dominant})
    cmap = matplotlib.colormaps["tab20"]
    colours = {lb: cmap(i % 20) for i, lb in enumerate(labels)}
    # One scatter per label and axis (a collection per point made a 60-speed diagram take ~5 s
    # to draw and save), in the order the labels first appear, as the legend lists them.
    points: dict[str, list[tuple[float, float, float]]] = {}
    for ms in result.mode_sets:
        for f, z, d in zip(ms.frequency_hz, ms.damping_ratio, ms.dominant, strict=True):
            if max_frequency_hz is not None and f > max_frequency_hz:
                continue
            points.setdefault(d, []).append((ms.speed_kmh, f, z))
    shown = set(points)
    for d, pts in points.items():
        v, f, z = np.asarray(pts, dtype=float).T
        ax_f.scatter(v, f, s=12, color=colours[d], label=d)
        ax_z.scatter(v, z, s=12, color=colours[d])
    ax_z.axhline(0.0, color="k", lw=0.8)
    ax_f.set_ylabel("damped frequency [Hz]")
    ax_z.set_ylabel("damping ratio [1]")
    ax_z.set_xlabel("speed [km/h]")
    ax_f.set_title("Linearised modes (linear Kalker, centred wheelsets)")
    if shown:
        ax_f.legend(fontsize=7, ncol=2, loc="best")
    return ax_f, ax_z


_CRITICAL_SPEED_LABEL = "linear critical speed [km/h]"


def plot_critical_speed_map(cmap, *, speed_kmh=None, ax=None):
    """Linear critical speed over one or two varied parameters, with the operating speed(s).

    One parameter: the critical speed against the parameter, a dashed line at each operating
    speed. Two parameters of a grid: a heat map (first parameter along x, second along y) with
    contour lines, the operating speeds as thick red contours. Sets with no crossing in the
    search range are marked: ``^`` stable up to ``v_max_kmh``, ``x`` unstable at ``v_min_kmh``
    (left blank on the heat map). A list of two-parameter sets is drawn as coloured points.

    Args:
        cmap: a :class:`railjax.analysis.critical_speed.CriticalSpeedMap` of one or two varied
            parameters.
        speed_kmh: operating speed(s) [km/h] to mark, or ``None``.
        ax: Axes to draw on (default: a new figure).

    Returns:
        The Axes.

    Raises:
        ValueError: more than two varied parameters.
    """
    import matplotlib

    from railjax.model.names import DESIGN_UNITS

    design = cmap.design
    if len(design.names) > 2:
        raise ValueError(
            f"plot_critical_speed_map draws one or two varied parameters, got {design.names}"
        )
    ax = new_axes(ax)
    ops = [] if speed_kmh is None else [float(v) for v in np.atleast_1d(speed_kmh)]
    v = np.asarray(cmap.speed_kmh, dtype=float)
    stable = ~np.asarray(cmap.found) & ~np.asarray(cmap.unstable_at_v_min)
    unstable = np.asarray(cmap.unstable_at_v_min)
    label = {n: f"{n} [{DESIGN_UNITS[n]}]" for n in design.names}
    title = f"linear critical speed ({cmap.options.creep_law} creep)"
    if len(design.names) == 1:
        _critical_speed_line(ax, cmap, v, stable, unstable, ops, label)
        ax.set_title(title)
        return ax
    nx, ny = design.names
    notes: list[str] = []  # what the title says about the operating speeds
    colours = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")
    if not design.is_grid:
        x, y = (np.asarray(design.axes[n], dtype=float) for n in (nx, ny))
        pts = ax.scatter(x, y, c=np.ma.masked_invalid(v), cmap=colours, s=40)
        ax.figure.colorbar(pts, ax=ax, label=_CRITICAL_SPEED_LABEL)
    else:
        x, y, stable, unstable, notes = _critical_speed_heat_map(
            ax, design, v, stable, unstable, ops, colours
        )
    if stable.any():
        ax.plot(x[stable], y[stable], "^", color="w", mec="k",
                label=f"stable to {cmap.v_max_kmh:g} km/h")  # fmt: skip
    if unstable.any():
        ax.plot(x[unstable], y[unstable], "x", color="C3",
                label=f"unstable at {cmap.v_min_kmh:g} km/h")  # fmt: skip
    if stable.any() or unstable.any():
        ax.legend(loc="best", fontsize="small")
    ax.set_xlabel(label[nx])
    ax.set_ylabel(label[ny])
    ax.set_title("; ".join([title, *notes]))
    return ax


def _critical_speed_line(ax, cmap, v, stable, unstable, ops, label) -> None:
    """One varied parameter: the critical speed against it, the operating speeds dashed."""
    (name,) = cmap.design.names
    x = np.asarray(cmap.design.axes[name], dtype=float)
    order = np.argsort(x, kind="stable")
    ax.plot(x[order], v[order], "o-", ms=4, label="critical speed")
    if stable.any():
        ax.plot(x[stable], np.full(stable.sum(), cmap.v_max_kmh), "^", color="C2",
                label=f"stable to {cmap.v_max_kmh:g} km/h")  # fmt: skip
    if unstable.any():
        ax.plot(x[unstable], np.full(unstable.sum(), cmap.v_min_kmh), "x", color="C3",
                label=f"unstable at {cmap.v_min_kmh:g} km/h")  # fmt: skip
    for i, s in enumerate(ops):
        ax.axhline(s, color="r", ls="--", lw=1.0, label="operating speed" if i == 0 else None)
    ax.set_xlabel(label[name])
    ax.set_ylabel(_CRITICAL_SPEED_LABEL)
    ax.legend(loc="best", fontsize="small")


def _critical_speed_heat_map(ax, design, v, stable, unstable, ops, colours):
    """A grid of two parameters as a heat map: ``(x, y, stable, unstable, notes)``.

    ``x``, ``y``, ``stable`` and ``unstable`` come back on the sorted grid's mesh (rows along
    y); ``notes``: what the title says about the operating speeds.
    """
    nx, ny = design.names
    ix = np.argsort(design.axes[nx], kind="stable")
    iy = np.argsort(design.axes[ny], kind="stable")
    x = np.asarray(design.axes[nx], dtype=float)[ix]
    y = np.asarray(design.axes[ny], dtype=float)[iy]
    # (n_x, n_y) grid, rows along x: transpose for pcolormesh's (rows = y) layout.
    z = np.ma.masked_invalid(v[np.ix_(ix, iy)].T)
    stable, unstable = stable[np.ix_(ix, iy)].T, unstable[np.ix_(ix, iy)].T
    xe, ye = _grid_axes(ax, x, y)
    mesh = ax.pcolormesh(xe, ye, z, shading="flat", cmap=colours)
    ax.figure.colorbar(mesh, ax=ax, label=_CRITICAL_SPEED_LABEL)
    notes = _speed_contours(ax, x, y, z, ops) if min(z.shape) >= 2 and z.count() >= 4 else []
    x, y = np.meshgrid(x, y)
    return x, y, stable, unstable, notes


def _speed_contours(ax, x, y, z, ops) -> list[str]:
    """Contours of the critical speeds ``z``; returns what the title says of the operating ones."""
    from matplotlib.ticker import MaxNLocator

    notes: list[str] = []
    lo, hi = float(z.min()), float(z.max())
    levels = sorted({s for s in ops if lo < s < hi})
    # Thin black contours at round speeds, leaving the operating speeds to the red ones.
    ticks = [t for t in MaxNLocator(8).tick_values(lo, hi) if lo < t < hi]
    ticks = [t for t in ticks if all(abs(t - s) > 1e-6 * hi for s in levels)]
    if ticks:
        lines = ax.contour(x, y, z, levels=ticks, colors="k", linewidths=0.6)
        ax.clabel(lines, fmt="%g", fontsize="x-small")
    if levels:
        op = ax.contour(x, y, z, levels=levels, colors="r", linewidths=2.0)
        ax.clabel(op, fmt="%g km/h", fontsize="small")
        notes.append(f"red: {', '.join(f'{s:g}' for s in levels)} km/h")
    notes += [f"all > {s:g} km/h" for s in ops if s <= lo]
    notes += [f"all < {s:g} km/h" for s in ops if s >= hi]
    return notes


def plot_tuning(report: dict, axes=None):
    """A tuning run (:meth:`~railjax.studies.tune.TuneResult.to_dict`): objectives by step.

    Top: the training and the held-out objective [m/s^2] against the step, the kept (best
    held-out) step marked. Bottom: each tuned parameter relative to its starting value (log
    scale), so dampers and springs share one axis. Returns the figure.
    """
    if axes is None:
        from matplotlib.figure import Figure

        axes = Figure(figsize=(7, 6), layout="constrained").subplots(2, 1, sharex=True)
    ax_o, ax_p = axes
    hist = report["history"]
    steps = [h["step"] for h in hist]
    ax_o.plot(steps, [h["objective"] for h in hist], "o-", ms=3, label="training seeds")
    val = [h["validation_objective"] for h in hist]
    if any(v is not None for v in val):
        ax_o.plot(steps, val, "s-", ms=3, label="held-out seeds")
    best = report.get("best_step")
    if best is not None:
        ax_o.axvline(best, color="k", lw=0.8, ls=":", label=f"kept: step {best}")
    ax_o.set_ylabel("objective [m/s$^2$]")
    ax_o.grid(alpha=0.3)
    ax_o.legend(fontsize="small")
    start = hist[0]["params"]
    for name, v0 in start.items():
        ax_p.plot(steps, [h["params"][name] / v0 for h in hist], "o-", ms=3,
                  label=f"{name} (start {v0:.4g})")  # fmt: skip
    ax_p.set_yscale("log")
    ax_p.set_xlabel("step")
    ax_p.set_ylabel("value / start value")
    ax_p.grid(alpha=0.3, which="both")
    ax_p.legend(fontsize="small")
    return ax_o.figure


def plot_identification(report: dict, axes=None):
    """An identification (:meth:`~railjax.studies.identify.IdentifyResult.to_dict`): residuals.

    Top: each residual (dimensionless, in units of its uncertainty; the Table 2 cells within the
    +-1.645 lines have the paper's value inside the seeds' 5-95 % band) at the start and at the
    fit. Bottom: each unknown's fitted value as a fraction of its log range (0: lower bound, 1:
    upper bound), the start marked. Returns the figure.
    """
    if axes is None:
        from matplotlib.figure import Figure

        axes = Figure(figsize=(9, 7), layout="constrained").subplots(2, 1)
    ax_r, ax_v = axes
    names = report["observables"]
    x = np.arange(len(names))
    ax_r.bar(
        x - 0.2, report["residuals_start"], 0.4, label=f"start (loss {report['loss_start']:.3g})"
    )
    ax_r.bar(x + 0.2, report["residuals"], 0.4, label=f"fit (loss {report['loss']:.3g})")
    for y in (-1.645, 1.645):
        ax_r.axhline(y, color="k", lw=0.6, ls=":")
    ax_r.axhline(0.0, color="k", lw=0.6)
    ax_r.set_xticks(x, [n.replace("table2/", "") for n in names], rotation=70, fontsize="x-small")
    ax_r.set_ylabel("residual [1]")
    ax_r.grid(alpha=0.3, axis="y")
    ax_r.legend(fontsize="small")
    unknowns = report["unknowns"]

    def fraction(name, value):
        lo, hi = report["bounds"][name]
        return (math.log(value) - math.log(lo)) / (math.log(hi) - math.log(lo))

    xu = np.arange(len(unknowns))
    ax_v.plot(xu, [fraction(n, report["start"][n]) for n in unknowns], "s", label="start")
    ax_v.plot(xu, [fraction(n, report["values"][n]) for n in unknowns], "o", label="fit")
    for i, n in enumerate(unknowns):
        lo, hi = report["bounds"][n]
        ax_v.annotate(f"{report['values'][n]:.4g}\n[{lo:g}, {hi:g}]", (i, 1.02), ha="center",
                      va="bottom", fontsize="x-small")  # fmt: skip
    ax_v.set_xticks(xu, unknowns, fontsize="small")
    ax_v.set_ylim(-0.05, 1.25)
    ax_v.set_ylabel("position in log range")
    ax_v.grid(alpha=0.3)
    ax_v.legend(fontsize="small")
    return ax_r.figure


def plot_geometry_identification(report: dict, axes=None):
    """An identification on profiles (``GeometryFit.to_dict``): loss map and residuals.

    ``report``: :meth:`railjax.studies.identify_geometry.GeometryFit.to_dict`.

    Left: the loss at every grid point (log colour scale; a grid of one quantity is a line), the
    best point ringed. Right: each observable's residual (in units of its uncertainty) at the
    best point and for the reference car. Returns the figure.
    """
    from matplotlib.colors import LogNorm

    if axes is None:
        from matplotlib.figure import Figure

        axes = Figure(figsize=(12, 5), layout="constrained").subplots(1, 2, width_ratios=(1, 1.6))
    ax_g, ax_r = axes
    grid = report["grid"]
    names = list(grid)
    loss = np.array([p["loss"] for p in report["points"]])
    best = report["best"]
    label = {"rail_inclination": "rail inclination", "track_gauge": "track gauge [mm]"}
    scale = {"rail_inclination": 1.0, "track_gauge": 1e3}
    if len(names) == 2:
        a, b = names
        x = np.asarray(grid[a]) * scale[a]
        y = np.asarray(grid[b]) * scale[b]
        z = loss.reshape(len(x), len(y)).T
        positive = loss[loss > 0]  # a log scale: a perfect fit drawn at the floor
        floor = float(positive.min()) if positive.size else 1.0
        norm = LogNorm(vmin=floor, vmax=max(loss.max(), 10.0 * floor))
        mesh = ax_g.pcolormesh(np.arange(len(x)), np.arange(len(y)), z, shading="nearest",
                               norm=norm, cmap="viridis_r")  # fmt: skip
        for i in range(len(x)):
            for j in range(len(y)):
                ax_g.annotate(f"{z[j, i]:.3g}", (i, j), ha="center", va="center",
                              fontsize="small", color="w" if z[j, i] > np.sqrt(
                                  floor * norm.vmax) else "k")  # fmt: skip
        ib = list(grid[a]).index(best[a])
        jb = list(grid[b]).index(best[b])
        ax_g.plot(ib, jb, "o", ms=28, mfc="none", mec="r", mew=2)
        ax_g.set_xticks(np.arange(len(x)), [f"1:{1 / v:.0f}" if a == "rail_inclination" else
                                            f"{v:g}" for v in x])  # fmt: skip
        ax_g.set_yticks(np.arange(len(y)), [f"{v:g}" for v in y])
        ax_g.set_xlabel(label[a])
        ax_g.set_ylabel(label[b])
        ax_g.figure.colorbar(mesh, ax=ax_g, label="loss (sum of squared residuals)")
    else:
        (a,) = names
        x = np.asarray(grid[a]) * scale[a]
        ax_g.semilogy(x, loss, "o-")  # inclination in rad here
        ax_g.semilogy([best[a] * scale[a]], [best["loss"]], "o", ms=12, mfc="none", mec="r")
        ax_g.set_xlabel(label[a])
        ax_g.set_ylabel("loss")
        ax_g.grid(alpha=0.3, which="both")
    ax_g.set_title("loss over the geometry grid", fontsize="medium")
    comparison = report["comparison"]
    xo = np.arange(len(comparison))
    where = ", ".join(
        (f"1:{1 / best[n]:.0f}" if n == "rail_inclination" else f"{best[n] * 1e3:g} mm")
        for n in names
    )
    ax_r.bar(xo - 0.2, [c["fit"] for c in comparison], 0.4,
             label=f"profiles, {where} (loss {best['loss']:.3g})")  # fmt: skip
    ref = report.get("reference")
    if ref is not None:
        ax_r.bar(xo + 0.2, [c["reference"] for c in comparison], 0.4,
                 label=f"{ref['name']} (loss {ref['loss']:.3g})")  # fmt: skip
    for yv in (-1.645, 1.645):
        ax_r.axhline(yv, color="k", lw=0.6, ls=":")
    ax_r.axhline(0.0, color="k", lw=0.6)
    ax_r.set_xticks(xo, [c["observable"].replace("table2/", "") for c in comparison],
                    rotation=70, fontsize="x-small")  # fmt: skip
    ax_r.set_ylabel("residual [1]")
    ax_r.grid(alpha=0.3, axis="y")
    ax_r.legend(fontsize="small")
    ax_r.set_title("residual per observable at the best point", fontsize="medium")
    return ax_r.figure
