"""Figures: a run in the kind of the paper's Figs 4-7, the track alignment, the Campbell diagram.

* :func:`plot_wheelset_displacement`: ``u_j`` of the four wheelsets against distance, with the
  flange clearance ``+-sigma/2`` (Fig 4).
* :func:`plot_floor_acceleration`: floor lateral acceleration at the centre and above each bogie
  against time (Fig 5).
* :func:`plot_max_displacement`: max ``|u_j|`` per wheelset over the seeds of a sweep, as box
  plots (Fig 6).
* :func:`plot_spectrum`: one-sided PSD of the floor accelerations with the peaks marked (Fig 7).
* :func:`plot_continuous_comfort`: EN 12299 continuous comfort C_Cy(t) of the three points on the
  comfort-scale bands.
* :func:`plot_sliding_guiding_force`: EN 14363 2 m sliding mean of sum Y per wheelset against
  distance, with the Prud'homme limit.
* :func:`plot_sweep`: all of these for every (quality, speed) of a sweep, written as PNG files.
* :func:`plot_alignment`: a track alignment and its Welch PSD against the ORE B176 target.
* :func:`plot_campbell`: damped frequency and damping ratio of the linearised modes against speed.
* :func:`plot_tuning`: a tuning run's objectives and parameters against the optimiser step.
* :func:`plot_identification`: an identification's residual per observable before and after.

matplotlib is imported inside each function (it is an analysis dependency, not a core one); every
function takes ``ax=None`` (a new figure) or an Axes to draw on, and returns the Axes; the
two-panel figures take and return a pair ``axes``. :func:`plot_sweep` draws on Agg figures, so it
needs no display.

Example:
    >>> import railjax; _ = railjax.configure()
    >>> import jax.numpy as jnp
    >>> from matplotlib.figure import Figure
    >>> from railjax.track import Track
    >>> tr = Track(1e-3 * jnp.sin(jnp.arange(801) * 0.25 / 4.0), jnp.zeros(801), jnp.asarray(0.25))
    >>> ax_x, ax_p = plot_alignment(tr, sigma_m=1e-3, axes=Figure().subplots(2, 1))
    >>> ax_x.get_ylabel()
    'alignment [mm]'
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from railjax import spectra
from railjax import track as _track
from railjax.safeio import write_figure

_POINT_LABELS = ("carbody centre", "above front bogie", "above rear bogie")


def _axes(ax):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots()
    return ax


def plot_wheelset_displacement(distance_m, u_m, *, clearance_m: float | None = None, ax=None):
    """Relative wheelset/track displacement of the four wheelsets against distance.

    Args:
        distance_m: (n,) distance of the leading wheelset [m].
        u_m: (n, 4) displacement ``u_j`` [m] (plotted in mm).
        clearance_m: flange clearance ``sigma`` [m]; lines at ``+-sigma/2`` when given.
        ax: Axes to draw on (default: a new figure).

    Returns:
        The Axes.
    """
    ax = _axes(ax)
    u_mm = np.asarray(u_m, dtype=float) * 1e3
    for j in range(u_mm.shape[-1]):
        ax.plot(distance_m, u_mm[:, j], lw=0.8, label=f"wheelset {j + 1}")
    if clearance_m is not None:
        half = 0.5 * clearance_m * 1e3
        for s in (1, -1):
            ax.axhline(s * half, color="k", ls="--", lw=0.8, label="±σ/2" if s > 0 else None)
    ax.set_xlabel("distance [m]")
    ax.set_ylabel("wheelset displacement u [mm]")
    ax.legend(loc="upper right", fontsize="small", ncol=2)
    return ax


def plot_floor_acceleration(time_s, acc, *, ax=None):
    """Floor lateral acceleration at the three points against time.

    Args:
        time_s: (n,) time [s].
        acc: (n, 3) acceleration at centre, front, rear [m/s^2].
        ax: Axes to draw on.

    Returns:
        The Axes.
    """
    ax = _axes(ax)
    acc = np.asarray(acc, dtype=float)
    for i, label in enumerate(_POINT_LABELS):
        ax.plot(time_s, acc[:, i], lw=0.8, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("floor lateral acceleration [m/s²]")
    ax.legend(loc="upper right", fontsize="small")
    return ax


def plot_max_displacement(u_max_m, *, clearance_m: float | None = None, ax=None):
    """Max ``|u_j|`` per wheelset: box plots over realisations (a bar for a single run).

    Args:
        u_max_m: (n_seed, 4) or (4,) maximum displacement per wheelset [m] (plotted in mm).
        clearance_m: flange clearance ``sigma`` [m]; a line at ``sigma/2`` when given.
        ax: Axes to draw on.

    Returns:
        The Axes.
    """
    ax = _axes(ax)
    u = np.atleast_2d(np.asarray(u_max_m, dtype=float)) * 1e3
    pos = np.arange(1, u.shape[-1] + 1)
    if u.shape[0] == 1:
        ax.bar(pos, u[0], width=0.6)
    else:
        ax.boxplot(u, positions=pos, widths=0.6)
    if clearance_m is not None:
        ax.axhline(0.5 * clearance_m * 1e3, color="k", ls="--", lw=0.8, label="σ/2")
        ax.legend(loc="upper right", fontsize="small")
    ax.set_xticks(pos, [str(j) for j in pos])
    ax.set_xlabel("wheelset")
    ax.set_ylabel("max |u| [mm]")
    ax.set_ylim(bottom=0)
    return ax


def plot_spectrum(
    f_hz,
    psd,
    *,
    band_hz: tuple[float, float] = spectra.DEFAULT_BAND_HZ,
    n_peaks: int = 3,
    ax=None,
):
    """One-sided PSD of the floor accelerations (log scale) with the peaks marked.

    Args:
        f_hz: (n_f,) frequency [Hz].
        psd: (3, n_f) PSD at centre, front, rear [(m/s^2)^2/Hz].
        band_hz: frequency range shown and searched for peaks [Hz].
        n_peaks: peaks marked per point (see :func:`railjax.spectra.find_peaks`).
        ax: Axes to draw on.

    Returns:
        The Axes.
    """
    ax = _axes(ax)
    f = np.asarray(f_hz, dtype=float)
    g = np.asarray(psd, dtype=float)
    sel = (f >= band_hz[0]) & (f <= band_hz[1])
    peaks = spectra.find_peaks(f, g, band_hz=band_hz, k=n_peaks)
    for i, label in enumerate(_POINT_LABELS):
        (line,) = ax.semilogy(f[sel], g[i, sel], lw=0.9, label=label)
        ok = np.isfinite(peaks.frequency[i])
        ax.plot(peaks.frequency[i, ok], peaks.level[i, ok], "v", color=line.get_color(), ms=5)
        for fr, lv in zip(peaks.frequency[i, ok], peaks.level[i, ok], strict=True):
            ax.annotate(f"{fr:.2f}", (fr, lv), textcoords="offset points", xytext=(3, 4),
                        fontsize="x-small", color=line.get_color())  # fmt: skip
    ax.set_xlim(*band_hz)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of lateral acceleration [(m/s²)²/Hz]")
    ax.legend(loc="upper right", fontsize="small")
    return ax


def plot_continuous_comfort(time_s, cc_y, *, ax=None):
    """Continuous comfort C_Cy(t) [m/s^2] of the three points on the comfort-scale bands.

    The bands are the EN 12299 mean-comfort scale of N_MV (:data:`railjax.assess.NMV_SCALE`:
    1.5, 2.5, 3.5, 4.5) divided by the factor 6 of ``N_MV = 6 a_P95``, i.e. at 0.25, 0.42,
    0.58 and 0.75 m/s^2: the level a 5 s rms would need to hold for the whole run to give that
    N_MV class (lateral term only). They are a reading aid, not the standard's own C_C scale.

    Args:
        time_s: (n,) time [s].
        cc_y: (n, 3) C_Cy at centre, front, rear [m/s^2] (full 5 s windows only).
        ax: Axes to draw on.

    Returns:
        The Axes.
    """
    from railjax.assess import NMV_FACTOR, NMV_SCALE

    ax = _axes(ax)
    cc = np.asarray(cc_y, dtype=float)
    top = max(float(np.nanmax(cc)) if cc.size else 0.0, NMV_SCALE[0][0] / NMV_FACTOR) * 1.15
    lo = 0.0
    colours = ("#d9f0d3", "#f7f7c8", "#fde0b2", "#f9c0a8", "#f4a3a3")
    for (bound, label), colour in zip(NMV_SCALE, colours, strict=True):
        hi = bound / NMV_FACTOR
        if lo < top:
            ax.axhspan(lo, min(hi, top), color=colour, zorder=0, lw=0,
                       label=f"N_MV {label}")  # fmt: skip
        lo = hi
    for i, label in enumerate(_POINT_LABELS):
        ax.plot(time_s, cc[:, i], lw=0.9, label=label)
    ax.set_ylim(0.0, top)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("C_Cy [m/s²] (bands: N_MV scale / 6)")
    ax.legend(loc="upper right", fontsize="x-small", ncol=2)
    return ax


def plot_sliding_guiding_force(distance_m, sum_y_2m, *, limit_n: float | None = None, ax=None):
    """2 m sliding mean of the guiding force sum Y per wheelset against distance (EN 14363).

    Args:
        distance_m: (n,) distance of the leading wheelset at the end of each window [m].
        sum_y_2m: (n, 4) sum Y_2m per wheelset [N] (plotted in kN).
        limit_n: the Prud'homme limit [N]; lines at ``+-limit`` when given.
        ax: Axes to draw on.

    Returns:
        The Axes.
    """
    ax = _axes(ax)
    y_kn = np.asarray(sum_y_2m, dtype=float) / 1e3
    for j in range(y_kn.shape[-1]):
        ax.plot(distance_m, y_kn[:, j], lw=0.8, label=f"wheelset {j + 1}")
    if limit_n is not None:
        lim = float(limit_n) / 1e3
        for s in (1, -1):
            ax.axhline(s * lim, color="r", ls="--", lw=0.9,
                       label=f"Prud'homme limit ±{lim:.1f} kN" if s > 0 else None)  # fmt: skip
    ax.set_xlabel("distance [m]")
    ax.set_ylabel("ΣY 2 m sliding mean [kN]")
    ax.legend(loc="upper right", fontsize="small", ncol=2)
    return ax


def _assessment_figures(result, idx, keep, title, tag, outdir, params) -> list[Path]:
    """C_Cy(t) and sum Y_2m(x) of one member ``idx = (iq, iv, n)``, over the evaluated stretch."""
    from matplotlib.figure import Figure

    from railjax import assess
    from railjax.assessment import window_samples
    from railjax.results import sampling_rates_hz

    s, plan = result.series, result.plan
    iq, iv, n = idx
    fs = float(sampling_rates_hz(plan, np.asarray(result.speeds_kmh, float))[iv])
    start = int(np.argmax(keep))
    written = []
    acc = np.asarray(s.acc)[iq, iv, n]
    n_win = int(round(assess.COMFORT_WINDOW_S * fs))
    if int(keep.sum()) >= n_win:
        aw = assess.apply_weighting(assess.weighting_filter("wd", fs), acc, axis=0)[start:]
        cc = np.asarray(assess.continuous_comfort(aw, fs, axis=0))[n_win - 1 :]
        t = np.asarray(s.time)[iq, iv, n][start:][n_win - 1 :]
        fig = Figure(figsize=(8, 4), layout="constrained")
        ax = plot_continuous_comfort(t, cc, ax=fig.add_subplot())
        ax.set_title(f"{title}: continuous comfort (5 s rms of Wd-weighted acceleration)")
        written.append(_save(fig, outdir / f"comfort_{tag}.png"))
    spacing = float(plan.save_spacing_m)
    n_2m = window_samples(spacing, assess.SLIDING_WINDOW_M)
    if int(keep.sum()) >= n_2m:
        m = np.asarray(
            assess.sliding_mean_distance(np.asarray(s.sum_y)[iq, iv, n][start:], spacing, axis=0)
        )
        x = np.asarray(s.distance)[iq, iv, n][start:][n_2m - 1 :]
        lim = None if params is None else float(assess.prudhomme_limit(params))
        fig = Figure(figsize=(8, 4), layout="constrained")
        ax = plot_sliding_guiding_force(x, m, limit_n=lim, ax=fig.add_subplot())
        ax.set_title(f"{title}: 2 m sliding mean of ΣY")
        written.append(_save(fig, outdir / f"sum_y_2m_{tag}.png"))
    return written


def _save(fig, path: Path) -> Path:
    return write_figure(fig, path, dpi=120)


def plot_sweep(result, outdir, *, params=None) -> list[Path]:
    """Write the figures of a sweep as PNG files, one set per (quality, speed).

    A sweep over parameters draws :func:`plot_parameter_study` instead.

    For each (quality, speed): ``u_<q>_<v>kmh.png`` and ``acc_<q>_<v>kmh.png`` (time series of
    the first non-diverged seed; only with series), ``comfort_<q>_<v>kmh.png`` (its C_Cy(t),
    :func:`plot_continuous_comfort`; only when the evaluated stretch holds a 5 s window),
    ``sum_y_2m_<q>_<v>kmh.png`` (its sum Y_2m(x) per wheelset, :func:`plot_sliding_guiding_force`,
    with the Prud'homme limit when ``params`` is given), ``psd_<q>_<v>kmh.png`` (seed-averaged
    PSD; only with series) and ``umax_<q>_<v>kmh.png`` (max |u| per wheelset over seeds).

    Args:
        result: :class:`railjax.engine.SweepResult`.
        outdir: directory (created if missing).
        params: the sweep's parameters, for the flange clearance and Prud'homme lines (omitted
            if ``None``).

    Returns:
        The paths written.
    """
    from matplotlib.figure import Figure

    from railjax.results import evaluated_samples, sweep_psd

    if getattr(result, "design", None) is not None:
        return plot_parameter_study(result, outdir)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    clearance = None if params is None else float(np.asarray(params.track.clearance))
    m, s = result.metrics, result.series
    diverged = np.asarray(m.diverged, bool)
    psd = None
    if s is not None:
        f, psd, _ = sweep_psd(result)
        keep = evaluated_samples(result.plan, np.asarray(s.acc).shape[3])
    written = []
    for iq, q in enumerate(result.qualities):
        for iv, v in enumerate(np.asarray(result.speeds_kmh, float)):
            tag = f"{q}_{v:g}kmh".replace("=", "").replace("/", "_")
            title = f"{q}, {v:g} km/h"
            fig = Figure(figsize=(6, 4), layout="constrained")
            ax = plot_max_displacement(
                np.asarray(m.u_max)[iq, iv][~diverged[iq, iv]], clearance_m=clearance,
                ax=fig.add_subplot(),
            )  # fmt: skip
            ax.set_title(f"{title}: max |u| over {int((~diverged[iq, iv]).sum())} seeds")
            written.append(_save(fig, outdir / f"umax_{tag}.png"))
            if s is None:
                continue
            ok = np.flatnonzero(~diverged[iq, iv])
            if ok.size:
                n = int(ok[0])
                seed = int(np.asarray(result.seeds)[n])
                dist = np.asarray(s.distance)[iq, iv, n]
                fig = Figure(figsize=(8, 4), layout="constrained")
                ax = plot_wheelset_displacement(
                    dist, np.asarray(s.u)[iq, iv, n], clearance_m=clearance, ax=fig.add_subplot()
                )
                ax.axvspan(dist[keep][0], dist[keep][-1], color="0.9", zorder=0)
                ax.set_title(f"{title}, seed {seed} (shaded: evaluated stretch)")
                written.append(_save(fig, outdir / f"u_{tag}.png"))
                fig = Figure(figsize=(8, 4), layout="constrained")
                ax = plot_floor_acceleration(
                    np.asarray(s.time)[iq, iv, n][keep],
                    np.asarray(s.acc)[iq, iv, n][keep],
                    ax=fig.add_subplot(),
                )
                ax.set_title(f"{title}, seed {seed}")
                written.append(_save(fig, outdir / f"acc_{tag}.png"))
                written += _assessment_figures(
                    result, (iq, iv, n), keep, f"{title}, seed {seed}", tag, outdir, params
                )
            if np.any(np.isfinite(psd[iq, iv])):
                fig = Figure(figsize=(7, 4), layout="constrained")
                ax = plot_spectrum(f, psd[iq, iv], ax=fig.add_subplot())
                ax.set_title(f"{title}: PSD averaged over {ok.size} seeds")
                written.append(_save(fig, outdir / f"psd_{tag}.png"))
    return written


def _worst_point_rms(result) -> np.ndarray:
    """Rms floor acceleration at the worst point [m/s^2], NaN for diverged members.

    Shaped ``(*design.shape, quality, speed, seed)``.
    """
    rms = np.max(np.asarray(result.metrics.acc_rms, float), axis=-1)
    return np.where(np.asarray(result.metrics.diverged, bool), np.nan, rms)


def plot_metric_vs_parameter(values, median, p5, p95, *, name: str, unit: str, ax=None):
    """Median and 5-95 % band of a metric (n,) against one parameter's values (n,) [SI]."""
    ax = _axes(ax)
    ax.fill_between(values, p5, p95, alpha=0.25, label="5-95 % over seeds")
    ax.plot(values, median, "o-", label="median")
    ax.set_xlabel(f"{name} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return ax


def plot_metric_map(x, y, z, *, names: tuple[str, str], units: tuple[str, str], label: str,
                    ax=None):  # fmt: skip
    """Heat map with contour lines of ``z (len(x), len(y))`` over two parameters [SI]."""
    ax = _axes(ax)
    mesh = ax.pcolormesh(x, y, np.asarray(z).T, shading="nearest", cmap="viridis")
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

    from railjax.params import UNITS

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
                    design.axes[names[0]], med, lo, hi, name=names[0], unit=UNITS[names[0]],
                    ax=ax,
                )  # fmt: skip
                ax.set_ylabel("rms floor acceleration, worst point [m/s^2]")
            else:
                plot_metric_map(
                    design.axes[names[0]], design.axes[names[1]], np.nanmedian(cell, axis=-1),
                    names=names, units=(UNITS[names[0]], UNITS[names[1]]), label=label, ax=ax,
                )  # fmt: skip
            ax.set_title(f"{q}, {v:g} km/h, {cell.shape[-1]} seeds")
            tag = f"{q}_{v:g}kmh".replace("=", "").replace("/", "_")
            written.append(_save(fig, outdir / f"vary_{tag}.png"))
    return written


