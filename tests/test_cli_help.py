"""Help in a moment: ``railjax [CMD] --help`` imports no JAX and lists every parameter's meaning."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from railjax.cli import COMMANDS
from railjax.model import names

PRESETS = Path(names.__file__).resolve().parent.parent / "presets"

_PROBE = """
import contextlib, io, sys
import railjax.cli
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        railjax.cli.main(sys.argv[1:] + ["--help"])
    except SystemExit as exc:
        assert exc.code == 0, exc.code
heavy = sorted(m for m in ("jax", "jaxlib", "diffrax", "optax", "matplotlib", "scipy")
               if m in sys.modules)
print(repr((heavy, out.getvalue())))
"""


def _help(*command):
    proc = subprocess.run([sys.executable, "-c", _PROBE, *command], capture_output=True,
                          text=True, timeout=60, check=True)  # fmt: skip
    return eval(proc.stdout)  # noqa: S307 (our own repr)


@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_help_imports_no_heavy_library(command):
    heavy, text = _help(*([command] if command else []))
    assert heavy == [], f"railjax {command} --help imported {heavy}: slow help"
    assert "usage: railjax" in text


def test_parameter_list_gives_unit_and_meaning_of_every_parameter():
    _, text = _help("simulate")
    listed = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) > 2 and parts[0] in names.UNITS and parts[1].startswith("["):
            listed[parts[0]] = line
    assert set(listed) == set(names.UNITS)
    for name, line in listed.items():
        assert f"[{names.UNITS[name]}]" in line and names.MEANINGS[name] in line


def test_names_match_the_model_and_the_presets():
    from railjax.model.params import GROUPS
    from railjax.model.spectrum import QUALITIES

    fields = [f for cls in GROUPS.values() for f in cls.__dataclass_fields__]
    assert list(names.UNITS) == fields and set(names.MEANINGS) == set(fields)
    assert all(names.MEANINGS[n].strip() for n in fields)
    assert names.QUALITIES == QUALITIES
    for path in PRESETS.glob("*.json"):
        groups = json.loads(path.read_text())["parameters"]
        given = {n: v["unit"] for group in groups.values() for n, v in group.items()}
        assert given == names.UNITS, path.name
