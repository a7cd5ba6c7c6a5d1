import functools
import json
import math
from pathlib import Path

import jax
import numpy as np
import pytest

import railjax
from railjax.common.errors import ParameterError, PresetError
from railjax.model.params import (
    GRAVITY,
    from_dict,
    parameter_names,
    parse_assignments,
    static_wheel_load,
    to_dict,
    with_values,
)
from railjax.model.presets import (
    SCENARIO_UNITS,
    load_preset,
    preset_metadata,
    preset_names,
    preset_scenario,
    save_preset,
)


def test_preset_has_unit_and_source_for_every_parameter():
    meta = preset_metadata("dumitriu2016")
    assert set(meta) == set(parameter_names())
    for name, entry in meta.items():
        assert entry["unit"], name
        assert len(entry["source"]) > 10, name


def test_preset_per_element_values_reproduce_table1_totals():
    p = to_dict(load_preset())
    # Table 1 totals: 2k = per pair, 4k = four axle boxes of a bogie. Measured 0: the per-element
    # values are the totals divided by 2 or 4, exact in binary; a few ulp allowed.
    approx = functools.partial(pytest.approx, rel=1e-15)
    assert 2 * p["k_yc"] == approx(340e3)
    assert 2 * p["k_zc"] == approx(1.2e6)
    assert 4 * p["k_xb"] == approx(140e6)
    assert 4 * p["c_yb"] == approx(35.77e3)
    assert 4 * p["c_zb"] == approx(52.21e3)
    assert 2 * p["c_zc"] == approx(34.44e3)
    assert p["c_yc"] == approx(15.205e3)


def test_static_wheel_load():
    p = load_preset()
    q0 = float(static_wheel_load(p))
    # docs/model.md §6: about 57.6 kN, printed to 3 digits (measured 33.8 N off).
    assert q0 == pytest.approx(57.6e3, abs=50.0)
    # Load path: each wheelset's weight rests on its own two wheels, each bogie's on four, the
    # carbody's on all eight, so dQ0/dm = g/2, g/4, g/8; Q0 has no other term (Euler: a
    # function homogeneous of degree 1 in the masses equals sum m dQ0/dm). Measured 0.
    grad = jax.grad(static_wheel_load)(p).bodies
    approx = functools.partial(pytest.approx, rel=1e-15)
    assert float(grad.m_w) == approx(GRAVITY / 2)
    assert float(grad.m_b) == approx(GRAVITY / 4)
    assert float(grad.m_c) == approx(GRAVITY / 8)
    b = p.bodies
    euler = float(b.m_w * grad.m_w + b.m_b * grad.m_b + b.m_c * grad.m_c)
    assert q0 == approx(euler)
    # Table 1 masses: 34 000, 3 200 and 1 650 kg.
    assert (float(b.m_c), float(b.m_b), float(b.m_w)) == (34000.0, 3200.0, 1650.0)


def test_params_are_a_float64_pytree():
    p = load_preset()
    leaves = jax.tree_util.tree_leaves(p)
    assert len(leaves) == len(parameter_names())
    assert all(leaf.dtype == np.float64 for leaf in leaves)
    # Gradients reach every number.
    g = jax.grad(lambda p: sum(jax.tree_util.tree_leaves(p)))(p)
    assert all(float(leaf) == 1.0 for leaf in jax.tree_util.tree_leaves(g))


def test_override_and_save_roundtrip(tmp_path):
    p = with_values(load_preset(), c_yc=20e3, conicity=0.2)
    assert float(p.dampers.c_yc) == 20e3
    path = save_preset(p, tmp_path / "mine.json")
    q = load_preset(path)
    assert to_dict(q) == to_dict(p)
    assert load_preset("dumitriu2016", mu=0.3).contact.mu == 0.3


@pytest.mark.parametrize(
    "name,value,unit",
    [
        ("m_c", -1.0, "kg"),
        ("J_zb", 0.0, "kg m^2"),
        ("k_yb", -5.0, "N/m"),
        ("c_xc", 0.0, "N s/m"),
        ("mu", 1.5, "1"),
        ("poisson_ratio", 0.6, "1"),
        ("conicity", 0.0, "1"),
        ("r0", math.nan, "m"),
        ("k_yr", math.inf, "N/m"),
    ],
)
def test_invalid_parameter_raises_naming_parameter_and_unit(name, value, unit):
    with pytest.raises(ParameterError) as err:
        with_values(load_preset(), **{name: value})
    assert name in str(err.value) and f"[{unit}]" in str(err.value)


def test_unknown_names_and_presets_raise():
    with pytest.raises(ParameterError, match="unknown parameter"):
        with_values(load_preset(), c_foo=1.0)
    with pytest.raises(ParameterError, match="unknown preset"):
        load_preset("nope")
    with pytest.raises(ParameterError, match="missing"):
        from_dict({"m_c": 1.0})
    with pytest.raises(ParameterError, match="NAME=VALUE"):
        parse_assignments(["c_yc"])
    with pytest.raises(ParameterError, match="not a number"):
        parse_assignments(["c_yc=abc"])
    assert parse_assignments(["c_yc=1e4"]) == {"c_yc": 1e4}


def test_options_reject_unknown_choices():
    with pytest.raises(ValueError, match="creep_law"):
        railjax.ModelOptions(creep_law="fastsim")


# --- the optional "scenario" object of a preset -------------------------------------------------


