"""Named presets: JSON files of parameter values with units and sources, and their scenario.

A preset is ``{"parameters": {name: {"value", "unit", "source"}}, "scenario": {...}}``; the
shipped ones live in ``railjax/presets/``. Every value is checked against its unit and the rules of
:mod:`railjax.model.params` on reading, so a bad file is one clear :class:`PresetError`.
"""

from __future__ import annotations

import difflib
import json
import math
import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from railjax.common.checks import describe

# Defined in railjax.common.errors with the other input errors; importable from here as before.
from railjax.common.errors import ParameterError, PresetError
from railjax.common.safeio import write_text
from railjax.model.params import (
    REPORTED_BY_TABLE,
    UNITS,
    VehicleParams,
    check_value,
    from_dict,
    parameter_names,
    parameter_value,
    to_dict,
    unknown_parameters_message,
)


def preset_names() -> list[str]:
    """Names of the shipped presets."""
    root = resources.files("railjax") / "presets"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


_PRESET_MAX_BYTES = 1 << 20  # a preset is about 6 kB; refuse to slurp a stray large file
_PRESET_FORM = (
    'a preset is {"parameters": {group: {name: {"value": number, "unit": "..."}}}}, '
    "as save_preset and railjax tune --out write"
)


def _json_kind(value) -> str:
    """The JSON name of a decoded value's type, for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    return {dict: "an object", list: "an array", str: "a string"}.get(type(value), "a number")


def _entry_number(refuse, label: str, entry, unit: str) -> float:
    """The number of a preset entry ``{"value": number, "unit": unit}``, else ``refuse``."""
    if not isinstance(entry, dict) or "value" not in entry:
        raise refuse(
            f'{label}: expected {{"value": number, "unit": "{unit}"}}, '
            f"got {json.dumps(entry, allow_nan=True)[:40]}"
        )
    if entry.get("unit") != unit:
        got = "no unit" if "unit" not in entry else f"unit {entry['unit']!r}"
        raise refuse(f"{label}: {got}, expected {unit!r}")
    v = entry["value"]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise refuse(
            f"{label}: value must be a number [{unit}], got {_json_kind(v)} {json.dumps(v)[:40]}"
        )
    try:
        return float(v)
    except OverflowError:
        raise refuse(f"{label}: value too large [{unit}]") from None


def _is_shipped(name_or_path: str | Path) -> bool:
    text = str(name_or_path)
    plain = isinstance(name_or_path, str) and "/" not in text and "\\" not in text
    return plain and text in preset_names()


def _read_preset_text(name_or_path: str | Path) -> str:
    """The text of a shipped preset or a preset file (any failure: :class:`PresetError`)."""
    if _is_shipped(name_or_path):
        return (resources.files("railjax") / "presets" / f"{name_or_path}.json").read_text()
    path = Path(name_or_path)

    def refuse(reason: str) -> PresetError:
        return PresetError(name_or_path, reason)

    if not path.exists():
        if path.suffix or path.parent != Path("."):
            raise refuse("no such file")
        near = difflib.get_close_matches(str(name_or_path), preset_names(), n=3)
        hint = f" (nearest: {', '.join(near)})" if near else ""
        raise refuse(
            f"unknown preset{hint} and no such file; shipped presets: {', '.join(preset_names())}"
        )
    if path.is_dir():
        raise refuse("is a directory, not a preset file")
    if not path.is_file():
        raise refuse("not a regular file")
    try:
        if path.stat().st_size > _PRESET_MAX_BYTES:
            raise refuse(f"too large for a preset ({path.stat().st_size} bytes)")
        data = path.read_bytes()
    except OSError as exc:
        raise refuse(f"cannot read: {exc.strerror or exc}") from None
    if not data.strip():
        raise refuse(f"empty file; {_PRESET_FORM}")
    if b"\x00" in data:
        raise refuse("a binary file, not JSON text")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise refuse(
            f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})"
        ) from None


def _preset_document(name_or_path: str | Path) -> dict[str, dict[str, Any]]:
    """``{name: entry}`` of a preset, every entry checked (value, unit); :class:`PresetError`."""
    return _checked_document(name_or_path)[1]


def _checked_document(name_or_path: str | Path) -> tuple[dict[str, Any], dict[str, dict]]:
    """The decoded preset object and its checked ``{name: entry}`` (:func:`_preset_document`)."""
    text = _read_preset_text(name_or_path)

    def refuse(reason: str) -> PresetError:
        return PresetError(name_or_path, reason)

    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise refuse(f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except (ValueError, RecursionError) as exc:  # e.g. an integer of > 4300 digits
        raise refuse(f"not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise refuse(f"the file holds {_json_kind(doc)}, not an object; {_PRESET_FORM}")
    if "parameters" not in doc:
        raise refuse(f'no "parameters" key; {_PRESET_FORM}')
    groups = doc["parameters"]
    if not isinstance(groups, dict):
        raise refuse(f'"parameters" is {_json_kind(groups)}, not an object; {_PRESET_FORM}')
    entries: dict[str, dict[str, Any]] = {}
    on_table = "geometry" in doc  # a car on profiles: its linear coefficients are a report
    for g, group in groups.items():
        if not isinstance(group, dict):
            raise refuse(f'"parameters"."{g}" is {_json_kind(group)}, not an object of parameters')
        for n, entry in group.items():
            if n not in UNITS:
                raise refuse(unknown_parameters_message([n]))
            if n in entries:
                raise refuse(f"parameter {n} given twice")
            unit = UNITS[n]
            v = _entry_number(refuse, f"parameter {n}", entry, unit)
            if on_table and n in REPORTED_BY_TABLE:  # the table's report: finite is enough
                if not math.isfinite(v):
                    raise refuse(f"parameter {n} [{unit}] must be finite, got {v}")
                entries[n] = entry
                continue
            try:
                check_value(n, v)
            except ParameterError as exc:
                raise refuse(str(exc)) from None
            entries[n] = entry
    missing = sorted(set(UNITS) - set(entries))
    if missing:
        raise refuse(
            f"missing parameter(s): {', '.join(missing)} (a preset names all {len(UNITS)})"
        )
    return doc, entries


SCENARIO_UNITS: dict[str, str] = {
    "alignment_scale": "1",
    "lambda_min_m": "m",
    "lambda_max_m": "m",
}
"""Keys of a preset's optional ``"scenario"`` object and their units (:func:`preset_scenario`)."""
ALIGNMENT_SCALE_MAX = 10.0
"""Largest accepted ``alignment_scale`` (ten times a quality level's D1 sigma is no longer it)."""
_SCENARIO_FORM = (
    '"scenario" is {"alignment_scale": {"value": number, "unit": "1"}, '
    '"lambda_min_m": {"value": number, "unit": "m"}, "lambda_max_m": {...}}, each optional'
)