def plot_alignment(track, *, sigma_m: float | None = None, A: float = _track.A_HIGH, axes=None):
    """Two panels: the alignment [mm] against distance [m]; its Welch PSD against the target.

    The target is the ORE B176 shape scaled to ``sigma_m`` in D1 (``S sigma^2 / band_variance``),
    or at level ``A`` when ``sigma_m`` is None; both one-sided, m^2/(rad/m), log-log.

    Args:
        track: one (unbatched) :class:`railjax.track.Track`.
        sigma_m: D1 level [m] the target PSD is scaled to.
        A: ORE B176 constant [m rad] used when ``sigma_m`` is None.
        axes: a pair of matplotlib Axes, or None to make a new figure.

    Returns:
        The two Axes.
    """
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(2, 1, figsize=(8, 7), layout="constrained")
    ax_x, ax_p = axes
    d1 = _track.D1_BAND_M
    dx = float(np.asarray(track.dx))
    values = np.asarray(track.values)
    ax_x.plot(np.arange(values.size) * dx, values * 1e3, lw=0.6)
    ax_x.set_xlabel("distance x [m]")
    ax_x.set_ylabel("alignment [mm]")
    ax_x.set_title("track alignment")

    omega, psd = _track.welch_psd(np.asarray(track.stationary_values()), dx)
    keep = omega > 0
    ax_p.loglog(omega[keep], psd[keep], lw=0.8, label="realisation (Welch)")
    level = A if sigma_m is None else sigma_m**2 / float(_track.band_variance(1.0, *d1))
    label = "ORE B176" + ("" if sigma_m is None else f", D1 std {sigma_m * 1e3:.3g} mm")
    target = np.asarray(_track.ore_b176_psd(omega[keep], level))
    ax_p.loglog(omega[keep], target, "k--", label=label)
    # Beyond the synthesised band the estimate is window leakage: keep it off the scale.
    ax_p.set_ylim(bottom=0.01 * float(_track.ore_b176_psd(2.0 * math.pi, level)))
    ax_p.axvspan(2 * math.pi / d1[1], 2 * math.pi / d1[0], color="0.9", label="D1")
    ax_p.set_xlabel("spatial frequency Omega [rad/m]")
    ax_p.set_ylabel("one-sided PSD [m^2/(rad/m)]")
    ax_p.legend()
    return axes