def _reference_document() -> dict:
    from importlib import resources

    return json.loads((resources.files("railjax") / "presets" / "dumitriu2016.json").read_text())


def _with_scenario(tmp_path, scenario) -> Path:
    doc = _reference_document()
    doc["scenario"] = scenario
    path = tmp_path / "car.json"
    path.write_text(json.dumps(doc, allow_nan=True))
    return path


GOOD_SCENARIO = {
    "alignment_scale": {"value": 0.8, "unit": "1", "source": "test"},
    "lambda_min_m": {"value": 2.0, "unit": "m"},
    "lambda_max_m": {"value": 60.0, "unit": "m"},
}


def test_preset_without_scenario_has_an_empty_one():
    assert preset_scenario("dumitriu2016") == {}
    assert preset_scenario() == {}


def test_scenario_is_read_and_load_preset_ignores_it(tmp_path):
    path = _with_scenario(tmp_path, GOOD_SCENARIO)
    assert preset_scenario(path) == {"alignment_scale": 0.8, "lambda_min_m": 2.0,
                                     "lambda_max_m": 60.0}  # fmt: skip
    # The vehicle values are those of the document, the scenario no parameter.
    assert to_dict(load_preset(path)) == to_dict(load_preset("dumitriu2016"))
    assert set(preset_metadata(path)) == set(parameter_names())
    only_scale = _with_scenario(tmp_path, {"alignment_scale": {"value": 1, "unit": "1"}})
    assert preset_scenario(only_scale) == {"alignment_scale": 1.0}
    assert preset_scenario(_with_scenario(tmp_path, {})) == {}


def test_shipped_identified_preset_loads_with_a_valid_scenario():
    assert "dumitriu2016-identified" in preset_names()
    assert preset_names()[0] == "dumitriu2016"
    p = load_preset("dumitriu2016-identified")
    assert set(to_dict(p)) == set(parameter_names())
    sc = preset_scenario("dumitriu2016-identified")
    assert set(sc) == set(SCENARIO_UNITS)  # alignment_scale and the band
    assert 0 < sc["alignment_scale"] <= 10 and 0 < sc["lambda_min_m"] < sc["lambda_max_m"]
    meta = preset_metadata("dumitriu2016-identified")
    assert "identified" in meta["conicity"]["source"]


@pytest.mark.parametrize(
    "scenario, reason",
    [
        ([1, 2], '"scenario" is an array, not an object'),
        ({"alignment": {"value": 1.0, "unit": "1"}},
         "scenario: unknown key 'alignment' (nearest: alignment_scale); known: alignment_scale"),
        ({"alignment_scale": 0.8}, 'scenario alignment_scale: expected {"value": number'),
        ({"alignment_scale": {"value": "big", "unit": "1"}},
         'scenario alignment_scale: value must be a number [1], got a string "big"'),
        ({"alignment_scale": {"value": True, "unit": "1"}},
         "scenario alignment_scale: value must be a number [1], got a boolean"),
        ({"alignment_scale": {"value": 0.8}}, "scenario alignment_scale: no unit, expected '1'"),
        ({"lambda_min_m": {"value": 1.0, "unit": "mm"}, "lambda_max_m": {"value": 9, "unit": "m"}},
         "scenario lambda_min_m: unit 'mm', expected 'm'"),
        ({"alignment_scale": {"value": math.nan, "unit": "1"}},
         "scenario alignment_scale [1] must be finite, got nan"),
        ({"alignment_scale": {"value": 0.0, "unit": "1"}},
         "scenario alignment_scale [1] = 0 must be in (0, 10]"),
        ({"alignment_scale": {"value": 12.0, "unit": "1"}},
         "scenario alignment_scale [1] = 12 must be in (0, 10]"),
        ({"lambda_min_m": {"value": 2.0, "unit": "m"}},
         "scenario: lambda_min_m without lambda_max_m"),
        ({"lambda_min_m": {"value": 30.0, "unit": "m"}, "lambda_max_m": {"value": 25, "unit": "m"}},
         "scenario band: lambda_min_m = 30 m and lambda_max_m = 25 m must satisfy 0 <"),
        ({"lambda_min_m": {"value": -1.0, "unit": "m"}, "lambda_max_m": {"value": 25, "unit": "m"}},
         "must satisfy 0 < lambda_min_m < lambda_max_m"),
    ],
    ids=["not-object", "unknown-key", "bare-number", "string", "boolean", "no-unit", "bad-unit",
         "nan", "zero-scale", "large-scale", "one-edge", "band-reversed", "band-negative"],
)  # fmt: skip
def test_bad_scenarios_are_refused_with_the_reason(tmp_path, scenario, reason):
    path = _with_scenario(tmp_path, scenario)
    with pytest.raises(PresetError) as err:
        preset_scenario(path)
    assert reason in err.value.reason, err.value.reason
    assert str(err.value) == f"preset {path}: {err.value.reason}" and "\n" not in str(err.value)
    # The vehicle values stay loadable: only the paper study applies a scenario.
    assert to_dict(load_preset(path)) == to_dict(load_preset("dumitriu2016"))


def test_scenario_of_a_broken_preset_is_the_preset_error(tmp_path):
    doc = _reference_document()
    del doc["parameters"]["dampers"]["c_yc"]
    doc["scenario"] = GOOD_SCENARIO
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(PresetError, match="missing parameter"):
        preset_scenario(path)
