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
    >>> from railjax.model.track import Track
    >>> tr = Track(1e-3 * jnp.sin(jnp.arange(801) * 0.25 / 4.0), jnp.zeros(801), jnp.asarray(0.25))
    >>> ax_x, ax_p = plot_alignment(tr, sigma_m=1e-3, axes=Figure().subplots(2, 1))
    >>> ax_x.get_ylabel()
    'alignment [mm]'
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from railjax.analysis import spectra
from railjax.io.figure_base import POINT_LABELS, new_axes, save_and_close
from railjax.io.study_plots import plot_parameter_study
from railjax.model import spectrum
from railjax.model.track import band_pass, welch_psd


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
    ax = new_axes(ax)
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
    ax = new_axes(ax)
    acc = np.asarray(acc, dtype=float)
    for i, label in enumerate(POINT_LABELS):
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
    ax = new_axes(ax)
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


PEAK_LABEL_SPACING = 0.12
"""Least spacing of two peak labels, as ``|ln(f1 / f2)|`` (12 %: apart on a log axis)."""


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
        n_peaks: peaks marked per point (see :func:`railjax.analysis.spectra.find_peaks`).
        ax: Axes to draw on.

    Returns:
        The Axes.
    """
    ax = new_axes(ax)
    f = np.asarray(f_hz, dtype=float)
    g = np.asarray(psd, dtype=float)
    sel = (f >= band_hz[0]) & (f <= band_hz[1])
    peaks = spectra.find_peaks(f, g, band_hz=band_hz, k=n_peaks)
    labelled: dict[float, tuple[float, str]] = {}  # frequency -> (highest level, colour)
    for i, label in enumerate(POINT_LABELS):
        (line,) = ax.semilogy(f[sel], g[i, sel], lw=0.9, label=label)
        ok = np.isfinite(peaks.frequency[i])
        ax.plot(peaks.frequency[i, ok], peaks.level[i, ok], "v", color=line.get_color(), ms=5)
        for fr, lv in zip(peaks.frequency[i, ok], peaks.level[i, ok], strict=True):
            key = round(float(fr), 2)
            if key not in labelled or lv > labelled[key][0]:
                labelled[key] = (float(lv), line.get_color())
    # One value per peak (two points often peak in the same or the next bin), the highest of
    # any within PEAK_LABEL_SPACING of each other, above its marker.
    shown: list[float] = []
    for fr, (lv, color) in sorted(labelled.items(), key=lambda kv: -kv[1][0]):
        if any(abs(math.log(fr / other)) < PEAK_LABEL_SPACING for other in shown):
            continue
        shown.append(fr)
        ax.annotate(f"{fr:.2f}", (fr, lv), textcoords="offset points", xytext=(0, 6),
                    ha="center", fontsize="x-small", color=color)  # fmt: skip
    ax.set_xlim(*band_hz)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of lateral acceleration [(m/s²)²/Hz]")
    ax.legend(loc="upper right", fontsize="small")
    return ax


FREQUENCY_TICKS_HZ = (0.1, 0.2, 0.3, 0.5, 1, 2, 3, 5, 10, 20, 30, 50, 100)
"""Tick marks of a logarithmic frequency axis (written as plain numbers)."""


def log_frequency_axis(ax, band_hz: tuple[float, float]) -> None:
    """A logarithmic frequency axis over ``band_hz`` [Hz] with readable ticks (0.5, 1, 2, ...)."""
    from matplotlib.ticker import FixedLocator, NullLocator, StrMethodFormatter

    ax.set_xscale("log")
    ax.set_xlim(*band_hz)
    ticks = [t for t in FREQUENCY_TICKS_HZ if band_hz[0] <= t <= band_hz[1]]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(StrMethodFormatter("{x:g}"))
    ax.xaxis.set_minor_locator(NullLocator())


def plot_continuous_comfort(time_s, cc_y, *, ax=None):
    """Continuous comfort C_Cy(t) [m/s^2] of the three points on the comfort-scale bands.

    The bands are the EN 12299 mean-comfort scale of N_MV
    (:data:`railjax.analysis.comfort.NMV_SCALE`: 1.5, 2.5, 3.5, 4.5) divided by the factor 6 of
    ``N_MV = 6 a_P95``, i.e. at 0.25, 0.42, 0.58 and 0.75 m/s^2: the level a 5 s rms would need to
    hold for the whole run to give that N_MV class (lateral term only). They are a reading aid, not
    the standard's own C_C scale.

    Args:
        time_s: (n,) time [s].
        cc_y: (n, 3) C_Cy at centre, front, rear [m/s^2] (full 5 s windows only).
        ax: Axes to draw on.

    Returns:
        The Axes.
    """
    from railjax.analysis.comfort import NMV_FACTOR, NMV_SCALE

    ax = new_axes(ax)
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
    for i, label in enumerate(POINT_LABELS):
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
    ax = new_axes(ax)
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

    from railjax.analysis import comfort as comfort_mod
    from railjax.analysis import safety
    from railjax.solve.samples import sampling_rates_hz

    s, plan = result.series, result.plan
    iq, iv, n = idx
    fs = float(sampling_rates_hz(plan, np.asarray(result.speeds_kmh, float))[iv])
    start = int(np.argmax(keep))
    written = []
    acc = np.asarray(s.acc)[iq, iv, n]
    n_win = int(round(comfort_mod.COMFORT_WINDOW_S * fs))
    if int(keep.sum()) >= n_win:
        aw = comfort_mod.apply_weighting(comfort_mod.weighting_filter("wd", fs), acc, axis=0)[
            start:
        ]
        cc = np.asarray(comfort_mod.continuous_comfort(aw, fs, axis=0))[n_win - 1 :]
        t = np.asarray(s.time)[iq, iv, n][start:][n_win - 1 :]
        fig = Figure(figsize=(8, 4), layout="constrained")
        ax = plot_continuous_comfort(t, cc, ax=fig.add_subplot())
        ax.set_title(f"{title}: continuous comfort (5 s rms of Wd-weighted acceleration)")
        written.append(save_and_close(fig, outdir / f"comfort_{tag}.png"))
    spacing = float(plan.save_spacing_m)
    n_2m = safety.window_samples(spacing, safety.SLIDING_WINDOW_M)
    if int(keep.sum()) >= n_2m:
        m = np.asarray(
            safety.sliding_mean_distance(np.asarray(s.sum_y)[iq, iv, n][start:], spacing, axis=0)
        )
        x = np.asarray(s.distance)[iq, iv, n][start:][n_2m - 1 :]
        lim = None if params is None else float(safety.prudhomme_limit(params))
        fig = Figure(figsize=(8, 4), layout="constrained")
        ax = plot_sliding_guiding_force(x, m, limit_n=lim, ax=fig.add_subplot())
        ax.set_title(f"{title}: 2 m sliding mean of ΣY")
        written.append(save_and_close(fig, outdir / f"sum_y_2m_{tag}.png"))
    return written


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
        result: :class:`railjax.solve.sweep.SweepResult`.
        outdir: directory (created if missing).
        params: the sweep's parameters, for the flange clearance and Prud'homme lines (omitted
            if ``None``).

    Returns:
        The paths written.
    """
    from matplotlib.figure import Figure

    from railjax.io.results import sweep_psd
    from railjax.solve.samples import evaluated_samples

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
            written.append(save_and_close(fig, outdir / f"umax_{tag}.png"))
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
                written.append(save_and_close(fig, outdir / f"u_{tag}.png"))
                fig = Figure(figsize=(8, 4), layout="constrained")
                ax = plot_floor_acceleration(
                    np.asarray(s.time)[iq, iv, n][keep],
                    np.asarray(s.acc)[iq, iv, n][keep],
                    ax=fig.add_subplot(),
                )
                ax.set_title(f"{title}, seed {seed}")
                written.append(save_and_close(fig, outdir / f"acc_{tag}.png"))
                written += _assessment_figures(
                    result, (iq, iv, n), keep, f"{title}, seed {seed}", tag, outdir, params
                )
            if np.any(np.isfinite(psd[iq, iv])):
                fig = Figure(figsize=(7, 4), layout="constrained")
                ax = plot_spectrum(f, psd[iq, iv], ax=fig.add_subplot())
                ax.set_title(f"{title}: PSD averaged over {ok.size} seeds")
                written.append(save_and_close(fig, outdir / f"psd_{tag}.png"))
    return written