def plot_campbell(result, axes=None, *, max_frequency_hz: float | None = 20.0):
    """Campbell diagram: damped frequency and damping ratio vs speed, coloured by mode label.

    Args:
        result: a :class:`railjax.modes.ModesVsSpeed` (from :func:`railjax.modes.modes_vs_speed`).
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
    shown = set()
    for ms in result.mode_sets:
        for f, z, d in zip(ms.frequency_hz, ms.damping_ratio, ms.dominant, strict=True):
            if max_frequency_hz is not None and f > max_frequency_hz:
                continue
            lab = d if d not in shown else None
            shown.add(d)
            ax_f.scatter(ms.speed_kmh, f, s=12, color=colours[d], label=lab)
            ax_z.scatter(ms.speed_kmh, z, s=12, color=colours[d])
    ax_z.axhline(0.0, color="k", lw=0.8)
    ax_f.set_ylabel("damped frequency [Hz]")
    ax_z.set_ylabel("damping ratio [1]")
    ax_z.set_xlabel("speed [km/h]")
    ax_f.set_title("Linearised modes (linear Kalker, centred wheelsets)")
    if shown:
        ax_f.legend(fontsize=7, ncol=2, loc="best")
    return ax_f, ax_z


def plot_critical_speed_map(cmap, *, speed_kmh=None, ax=None):
    """Linear critical speed over one or two varied parameters, with the operating speed(s).

    One parameter: the critical speed against the parameter, a dashed line at each operating
    speed. Two parameters of a grid: a heat map (first parameter along x, second along y) with
    contour lines, the operating speeds as thick red contours. Sets with no crossing in the
    search range are marked: ``^`` stable up to ``v_max_kmh``, ``x`` unstable at ``v_min_kmh``
    (left blank on the heat map). A list of two-parameter sets is drawn as coloured points.

    Args:
        cmap: a :class:`railjax.modes.CriticalSpeedMap` of one or two varied parameters.
        speed_kmh: operating speed(s) [km/h] to mark, or ``None``.
        ax: Axes to draw on (default: a new figure).

    Returns:
        The Axes.

    Raises:
        ValueError: more than two varied parameters.
    """
    import matplotlib

    from railjax.params import UNITS

    design = cmap.design
    if len(design.names) > 2:
        raise ValueError(
            f"plot_critical_speed_map draws one or two varied parameters, got {design.names}"
        )
    ax = _axes(ax)
    ops = [] if speed_kmh is None else [float(v) for v in np.atleast_1d(speed_kmh)]
    v = np.asarray(cmap.speed_kmh, dtype=float)
    stable = ~np.asarray(cmap.found) & ~np.asarray(cmap.unstable_at_v_min)
    unstable = np.asarray(cmap.unstable_at_v_min)
    label = {n: f"{n} [{UNITS[n]}]" for n in design.names}
    title = f"linear critical speed ({cmap.options.creep_law} creep)"
    crit_label = "linear critical speed [km/h]"
    if len(design.names) == 1:
        (name,) = design.names
        x = np.asarray(design.axes[name], dtype=float)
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
        ax.set_ylabel(crit_label)
        ax.legend(loc="best", fontsize="small")
        ax.set_title(title)
        return ax
    nx, ny = design.names
    notes: list[str] = []  # what the title says about the operating speeds
    colours = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")
    if not design.is_grid:
        x, y = (np.asarray(design.axes[n], dtype=float) for n in (nx, ny))
        pts = ax.scatter(x, y, c=np.ma.masked_invalid(v), cmap=colours, s=40)
        ax.figure.colorbar(pts, ax=ax, label=crit_label)
    else:
        ix = np.argsort(design.axes[nx], kind="stable")
        iy = np.argsort(design.axes[ny], kind="stable")
        x = np.asarray(design.axes[nx], dtype=float)[ix]
        y = np.asarray(design.axes[ny], dtype=float)[iy]
        # (n_x, n_y) grid, rows along x: transpose for pcolormesh's (rows = y) layout.
        z = np.ma.masked_invalid(v[np.ix_(ix, iy)].T)
        stable, unstable = stable[np.ix_(ix, iy)].T, unstable[np.ix_(ix, iy)].T
        mesh = ax.pcolormesh(x, y, z, shading="nearest", cmap=colours)
        ax.figure.colorbar(mesh, ax=ax, label=crit_label)
        if min(z.shape) >= 2 and z.count() >= 4:
            from matplotlib.ticker import MaxNLocator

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
        x, y = np.meshgrid(x, y)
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


def plot_tuning(report: dict, axes=None):
    """A tuning run (:meth:`railjax.tune.TuneResult.to_dict`): objectives and parameters by step.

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
    """An identification (:meth:`railjax.identify.IdentifyResult.to_dict`): residuals by observable.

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