def preset_scenario(name_or_path: str | Path = "dumitriu2016") -> dict[str, float]:
    """The track settings a preset carries beside its vehicle values (``{}`` when it has none).

    A preset may hold a top-level ``"scenario"`` object (written by
    :meth:`railjax.studies.identify.IdentifyResult.save_preset`) whose entries have the form of the
    parameters' (``{"value": number, "unit": "...", "source": "..."}``):

    * ``alignment_scale`` [1]: factor on the D1-band sigma of every quality level, in
      ``(0, 10]`` (the paper's track may have been scaled to its quality level over another
      band or quantity than the D1 band: docs/validation.md §4);
    * ``lambda_min_m``, ``lambda_max_m`` [m]: the synthesised wavelength band
      (:class:`railjax.model.trackspec.TrackSpec`), given together, ``0 < lambda_min_m <
      lambda_max_m``; whether the band suits a track grid is checked where the tracks are
      synthesised.

    Every command that synthesises track applies it (``railjax simulate``, ``tune``,
    ``identify``, ``paper``; ``--no-scenario`` does not) through
    :func:`railjax.model.scenario.track_scenario`; :func:`load_preset` reads the vehicle values
    alone.

    Args:
        name_or_path: a shipped preset name or a preset file, as for :func:`load_preset`.

    Returns:
        ``{key: value}`` [SI] of the keys present.

    Raises:
        railjax.common.errors.PresetError: the preset cannot be loaded (as :func:`load_preset`), or
        its
            scenario is not an object, has an unknown key, an entry without a number value or
            with the wrong unit, a non-finite value, ``alignment_scale`` outside ``(0, 10]``,
            one band edge without the other, or a band not ``0 < lambda_min_m < lambda_max_m``.

    Example:
        >>> preset_scenario("dumitriu2016")
        {}
    """
    doc, _ = _checked_document(name_or_path)

    def refuse(reason: str) -> PresetError:
        return PresetError(name_or_path, reason)

    if "scenario" not in doc:
        return {}
    block = doc["scenario"]
    if not isinstance(block, dict):
        raise refuse(f'"scenario" is {_json_kind(block)}, not an object; {_SCENARIO_FORM}')
    out: dict[str, float] = {}
    for key, entry in block.items():
        if key not in SCENARIO_UNITS:
            near = difflib.get_close_matches(str(key), list(SCENARIO_UNITS), n=1)
            hint = f" (nearest: {near[0]})" if near else ""
            raise refuse(f"scenario: unknown key {key!r}{hint}; known: {', '.join(SCENARIO_UNITS)}")
        unit = SCENARIO_UNITS[key]
        value = _entry_number(refuse, f"scenario {key}", entry, unit)
        if not math.isfinite(value):
            raise refuse(f"scenario {key} [{unit}] must be finite, got {value}")
        out[key] = value
    scale = out.get("alignment_scale")
    if scale is not None and not 0.0 < scale <= ALIGNMENT_SCALE_MAX:
        raise refuse(
            f"scenario alignment_scale [1] = {scale:g} must be in (0, {ALIGNMENT_SCALE_MAX:g}]: "
            "a factor on the quality level's D1-band sigma"
        )
    edges = [k for k in ("lambda_min_m", "lambda_max_m") if k in out]
    if len(edges) == 1:
        other = "lambda_max_m" if edges[0] == "lambda_min_m" else "lambda_min_m"
        raise refuse(f"scenario: {edges[0]} without {other}; the band's edges come together")
    if edges:
        lo, hi = out["lambda_min_m"], out["lambda_max_m"]
        if not 0.0 < lo < hi:
            raise refuse(
                f"scenario band: lambda_min_m = {lo:g} m and lambda_max_m = {hi:g} m must "
                "satisfy 0 < lambda_min_m < lambda_max_m"
            )
    return out


