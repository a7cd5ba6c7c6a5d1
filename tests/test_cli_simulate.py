import json
import os
import subprocess
import sys

import numpy as np
import pytest
from json_units import missing_units

from railjax.cli import main

TINY = ["simulate", "--speed-kmh", "100", "--seeds", "2", "--length-m", "50", "--no-progress"]
# 150 m at 100 km/h: 5.4 s, one 5 s comfort block and 50 m of 100 m instability windows.
LONG = ["simulate", "--speed-kmh", "100", "--seeds", "2", "--length-m", "150", "--no-progress"]
POINT_KEYS = {"centre", "front", "rear"}
COMFORT_KEYS = {"nmv_y", "cc_y_max", "wz_y"}
SAFETY_BANDS = ("sum_y_2m_max_kn", "y_over_q_2m_max", "instability_rms_kn")
SAFETY_LIMITS = ("prudhomme_limit_kn", "y_over_q_limit", "instability_limit_kn")


def _check_summary(obj, n_runs=1):
    assert set(obj) == {"runs", "assessment_notes", "scenario", "units"}
    assert missing_units(obj) == []  # the JSON convention of every command
    assert obj["scenario"]["preset"] == "dumitriu2016" and obj["scenario"]["applied"] is False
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
    assert set(r["comfort"]) == POINT_KEYS
    assert all(set(r["comfort"][p]) == COMFORT_KEYS for p in POINT_KEYS)
    assert set(r["safety"]) >= set(SAFETY_BANDS + SAFETY_LIMITS)
    assert r["safety"]["prudhomme_limit_kn"] == pytest.approx(48.4225)
    assert r["safety"]["y_over_q_limit"] == 0.8
    assert r["safety"]["instability_limit_kn"] == pytest.approx(48.4225 / 2)
    # The 2 m means fit in any run; well inside the limits on QN2 track at 100 km/h.
    assert 0 < r["safety"]["sum_y_2m_max_kn"]["median"] < 48.4
    assert 0 < r["safety"]["y_over_q_2m_max"]["median"] < 0.8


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
    # 50 m (1.8 s): shorter than a 5 s comfort block and the 100 m window: null, not a crash.
    r = obj["runs"][0]
    none = {"median": None, "p5": None, "p95": None}
    assert all(r["comfort"][p]["nmv_y"] == none for p in POINT_KEYS)
    assert r["safety"]["instability_rms_kn"] == none and r["safety"]["hunting_hz"] is None
    assert r["comfort"]["centre"]["wz_y"]["median"] > 0
    assert any("5 s block" in n for n in obj["assessment_notes"])


