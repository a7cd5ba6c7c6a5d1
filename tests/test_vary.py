"""Parameter sweeps: designs, a varied sweep against the loop of single sweeps, no retrace."""

import json

import numpy as np
import pytest
from json_units import missing_units
from tracing import traces

import railjax
from railjax.common.errors import ConfigError
from railjax.model.trackspec import TrackSpec
from railjax.model.vary import SET_DIM, parameter_design, parse_vary
from railjax.solve.plan import RunConfig
from railjax.solve.sweep import sweep

RUN = dict(config=RunConfig(length_m=22.0, lead_in_m=25.0), track=TrackSpec(taper_m=5.0), n_seeds=2)
GRID = {"c_yc": [10e3, 20e3], "conicity": [0.15, 0.25]}


@pytest.fixture(scope="module")
def grid_sweep(params):
    return sweep(params, speeds_kmh=[150.0], vary=GRID, **RUN)


def test_grid_design_is_the_full_product():
    d = parameter_design({"c_yc": [1.0, 2.0, 3.0], "k_yc": [5.0, 6.0]})
    assert d.shape == (3, 2) and d.dims == ("c_yc", "k_yc") and d.n_sets == 6
    assert d.values.tolist() == [[a, b] for a in (1.0, 2.0, 3.0) for b in (5.0, 6.0)]
    lst = parameter_design([{"c_yc": 1.0, "mu": 0.3}, {"c_yc": 2.0, "mu": 0.4}])
    assert lst.dims == (SET_DIM,) and lst.shape == (2,) and lst.axes["mu"].tolist() == [0.3, 0.4]


@pytest.mark.parametrize(
    ("vary", "match"),
    [
        ({"c_yx": [1.0]}, "nearest: c_yc"),
        ({}, "at least one"),
        ({"c_yc": []}, "non-empty"),
        ({"c_yc": [1.0, np.nan]}, "finite"),
        ({"c_yc": "1e4"}, "numbers"),
        ([{"c_yc": 1.0}, {"c_xc": 2.0}], "every set must name"),
        ([], "at least one set"),
        ("c_yc", "mapping"),
    ],
)
def test_bad_designs_raise(vary, match):
    with pytest.raises(ConfigError, match=match):
        parameter_design(vary)


@pytest.mark.parametrize(
    ("text", "values"),
    [("c_yc=5e3:40e3:8", np.linspace(5e3, 40e3, 8)), ("conicity=0.1,0.2", [0.1, 0.2])],
)
def test_parse_vary(text, values):
    name, got = parse_vary(text)
    assert name == text.split("=")[0]
    np.testing.assert_array_equal(got, values)


@pytest.mark.parametrize("text", ["c_yc", "c_yc=1:2", "c_yc=1:2:0", "c_yc=a,b", "nope=1"])
def test_parse_vary_rejects(text):
    with pytest.raises(ConfigError):
        parse_vary(text)


def test_invalid_set_names_the_set(params):
    with pytest.raises(railjax.ParameterError, match="vary set .*c_yc"):
        sweep(params, speeds_kmh=[150.0], vary={"c_yc": [1e4, -1.0]}, **RUN)


def test_varied_sweep_equals_the_loop_of_single_sweeps(params, grid_sweep):
    assert grid_sweep.metrics.acc_rms.shape == (2, 2, 1, 1, 2, 3)
    for i, c_yc in enumerate(GRID["c_yc"]):
        for j, conicity in enumerate(GRID["conicity"]):
            p = railjax.with_values(params, c_yc=c_yc, conicity=conicity)
            solo = sweep(p, speeds_kmh=[150.0], **RUN)
            for name in ("acc_max", "acc_rms", "u_max", "sum_y_max", "y_over_q_max", "q_min"):
                got = getattr(grid_sweep.metrics, name)[i, j]
                # Per-member against shared matrices: another XLA program, round-off only
                # (measured 6.2e-14).
                np.testing.assert_allclose(got, getattr(solo.metrics, name), rtol=1e-12)
    # The parameters matter: the four sets differ.
    rms = grid_sweep.metrics.acc_rms.reshape(4, -1)
    assert len({tuple(np.round(r, 12)) for r in rms}) == 4