def preset_metadata(name_or_path: str | Path = "dumitriu2016") -> dict[str, dict[str, str]]:
    """``{name: {"unit", "source"}}`` for every parameter of a preset.

    Raises:
        railjax.common.errors.PresetError: as :func:`load_preset`.
    """
    return {
        n: {"unit": e["unit"], "source": str(e.get("source", ""))}
        for n, e in _preset_document(name_or_path).items()
    }


GEOMETRY_TEXT = ("wheel", "rail", "inclination", "source")
GEOMETRY_LENGTHS = {"gauge_m": 1.435, "back_to_back_m": 1.360, "tape_radius_m": 0.4598,
                    "amplitude_m": 3e-3, "table_half_range_m": 12e-3,
                    "table_step_m": 0.05e-3, "table_smoothing_m": 0.2e-3}  # fmt: skip
"""Keys of a preset's optional ``"geometry"`` object: texts, and lengths [m] with defaults."""
_GEOMETRY_FORM = (
    '"geometry" is {"wheel": "S1002" or a file, "rail": "60E1" or a file, "inclination": "1:40", '
    '"gauge_m": {"value": 1.435, "unit": "m"}, "back_to_back_m": {...}, "amplitude_m": {...}, '
    '"source": "..."}; wheel and rail required'
)