def test_out_and_plot(tmp_path, capsys):
    from railjax.io.results import load_dataset

    out = tmp_path / "run.nc"
    figs = tmp_path / "figs"
    rc = main([*LONG, "--json", "--out", str(out), "--plot", str(figs), "--set", "c_yc=20e3"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    obj = json.loads(captured.out)
    _check_summary(obj)
    ds = load_dataset(out)
    assert ds.acc_max.dims == ("quality", "speed", "seed", "point")
    assert ds.sizes["seed"] == 2 and "psd" in ds
    assert ds.attrs["parameters"]["c_yc"]["value"] == 20e3
    assert ds.attrs["settings"]["length_m"] == 150.0
    # The JSON summary is the dataset's statistics.
    ok = ~ds.diverged.values
    med = float(np.median(ds.acc_rms.sel(point="rear").values[ok]))
    assert obj["runs"][0]["points"]["rear"]["rms"]["median"] == pytest.approx(med)
    # Long enough for every quantity of the standards: finite, and the same in both files.
    r = obj["runs"][0]
    assert obj["assessment_notes"] == []
    for p in POINT_KEYS:
        c = r["comfort"][p]
        assert 0 < c["nmv_y"]["p5"] <= c["nmv_y"]["median"] <= c["nmv_y"]["p95"] < 4.5
        assert 0 < c["cc_y_max"]["median"] < 1.0 and 1.0 < c["wz_y"]["median"] < 4.5
    assert 0 < r["safety"]["instability_rms_kn"]["median"] < r["safety"]["instability_limit_kn"]
    assert r["safety"]["hunting_hz"] > 2.0
    med = float(np.median(ds.nmv_y.sel(point="front").values[ok]))
    assert r["comfort"]["front"]["nmv_y"]["median"] == pytest.approx(med)
    sy = ds.sum_y_2m_max.max("wheelset").values[ok] / 1e3
    assert r["safety"]["sum_y_2m_max_kn"]["p95"] == pytest.approx(np.percentile(sy, 95.0))
    for name, dims, units in (
        ("nmv_y", ("quality", "speed", "seed", "point"), "1"),
        ("cc_y_max", ("quality", "speed", "seed", "point"), "m/s^2"),
        ("wz_y", ("quality", "speed", "seed", "point"), "1"),
        ("sum_y_2m_max", ("quality", "speed", "seed", "wheelset"), "N"),
        ("y_over_q_2m_max", ("quality", "speed", "seed", "wheelset", "wheel"), "1"),
        ("instability_rms", ("quality", "speed", "seed", "wheelset"), "N"),
        ("prudhomme_limit", (), "N"),
        ("instability_limit", (), "N"),
        ("y_over_q_limit", (), "1"),
    ):
        assert ds[name].dims == dims and ds[name].attrs["units"] == units, name
        assert ds[name].attrs["long_name"], name
    assert float(ds.prudhomme_limit) == pytest.approx(48.4225e3)
    names = sorted(p.name for p in figs.iterdir())
    assert all(n.endswith(".png") for n in names)
    for stem in ("comfort", "sum_y_2m", "acc", "u", "psd", "umax"):
        assert f"{stem}_QN2_100kmh.png" in names, stem
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_no_series_keeps_the_assessment_and_no_history(tmp_path, capsys):
    from railjax.io.results import load_dataset

    out = tmp_path / "run.nc"
    rc = main([*LONG, "--json", "--no-series", "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    obj = json.loads(captured.out)
    _check_summary(obj)
    r = obj["runs"][0]
    assert r["spectral_peaks_hz"] == [] and obj["assessment_notes"] == []
    assert 0 < r["comfort"]["front"]["nmv_y"]["median"] < 4.5
    assert 0 < r["safety"]["instability_rms_kn"]["median"] < r["safety"]["instability_limit_kn"]
    ds = load_dataset(out)
    assert "time" not in ds.dims and "acc" not in ds
    assert ds.nmv_y.attrs["computed_from"] == "time loop"
    med = float(np.median(ds.nmv_y.sel(point="front").values[~ds.diverged.values]))
    assert r["comfort"]["front"]["nmv_y"]["median"] == pytest.approx(med)


@pytest.mark.parametrize(
    "extra",
    [
        ["--no-series", "--plot", "figs"],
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


def test_compilation_cache_is_filled_once_and_then_only_read(tmp_path):
    # The claim "compiled programs are cached": a second identical command compiles nothing new
    # (every program loads from the cache the first run wrote), and --no-cache writes none.
    # `railjax track` compiles a few small programs (the synthesis, filters, statistics): the
    # claim for every one of them, at a fraction of a vehicle program's compile time.
    cache = tmp_path / "xla"
    env = {**os.environ, "RAILJAX_CACHE_DIR": str(cache)}
    env.pop("RAILJAX_NO_CACHE", None)
    cmd = [sys.executable, "-m", "railjax", "track", "--json"]
    first = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    entries = sorted(p.name for p in cache.iterdir())
    assert len(entries) >= 3, f"the first run stored too few compiled programs: {entries}"
    assert any(e.startswith("jit__synthesise-") for e in entries), entries  # the track itself
    second = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    assert sorted(p.name for p in cache.iterdir()) == entries  # nothing compiled again
    assert json.loads(second.stdout) == json.loads(first.stdout)
    # --no-cache: the same command leaves no cache behind.
    off = tmp_path / "off"
    subprocess.run([*cmd, "--no-cache"], env={**env, "RAILJAX_CACHE_DIR": str(off)},
                   capture_output=True, check=True)  # fmt: skip
    assert not off.exists()