def test_varying_parameters_never_retraces(params, grid_sweep):
    other = {"c_yc": [12e3, 30e3], "conicity": [0.1, 0.3]}
    with traces() as later:
        sweep(params, speeds_kmh=[150.0], vary=other, **RUN)
        sweep(params, speeds_kmh=[140.0], vary=[{"c_xc": 1e4, "mu": 0.3}] * 4, **RUN)
    assert "sweep_members" not in later


def test_step_is_stable_for_the_most_demanding_set(params):
    # A heavier wheelset spin inertia lowers the stiff creep rate; a lighter one raises it: the
    # sweep must take the step the lightest needs at the lowest speed.
    light = 0.3 * float(params.bodies.J_yw)
    cheap = RunConfig(
        length_m=22.0,
        lead_in_m=25.0,
        options=railjax.ModelOptions(creep_law="kalker", normal_load_passes=0),
    )  # the step does not depend on the law
    run = {**RUN, "config": cheap}
    res = sweep(params, speeds_kmh=[120.0], vary={"J_yw": [float(params.bodies.J_yw), light]},
                **run)  # fmt: skip
    alone = sweep(railjax.with_values(params, J_yw=light), speeds_kmh=[120.0], **run)
    assert res.plan.step_m == alone.plan.step_m < 0.05
    assert res.settings["step_m"] == res.plan.step_m


def test_vary_dataset_has_one_dimension_per_parameter(params, grid_sweep):
    from railjax.io.results import sweep_to_dataset

    ds = sweep_to_dataset(grid_sweep, params)
    assert ds.acc_rms.dims == ("c_yc", "conicity", "quality", "speed", "seed", "point")
    assert ds.c_yc.attrs["units"] == "N s/m" and ds.conicity.attrs["units"] == "1"
    np.testing.assert_array_equal(ds.c_yc.values, GRID["c_yc"])
    # Select and reduce like any other dimension.
    one = ds.acc_rms.sel(c_yc=20e3, conicity=0.25).median("seed")
    np.testing.assert_allclose(
        one.values, np.median(grid_sweep.metrics.acc_rms[1, 1], axis=-2), rtol=1e-15
    )


def test_vary_summary_nests_one_level_per_parameter(grid_sweep):
    from railjax.io.summary import summarise

    s = summarise(grid_sweep)
    assert len(s["runs"]) == 4 and s["vary"]["dims"] == ["c_yc", "conicity"]
    leaf = s["grid"]["c_yc"]["20000"]["conicity"]["0.25"]["runs"]
    assert leaf[0]["parameters"] == {"c_yc": 20000.0, "conicity": 0.25}
    expected = float(np.median(grid_sweep.metrics.acc_rms[1, 1, 0, 0, :, 0]))
    assert leaf[0]["points"]["centre"]["rms"]["median"] == pytest.approx(expected, rel=1e-15)


TINY_CLI = ["simulate", "--speed-kmh", "150", "--seeds", "2", "--length-m", "22",
            "--no-progress", "--json"]  # fmt: skip


def test_cli_vary_runs_and_plots(tmp_path, capsys):
    from railjax.cli import main

    rc = main([*TINY_CLI, "--vary", "c_yc=1e4:2e4:2", "--vary", "c_xc=20e3,40e3",
               "--plot", str(tmp_path / "fig")])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert set(out["grid"]["c_yc"]["10000"]["c_xc"]) == {"20000", "40000"}
    assert missing_units(out) == [] and out["units"]["c_yc"] == "N s/m"
    assert (tmp_path / "fig" / "vary_QN2_150kmh.png").stat().st_size > 0


@pytest.mark.parametrize(
    "extra",
    [["--vary", "c_yx=1:2:3"], ["--vary", "c_yc=1:2"], ["--vary", "c_yc=-1,2"],
     ["--vary", "c_yc=1,2", "--vary", "c_yc=3,4"], ["--vary", "c_yc"]],
)  # fmt: skip
def test_cli_vary_bad_input_exits_2_with_one_line(extra, capsys):
    from railjax.cli import main

    rc = main([*TINY_CLI, *extra])
    err = capsys.readouterr()
    assert rc == 2 and err.out == ""
    lines = err.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("railjax: error:"), err.err