def preset_geometry(name_or_path: str | Path = "dumitriu2016") -> dict[str, Any]:
    """A preset's ``"geometry"`` object, checked, as written in the file (``{}`` when none).

    A preset with one runs on the contact-geometry table of its profiles (docs/geometry.md §3):
    :func:`load_preset` builds it (:func:`railjax.geometry`, kept beside the compilation cache
    when there is one) and attaches it (:func:`railjax.with_table`). Keys: ``wheel`` and
    ``rail`` (profile names, or files relative to the preset's directory), ``inclination``
    (``"1:40"`` or radians), ``gauge_m``, ``back_to_back_m``, ``tape_radius_m`` and
    ``amplitude_m`` (the amplitude of the car's linear values, :func:`railjax.with_table`),
    ``table_half_range_m``, ``table_step_m`` (its grid) and ``table_smoothing_m`` (its
    regularisation) as ``{"value", "unit": "m"}``, and ``source``.

    Raises:
        railjax.common.errors.PresetError: not an object, an unknown key, a missing profile, a
            length without its unit or not positive.
    """
    doc, _ = _checked_document(name_or_path)
    if "geometry" not in doc:
        return {}
    block = doc["geometry"]

    def refuse(reason: str) -> PresetError:
        return PresetError(name_or_path, f"geometry: {reason}")

    if not isinstance(block, dict):
        raise refuse(f"{_json_kind(block)}, not an object; {_GEOMETRY_FORM}")
    for key, entry in block.items():
        if key in GEOMETRY_TEXT:
            ok = isinstance(entry, str) or (key == "inclination" and isinstance(entry, float))
            if not ok:
                raise refuse(f"{key} must be a text, got {_json_kind(entry)}")
        elif key in GEOMETRY_LENGTHS:
            value = _entry_number(refuse, key, entry, "m")
            low_ok = value > 0 or (key == "table_smoothing_m" and value == 0)
            if not (math.isfinite(value) and low_ok):
                raise refuse(f"{key} [m] must be positive, got {value:g}")
        else:
            known = (*GEOMETRY_TEXT, *GEOMETRY_LENGTHS)
            raise refuse(f"unknown key {key!r}; known: {', '.join(known)}")
    for key in ("wheel", "rail"):
        if key not in block:
            raise refuse(f"no {key!r}; {_GEOMETRY_FORM}")
    return dict(block)


def with_preset_geometry(params: VehicleParams, block: Mapping[str, Any], base_dir=None):
    """``params`` on the table of a preset's ``"geometry"`` block (:func:`preset_geometry`)."""
    from railjax.model.params import static_wheel_load
    from railjax.model.wheelrail.geometry import default_table_cache, geometry
    from railjax.model.wheelrail.runtime import with_table

    lengths = {k: float(block[k]["value"]) if k in block else v
               for k, v in GEOMETRY_LENGTHS.items()}  # fmt: skip

    def profile(key):
        name = block[key]
        if base_dir is None or os.path.isabs(name) or not os.path.exists(Path(base_dir) / name):
            return name
        return str(Path(base_dir) / name)

    table = geometry(profile("wheel"), profile("rail"),
                     inclination=block.get("inclination", "1:40"), gauge_m=lengths["gauge_m"],
                     back_to_back_m=lengths["back_to_back_m"], r0=lengths["tape_radius_m"],
                     q0_n=float(static_wheel_load(params)),
                     half_range_m=lengths["table_half_range_m"], step_m=lengths["table_step_m"],
                     smoothing_m=lengths["table_smoothing_m"],
                     cache_dir=default_table_cache())  # fmt: skip
    return with_table(params, table, amplitude_m=lengths["amplitude_m"], origin=block)


