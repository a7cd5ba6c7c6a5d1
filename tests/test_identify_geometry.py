"""Identification on the profile model (railjax.studies.identify_geometry): the geometry grid and
its ranges, each point on its own table, the least loss chosen, bounds and the comparison reported.

The fits themselves are :func:`railjax.identify`'s (tested in test_identify, recovering a known
car); here each point's fit is replaced by a loss computed from the point's own table, so that
the grid search is checked without running Levenberg-Marquardt twelve times.
"""

import types

import numpy as np
import pytest

import railjax
from railjax.studies import identify_geometry as ig
from railjax.studies.identification import OBSERVABLES


@pytest.fixture(scope="module")
def car():
    railjax.configure()
    # A coarse table (cheap to rebuild at every point) that covers the flange at 1440 mm.
    coarse = railjax.geometry(inclination=0.025, half_range_m=9e-3, step_m=0.25e-3)
    return railjax.with_table(railjax.load_preset("dumitriu2016"), coarse)


def test_the_grid_is_checked_against_the_ranges_and_their_reasons():
    grid = ig.check_geometry_grid({"rail_inclination": [0.025, 0.0125, 0.025]})
    assert grid == {"rail_inclination": (0.0125, 0.025)}  # sorted, once each
    with pytest.raises(railjax.ConfigError, match=r"track_gauge: give values in \[1.432, 1.44\] m"):
        ig.check_geometry_grid({"track_gauge": [1.435, 1.5]})
    with pytest.raises(railjax.ConfigError, match="'conicity' is not one of"):
        ig.check_geometry_grid({"conicity": [0.1]})
    for name, rng in ig.GEOMETRY_RANGES.items():
        assert rng.lo < rng.hi and len(rng.why) > 40, name


def _fake_fit(scores):
    """An ``identify`` stand-in: the loss of a car from its own table's origin block."""

    def fit(car, unknowns, **_):
        block = car.wheel_rail.origin.block
        key = (round(block["inclination"], 6), round(block["gauge_m"]["value"], 6))
        scores.append(key)
        loss = 1e4 * (key[0] - 0.0125) ** 2 + 1e4 * (key[1] - 1.440) ** 2
        residuals = np.full(len(OBSERVABLES), np.sqrt(loss / len(OBSERVABLES)))
        return types.SimpleNamespace(
            loss=loss, residuals=residuals, values={"h_floor": 0.8}, at_bound=lambda: {},
            hunting_hz=3.6, table2_inside=lambda: 6, params=car, to_dict=lambda: {"loss": loss},
        )  # fmt: skip

    return fit


def test_every_point_runs_on_its_own_table_and_the_least_loss_is_the_fit(
    car, monkeypatch, tmp_path
):
    seen = []
    monkeypatch.setattr(ig, "identify", _fake_fit(seen))
    grid = {"rail_inclination": [0.0125, 0.025], "track_gauge": [1.435, 1.440]}
    fit = ig.identify_geometry(car, grid)
    assert seen == [(i, g) for i in (0.0125, 0.025) for g in (1.435, 1.44)]
    assert fit.points[fit.best] == {"rail_inclination": 0.0125, "track_gauge": 1.44}
    # The tables differ: the gauge moves the centred contact, so e0 with it.
    e0 = {(p["rail_inclination"], p["track_gauge"]): float(r.params.contact.e0)
          for p, r in zip(fit.points, fit.results, strict=True)}  # fmt: skip
    assert e0[(0.0125, 1.44)] > e0[(0.0125, 1.435)]
    # Both at the ends of their ranges.
    assert fit.at_bound() == {"rail_inclination": "lower bound of its range",
                              "track_gauge": "upper bound of its range"}  # fmt: skip
    doc = fit.to_dict()
    assert len(doc["points"]) == 4 and doc["best"]["track_gauge"] == 1.44
    assert [c["observable"] for c in doc["comparison"]] == list(OBSERVABLES)
    from railjax.io.study_plots import plot_geometry_identification

    plot_geometry_identification(doc).savefig(tmp_path / "fit.png")
    assert (tmp_path / "fit.png").stat().st_size > 10_000
    # At the end of a grid that stops short of the range: the data ask beyond the grid.
    short = ig.identify_geometry(car, {"rail_inclination": [0.02, 0.025]})
    why = "lowest point of the grid (not the range's end)"
    assert short.at_bound() == {"rail_inclination": why}


def test_the_command_line_refuses_a_bad_geometry_grid(capsys):
    from test_cli_guards import refused

    argv = ["identify", "--preset", "dumitriu2016-s1002", "--geometry"]
    assert "track_gauge: give values in" in refused(capsys, [*argv, "track_gauge=1.5"])
    line = refused(capsys, [*argv, "rail_inclination=0.02", "--geometry", "rail_inclination=0.03"])
    assert "--geometry rail_inclination given twice" in line
    assert "--geometry" in refused(capsys, [*argv, "rail_inclination=a,b"])
