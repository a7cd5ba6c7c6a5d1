"""Critical speed and modes over parameter sets: the batched map against single-set calls."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from json_units import missing_units
from tracing import traces

import railjax
from railjax.analysis import critical_speed as critical_speed_mod
from railjax.analysis import modes as modes_mod
from railjax.analysis.critical_speed import critical_speed_map, modes_map
from railjax.cli import main
from railjax.model.options import ModelOptions

# Four sets in every map below (2 x 2 grid or a list of 4): one compiled program for the module.
GRID = {"conicity": [0.1, 0.3], "c_xc": [10e3, 40e3]}
TOL_KMH = 0.1  # the bisection's final bracket, as in find_critical_speed


@pytest.fixture(scope="module")
def grid_map(params):
    return critical_speed_map(params, GRID)


def test_grid_map_equals_single_critical_speed_calls(params, grid_map):
    cm = grid_map
    assert cm.design.shape == (2, 2) and cm.speed_kmh.shape == (2, 2)
    assert cm.found.all() and not cm.unstable_at_v_min.any()
    for i, conicity in enumerate(GRID["conicity"]):
        for j, c_xc in enumerate(GRID["c_xc"]):
            p = railjax.with_values(params, conicity=conicity, c_xc=c_xc)
            single = critical_speed_mod.find_critical_speed(p)
            assert critical_speed_mod.critical_speed(p) == single.speed_kmh
            # Same grid, brackets and midpoints: equal to within the bisection tolerance (in
            # practice to rounding; only the batched eigenvalue routine differs).
            assert abs(cm.speed_kmh[i, j] - single.speed_kmh) <= TOL_KMH
            assert cm.mode[i, j] == single.mode
            assert cm.frequency_hz[i, j] == pytest.approx(single.frequency_hz, rel=1e-6)
    # Not a flat map: conicity lowers the critical speed far more than c_xc raises it.
    assert cm.speed_kmh[1, 0] < cm.speed_kmh[0, 0] - 100.0
    assert cm.speed_kmh[0, 1] > cm.speed_kmh[0, 0]


def test_list_design_equals_single_calls(params):
    sets = [
        {"conicity": 0.12, "c_xc": 20e3},
        {"conicity": 0.2, "c_xc": 50e3},
        {"conicity": 0.25, "c_xc": 15e3},
        {"conicity": 0.4, "c_xc": 60e3},
    ]
    with traces() as seen:
        cm = critical_speed_map(params, sets)
    # Four sets of any form are the grid's shapes: the program compiled for the grid runs.
    assert "_critical_speed_map_jit" not in seen
    assert cm.design.shape == (4,) and cm.design.dims == ("set",)
    want = [critical_speed_mod.critical_speed(railjax.with_values(params, **s)) for s in sets]
    np.testing.assert_allclose(cm.speed_kmh, want, rtol=0, atol=TOL_KMH)  # bisection tolerance
    doc = cm.to_dict()
    assert doc["vary"]["kind"] == "list" and len(doc["sets"]) == 4
    assert doc["sets"][3]["conicity"] == 0.4 and doc["sets"][3]["c_xc"] == 60e3
    assert doc["sets"][3]["critical_speed_kmh"] == pytest.approx(want[3], abs=TOL_KMH)


def test_sets_without_a_crossing_are_flagged(params):
    # Search 200-400 km/h: conicity 0.01 is stable to 400, 0.15 crosses at ~233, 0.3 (~159) and
    # 0.5 are unstable from the start of the range.
    vary = {"conicity": [0.01, 0.15, 0.3, 0.5]}
    cm = critical_speed_map(params, vary, v_min_kmh=200.0, v_max_kmh=400.0)
    assert cm.found.tolist() == [False, True, False, False]
    assert cm.unstable_at_v_min.tolist() == [False, False, True, True]
    assert np.isnan(cm.speed_kmh[[0, 2, 3]]).all() and 200 < cm.speed_kmh[1] < 400
    assert cm.margin[0] < 0 < cm.margin[2] and cm.margin[1] == 0.0  # max Re lam at the ends
    assert cm.mode[0] == "" and math.isnan(cm.frequency_hz[0])
    for k, c in enumerate(vary["conicity"]):
        single = critical_speed_mod.find_critical_speed(
            railjax.with_values(params, conicity=c), 200.0, 400.0
        )
        assert (single.found, single.unstable_at_v_min) == (cm.found[k], cm.unstable_at_v_min[k])
        assert math.isnan(single.speed_kmh) == (not single.found)  # one convention: NaN
        assert single.margin == pytest.approx(cm.margin[k], rel=1e-9, abs=1e-12)
        assert single.mode == cm.mode[k]
    rec = cm.records()
    assert rec[0]["critical_speed_kmh"] is None and rec[0]["critical_mode"] is None
    assert rec[2]["unstable_at_search_start"] and rec[2]["critical_mode"] == cm.mode[2]


def test_grid_to_dict_nests_one_level_per_parameter(grid_map):
    doc = json.loads(json.dumps(grid_map.to_dict()))
    assert doc["vary"]["dims"] == ["conicity", "c_xc"]
    assert doc["vary"]["units"] == {"conicity": "1", "c_xc": "N s/m"}
    assert list(doc["sets"]) == ["conicity"] and list(doc["sets"]["conicity"]) == ["0.1", "0.3"]
    leaf = doc["sets"]["conicity"]["0.3"]["c_xc"]["10000"]
    assert leaf["critical_speed_kmh"] == grid_map.speed_kmh[1, 0] and leaf["found"] is True
    assert doc["critical_search_kmh"] == [5.0, 600.0] and doc["creep_law"] == "kalker"


def test_modes_map_equals_single_mode_sets(params):
    mm = modes_map(params, GRID, 200.0)
    assert mm.damping_ratio.shape == (2, 2) and len(mm.mode_sets) == 4
    for k in range(4):
        values = mm.design.set_values(k)
        ms = modes_mod.modes(railjax.with_values(params, **values), 200.0)
        i, j = np.unravel_index(k, (2, 2))
        # Same Jacobian, batched vs single eigenvalue calls: rounding only.
        assert mm.damping_ratio[i, j] == pytest.approx(ms.damping_ratio.min(), abs=1e-9)
        assert mm.max_real_part[i, j] == pytest.approx(ms.max_real_part, abs=1e-9)
        assert mm.mode[i, j] == ms.dominant[int(np.argmin(ms.damping_ratio))]
    # 200 km/h lies between the critical speeds of conicity 0.1 (~285) and 0.3 (~160).
    assert (mm.damping_ratio[0] > 0).all() and (mm.damping_ratio[1] < 0).all()


def test_maps_never_retrace_for_new_values(params):
    # Options no other test uses, so that the first call must compile (the probe works).
    options = ModelOptions(creep_law="kalker", normal_load_passes=3)
    kw = dict(v_min_kmh=100.0, v_max_kmh=300.0, n_grid=6, options=options)
    with traces() as first:
        critical_speed_map(params, {"conicity": [0.1, 0.2]}, **kw)
    assert first.count("_critical_speed_map_jit") == 1
    with traces() as later:
        critical_speed_map(params, {"conicity": [0.15, 0.3]}, **kw)
        critical_speed_map(params, {"c_xc": [5e3, 80e3]}, **{**kw, "v_max_kmh": 500.0})
        critical_speed_map(params, [{"k_xb": 5e6}, {"k_xb": 2e7}], **{**kw, "tol_kmh": 0.5})
        modes_map(params, {"conicity": [0.1, 0.2]}, 150.0, options)
        modes_map(params, {"c_yc": [5e3, 30e3]}, 250.0, options)
    assert "_critical_speed_map_jit" not in later and "_spectra_over_sets_jit" not in later


@pytest.mark.parametrize(
    ("vary", "error", "match"),
    [
        ({"nosuch": [1.0]}, railjax.ConfigError, "unknown parameter"),
        ({"conicty": [0.1]}, railjax.ConfigError, "nearest: conicity"),
        ({"conicity": []}, railjax.ConfigError, "non-empty"),
        ({}, railjax.ConfigError, "at least one parameter"),
        ([], railjax.ConfigError, "at least one set"),
        ({"conicity": [0.1, float("nan")]}, railjax.ConfigError, "finite"),
        ({"conicity": [0.1, -0.2]}, railjax.ParameterError, "vary set"),
    ],
)
def test_bad_designs_raise(params, vary, error, match):
    with pytest.raises(error, match=match):
        critical_speed_map(params, vary)
    with pytest.raises(error, match=match):
        modes_map(params, vary, 100.0)


def test_bad_search_raises(params):
    with pytest.raises(railjax.ConfigError, match="v_min_kmh < v_max_kmh"):
        critical_speed_map(params, GRID, v_min_kmh=300.0, v_max_kmh=100.0)
    with pytest.raises(railjax.ConfigError, match="n_grid"):
        critical_speed_map(params, GRID, n_grid=1)
    with pytest.raises(railjax.ConfigError, match="outside"):
        modes_map(params, GRID, 700.0)


# --- plots and the command line -------------------------------------------------------------------


def test_plot_map_and_curve(params, grid_map):
    from matplotlib.collections import QuadMesh
    from matplotlib.figure import Figure

    from railjax.io.study_plots import plot_critical_speed_map

    ax = Figure().add_subplot()
    assert plot_critical_speed_map(grid_map, speed_kmh=200.0, ax=ax) is ax
    assert any(isinstance(c, QuadMesh) for c in ax.collections)
    assert ax.get_xlabel() == "conicity [1]" and ax.get_ylabel() == "c_xc [N s/m]"
    assert "red: 200 km/h" in ax.get_title()  # the operating speed's contour is drawn
    cm1 = critical_speed_map(params, {"conicity": [0.01, 0.15, 0.3, 0.5]}, v_min_kmh=200.0,
                               v_max_kmh=400.0)  # fmt: skip
    ax = plot_critical_speed_map(cm1, speed_kmh=[180.0], ax=Figure().add_subplot())
    assert ax.get_ylabel() == "linear critical speed [km/h]"
    labels = ax.get_legend_handles_labels()[1]
    assert {"stable to 400 km/h", "unstable at 200 km/h", "operating speed"} <= set(labels)


def _exit_status(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors exit directly
        return exc.code


def test_cli_vary_json(capsys, grid_map):
    argv = ["modes", "--vary", "conicity=0.1:0.3:2", "--vary", "c_xc=10e3,40e3", "--json"]
    assert main([*argv, "--speed-kmh", "200"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    doc = json.loads(out[0])
    assert doc["speed_kmh"] == [200.0] and doc["vary"]["dims"] == ["conicity", "c_xc"]
    assert missing_units(doc) == []
    leaf = doc["sets"]["conicity"]["0.3"]["c_xc"]["40000"]
    assert leaf["critical_speed_kmh"] == pytest.approx(grid_map.speed_kmh[1, 1], abs=1e-9)
    (least,) = leaf["least_damped"]
    assert least["speed_kmh"] == 200.0 and least["damping_ratio"] < 0  # above v_crit ~161 km/h


def test_cli_vary_text_and_plot(capsys, tmp_path):
    png = tmp_path / "map.png"
    argv = ["modes", "--vary", "conicity=0.1,0.3", "--vary", "c_xc=10e3,40e3", "--plot", str(png)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "linear critical speed of 4 parameter set(s)" in out and "at 200 km/h:" in out
    assert png.stat().st_size > 0


@pytest.mark.parametrize(
    "argv",
    [
        ["--vary", "nosuch=1:2:3"],
        ["--vary", "conicity"],
        ["--vary", "conicity="],
        ["--vary", "conicity=0.1:0.3"],
        ["--vary", "conicity=0.1:0.3:0"],
        ["--vary", "conicity=0.1,abc"],
        ["--vary", "conicity=-0.1,0.2"],
        ["--vary", "conicity=0.1", "--vary", "conicity=0.2"],
        ["--vary", "conicity=0.1", "--vary", "c_xc=1e4", "--vary", "c_yc=1e4", "--plot", "a.png"],
        ["--vary", "conicity=0.1", "--speed-kmh", "700"],
    ],
)
def test_cli_vary_bad_input(argv, capsys):
    assert _exit_status(["modes", *argv, "--json"]) == 2
    err = capsys.readouterr()
    assert err.out == ""
    assert len(err.err.strip().splitlines()) == 1 and err.err.startswith("railjax: error:")
