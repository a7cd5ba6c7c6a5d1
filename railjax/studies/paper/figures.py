"""The paper study's PNG figures, in the kind of the paper's Figs 4-7, plus the Monte Carlo views.

Each ``fig_*`` function draws one figure of the reference sweep (arrays shaped ``(quality, speed,
seed, ...)``) on an Agg :class:`matplotlib.figure.Figure` and returns it; :func:`write_figures`
draws them all and saves them. matplotlib is imported inside the functions (importing
:mod:`railjax.studies.paper` does not import it), and no display is needed.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from railjax.common.safeio import write_figure
from railjax.io import plotting
from railjax.solve.integrate import POINTS
from railjax.studies.paper.scenario import PAPER_TABLE2, POINT_NAMES, STATISTICS, speed_key

__all__ = [
    "fig_floor_acceleration",
    "fig_max_displacement",
    "fig_sensitivity",
    "fig_spectra",
    "fig_table2_distributions",
    "fig_wheelset_displacement",
    "write_figures",
]


@dataclasses.dataclass(frozen=True)
class _Sweep:
    """What the figures read from the reference sweep (numpy)."""

    result: object
    clearance_m: float
    diverged: np.ndarray  # (quality, speed, seed) bool
    keep: np.ndarray  # (n_saved,) samples inside the evaluated stretch
    speeds: list[float]  # [km/h]
    iq: int  # index of QN2

    @classmethod
    def of(cls, result, params) -> _Sweep:
        from railjax.solve.samples import evaluated_samples

        s = result.series
        return cls(
            result=result,
            clearance_m=float(np.asarray(params.track.clearance)),
            diverged=np.asarray(result.metrics.diverged, bool),
            keep=evaluated_samples(result.plan, np.asarray(s.acc).shape[3]),
            speeds=[float(v) for v in result.speeds_kmh],
            iq=list(result.qualities).index("QN2"),
        )

    @property
    def iv200(self) -> int:
        return self.speeds.index(200.0)

    def first_ok(self, iq: int, iv: int) -> int:
        """Index of the first non-diverged seed (0 if all diverged)."""
        ok = np.flatnonzero(~self.diverged[iq, iv])
        return int(ok[0]) if ok.size else 0


def _figure(figsize):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def fig_wheelset_displacement(sw: _Sweep):
    """Fig 4: wheelset displacement at 200 km/h (QN2, first non-diverged seed)."""
    s, iq, iv = sw.result.series, sw.iq, sw.iv200
    n = sw.first_ok(iq, iv)
    d = np.asarray(s.distance)[iq, iv, n]
    fig = _figure((9, 4))
    ax = plotting.plot_wheelset_displacement(
        d, np.asarray(s.u)[iq, iv, n], clearance_m=sw.clearance_m, ax=fig.add_subplot()
    )
    ax.axvspan(d[sw.keep][0], d[sw.keep][-1], color="0.92", zorder=0)
    ax.set_title(f"QN2, 200 km/h, seed {int(sw.result.seeds[n])}: wheelset/track displacement")
    return fig


def fig_max_displacement(sw: _Sweep):
    """Fig 6 (the paper's name kept): max displacement per wheelset, every quality and speed."""
    u_max = np.asarray(sw.result.metrics.u_max)
    qualities = sw.result.qualities
    fig = _figure((9, 6))
    axes = fig.subplots(len(qualities), len(sw.speeds), squeeze=False, sharey=True)
    for a, q in enumerate(qualities):
        for b, v in enumerate(sw.speeds):
            ax = plotting.plot_max_displacement(
                u_max[a, b][~sw.diverged[a, b]], clearance_m=sw.clearance_m, ax=axes[a, b]
            )
            ax.set_title(f"{q}, {v:g} km/h", fontsize="medium")
    return fig


def fig_floor_acceleration(sw: _Sweep):
    """Fig 5: floor accelerations at both speeds (QN2, first non-diverged seed of each)."""
    s, iq, keep = sw.result.series, sw.iq, sw.keep
    fig = _figure((9, 6))
    axes = fig.subplots(len(sw.speeds), 1, squeeze=False)[:, 0]
    for b, v in enumerate(sw.speeds):
        n = sw.first_ok(iq, b)
        ax = plotting.plot_floor_acceleration(
            np.asarray(s.time)[iq, b, n][keep], np.asarray(s.acc)[iq, b, n][keep], ax=axes[b]
        )
        ax.set_title(f"QN2, {v:g} km/h, seed {int(sw.result.seeds[n])}", fontsize="medium")
    return fig


def _label_peaks_on(ax, peaks: list[dict]) -> None:
    """A dotted line at each peak and its mode's name once, along the bottom of the axes.

    The peak values are written above the curves (:func:`railjax.io.plotting.plot_spectrum`);
    the mode names stand at the bottom, clear of them, one per frequency.
    """
    seen = set()
    for pk in peaks:
        key = round(pk["frequency_hz"], 2)
        if key in seen:
            continue
        seen.add(key)
        ax.axvline(pk["frequency_hz"], color="0.5", ls=":", lw=0.8)
        ax.text(
            pk["frequency_hz"], 0.02, f" {pk['mode'] or '?'}",
            rotation=90, va="bottom", ha="right", fontsize="x-small", color="0.3",
            transform=ax.get_xaxis_transform(),
        )  # fmt: skip


def fig_spectra(sw: _Sweep, report: dict):
    """Fig 7: seed-averaged spectra at 200 km/h, peaks labelled by the nearest mode."""
    from railjax.io.results import sweep_psd

    qualities = sw.result.qualities
    f, psd, _ = sweep_psd(sw.result)
    fig = _figure((10, 4.5 * len(qualities)))
    axes = fig.subplots(len(qualities), 1, squeeze=False)[:, 0]
    for a, q in enumerate(qualities):
        ax, g = axes[a], psd[a, sw.iv200]
        if not np.any(np.isfinite(g)):
            ax.set_title(f"{q}, 200 km/h: no spectrum")
            continue
        plotting.plot_spectrum(f, g, ax=ax)
        _label_peaks_on(ax, report["spectral_peaks_hz"][q]["200"])
        plotting.log_frequency_axis(ax, ax.get_xlim())
        n_ok = int((~sw.diverged[a, sw.iv200]).sum())
        ax.set_title(f"{q}, 200 km/h: PSD averaged over {n_ok} seeds (peaks: nearest mode)")
    return fig


def _distribution(ax, sets, paper: list[float], title: str, stat: str) -> None:
    """Box plots and members of one Table-2 row per preset, the paper's values as X.

    ``sets``: ``[(label, data (n_ok, 3), colour), ...]``, drawn side by side at each point.
    """
    pos = np.arange(1, len(POINTS) + 1)
    width = 0.7 / len(sets)
    for k, (label, data, color) in enumerate(sets):
        at = pos + (k - (len(sets) - 1) / 2) * width
        if data.shape[0]:
            box = ax.boxplot(data, positions=at, widths=0.8 * width, whis=(5, 95),
                             patch_artist=True, manage_ticks=False)  # fmt: skip
            for patch in box["boxes"]:
                patch.set(facecolor=color, alpha=0.3)
            for i in range(len(POINTS)):
                jitter = at[i] + 0.15 * width * np.linspace(-1, 1, data.shape[0])
                ax.plot(jitter, data[:, i], ".", color=color, ms=3, alpha=0.7)
        ax.plot([], [], "s", color=color, alpha=0.5, label=f"{label} ({data.shape[0]} seeds)")
    ax.plot(pos, paper, "rX", ms=10, label="paper, Table 2")
    ax.set_xticks(pos, [POINT_NAMES[p] for p in POINTS], fontsize="small")
    ax.set_ylabel(f"{stat} lateral acceleration [m/s²]")
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize="x-small")


