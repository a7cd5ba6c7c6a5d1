"""A preset's track scenario, applied by every command that synthesises track.

``railjax simulate --preset dumitriu2016-identified`` runs the identified car on its scenario's
track (each level's D1 sigma x ``alignment_scale``, its band), equal to the same sweep through the
API with the sigma scaled and the band set; explicit ``--sigma-mm``/``--band-m`` win and are
reported; ``--no-scenario`` runs the car alone on the standard track. One simulation compiles
(100 km/h, 2 seeds, 50 m: the shape of the other simulate tests, on the scenario's band); the
other commands are stopped where their computation would start, their arguments checked.
"""

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

import railjax
from railjax.cli import main
from railjax.model.presets import preset_scenario
from railjax.model.scenario import TrackScenario, track_scenario
from railjax.model.spectrum import quality_sigma
from railjax.model.trackspec import TrackSpec

IDENTIFIED = "dumitriu2016-identified"
TINY = ["simulate", "--speed-kmh", "100", "--seeds", "2", "--length-m", "50", "--no-progress"]
SCENARIO = preset_scenario(IDENTIFIED)
SCALE = SCENARIO["alignment_scale"]
BAND = [SCENARIO["lambda_min_m"], SCENARIO["lambda_max_m"]]


def run_cli(capsys, argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """``railjax simulate --preset dumitriu2016-identified --json --out r.nc`` (one compile)."""
    out = tmp_path_factory.mktemp("scenario") / "r.nc"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main([*TINY, "--preset", IDENTIFIED, "--json", "--out", str(out)])
    assert rc == 0, stderr.getvalue()
    return json.loads(stdout.getvalue()), stderr.getvalue(), out


def test_simulate_applies_the_scenario_reports_it_and_equals_the_api_run(simulated):
    from railjax.io.results import load_dataset
    from railjax.io.summary import summarise
    from railjax.solve.plan import RunConfig

    obj, err, out = simulated
    assert obj["scenario"] == {
        "preset": IDENTIFIED, "alignment_scale": SCALE, "band_m": BAND, "applied": True,
        "overridden": {}, "disabled": False,
    }  # fmt: skip
    (run,) = obj["runs"]
    sigma = quality_sigma("QN2", 200.0) * SCALE
    assert run["quality"] == "QN2" and run["sigma_mm"] == pytest.approx(sigma * 1e3, rel=1e-15)
    assert f"track scenario of preset {IDENTIFIED} (alignment_scale {SCALE:.4g}" in err
    ds = load_dataset(out)
    assert ds.attrs["settings"]["scenario"] == obj["scenario"]
    assert ds.attrs["settings"]["alignment_scale"] == SCALE
    assert [ds.attrs["settings"][k] for k in ("lambda_min_m", "lambda_max_m")] == BAND
    # The same run through the API, the sigma scaled and the band set by hand: equal.
    api = railjax.sweep(
        railjax.load_preset(IDENTIFIED), speeds_kmh=[100.0], sigmas_m=[sigma], n_seeds=2,
        config=RunConfig(length_m=50.0, save_rate_hz=100.0, assess=True),
        track=TrackSpec(lambda_min_m=BAND[0], lambda_max_m=BAND[1]),
    )  # fmt: skip
    np.testing.assert_array_equal(ds.acc_max.values, api.metrics.acc_max)
    np.testing.assert_array_equal(ds.acc_rms.values, api.metrics.acc_rms)
    (ref,) = summarise(api)["runs"]
    assert run["points"] == ref["points"]


def test_an_explicit_sigma_wins_and_is_reported(capsys, simulated):
    # The compiled program of the run above: only the sigma differs.
    rc, out, err = run_cli(capsys, [*TINY, "--preset", IDENTIFIED, "--sigma-mm", "1", "--json"])
    assert rc == 0, err
    obj = json.loads(out)
    sc = obj["scenario"]
    assert sc["overridden"] == {"alignment_scale": "--sigma-mm"}
    assert sc["applied"] is True and sc["alignment_scale"] == SCALE  # the band still applies
    (run,) = obj["runs"]
    assert run["quality"] == "sigma=1mm" and run["sigma_mm"] == 1.0
    assert "alignment_scale replaced by --sigma-mm" in err


class _Stop(Exception):
    """Raised by a stand-in where a command's computation would start."""


def _stop_at(monkeypatch, module, name):
    """Replace ``module.name`` by a stand-in that records its keywords and stops the command."""
    seen = {}

    def fake(*args, **kwargs):
        seen.update(kwargs, args=args)
        raise _Stop

    monkeypatch.setattr(module, name, fake)
    return seen


# (extra arguments, alignment_scale applied, band applied, overridden)
RULES = [
    (["--preset", IDENTIFIED], SCALE, BAND, {}),
    (["--preset", IDENTIFIED, "--band-m", "2:60"], SCALE, [2.0, 60.0], {"band_m": "--band-m"}),
    (["--preset", IDENTIFIED, "--no-scenario"], 1.0, [1.0, 120.0], {}),
    (["--band-m", "2:60"], 1.0, [2.0, 60.0], {}),  # no scenario: nothing to replace
    ([], 1.0, [1.0, 120.0], {}),
]
RULE_IDS = ["scenario", "band-wins", "no-scenario", "band-alone", "no-preset"]


@pytest.mark.parametrize("extra, scale, band, overridden", RULES, ids=RULE_IDS)
def test_simulate_rule(capsys, monkeypatch, no_work, extra, scale, band, overridden):
    import railjax.solve.sweep

    seen = _stop_at(monkeypatch, railjax.solve.sweep, "sweep")
    with pytest.raises(_Stop):
        main([*TINY, *extra])
    assert seen["alignment_scale"] == scale and seen["sigmas_m"] is None
    assert [seen["track"].lambda_min_m, seen["track"].lambda_max_m] == band
    err = capsys.readouterr().err
    for key, option in overridden.items():
        assert f"{key} replaced by {option}" in err, err
    assert ("not applied (--no-scenario)" in err) is ("--no-scenario" in extra)


def test_simulate_sigma_rule(capsys, monkeypatch, no_work):
    import railjax.solve.sweep

    seen = _stop_at(monkeypatch, railjax.solve.sweep, "sweep")
    with pytest.raises(_Stop):
        main([*TINY, "--preset", IDENTIFIED, "--sigma-mm", "1", "2"])
    assert seen["alignment_scale"] == 1.0 and seen["sigmas_m"] == [1e-3, 2e-3]
    assert [seen["track"].lambda_min_m, seen["track"].lambda_max_m] == BAND


@pytest.mark.parametrize("extra, scale, band, overridden", RULES, ids=RULE_IDS)
def test_tune_rule(capsys, monkeypatch, no_work, extra, scale, band, overridden):
    import railjax.studies.tuning_problem

    seen = _stop_at(monkeypatch, railjax.studies.tuning_problem, "tuning_problem")
    with pytest.raises(_Stop):
        main(["tune", "--seeds", "2", "--validation-seeds", "2", "--length-m", "20", *extra])
    assert seen["alignment_scale"] == scale and seen["quality"] == "QN2"
    assert [seen["track"].lambda_min_m, seen["track"].lambda_max_m] == band


@pytest.mark.parametrize("extra, scale, band, overridden", RULES, ids=RULE_IDS)
def test_identify_rule(capsys, monkeypatch, no_work, extra, scale, band, overridden):
    import railjax.studies.identify

    seen = _stop_at(monkeypatch, railjax.studies.identify, "identify")
    with pytest.raises(_Stop):
        main(["identify", "--seeds", "3", "--length-m", "60", "--lead-in-m", "40", *extra])
    assert seen["alignment_scale"] == scale
    assert [seen["track"].lambda_min_m, seen["track"].lambda_max_m] == band


@pytest.mark.parametrize(
    "extra, car, validation",
    [
        (["--preset", IDENTIFIED], True, None),
        (["--preset", IDENTIFIED, "--no-scenario"], False, None),
        ([], False, True),  # dumitriu2016 has no scenario; the validation run applies its own
        (["--no-scenario"], False, False),
    ],
    ids=["preset", "preset-no-scenario", "default", "default-no-scenario"],
)
def test_paper_rule(tmp_path, capsys, monkeypatch, no_work, extra, car, validation):
    import railjax.studies.paper.study

    seen = _stop_at(monkeypatch, railjax.studies.paper.study, "run_study")
    with pytest.raises(_Stop):
        main(["paper", "--out", str(tmp_path / "rep"), "--no-sensitivity", *extra])
    cfg = seen["args"][0]
    assert cfg.scenario.to_dict()["applied"] is car
    if car:
        assert cfg.sigmas_m == tuple(quality_sigma(q, 200.0) * SCALE for q in ("QN1", "QN2"))
        assert [cfg.track.lambda_min_m, cfg.track.lambda_max_m] == BAND
    else:
        assert (cfg.track.lambda_min_m, cfg.track.lambda_max_m) == (1.0, 120.0)
    if validation is None:
        assert cfg.identified is None
    else:
        assert cfg.identified == IDENTIFIED
        assert bool(cfg.identified_track_scenario.applied) is validation
        assert cfg.identified_sigmas_m[1] == quality_sigma("QN2", 200.0) * (
            SCALE if validation else 1.0)  # fmt: skip
    err = capsys.readouterr().err
    if IDENTIFIED in extra:
        assert f"track scenario of preset {IDENTIFIED}" in err
        assert ("not applied (--no-scenario)" in err) is ("--no-scenario" in extra)


@pytest.mark.parametrize(
    "argv, reason",
    [
        ([*TINY, "--band-m", "30:100"], "--band-m 30:100: wavelength band 30-100 m does not"),
        ([*TINY, "--band-m", "0.5:120"], "--band-m 0.5:120: grid step 0.25 m is too coarse"),
        ([*TINY, "--band-m", "60"], "argument --band-m: expected LMIN:LMAX in m, got '60'"),
        (["tune", "--band-m", "60:3"], "argument --band-m: needs 0 < LMIN < LMAX [m]"),
        (["paper", "--band-m", "3:60"], "unrecognized arguments: --band-m"),
    ],
    ids=["no-d1-overlap", "too-short", "one-number", "reversed", "paper-has-none"],
)  # fmt: skip
def test_a_bad_band_is_one_line(tmp_path, capsys, no_work, argv, reason):
    rc, out, err = run_cli(capsys, argv)
    assert rc == 2 and out == "" and len(err.splitlines()) == 1, err
    assert reason in err, err


@pytest.mark.parametrize("command", [TINY, ["tune"], ["identify"]], ids=lambda c: c[0])
def test_a_preset_band_that_cannot_be_synthesised_blames_the_preset(tmp_path, capsys, no_work,
                                                                     command):  # fmt: skip
    doc = json.loads((Path(railjax.__file__).parent / "presets" / "dumitriu2016.json").read_text())
    doc["scenario"] = {"lambda_min_m": {"value": 30.0, "unit": "m"},
                       "lambda_max_m": {"value": 100.0, "unit": "m"}}  # fmt: skip
    path = tmp_path / "car.json"
    path.write_text(json.dumps(doc))
    rc, out, err = run_cli(capsys, [*command, "--preset", path])
    assert rc == 2 and out == "" and len(err.splitlines()) == 1, err
    assert err.startswith(f"railjax: error: preset {path}: scenario: wavelength band 30-100 m")
    # Without the scenario the same car runs on the standard track (stopped here by no_work).
    assert track_scenario(path, apply=False).track() == TrackSpec()


def test_scenario_block_round_trips_through_a_saved_preset(tmp_path):
    from railjax.model.presets import load_preset, save_preset

    sc = track_scenario(IDENTIFIED, overridden={"band_m": "--band-m"})
    assert sc.applied == ("alignment_scale",) and sc.applied_values() == {"alignment_scale": SCALE}
    path = save_preset(load_preset(IDENTIFIED), tmp_path / "tuned.json",
                       scenario=sc.preset_block("tuned on it"))  # fmt: skip
    assert preset_scenario(path) == {"alignment_scale": SCALE}
    assert json.loads(path.read_text())["scenario"]["alignment_scale"]["source"] == "tuned on it"
    assert track_scenario(IDENTIFIED, apply=False).preset_block("x") == {}
    assert TrackScenario().to_dict() == {
        "preset": None, "alignment_scale": None, "band_m": None, "applied": False,
        "overridden": {}, "disabled": False,
    }  # fmt: skip
