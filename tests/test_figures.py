"""Figures that read well: no label collisions, readable log axes, no impossible axis values."""

import math

import jax
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from railjax.io import plotting, study_plots  # noqa: E402
from railjax.studies.paper.figures import _label_peaks_on  # noqa: E402


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _psd_with_peaks(f, centres, width=0.08):
    return sum(np.exp(-0.5 * ((np.log(f) - math.log(c)) / width) ** 2) for c in centres) + 1e-4


def test_spectrum_labels_each_peak_once_and_mode_names_stay_clear_of_them():
    f = np.linspace(0.3, 20.0, 400)
    # front and rear peak one bin apart at 4.3 Hz: one label there, not two on top of each other
    psd = np.stack([_psd_with_peaks(f, [1.1]), _psd_with_peaks(f, [0.87, 4.30]),
                    _psd_with_peaks(f, [0.87, 4.35])])  # fmt: skip
    _, ax = plt.subplots()
    plotting.plot_spectrum(f, psd, ax=ax)
    values = sorted(float(t.get_text()) for t in ax.texts)
    assert len(values) == 3 and values[0] == pytest.approx(0.87, abs=0.03)
    assert np.all(np.diff(np.log(values)) >= plotting.PEAK_LABEL_SPACING)
    peaks = [{"frequency_hz": 0.87, "mode": "carbody yaw"}, {"frequency_hz": 0.87, "mode": "x"},
             {"frequency_hz": 4.3, "mode": "bogie lateral, in phase"}]  # fmt: skip
    n_before = len(ax.texts)
    _label_peaks_on(ax, peaks)
    names = ax.texts[n_before:]
    assert [t.get_text().strip() for t in names] == ["carbody yaw", "bogie lateral, in phase"]
    assert all(t.get_position()[1] < 0.1 for t in names)  # along the bottom, values at the top


def test_log_frequency_axis_has_plain_ticks():
    fig, ax = plt.subplots()
    ax.plot([0.3, 20.0], [1.0, 1.0])
    plotting.log_frequency_axis(ax, (0.3, 20.0))
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == ["0.3", "0.5", "1", "2", "3", "5", "10", "20"]


@pytest.mark.parametrize("n", [2, 7])
def test_parameter_maps_never_show_negative_values(n):
    x, y = np.geomspace(4e3, 6e4, n), np.geomspace(5e3, 2e5, n)  # dampers [N s/m]
    _, ax = plt.subplots()
    study_plots.plot_metric_map(x, y, np.add.outer(x, y), names=("c_yc", "c_xc"),
                                units=("N s/m", "N s/m"), label="z", ax=ax)  # fmt: skip
    assert ax.get_xscale() == ax.get_yscale() == "log"
    assert ax.get_xlim()[0] > 0 and ax.get_ylim()[0] > 0
    edges, log = study_plots.cell_edges([0.0, 0.1, 0.2])  # a linear grid from zero
    assert not log and edges[0] == 0.0 and np.allclose(edges[1:], [0.05, 0.15, 0.25])


def test_track_figure_is_titled_and_shows_the_d1_band_and_wavelengths():
    import railjax
    from railjax.model.track import band_pass

    railjax.configure()
    tr = railjax.sample_alignment(jax.random.key(3), 1.1e-3, length_m=300.0, dx_m=0.25)
    ax_x, ax_p = plotting.plot_alignment(tr, sigma_m=1.1e-3, title="QN2, seed 3")
    assert ax_x.get_title() == "QN2, seed 3"
    alignment, d1 = ax_x.get_lines()
    np.testing.assert_allclose(d1.get_ydata(), 1e3 * np.asarray(band_pass(tr.values, tr.dx)))
    assert "D1 band 3-25 m" in d1.get_label()
    (top,) = ax_p.child_axes  # the wavelength axis
    assert top.get_xlabel() == "wavelength [m]"


def test_table2_figure_shows_every_preset_beside_the_paper(tmp_path):
    from types import SimpleNamespace

    from railjax.solve.integrate import POINTS
    from railjax.studies.paper.figures import _Sweep, fig_table2_distributions
    from railjax.studies.paper.scenario import PAPER_TABLE2

    rng = np.random.default_rng(0)
    shape = (2, 2, 5, 3)  # (quality QN1/QN2, speed 100/200, seed, point)

    def metrics(scale, n_diverged):
        diverged = np.zeros(shape[:3], bool)
        diverged[1, :, :n_diverged] = True
        acc = scale * rng.uniform(0.5, 1.5, shape)
        return SimpleNamespace(acc_max=acc, acc_rms=acc / 3, diverged=diverged)

    ref, fitted = metrics(0.3, 0), metrics(0.2, 1)
    sw = _Sweep(result=SimpleNamespace(metrics=ref), clearance_m=0.012, diverged=ref.diverged,
                keep=np.ones(1, bool), speeds=[100.0, 200.0], iq=1)  # fmt: skip
    fig = fig_table2_distributions(
        sw, "dumitriu2016", [("identified", SimpleNamespace(metrics=fitted))]
    )
    fig.savefig(tmp_path / "table2.png")
    axes = fig.axes
    assert len(axes) == 4  # max and rms rows, one column per speed
    for k, ax in enumerate(axes):
        stat, speed = ("max", "rms")[k // 2], ("100", "200")[k % 2]
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        # Both presets, each with the seeds it kept (the diverged one left out), and the paper.
        assert legend == ["dumitriu2016 (5 seeds)", "identified (4 seeds)", "paper, Table 2"]
        paper = [line for line in ax.lines if line.get_label() == "paper, Table 2"][0]
        assert list(paper.get_ydata()) == [PAPER_TABLE2["QN2"][speed][p][stat] for p in POINTS]
        # Every kept member of both presets is drawn, none of the diverged one.
        field = "acc_max" if stat == "max" else "acc_rms"
        drawn = np.concatenate([line.get_ydata() for line in ax.lines if line.get_marker() == "."])
        kept = [getattr(m, field)[1, k % 2][~m.diverged[1, k % 2]] for m in (ref, fitted)]
        assert sorted(drawn) == sorted(np.concatenate([x.ravel() for x in kept]))
        assert ax.get_ylim()[0] == 0.0
