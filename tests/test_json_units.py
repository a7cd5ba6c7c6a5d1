"""The JSON unit convention (railjax.io.json_units) and its check (tests/json_units.py)."""

import pytest
from json_units import missing_units

from railjax.io.json_units import with_units


def test_the_nearest_key_that_names_a_unit_gives_it():
    doc = with_units(
        {
            "hunting_hz": {"paper": 3.6, "fit": 4.4},  # the suffix above the labels
            "table2": {"paper": [0.29, 0.28], "median": [0.2, 0.3]},
            "acceleration": {"QN1": {"100": {"centre": {"max": {"median": 0.19}}}}},
            "c_yc": 1.0e4,  # a vehicle parameter: its unit from the preset's table
            "seed": 3,
        },
        {"table2": "m/s^2", "max": "m/s^2"},
    )
    assert doc["units"] == {"c_yc": "N s/m", "max": "m/s^2", "seed": "1", "table2": "m/s^2"}
    assert missing_units(doc) == []


def test_a_number_without_a_unit_is_reported_by_its_path():
    doc = with_units({"runs": [{"speed_kmh": 100.0, "mystery": {"median": 1.0}}], "seed": 1})
    assert "mystery" not in doc["units"]
    assert missing_units(doc) == ["runs.mystery.median"]
    # A key of a quantity does not lend its unit to a number beside it.
    assert missing_units({"runs": {"n": 2, "x_m": 1.0}, "units": {}}) == ["runs.n"]


def test_a_document_without_numbers_checks_nothing():
    with pytest.raises(AssertionError, match="nothing checked"):
        missing_units({"quality": "QN2", "flags": [True, False], "units": {}})
