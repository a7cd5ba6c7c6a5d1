"""Tests of ``railjax track`` (in-process via railjax.cli.main, one subprocess)."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from json_units import missing_units

from railjax.cli import main
from railjax.io import track_files as track_io

KEYS = {"quality", "vmax_kmh", "seed", "length_m", "dx_m", "sigma_d1_mm", "max_abs_d1_mm", "units"}
SHORT = ["--length-m", "300"]  # small tracks keep the error and I/O tests fast


def run(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors exit through sys.exit
        return exc.code


def run_json(capsys, argv):
    rc = run(["track", *argv, "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    doc = json.loads(out)  # raises unless stdout is exactly one JSON document
    assert isinstance(doc, dict) and out.count("\n") == 1
    assert missing_units(doc) == []
    return doc


def test_acceptance_qn2_200(capsys):
    doc = run_json(
        capsys, ["--quality", "QN2", "--vmax-kmh", "200", "--length-m", "2000", "--seed", "7"]
    )
    assert set(doc) == KEYS
    # Acceptance band +-0.005 mm; by construction the level is exact up to rounding.
    assert doc["sigma_d1_mm"] == pytest.approx(1.100, abs=0.005)
    assert doc["quality"] == "QN2" and doc["seed"] == 7 and doc["length_m"] == 2000.0
    # Gaussian-like D1 signal over ~2 km: peaks of 2.5-5 sigma.
    assert 2.5 * 1.1 < doc["max_abs_d1_mm"] < 5.5 * 1.1


def test_sigma_override_and_quality_levels(capsys):
    doc = run_json(capsys, [*SHORT, "--sigma-mm", "0.8", "--gaussian"])
    assert doc["sigma_d1_mm"] == pytest.approx(0.8, rel=1e-9)  # exact up to rounding
    doc = run_json(capsys, [*SHORT, "--quality", "QN1", "--vmax-kmh", "100"])
    assert doc["sigma_d1_mm"] == pytest.approx(1.2, rel=1e-9)  # QN1, 80 < V <= 120


def test_human_summary(capsys):
    assert run(["track", *SHORT, "--seed", "3"]) == 0
    out, _ = capsys.readouterr()
    assert "QN2" in out and "1.100 mm" in out and not out.lstrip().startswith("{")


@pytest.mark.parametrize("ext", [".csv", ".npz"])
def test_out_and_from_csv(tmp_path, capsys, ext):
    path = tmp_path / f"track{ext}"
    doc = run_json(capsys, [*SHORT, "--seed", "2", "--out", str(path)])
    assert path.exists()
    tr = track_io.load_alignment(path, dx_m=0.25)
    assert tr.n == 1201
    back = run_json(capsys, ["--from-csv", str(path), "--dx-m", "0.25", "--taper-m", "20"])
    assert back["length_m"] == 300.0 and back["quality"] is None
    # Same nodes beyond the 20 m taper (17-digit file): same D1 statistics up to rounding.
    assert back["sigma_d1_mm"] == pytest.approx(doc["sigma_d1_mm"], rel=1e-9)
    assert back["max_abs_d1_mm"] == pytest.approx(doc["max_abs_d1_mm"], rel=1e-9)


def test_plot(tmp_path, capsys):
    png = tmp_path / "t.png"
    run_json(capsys, [*SHORT, "--plot", str(png)])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _bad_csv(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("distance,alignment\n0,0\n1,0\n2,0\n3,0\n")
    return str(p)


def _mm_csv(tmp_path):
    p = tmp_path / "mm.csv"
    p.write_text("distance_m,alignment_m\n0,0\n1,1.2\n2,-3\n3,0\n")
    return str(p)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--quality", "QN3"], "invalid choice"),
        (["--vmax-kmh", "0"], "outside the UIC 518 range"),
        (["--vmax-kmh", "301"], "outside the UIC 518 range"),
        (["--vmax-kmh", "-80"], "outside the UIC 518 range"),
        (["--vmax-kmh", "fast"], "invalid float"),
        (["--length-m", "0"], "length must be positive"),
        (["--length-m", "-100"], "length must be positive"),
        (["--dx-m", "0"], "step must be positive"),
        (["--dx-m", "-0.1"], "step must be positive"),
        (["--dx-m", "0.5"], "too coarse"),
        (["--length-m", "20", "--taper-m", "20"], "shorter than the track"),
        (["--sigma-mm", "-1"], "--sigma-mm must be a positive"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--out", "track.txt"], r"--out must end in \.csv or \.npz"),
        (["--plot", "track.jpg"], r"--plot must end in \.png"),
        (["--from-csv", "BAD"], "header must be distance_m,alignment_m"),
        (["--from-csv", "MM"], "millimetres"),
        (["--from-csv", "MISSING"], "cannot read"),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, capsys, argv, match):
    subst = {
        "BAD": _bad_csv(tmp_path),
        "MM": _mm_csv(tmp_path),
        "MISSING": str(tmp_path / "none.csv"),
    }
    argv = [subst.get(a, a) for a in argv]
    rc = run(["track", *argv, "--json"])
    out, err = capsys.readouterr()
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("railjax: error: ")
    assert re.search(match, lines[0]), lines[0]
    assert "Traceback" not in err


def test_subprocess_json():
    code = "import sys; from railjax.cli import main; sys.exit(main())"
    ok = subprocess.run(
        [sys.executable, "-c", code, "track", *SHORT, "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ok.returncode == 0, ok.stderr
    doc = json.loads(ok.stdout)
    assert set(doc) == KEYS and np.isfinite(doc["sigma_d1_mm"])