def load_preset(name_or_path: str | Path = "dumitriu2016", **overrides: float) -> VehicleParams:
    """Load a shipped preset by name (or a preset JSON file by path), optionally overriding values.

    Args:
        name_or_path: ``"dumitriu2016"`` (the paper's car; :func:`preset_names`) or a path to a
            file written by :func:`save_preset`. A plain name that is a shipped preset means
            the shipped one even if a file of that name exists.
        **overrides: parameter values by name, SI units (``c_yc=20e3``).

    Raises:
        railjax.common.errors.PresetError: (a :class:`ParameterError`) the preset cannot be used,
        with
            the message ``preset NAME: reason``: no such preset or file, a directory, not UTF-8
            or binary, empty, not JSON, no ``"parameters"`` object, an unknown, missing or
            repeated parameter, a unit mismatch, a value that is not a number or is refused by
            :func:`validate_params`.
        ParameterError: an unknown or invalid override (one number each: strings, bools and
            sequences are refused).
    """
    if not isinstance(name_or_path, str | os.PathLike):
        raise PresetError(
            describe(name_or_path),
            "name_or_path must be a preset name such as 'dumitriu2016' or a path to a preset file",
        )
    entries = _preset_document(name_or_path)
    values = {n: float(e["value"]) for n, e in entries.items()}
    unknown = sorted(set(overrides) - set(values))
    if unknown:
        raise ParameterError(unknown_parameters_message(unknown))
    checked = {n: parameter_value(n, v) for n, v in overrides.items()}
    block = preset_geometry(name_or_path)
    if not block:
        return from_dict({**values, **checked})
    base_dir = None if _is_shipped(name_or_path) else Path(name_or_path).parent
    from railjax.model.params import with_values

    # Unvalidated here: the file's linear coefficients are the table's report (with_table sets
    # them again and validates the car as a table car, whose reported values may lie outside the
    # linear model's ranges).
    car = with_preset_geometry(from_dict(values, validate=False), block, base_dir)
    # The lever arm and the clearance the file holds (with_table's own, unless changed).
    car = with_values(car, e0=values["e0"], clearance=values["clearance"])
    return with_values(car, **checked) if checked else car


def save_preset(
    params: VehicleParams,
    path: str | Path,
    *,
    name: str = "custom",
    description: str = "Saved by railjax.",
    sources: Mapping[str, str] | None = None,
    scenario: Mapping[str, Mapping[str, Any]] | None = None,
    geometry: Mapping[str, Any] | None = None,
) -> Path:
    """Write a parameter set as a preset JSON file (value, unit, source per parameter).

    Args:
        params: the values to write.
        path: the file (``.json``); :func:`load_preset` and every ``--preset`` read it back.
        name: the preset's name.
        description: one line saying what the set is.
        sources: ``{name: source}`` for values with their own provenance (e.g. tuned); any
            other value keeps the reference preset's source if it equals the reference value,
            and reads "set by the user" if not.
        scenario: the preset's ``"scenario"`` object (``{key: {"value", "unit", "source"}}``,
            :func:`preset_scenario`; e.g. :meth:`railjax.model.scenario.TrackScenario.
            preset_block`); ``None`` or empty: none.
        geometry: the ``"geometry"`` object of a car on a geometry table, from which its table
            is rebuilt on loading; ``None``: the table's own (its preset's block, or that of
            the named profiles it was built from).

    Raises:
        railjax.common.errors.PresetError: a car on a table of profile files without
            ``geometry``.
    """
    if params.wheel_rail is not None and not geometry:
        geometry = params.wheel_rail.origin.block
    if params.wheel_rail is not None and not geometry:
        raise PresetError(
            str(path), "this car runs on a table of profile files: save it with geometry=, "
            "the \"geometry\" object that names them (preset_geometry)"
        )  # fmt: skip
    meta = preset_metadata("dumitriu2016")
    ref = to_dict(load_preset("dumitriu2016"))
    sources = dict(sources or {})
    doc: dict[str, Any] = {"name": name, "description": description, "parameters": {}}
    names = parameter_names()
    for n, v in to_dict(params).items():
        if n in sources:
            src = sources[n]
        elif v == ref[n]:
            src = meta[n]["source"]
        else:
            src = "set by the user"
        doc["parameters"].setdefault(names[n], {})[n] = {
            "value": v,
            "unit": UNITS[n],
            "source": src,
        }
    if scenario:
        doc["scenario"] = {k: dict(v) for k, v in scenario.items()}
    if geometry:
        doc["geometry"] = dict(geometry)
    return write_text(Path(path), json.dumps(doc, indent=2) + "\n")