def fig_table2_distributions(sw: _Sweep, label: str, others=()):
    """Monte Carlo distributions of the Table-2 cells (QN2) of every preset run, with the paper's.

    ``others``: ``[(label, SweepResult), ...]`` of the other presets the study ran (the
    validation run of the identified preset), same qualities, speeds and seeds (metrics only).
    """
    iq = sw.iq
    fig = _figure((10, 7))
    axes = fig.subplots(2, len(sw.speeds), squeeze=False)
    runs = [(label, sw.result.metrics, sw.diverged)]
    runs += [(name, res.metrics, np.asarray(res.metrics.diverged)) for name, res in others]
    for r, (stat, field) in enumerate((("max", "acc_max"), ("rms", "acc_rms"))):
        for b, v in enumerate(sw.speeds):
            sets = [(name, np.asarray(getattr(m, field))[iq, b][~bad[iq, b]], f"C{k}")
                    for k, (name, m, bad) in enumerate(runs)]  # fmt: skip
            paper = [PAPER_TABLE2["QN2"][speed_key(v)][p][stat] for p in POINTS]
            title = f"QN2, {v:g} km/h: {stat} (whiskers 5-95 %)"
            _distribution(axes[r, b], sets, paper, title, stat)
    return fig


def _ratio(b, base) -> float:
    if b.get("median") is None or base.get("median") in (None, 0.0):
        return math.nan
    return b["median"] / base["median"]


