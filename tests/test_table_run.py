"""The geometry table in the run (docs/geometry.md §3): the linear model as a table gives the
linear model's vector field, a cone on a knife-edge rail runs as the linear model with its
effective conicity, the interpolant and its derivatives, gradients through table values, and the
S1002/60E1 car through simulation, sweeps of several tables in one call and modal analysis.

Vector fields are compared at random states (one compiled function, no time loop): equal
vector fields give equal runs.
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import railjax
from railjax.model import conventions as cv
from railjax.model.creep import contact_patch
from railjax.model.dynamics import state_derivative
from railjax.model.params import static_wheel_load
from railjax.model.track import sample_alignment
from railjax.model.wheelrail import profiles as pf
from railjax.model.wheelrail import runtime as rt
from railjax.model.wheelrail import table as tb
from railjax.model.wheelrail.search import Assembly

SPEED = 55.0  # [m/s], 198 km/h


@pytest.fixture(scope="module")
def car():
    railjax.configure()
    return railjax.load_preset("dumitriu2016")


@pytest.fixture(scope="module")
def track():
    # 0.5 mm: with the states' 4 mm, |u| stays inside the 6 mm flange clearance
    return sample_alignment(jax.random.key(3), 0.5e-3, length_m=80.0, dx_m=0.25)


def _linear_model_as_table(params, half_range_m=8e-3, step_m=0.05e-3) -> tb.GeometryTable:
    """The linear geometry of docs/contact.md §1 written as a table, with the linear patch.

    The semi-axes are tabulated at ``n_ref = q0_n / cos(gamma)`` so that the table's
    ``a (N / n_ref)^(1/3)`` is the linear model's ``a0 (N / Q0)^(1/3)``.
    """
    c = params.contact
    u = np.arange(-round(half_range_m / step_m), round(half_range_m / step_m) + 1) * step_m
    side = np.array([1.0, -1.0])
    su = side * u[:, None]
    gamma = float(c.gamma0) + float(c.eps_gamma) / float(c.e0) * su
    q0, q0_n = float(static_wheel_load(params)), 80e3
    patch = contact_patch(params)
    scale = np.cbrt(q0_n / np.cos(gamma) / q0)
    ones = np.ones_like(gamma)
    columns = {
        "r": float(c.r0) + float(c.conicity) * su, "gamma": gamma, "sin_gamma": np.sin(gamma),
        "cos_gamma": np.cos(gamma), "a": float(patch.a0) * scale, "b": float(patch.b0) * scale,
        "c11": float(patch.c11) * ones, "c22": float(patch.c22) * ones,
        "c23": float(patch.c23) * ones, "roll": float(c.roll_coeff) * u / float(c.e0),
    }  # fmt: skip
    return tb.GeometryTable(u=u, columns=columns, settings={"q0_n": q0_n}, raw_delta_r=None,
                            profiles={})  # fmt: skip


def _random_states(n, seed=0, u_max=4e-3):
    rng = np.random.default_rng(seed)
    scale = np.concatenate([np.full(cv.N_Q, 1e-3), np.full(cv.N_Q, 2e-2), np.full(4, 0.5)])
    states = rng.normal(size=(n, cv.N_STATE)) * scale
    i_y_w = [cv.Q_NAMES.index(f"y_w{k}") for k in range(1, 5)]
    states[:, i_y_w] = rng.uniform(-u_max, u_max, size=(n, 4))
    return jnp.asarray(states), jnp.asarray(rng.uniform(0.0, 1.0, size=n))


@jax.jit
def _fields(params, states, times, track):
    return jax.vmap(lambda s, t: state_derivative(params, s, t, track, SPEED))(states, times)


def test_the_linear_model_as_a_table_gives_the_linear_vector_field(car, track):
    table_car = dataclasses.replace(car, wheel_rail=rt.run_table(_linear_model_as_table(car)))
    states, times = _random_states(64)
    linear, tabled = _fields(car, states, times, track), _fields(table_car, states, times, track)
    assert np.all(np.isfinite(linear))
    # Every equation, each to 1e-9 of its own scale over the states (rounding of r - r0 and
    # of the spline through the patch's cube-root factor; a sign or a wheel swapped is O(1)).
    scale = np.max(np.abs(linear), axis=0) + 1e-300
    np.testing.assert_array_less(np.max(np.abs(tabled - linear), axis=0) / scale, 1e-9)


def test_a_cone_on_a_knife_edge_runs_as_the_linear_model_with_its_effective_conicity(car, track):
    lam = 0.05
    assembly = Assembly(wheel=pf.cone(lam), rail=pf.knife_edge(), inclination_rad=0.0,
                        r0=float(car.contact.r0))  # fmt: skip
    table = tb.build_table(assembly, half_range_m=6e-3, step_m=0.1e-3, smoothing_m=0.0)
    assert rt.flange_onset(table) == np.inf  # no flange: the dead-band spring stays
    cone_car = railjax.with_table(car, table)
    assert float(cone_car.wheel_rail.flange_from_table) == 0.0
    c = cone_car.contact
    lam_eff = lam / (1.0 - lam * float(c.r0) / float(c.e0))
    assert float(c.conicity) == pytest.approx(lam_eff, rel=2e-3)
    linear_twin = dataclasses.replace(cone_car, wheel_rail=None)
    states, times = _random_states(64, seed=1)
    tabled = _fields(cone_car, states, times, track)
    linear = _fields(linear_twin, states, times, track)
    # The cone's geometry is linear to the rounding of the wedge's 0.05 mm tip (2e-3 of
    # lambda_eff, test_geometry): the vector fields agree to that, equation by equation.
    scale = np.max(np.abs(linear), axis=0) + 1e-300
    assert np.max(np.max(np.abs(tabled - linear), axis=0) / scale) < 5e-3


def test_the_lookup_is_the_spline_through_the_table_between_its_nodes(car):
    from scipy.interpolate import CubicSpline

    table = _linear_model_as_table(car, step_m=0.25e-3)
    # Curved columns, so that every coefficient of the cubic counts.
    table.columns["r"] = table.columns["r"] + 2e-4 * np.sin(table.u[:, None] / 1.3e-3)
    table.columns["roll"] = 3e-3 * np.sin(table.u / 2.1e-3) + 1e-1 * table.u**2
    run = rt.run_table(table)
    x = np.linspace(-5.9e-3, 5.9e-3, 97) + 0.0371e-3  # off the nodes
    tc = rt.lookup(run, jnp.asarray(x), car.track.clearance)
    for got, column in ((tc.r[:, 0], table.columns["r"][:, 0]), (tc.roll_w, table.columns["roll"])):
        np.testing.assert_allclose(got, CubicSpline(table.u, column)(x), rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(tc.droll_du, CubicSpline(table.u, table.columns["roll"])(x, 1),
                               rtol=1e-10, atol=1e-12)  # fmt: skip


def test_the_lookup_interpolates_and_its_roll_rate_is_the_derivative(car):
    table = _linear_model_as_table(car)
    run = rt.run_table(table)
    u = jnp.linspace(-5e-3, 5e-3, 41)
    tc = rt.lookup(run, u, car.track.clearance)
    for name, got in (("r", tc.r), ("sin_gamma", tc.sin_gamma), ("cos_gamma", tc.cos_gamma)):
        np.testing.assert_allclose(got, np.stack([np.interp(u, table.u, table.columns[name][:, w])
                                                  for w in (0, 1)], -1), rtol=1e-12)  # fmt: skip
    droll = jax.vmap(jax.grad(lambda x: rt.lookup(run, x, car.track.clearance).roll_w))(u)
    np.testing.assert_allclose(tc.droll_du, droll, rtol=1e-12)
    np.testing.assert_allclose(tc.droll_du, float(car.contact.roll_coeff / car.contact.e0),
                               rtol=1e-9)  # fmt: skip
    # Held beyond the flange clearance: the geometry stops there, and so does the roll.
    half = 0.5 * float(car.track.clearance)
    out = rt.lookup(run, jnp.asarray([half + 1e-3, -half - 1e-3]), car.track.clearance)
    edge = rt.lookup(run, jnp.asarray([half, -half]), car.track.clearance)
    np.testing.assert_array_equal(out.r, edge.r)
    np.testing.assert_array_equal(out.droll_du, 0.0)


def test_gradients_reach_the_table_values(car, track):
    table_car = dataclasses.replace(car, wheel_rail=rt.run_table(_linear_model_as_table(car)))
    states, times = _random_states(4, seed=2)

    def lateral_force(values):
        p = dataclasses.replace(table_car, wheel_rail=dataclasses.replace(
            table_car.wheel_rail, values=values))  # fmt: skip
        return jnp.sum(_fields(p, states, times, track)[:, cv.N_Q + cv.Q_NAMES.index("y_w1")])

    values = table_car.wheel_rail.values
    grad = jax.grad(lateral_force)(values)
    assert np.count_nonzero(np.asarray(grad)) > 0
    direction = jax.random.normal(jax.random.key(0), values.shape) * 1e-4 * jnp.abs(values)
    h = 1e-3
    fd = (lateral_force(values + h * direction) - lateral_force(values - h * direction)) / (2 * h)
    assert float(jnp.vdot(grad, direction)) == pytest.approx(float(fd), rel=1e-6)


def test_refused_where_the_table_would_be_wrong(car):
    table = _linear_model_as_table(car, half_range_m=4e-3)
    with pytest.raises(railjax.ParameterError, match="covers u = -4 to 4 mm"):
        railjax.validate_params(dataclasses.replace(car, wheel_rail=rt.run_table(table)))
    table_car = dataclasses.replace(car, wheel_rail=rt.run_table(_linear_model_as_table(car)))
    with pytest.raises(railjax.ParameterError, match="conicity: set by this car's contact geo"):
        railjax.with_values(table_car, conicity=0.2)
    with pytest.raises(railjax.ParameterError, match="must be a RunTable"):
        railjax.validate_params(dataclasses.replace(car, wheel_rail=table))
    with pytest.raises(railjax.ConfigError, match="table must be a GeometryTable"):
        railjax.with_table(car, "S1002")


def test_a_linear_preset_from_the_profiles_of_a_car_on_a_table(tmp_path, capsys):
    # railjax geometry --preset <a car on profiles> --preset-out: the linear car of the table
    # (its own table left out), with the preset's tape-circle radius, not its centred r0.
    from railjax.cli import main

    out = tmp_path / "linear.json"
    argv = ["geometry", "--preset", "dumitriu2016-s1002", "--range-mm", "7", "--step-mm",
            "0.25", "--preset-out", str(out), "--json"]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    linear = railjax.load_preset(out)
    assert linear.wheel_rail is None
    assert float(linear.contact.conicity) == pytest.approx(doc["linear"]["conicity"], rel=1e-12)
    assert doc["r0_m"] == 0.4598


@pytest.mark.parametrize("name", ["dumitriu2016-s1002", "dumitriu2016-s1002-1-20",
                                  "manchester-coach"])  # fmt: skip
def test_geometry_presets_run_on_their_tables_and_their_files_are_current(name, tmp_path):
    import json

    from railjax.model.params import to_dict
    from railjax.model.presets import preset_metadata

    car = railjax.load_preset(name)
    assert isinstance(car.wheel_rail, rt.RunTable)
    # The file's values are those with_table derives from its geometry block (not stale).
    written = {n: float(e["value"]) for n, e in _preset_values(name).items()}
    np.testing.assert_allclose([to_dict(car)[n] for n in written], list(written.values()),
                               rtol=1e-12)  # fmt: skip
    assert "not used by the run" in preset_metadata(name)["conicity"]["source"]
    block = railjax.preset_geometry(name)
    assert block["wheel"] == "S1002"
    assert ("S78" if name.startswith("dumitriu") else "Iwnicki") in block["source"]
    # Saved with its block, loaded back on the same table; without it, refused.
    path = railjax.save_preset(car, tmp_path / "car.json", geometry=block)
    back = railjax.load_preset(path, c_yc=20e3)
    np.testing.assert_array_equal(back.wheel_rail.values, car.wheel_rail.values)
    assert float(back.dampers.c_yc) == 20e3
    # Without geometry=, the table's own origin; a table of profile files has none to write.
    railjax.save_preset(car, tmp_path / "own.json")
    assert railjax.preset_geometry(tmp_path / "own.json") == block
    with pytest.raises(railjax.ParameterError, match="set by this car's contact geometry"):
        railjax.load_preset(name, conicity=0.3)
    with pytest.raises(railjax.ParameterError, match="young_modulus: set by this car's"):
        railjax.with_values(car, young_modulus=2.0e11)
    # A changed lever arm or clearance survives the file (the table does not overwrite it).
    changed = railjax.with_values(car, e0=0.755, clearance=0.0118)
    again = railjax.load_preset(railjax.save_preset(changed, tmp_path / "changed.json"))
    assert (float(again.contact.e0), float(again.track.clearance)) == (0.755, 0.0118)
    bad = json.loads(path.read_text())
    bad["geometry"]["gauge"] = 1.435
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(railjax.PresetError, match="geometry: unknown key 'gauge'"):
        railjax.load_preset(tmp_path / "bad.json")
    del bad["geometry"]["gauge"], bad["geometry"]["rail"]
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(railjax.PresetError, match="geometry: no 'rail'"):
        railjax.load_preset(tmp_path / "bad.json")


def _preset_values(name):
    import json
    from importlib import resources

    doc = json.loads((resources.files("railjax") / "presets" / f"{name}.json").read_text())
    return {n: e for group in doc["parameters"].values() for n, e in group.items()}


def test_a_table_of_profile_files_is_saved_with_the_block_that_names_them(car, tmp_path):
    from railjax.model.wheelrail.profiles import s1002, write_profile

    write_profile(s1002(), tmp_path / "wheel.txt")
    table = railjax.geometry(tmp_path / "wheel.txt", "60E1", half_range_m=7e-3, step_m=0.25e-3)
    file_car = railjax.with_table(car, table)
    with pytest.raises(railjax.PresetError, match="save it with geometry="):
        railjax.save_preset(file_car, tmp_path / "lost.json")
    grid = {"table_half_range_m": {"value": 7e-3, "unit": "m"},
            "table_step_m": {"value": 0.25e-3, "unit": "m"}}  # fmt: skip
    block = {"wheel": "wheel.txt", "rail": "60E1", "inclination": "1:40", **grid}
    railjax.save_preset(file_car, tmp_path / "car.json", geometry=block)
    back = railjax.load_preset(tmp_path / "car.json")  # the wheel file beside the preset
    np.testing.assert_allclose(back.wheel_rail.values, file_car.wheel_rail.values, rtol=1e-12)


@pytest.mark.parametrize(
    "preset, critical_kmh",
    [("dumitriu2016-s1002", (60.0, 110.0)), ("manchester-coach", (100.0, 160.0))],
)
def test_the_command_line_runs_the_profile_cars(capsys, tmp_path, preset, critical_kmh):
    import json

    from railjax.cli import main
    from railjax.io.results import load_dataset

    assert main(["modes", "--preset", preset, "--speed-kmh", "100", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["contact_geometry"].startswith("table, linearised by its tangent at u = 0")
    # The tangent at u = 0 of S1002/60E1 1:40 is steep (the smoothed contact jump at 0.25 mm:
    # a local conicity of 0.56), hence low linear critical speeds (81.0 and 128.5 km/h), against
    # 217.9 and 292.2 km/h for the same cars linearised at 3 mm (docs/geometry.md).
    assert critical_kmh[0] < doc["critical_speed_kmh"] < critical_kmh[1]
    argv = ["simulate", "--preset", preset, "--speed-kmh", "160", "--seeds", "1", "--length-m",
            "60", "--no-series", "--json", "--out", str(tmp_path / "r.nc")]  # fmt: skip
    assert main(argv) == 0
    run = json.loads(capsys.readouterr().out)["runs"][0]
    u_max = np.asarray(run["wheelset_max_u_mm"]["median"])
    assert np.all(np.isfinite(u_max)) and np.all(u_max < 15.0)
    # The results file says the run used the table (its linear values are for reports only).
    geometry = load_dataset(tmp_path / "r.nc").attrs["contact_geometry"]
    assert geometry["kind"] == "table" and geometry["geometry"] == railjax.preset_geometry(preset)


def test_a_design_over_rail_inclinations_runs_every_table_in_one_call(car):
    import math

    from railjax.analysis.critical_speed import modes_map

    coarse = dict(half_range_m=6.5e-3, step_m=0.25e-3)  # covers both flange clearances
    table_car = railjax.with_table(car, railjax.geometry(inclination="1:40", **coarse))
    inclinations = [math.atan(1 / 40), math.atan(1 / 20)]
    both = modes_map(table_car, {"rail_inclination": inclinations, "c_yb": [4e3, 8e3]}, 150.0)
    assert both.max_real_part.shape == (2, 2)
    # The batch equals the same cars one table at a time (four sets again: the same program).
    for i, incl in enumerate(inclinations):
        one = railjax.with_table(car, railjax.geometry(inclination=incl, **coarse))
        single = modes_map(one, [{"c_yb": c} for c in (4e3, 8e3, 4e3, 8e3)], 150.0)
        np.testing.assert_allclose(both.max_real_part[i], single.max_real_part[:2], rtol=1e-9)
        np.testing.assert_allclose(both.frequency_hz[i], single.frequency_hz[:2], rtol=1e-9)
    assert not np.allclose(both.max_real_part[0], both.max_real_part[1])  # the tables differ
    with pytest.raises(railjax.ConfigError, match="needs a car on a geometry table"):
        modes_map(car, {"rail_inclination": inclinations}, 150.0)


def test_identification_on_a_table_car_takes_the_unknowns_the_table_does_not_set(car):
    from railjax.studies.identification import DEFAULT_UNKNOWNS, check_unknowns

    table_car = dataclasses.replace(car, wheel_rail=rt.run_table(_linear_model_as_table(car)))
    assert check_unknowns(None, params=car)[0] == DEFAULT_UNKNOWNS
    names, box = check_unknowns(None, params=table_car)
    assert names == ("h_floor", "alignment_scale") and set(box) == set(names)
    with pytest.raises(railjax.ConfigError, match="eps_gamma: set by this car's contact geo"):
        check_unknowns(["h_floor", "eps_gamma"], params=table_car)


def test_a_table_car_may_report_linear_values_no_linear_car_could_run(car, tmp_path):
    # S1002/60E1 at 1:20 on a 1437 mm gauge: its linearisation at 3 mm has a negative eps_gamma.
    # The run uses the table, so the report is kept (finite) and the car builds, saves and loads.
    coarse = dict(half_range_m=9e-3, step_m=0.25e-3)  # covers its 7.2 mm flange onset
    table_car = railjax.with_table(car, railjax.geometry(inclination="1:20", gauge_m=1.437,
                                                         **coarse))  # fmt: skip
    assert float(table_car.contact.eps_gamma) < 0.0
    with pytest.raises(railjax.ParameterError, match="eps_gamma"):  # as a linear car: refused
        railjax.validate_params(dataclasses.replace(table_car, wheel_rail=None))
    with pytest.raises(railjax.ParameterError, match="eps_gamma .* must be finite"):
        contact = dataclasses.replace(table_car.contact, eps_gamma=jnp.nan)
        railjax.validate_params(dataclasses.replace(table_car, contact=contact))
    back = railjax.load_preset(railjax.save_preset(table_car, tmp_path / "car.json"))
    np.testing.assert_allclose(back.wheel_rail.values, table_car.wheel_rail.values, rtol=1e-12)
    assert float(back.contact.eps_gamma) == pytest.approx(float(table_car.contact.eps_gamma))
