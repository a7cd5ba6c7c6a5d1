import json
import os
import subprocess
import sys

import numpy as np
import pytest

from railjax.cli import main

TINY = ["simulate", "--speed-kmh", "100", "--seeds", "2", "--length-m", "50", "--no-progress"]
POINT_KEYS = {"centre", "front", "rear"}


def _check_summary(obj, n_runs=1):
    assert set(obj) == {"runs"}
    assert len(obj["runs"]) == n_runs
    r = obj["runs"][0]
    for key in (
        "speed_kmh",
        "quality",
        "n_seeds",
        "points",
        "wheelset_max_u_mm",
        "spectral_peaks_hz",
        "n_flange_contact",
        "n_failed",
    ):
        assert key in r, key
    assert r["speed_kmh"] == 100.0 and r["quality"] == "QN2" and r["n_seeds"] == 2
    assert set(r["points"]) == POINT_KEYS
    for p in POINT_KEYS:
        for stat in ("max", "rms"):
            band = r["points"][p][stat]
            assert set(band) == {"median", "p5", "p95"}
            if r["n_failed"] < 2:
                assert 0 < band["p5"] <= band["median"] <= band["p95"] < 10  # m/s^2
    assert len(r["wheelset_max_u_mm"]["median"]) == 4
    assert len(r["wheelset_max_u_mm"]["p95"]) == 4
    assert all(0.3 <= f <= 20 for f in r["spectral_peaks_hz"])


def test_json_stdout_is_one_object_subprocess():
    code = "import sys; from railjax.cli import main; sys.exit(main())"
    proc = subprocess.run(
        [sys.executable, "-c", code, *TINY, "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert proc.returncode == 0, proc.stderr
    # Exactly one JSON object and nothing else on stdout (logs went to stderr).
    obj, end = json.JSONDecoder().raw_decode(proc.stdout)
    assert proc.stdout[end:].strip() == ""
    _check_summary(obj)
    assert "simulate:" in proc.stderr


def test_out_and_plot(tmp_path, capsys):
    from railjax.results import load_dataset

    out = tmp_path / "run.nc"
    figs = tmp_path / "figs"
    rc = main([*TINY, "--json", "--out", str(out), "--plot", str(figs), "--set", "c_yc=20e3"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    obj = json.loads(captured.out)
    _check_summary(obj)
    ds = load_dataset(out)
    assert ds.acc_max.dims == ("quality", "speed", "seed", "point")
    assert ds.sizes["seed"] == 2 and "psd" in ds
    assert ds.attrs["parameters"]["c_yc"]["value"] == 20e3
    assert ds.attrs["settings"]["length_m"] == 50.0
    # The JSON summary is the dataset's statistics.
    med = float(np.median(ds.acc_rms.sel(point="rear").values[~ds.diverged.values]))
    assert obj["runs"][0]["points"]["rear"]["rms"]["median"] == pytest.approx(med)
    assert sorted(p.suffix for p in figs.iterdir()) == [".png"] * len(list(figs.iterdir()))
    assert len(list(figs.iterdir())) >= 1
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize(
    "extra",
    [
        ["--speed-kmh", "700"],  # ConfigError: above 600 km/h
        ["--speed-kmh", "2"],
        ["--length-m", "0"],
        ["--length-m", "-10"],
        ["--seeds", "0"],
        ["--quality", "QN3"],
        ["--vmax-kmh", "400"],  # TrackError: outside the UIC 518 classes
        ["--set", "no_such_parameter=1"],
        ["--set", "c_yc=-1"],  # ParameterError: must be positive
        ["--set", "c_yc=abc"],
        ["--save-rate-hz", "0"],
        ["--preset", "no_such_preset"],
        ["--out", "result.txt"],
        ["--out", "/nonexistent-dir/result.nc"],
    ],
)
def test_bad_input_exits_2_with_one_line(extra, capsys):
    try:
        rc = main([*TINY, "--json", *extra])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    captured = capsys.readouterr()
    assert rc == 2
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("railjax: error:"), captured.err