def fig_sensitivity(sens: dict):
    """Median of each QN2 cell per sensitivity variant, relative to the same-seed reference."""
    fig = _figure((11, 5))
    ax = fig.add_subplot()
    cells = [(v, p, st) for v in ("100", "200") for st in STATISTICS for p in POINTS]
    base = [sens["baseline"][v]["cells"][p][st] for v, p, st in cells]
    x = np.arange(len(cells))
    for k, var in enumerate(sens["variants"]):
        res = [var["results"][v]["cells"][p][st] for v, p, st in cells]
        y = [_ratio(b, b0) for b, b0 in zip(res, base, strict=True)]
        ax.plot(x, y, "o-", lw=0.8, ms=4, label=var["label"], color=f"C{k % 10}")
    paper = [
        _ratio({"median": PAPER_TABLE2["QN2"][v][p][st]}, b0)
        for (v, p, st), b0 in zip(cells, base, strict=True)
    ]
    ax.plot(x, paper, "kX", ms=10, label="paper")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, [f"{v} {st}\n{p}" for v, p, st in cells], fontsize="x-small")
    ax.set_ylabel("median / reference median (same seeds)")
    ax.set_title(f"QN2 sensitivity, {sens['n_seeds']} seeds per variant")
    ax.legend(fontsize="x-small", ncol=3)
    return fig


def write_figures(
    result, report: dict, params, out_dir: Path, *, label: str = "reference", others=()
) -> dict[str, str]:
    """Draw every figure of the study and save it as PNG in ``out_dir``.

    Args:
        result: the reference :class:`railjax.solve.sweep.SweepResult` (with series).
        report: the report dict (its spectral peaks and sensitivity results are drawn).
        params: the sweep's parameters (for the flange clearance).
        out_dir: existing directory.
        label: the reference car's name (its preset) in the legends.
        others: ``[(label, SweepResult), ...]``: the other presets the study ran, drawn beside
            the reference where the figure compares runs (the Table 2 distributions).

    Returns:
        ``{name: path}`` of the files written, the name being the file's stem.
    """
    sw = _Sweep.of(result, params)
    figures = {
        "fig4_wheelset_displacement_200kmh": lambda: fig_wheelset_displacement(sw),
        "fig6_max_wheelset_displacement": lambda: fig_max_displacement(sw),
        "fig5_floor_acceleration": lambda: fig_floor_acceleration(sw),
        "fig7_spectra_200kmh": lambda: fig_spectra(sw, report),
        "fig_table2_distributions": lambda: fig_table2_distributions(sw, label, others),
    }
    if report.get("sensitivity"):
        figures["fig_sensitivity"] = lambda: fig_sensitivity(report["sensitivity"])
    files = {}
    for name, draw in figures.items():
        path = Path(out_dir) / f"{name}.png"
        write_figure(draw(), path, dpi=110)
        files[name] = str(path)
    return files
