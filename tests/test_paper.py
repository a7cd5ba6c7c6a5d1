"""The paper study at test size: files, report keys, discussion lines, CLI and the notebook.

Sizes: ``small=True`` (2 seeds x 60 m); the study, the CLI call and the notebook use the same
shapes so that the compiled sweeps are reused within this process.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from json_units import missing_units

from railjax.cli import main
from railjax.common.errors import ConfigError
from railjax.studies import paper

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "01_paper_study.ipynb"
POINTS = ("centre", "front", "rear")
SPEEDS = ("100", "200")
QUALITIES = ("QN1", "QN2")


def _strict_json(text: str):
    def no_constant(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=no_constant)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    report = paper.run_paper_study(out, small=True, sensitivity=True)
    return out, report


def test_files_written(study):
    out, report = study
    for name in ("report.md", "report.json", "results.nc", "results-identified.nc",
                 "results-profile.nc"):  # fmt: skip
        assert (out / name).is_file(), name
    pngs = sorted(p.name for p in out.glob("*.png"))
    for stem in (
        "fig4_wheelset_displacement_200kmh",
        "fig5_floor_acceleration",
        "fig6_max_wheelset_displacement",
        "fig7_spectra_200kmh",
        "fig_table2_distributions",
        "fig_sensitivity",
    ):
        assert f"{stem}.png" in pngs, stem
    for path in report["files"].values():
        assert Path(path).is_file(), path


def test_results_file_is_the_sweep(study):
    from railjax.io.results import load_dataset

    out, report = study
    ds = load_dataset(out / "results.nc")
    assert list(ds.quality.values) == list(QUALITIES)
    assert [float(v) for v in ds.speed.values] == [100.0, 200.0]
    assert ds.sizes["seed"] == report["settings"]["n_seeds"]


def test_report_json_keys(study):
    out, report = study
    data = _strict_json((out / "report.json").read_text())
    assert data == report
    for key in (
        "acceleration",
        "spectral_peaks_hz",
        "wheelset_max_u_mm",
        "modes",
        "critical_speed_kmh",
        "n_flange_contact",
        "n_failed",
        "paper",
        "sensitivity",
        "settings",
        "comparison",
        "claim_centre_lower",
        "comfort",
        "safety",
        "assessment_notes",
        "validation",
    ):
        assert key in data, key
    for q in QUALITIES:
        for v in SPEEDS:
            for p in POINTS:
                for s in ("max", "rms"):
                    b = data["acceleration"][q][v][p][s]
                    assert set(b) == {"median", "p5", "p95"}
                    # physical range of a floor acceleration [m/s^2]
                    assert 0 < b["p5"] <= b["median"] <= b["p95"] < 10
            assert isinstance(data["n_flange_contact"][q][v], int)
            assert isinstance(data["n_failed"][q][v], int)
            u = data["wheelset_max_u_mm"][q][v]
            assert len(u["median"]) == 4 and len(u["p95"]) == 4
            for pk in data["spectral_peaks_hz"][q][v]:
                assert set(pk) >= {"frequency_hz", "mode", "mode_frequency_hz"}
            # 60 m: no 5 s comfort block, no 100 m window (null); the 2 m means are there.
            assert data["comfort"][q][v]["centre"]["nmv_y"]["median"] is None
            assert data["comfort"][q][v]["rear"]["wz_y"]["median"] > 0
            sf = data["safety"][q][v]
            assert 0 < sf["sum_y_2m_max_kn"]["median"] < sf["prudhomme_limit_kn"]
            assert 0 < sf["y_over_q_2m_max"]["median"] < sf["y_over_q_limit"] == 0.8
            assert sf["instability_rms_kn"]["median"] is None
    for v in SPEEDS:
        modes = data["modes"][v]
        assert modes and {"frequency_hz", "damping_ratio", "dominant"} <= set(modes[0])
    # the default preset's linear critical speed lies above the study's 200 km/h
    assert 200 < data["critical_speed_kmh"] < 300
    t2 = data["paper"]["table2"]["QN2"]
    assert t2["100"]["centre"]["max"] == 0.29 and t2["200"]["front"]["rms"] == 0.14
    assert len(data["comparison"]) == 12
    sens = data["sensitivity"]
    names = {v["name"] for v in sens["variants"]}
    assert {"conicity_0.10", "conicity_0.20", "mu_0.25", "mu_0.45", "h_floor_0", "gravity"} <= names
    assert {"short_record", "d1_band", "kalker"} <= names
    st = data["settings"]
    assert st["n_seeds"] == paper.SMALL_N_SEEDS and st["length_m"] == paper.SMALL_LENGTH_M
    assert st["preset_values"]["conicity"] == 0.15 and "step_m" in st


def test_sensitivity_variants_change_the_model(study):
    _, report = study
    sens = report["sensitivity"]
    base = sens["baseline"]["100"]["cells"]
    by_name = {v["name"]: v["results"]["100"]["cells"] for v in sens["variants"]}
    # h_floor = 0 removes the roll term: the centre reading must change markedly
    ratio = by_name["h_floor_0"]["centre"]["rms"]["median"] / base["centre"]["rms"]["median"]
    assert not math.isclose(ratio, 1.0, rel_tol=0.05)
    # the 3-25 m band changes the track, hence the response
    assert by_name["d1_band"]["front"]["rms"]["median"] != base["front"]["rms"]["median"]


def test_report_md_table_and_discussion(study):
    out, report = study
    md = (out / "report.md").read_text()
    assert "| speed | quantity | carbody centre | above front bogie | above rear bogie |" in md
    assert "## Discussion of the paper values outside the 5-95 % band" in md
    assert paper.PAPER_CLAIM in md and "## The paper's claim" in md
    assert "## Sensitivity runs (QN2)" in md
    assert "## Ride comfort and running behaviour (EN 12299, Sperling, EN 14363)" in md
    assert "reported as values only" in md
    outside = [c for c in report["comparison"] if not c["inside"]]
    for c in outside:
        head = f"- **{paper.cell_name(c)}**:"
        lines = [ln for ln in md.splitlines() if ln.startswith(head)]
        assert len(lines) == 1, head
    if not outside:
        assert "Every paper value of Table 2 lies inside" in md


def test_profile_section_runs_the_car_on_s1002_beside_the_linear_presets(study):
    import numpy as np

    from railjax.io.results import load_dataset
    from railjax.model.presets import load_preset

    out, report = study
    prof = report["profile"]
    assert list(prof["presets"]) == ["as_read", "identified", "profile"]
    b = prof["presets"]["profile"]
    assert b["preset"] == paper.PROFILE_PRESET and prof["geometry"]["rail"] == "60E1"
    # The same track as the reference: its sigmas, and the same car but for the contact.
    assert b["sigmas_mm"] == prof["presets"]["as_read"]["sigmas_mm"]
    assert "r0" in b["changed_from_reference"] and "c_yc" not in b["changed_from_reference"]
    # Its critical speed is that of the table's tangent at u = 0 (docs/geometry.md §5).
    assert b["critical_speed_kmh"] == pytest.approx(
        railjax_critical_speed(load_preset(paper.PROFILE_PRESET)), rel=1e-9
    )
    ds = load_dataset(out / "results-profile.nc")
    assert np.all(np.isfinite(ds["acc_rms"].values))
    md = (out / "report.md").read_text()
    section = md[md.index("## Profile car") :]
    head = ("| speed | quantity | point | paper | dumitriu2016 | dumitriu2016-identified | "
            "dumitriu2016-s1002 |")  # fmt: skip
    assert head in section and "linear critical speed [km/h]" in section


def railjax_critical_speed(params):
    from railjax.studies.paper.study import modal_analysis

    return modal_analysis(params)[1]["speed_kmh"]


def test_validation_section_runs_both_presets_side_by_side(study):
    from railjax.analysis.modes import hunting_frequency
    from railjax.io.results import load_dataset
    from railjax.model.presets import load_preset, preset_scenario
    from railjax.model.spectrum import quality_sigma

    out, report = study
    val = report["validation"]
    a, b = val["presets"]["as_read"], val["presets"]["identified"]
    assert (a["preset"], b["preset"]) == (paper.PRESET, paper.IDENTIFIED_PRESET)
    assert "refitted" in val["note"] and val["n_seeds"] == report["settings"]["n_seeds"]
    assert val["seeds"] == list(range(paper.SMALL_N_SEEDS)) and val["length_m"] == 60.0
    # The as-read side is the report's reference, unchanged.
    assert a["acceleration"] == report["acceleration"] and a["comparison"] == report["comparison"]
    assert a["sigmas_mm"] == report["settings"]["sigmas_mm"] and a["scenario"] == {}
    assert a["changed_from_reference"] == {}
    # The identified run applies the preset's scenario: sigma x alignment_scale, its band.
    sc = preset_scenario(paper.IDENTIFIED_PRESET)
    assert b["scenario"] == sc and b["track_scenario"]["applied"] is True
    assert report["scenario"] == report["settings"]["scenario"]  # the as-read car: none
    assert report["scenario"]["preset"] == paper.PRESET and not report["scenario"]["applied"]
    for q in QUALITIES:
        want = quality_sigma(q, paper.VMAX_KMH) * sc["alignment_scale"]
        assert b["sigmas_mm"][q] == pytest.approx(want * 1e3, rel=1e-12)
    assert b["lambda_band_m"] == [sc["lambda_min_m"], sc["lambda_max_m"]]
    ds = load_dataset(out / "results-identified.nc")
    assert list(ds.quality.values) == list(QUALITIES) and ds.sizes["seed"] == val["n_seeds"]
    assert [s * 1e3 for s in ds.sigma_m.values] == [b["sigmas_mm"][q] for q in QUALITIES]
    assert [ds.attrs["settings"][k] for k in ("lambda_min_m", "lambda_max_m")] == b["lambda_band_m"]
    assert ds.attrs["settings"]["scenario"] == b["track_scenario"]
    # Its vehicle values: the preset's (not the reference's), so other numbers.
    ident = load_preset(paper.IDENTIFIED_PRESET)
    assert set(b["changed_from_reference"]) >= {"conicity", "h_floor"}
    assert b["acceleration"]["QN2"]["200"]["front"]["rms"] != a["acceleration"]["QN2"]["200"][
        "front"]["rms"]  # fmt: skip
    assert b["hunting_200"]["frequency_hz"] == pytest.approx(hunting_frequency(ident, 200.0))
    assert a["hunting_200"]["frequency_hz"] == pytest.approx(hunting_frequency(load_preset(), 200))
    for blk in (a, b):
        assert 0 <= blk["n_inside"] <= 12 and len(blk["comparison"]) == 12
        assert set(blk["acceleration"]) == set(QUALITIES)  # QN1 too: validation
        u = blk["wheelset_max_u_200_mm"]
        assert len(u["median"]) == 4 and blk["u_below_limit"] == (max(u["median"]) < 6.0)
        assert len(blk["leading_above_trailing"]) == 2
        assert set(blk["body_modes_200"]) == {"lower_sway", "upper_sway", "yaw"}
        assert all(0 < f < 3 for f in blk["body_modes_200"].values())
        for v in SPEEDS:
            assert set(blk["critical_points"][v].values()) <= set(POINTS)
    assert val["paper"]["critical_points_text"] == {"100": "rear", "200": "front"}
    assert val["paper"]["body_modes_hz"] == {"lower_sway": 0.46, "upper_sway": 1.212, "yaw": 0.78}
    # report.md: the section, both presets in each table, the counts.
    md = (out / "report.md").read_text()
    section = md[md.index("## Identified preset (validation)") :]
    section = section[: section.index("\n## ", 1)]
    assert "**Nothing in this section was refitted.**" in section
    head = "| speed | quantity | point | paper | dumitriu2016 (as read) | dumitriu2016-identified |"
    assert head in section
    assert (
        f"Paper values inside the 5-95 % band: {a['n_inside']} of 12 (as read), "
        f"{b['n_inside']} of 12 (identified)." in section
    )
    assert f"sigma x alignment_scale = {sc['alignment_scale']:.4g}" in section
    for row in (
        "| hunting line [Hz] | about 3.6 |",
        "| carbody lower sway [Hz] | 0.46 |",
        "| carbody upper sway [Hz] | 1.212 |",
        "| carbody yaw [Hz] | 0.78 |",
        "| max \\|u\\| wheelsets 1-4 [mm] | < 6 |",
        "| 100 km/h | maximum | above rear bogie |",
        "### Critical points (not fitted)",
        "### QN1 track (not fitted) [m/s²]",
    ):
        assert row in section, row
    qn1 = section[section.index("### QN1 track") :].splitlines()
    assert len([ln for ln in qn1 if ln.startswith("| ") and " km/h | " in ln]) == 12
    assert paper.render_validation_markdown(report).startswith("## Identified preset")
    assert paper.render_validation_markdown({"validation": None}) == ""


def test_validation_section_renders_failed_members(study):
    import copy

    report = copy.deepcopy(study[1])
    b = report["validation"]["presets"]["identified"]
    none = {"median": None, "p5": None, "p95": None}
    b["acceleration"]["QN2"]["200"]["front"]["rms"] = none  # every member diverged
    b["n_failed"]["QN2"]["200"] = paper.SMALL_N_SEEDS
    b["wheelset_max_u_200_mm"] = {"median": [None] * 4, "p95": [None] * 4}
    b["u_below_limit"] = b["u_p95_below_limit"] = b["leading_above_trailing"] = None
    b["hunting_200"] = {"frequency_hz": None, "damping_ratio": None, "mode": None}
    b["critical_points"]["200"]["rms"] = None
    b["comparison"] = paper.compare_with_paper(b["acceleration"])
    md = paper.render_validation_markdown(report)
    row = next(ln for ln in md.splitlines() if ln.startswith("| 200 km/h | rms | above front"))
    assert row.endswith("| (all failed) |")
    assert "| hunting line [Hz] | about 3.6 |" in md and md.count("| - |") >= 2
    assert f"dumitriu2016-identified QN2 200 km/h: {paper.SMALL_N_SEEDS}" in md


def test_study_config_chooses_the_second_preset(tmp_path):
    from railjax.common.errors import PresetError
    from railjax.model.presets import load_preset

    assert paper.StudyConfig.make(small=True).identified == paper.IDENTIFIED_PRESET
    # A car given by the caller is studied alone unless a second preset is named.
    assert paper.StudyConfig.make(small=True, params=load_preset()).identified is None
    assert paper.StudyConfig.make(small=True, identified=False).identified is None
    doc = json.loads((Path(paper.__file__).parents[2] / "presets" / "dumitriu2016.json")
                     .read_text())  # fmt: skip
    doc["scenario"] = {"alignment_scale": {"value": 0.5, "unit": "1"}}
    path = tmp_path / "half.json"
    path.write_text(json.dumps(doc))
    cfg = paper.StudyConfig.make(small=True, identified=path)
    assert cfg.identified == str(path) and cfg.identified_scenario == {"alignment_scale": 0.5}
    assert cfg.identified_sigmas_m == pytest.approx((0.4e-3, 0.55e-3), rel=1e-12)
    # No band in the scenario: the reference's synthesised band.
    assert (cfg.identified_track.lambda_min_m, cfg.identified_track.lambda_max_m) == (1.0, 120.0)
    band = {"lambda_min_m": {"value": 2.0, "unit": "m"}, "lambda_max_m": {"value": 60, "unit": "m"}}
    doc["scenario"] = band
    path.write_text(json.dumps(doc))
    cfg = paper.StudyConfig.make(small=True, identified=path)
    assert (cfg.identified_track.lambda_min_m, cfg.identified_track.lambda_max_m) == (2.0, 60.0)
    assert cfg.identified_sigmas_m == pytest.approx((0.8e-3, 1.1e-3), rel=1e-12)
    paper.check_study(cfg)
    # A band the synthesis cannot scale to a quality level is refused before anything runs.
    band["lambda_min_m"]["value"] = 30.0
    band["lambda_max_m"]["value"] = 100.0
    path.write_text(json.dumps(doc))
    cfg = paper.StudyConfig.make(small=True, identified=path)
    with pytest.raises(PresetError, match="scenario: wavelength band 30-100 m does not overlap"):
        paper.check_study(cfg)
    doc["scenario"] = {"alignment_scale": {"value": 50.0, "unit": "1"}}
    path.write_text(json.dumps(doc))
    with pytest.raises(PresetError, match="alignment_scale"):
        paper.StudyConfig.make(small=True, identified=path)


def test_cli_json(tmp_path, capsys, study):
    assert os.environ.get("RAILJAX_SMALL") == "1"  # set by conftest: small defaults
    out = tmp_path / "rep"
    assert main(["paper", "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    obj = _strict_json(captured.out)
    assert obj["settings"]["n_seeds"] == paper.SMALL_N_SEEDS
    assert missing_units(obj) == [] and obj["units"]["max"] == "m/s^2"
    assert (out / "report.json").is_file() and (out / "report.md").is_file()
    assert Path(obj["files"]["results_nc"]).is_file()
    assert Path(obj["files"]["results_identified_nc"]).is_file()
    # common random numbers: the same seeds give the same numbers as the API study
    assert obj["acceleration"] == study[1]["acceleration"]
    assert obj["validation"] == study[1]["validation"]  # both presets by default
    assert "dumitriu2016 and dumitriu2016-identified (validation)" in captured.err


def test_cli_summary_is_short_and_names_the_files(study):
    from railjax.cli.paper import summary_text

    _, report = study
    text = summary_text(report, paper.StudyConfig.make(small=True))
    assert len(text.splitlines()) < 20  # the report itself is in report.md
    assert all(str(path) in text for path in report["files"].values())
    for quality in ("QN1", "QN2"):
        for speed in ("100", "200"):
            cell = report["acceleration"][quality][speed]["centre"]
            assert f"max {cell['max']['median']:.3f}, rms {cell['rms']['median']:.3f}" in text
    assert f"linear critical speed {report['critical_mode']['speed_kmh']:.1f} km/h" in text
    v_nl = report["stability"]["cars"]["dumitriu2016"]["nonlinear_critical_speed_kmh"]
    assert f"non-linear critical speed {v_nl:.1f} km/h" in text


@pytest.mark.parametrize(
    "argv",
    [["--preset", "dumitriu2016"], ["--no-identified"], ["--set", "mu=0.35"]],
    ids=["named-preset", "no-identified", "set"],
)
def test_cli_runs_one_car_when_asked(tmp_path, capsys, study, argv):
    out = tmp_path / "rep"
    args = ["paper", "--out", str(out), "--no-sensitivity", "--no-figures", "--json", *argv]
    assert main(args) == 0
    obj = _strict_json(capsys.readouterr().out)
    assert obj["validation"] is None and "results_identified_nc" not in obj["files"]
    assert not (out / "results-identified.nc").exists()
    assert "## Identified preset (validation)" not in (out / "report.md").read_text()
    assert obj["acceleration"] == study[1]["acceleration"]  # mu=0.35 is the preset's value


@pytest.mark.parametrize(
    "argv",
    [
        ["--seeds", "0"],
        ["--length-m", "-5"],
        ["--length-m", "nan"],
        ["--seeds", "two"],
        ["--bogus"],
    ],
)
def test_cli_bad_arguments(tmp_path, capsys, argv):
    try:
        rc = main(["paper", "--out", str(tmp_path / "x"), *argv])
    except SystemExit as exc:  # argparse errors
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("railjax: error:") and "\n" not in err


def test_cli_preset_with_a_scenario(tmp_path, capsys):
    # Studied alone, a preset runs on its scenario (tests/test_scenario.py: test_paper_rule).
    # A bad scenario is a bad preset: one line, nothing run or written.
    doc = json.loads((Path(paper.__file__).parents[2] / "presets" / "dumitriu2016.json")
                     .read_text())  # fmt: skip
    doc["scenario"] = {"lambda_min_m": {"value": 5.0, "unit": "m"}}
    path = tmp_path / "car.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "rep"
    assert main(["paper", "--out", str(out), "--preset", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"railjax: error: preset {path}: scenario: lambda_min_m without")
    assert "\n" not in err and not out.exists()


def test_cli_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert main(["paper", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err


def test_interrupted_study_resumes_bitwise(tmp_path, study, monkeypatch):
    from railjax.io.results import load_dataset
    from railjax.solve import chunking as engine
    from railjax.solve.checkpoint import SweepCheckpoint

    out = tmp_path / "rep"
    ckpt = out / "checkpoint"
    saved, original = [], SweepCheckpoint.save

    def save(self, index, leaves):
        original(self, index, leaves)
        saved.append(self.directory.name)
        if len(saved) == 4:  # the reference, identified, profile and one sensitivity sweep
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(SweepCheckpoint, "save", save)
        with pytest.raises(KeyboardInterrupt):
            paper.run_paper_study(out, small=True, figures=False, checkpoint=ckpt)
    assert saved[:3] == ["reference", "identified", "profile"]
    assert sorted(p.name for p in ckpt.iterdir()) == sorted(saved)
    assert not (out / "results.nc").exists()
    calls, chunk = [], engine.sweep_chunk
    monkeypatch.setattr(engine, "sweep_chunk", lambda *a, **k: calls.append(1) or chunk(*a, **k))
    report = paper.run_paper_study(out, small=True, figures=False, checkpoint=ckpt)
    assert len(calls) == len(paper.VARIANTS) - 1  # only the sweeps not yet done ran
    assert not ckpt.exists()
    for file in ("results.nc", "results-identified.nc", "results-profile.nc"):
        ref, res = load_dataset(study[0] / file), load_dataset(out / file)
        assert set(res.variables) == set(ref.variables)
        for name in ref.variables:
            a, b = ref[name].values, res[name].values
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (file, name)
    assert report["validation"] == study[1]["validation"]
    assert report["profile"] == study[1]["profile"]
    for mine, theirs in zip(
        report["sensitivity"]["variants"], study[1]["sensitivity"]["variants"], strict=True
    ):
        assert mine["results"] == theirs["results"], mine["name"]


def test_cli_keeps_an_existing_checkpoint_without_resume(tmp_path, capsys):
    (tmp_path / "rep" / "checkpoint").mkdir(parents=True)
    assert main(["paper", "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--resume" in err and "\n" not in err
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == ["checkpoint"]


def test_importing_the_study_leaves_matplotlib_unloaded():
    # Figures are drawn by functions that import matplotlib when called.
    code = "import sys, railjax.studies.paper; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_assessment_table_renders_from_a_synthetic_report():
    def band(median):
        return {"median": median, "p5": 0.9 * median, "p95": 1.1 * median}

    none = {"median": None, "p5": None, "p95": None}
    comfort = {
        q: {v: {p: {"nmv_y": band(1.2), "cc_y_max": band(0.2), "wz_y": band(2.1)} for p in POINTS}
            for v in SPEEDS}
        for q in QUALITIES
    }  # fmt: skip
    comfort["QN1"]["100"]["front"]["nmv_y"] = none
    safety = {
        q: {
            v: {
                "sum_y_2m_max_kn": band(20.0),
                "prudhomme_limit_kn": 48.4225,
                "y_over_q_2m_max": band(0.3),
                "y_over_q_limit": 0.8,
                "instability_rms_kn": band(3.0),
                "instability_limit_kn": 24.21125,
                "hunting_hz": 4.4,
            }
            for v in SPEEDS
        }
        for q in QUALITIES
    }
    safety["QN2"]["200"]["sum_y_2m_max_kn"] = band(50.0)  # p95 55 kN > 48.4 kN
    report = {"comfort": comfort, "safety": safety, "assessment_notes": ["100 km/h: a note"]}
    md = paper.render_assessment_markdown(report)
    lines = md.splitlines()
    assert lines[0] == "## Ride comfort and running behaviour (EN 12299, Sperling, EN 14363)"
    row = next(ln for ln in lines if ln.startswith("| QN1 | 100 km/h | 1.20"))
    # N_MV centre, front (no value), rear; then Wz of the three points.
    nmv, wz = "1.20 [1.08, 1.32]", "2.10 [1.89, 2.31]"
    assert row.split(" | ")[2:6] == [nmv, "-", nmv, wz]
    row = next(ln for ln in lines if ln.startswith("| QN2 | 200 km/h | 50.0"))
    assert "| 50.0 [45.0, 55.0] | 48.4 | 0.300 [0.270, 0.330] | 0.800 |" in row
    assert "| 3.00 [2.70, 3.30] | 24.21 | 4.40 |" in row
    assert "95th percentile above its limit: QN2 200 km/h ΣY_2m max [kN]." in md
    assert "reported as values only" in md and "- 100 km/h: a note" in lines
    assert paper.render_assessment_markdown({"comfort": None, "safety": None}) == ""


def test_compare_with_paper_positions():
    def band(median):
        return {"median": median, "p5": 0.8 * median, "p95": 1.2 * median}

    acc = {"QN2": {v: {p: {"max": band(0.3), "rms": band(0.1)} for p in POINTS} for v in SPEEDS}}
    acc["QN2"]["100"]["rear"]["max"] = {"median": None, "p5": None, "p95": None}
    rows = {(c["speed"], c["point"], c["statistic"]): c for c in paper.compare_with_paper(acc)}
    # Paper 0.29 in [0.24, 0.36]; 0.44 above it; 0.10 in [0.08, 0.12]; no members: unknown.
    assert rows[("100", "centre", "max")]["position"] == "inside"
    assert rows[("200", "rear", "max")]["position"] == "above"
    assert rows[("100", "front", "rms")]["inside"]
    assert rows[("100", "rear", "max")]["position"] == "unknown"
    assert rows[("100", "rear", "max")]["median_over_paper"] is None


@pytest.mark.slow
def test_notebook_runs(tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    # Committed with its outputs (notebooks/execute.py), none an error; run again from scratch.
    assert all(c.get("execution_count") for c in code) and any(c.outputs for c in code)
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    for cell in code:
        cell.outputs, cell.execution_count = [], None
    env_before = os.environ.get("RAILJAX_SMALL")
    os.environ["RAILJAX_SMALL"] = "1"  # the kernel inherits the environment
    try:
        client = NotebookClient(
            nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
        )
        client.execute()
    finally:
        if env_before is None:
            os.environ.pop("RAILJAX_SMALL", None)
        else:
            os.environ["RAILJAX_SMALL"] = env_before
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors


def test_run_paper_study_takes_a_config_or_its_settings(tmp_path):
    cfg = paper.StudyConfig.make(small=True)
    with pytest.raises(TypeError, match="not both"):
        paper.run_paper_study(tmp_path / "r", cfg, small=True)
    with pytest.raises(ConfigError, match="config must be a StudyConfig"):
        paper.run_paper_study(tmp_path / "r", {"small": True})
    with pytest.raises(TypeError, match="n_seed"):
        paper.run_paper_study(tmp_path / "r", n_seed=3)
    assert not (tmp_path / "r").exists()


def test_stability_section_reports_the_reference_car(study):
    out, report = study
    sec = report["stability"]
    # Small size: the reference car alone at 240 and 300 km/h, no refinement (the full size
    # adds the identified car and refines).
    assert list(sec["cars"]) == ["dumitriu2016"] and sec["refined"] is False
    car = sec["cars"]["dumitriu2016"]
    assert car["nonlinear_critical_speed_kmh"] == 300.0
    assert car["onset_bracket_kmh"] == [240.0, 300.0]
    assert car["linear_critical_speed_kmh"] == pytest.approx(233.7, abs=0.5)
    assert car["cycle"]["reaches_flange"] is True
    md = (out / "report.md").read_text()
    assert "## Running stability (non-linear critical speed)" in md
    assert "| dumitriu2016 | 300.0 | 240.0-300.0 | 233.7 |" in md