def plot_alignment(
    track,
    *,
    sigma_m: float | None = None,
    A: float = spectrum.A_HIGH,
    axes=None,
    title: str | None = None,
):
    """Two panels: the alignment [mm] and its D1 part against distance; its PSD against the target.

    The top panel shows the alignment as synthesised (or measured) and its D1-band part (3-25 m,
    the band the quality levels are defined on). The bottom one shows its Welch PSD against the
    target, the ORE B176 shape scaled to ``sigma_m`` in D1 (``S sigma^2 / band_variance``), or at
    level ``A`` when ``sigma_m`` is None; both one-sided, m^2/(rad/m), log-log, with the
    wavelength [m] on the top axis.

    Args:
        track: one (unbatched) :class:`railjax.model.track.Track`.
        sigma_m: D1 level [m] the target PSD is scaled to.
        A: ORE B176 constant [m rad] used when ``sigma_m`` is None.
        axes: a pair of matplotlib Axes, or None to make a new figure.
        title: the figure's subject (quality, speed class, seed...), default "track alignment".

    Returns:
        The two Axes.
    """
    if axes is None:
        import matplotlib.pyplot as plt

        _, axes = plt.subplots(2, 1, figsize=(8, 7), layout="constrained")
    ax_x, ax_p = axes
    d1 = spectrum.D1_BAND_M
    dx = float(np.asarray(track.dx))
    values = np.asarray(track.values)
    x = np.arange(values.size) * dx
    d1_part = np.asarray(band_pass(values, dx))
    d1_std = float(np.std(np.asarray(band_pass(np.asarray(track.stationary_values()), dx))))
    ax_x.plot(x, values * 1e3, lw=0.6, color="0.55", label="alignment")
    ax_x.plot(x, d1_part * 1e3, lw=0.8, color="tab:blue",
              label=f"D1 band {d1[0]:g}-{d1[1]:g} m (std {d1_std * 1e3:.2f} mm)")  # fmt: skip
    ax_x.set_xlabel("distance x [m]")
    ax_x.set_ylabel("alignment [mm]")
    ax_x.set_title(title or "track alignment")
    ax_x.legend(loc="upper right", fontsize="small")

    omega, psd = welch_psd(np.asarray(track.stationary_values()), dx)
    keep = omega > 0
    ax_p.loglog(omega[keep], psd[keep], lw=0.8, label="realisation (Welch)")
    level = A if sigma_m is None else sigma_m**2 / float(spectrum.band_variance(1.0, *d1))
    label = "ORE B176" + ("" if sigma_m is None else f", D1 std {sigma_m * 1e3:.3g} mm")
    target = np.asarray(spectrum.ore_b176_psd(omega[keep], level))
    ax_p.loglog(omega[keep], target, "k--", label=label)
    # Beyond the synthesised band the estimate is window leakage: keep it off the scale.
    ax_p.set_ylim(bottom=0.01 * float(spectrum.ore_b176_psd(2.0 * math.pi, level)))
    ax_p.axvspan(2 * math.pi / d1[1], 2 * math.pi / d1[0], color="0.9", label="D1")
    ax_p.set_xlabel("spatial frequency Omega [rad/m]")
    ax_p.set_ylabel("one-sided PSD [m^2/(rad/m)]")
    ax_p.legend(loc="lower left", fontsize="small")

    def swap(v):  # Omega [rad/m] <-> wavelength [m], its own inverse
        v = np.asarray(v, dtype=float)
        with np.errstate(divide="ignore"):
            return np.where(v > 0, 2 * math.pi / np.where(v > 0, v, 1.0), np.inf)

    top = ax_p.secondary_xaxis("top", functions=(swap, swap))
    top.set_xlabel("wavelength [m]")
    from matplotlib.ticker import StrMethodFormatter

    top.xaxis.set_major_formatter(StrMethodFormatter("{x:g}"))
    return axes
