"""Identification of unstated parameters (railjax.studies.identify): gradients, recovery,
information, CLI.

Tiny runs (3 seeds x 60 m at 100 and 200 km/h): every test shares the module's compiled programs
(one static key), so the module compiles one forward and one Jacobian program.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import railjax
from railjax.cli import main
from railjax.common.errors import ConfigError
from railjax.studies.identification import (
    HUNTING_LOG_SD,
    N_TABLE,
    OBSERVABLES,
    identification_problem,
    paper_cells,
)
from railjax.studies.identify import IdentifyResult, _lm, identifiability, identified_source

TINY = dict(n_seeds=3, length_m=60.0, lead_in_m=40.0)
UNKNOWNS = ("conicity", "h_floor", "alignment_scale")


@pytest.fixture(scope="module")
def problem(params):
    return identification_problem(params, UNKNOWNS, **TINY)


@pytest.fixture(scope="module")
def at_start(problem):
    return problem.evaluate(problem.tunable.z0(), jacobian=True)


def test_residual_vector_and_weights(problem, at_start):
    r, aux, jac = at_start
    assert r.shape == (len(OBSERVABLES),) and jac.shape == (
        len(OBSERVABLES),
        3,
    )
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(jac))
    # The Table 2 residuals are log(median / paper) in units of the seeds' log spread.
    expect = np.log(aux["median"] / paper_cells()) / np.asarray(problem.log_sd)
    np.testing.assert_allclose(r[:N_TABLE], expect, rtol=1e-12)
    np.testing.assert_allclose(problem.log_sd, aux["log_spread"], rtol=1e-12)
    # The hunting residual is the frequency of railjax.analysis.modes' least-damped bogie/wheelset
    # mode.
    ms = railjax.analysis.modes.modes(
        problem.car(problem.tunable.z0()), 200.0, problem.modes_options
    )
    f = railjax.analysis.modes.hunting_mode_frequency(ms)
    assert aux["hunting_hz"] == pytest.approx(f, rel=1e-9)
    assert r[OBSERVABLES.index("hunting_hz")] == pytest.approx(
        math.log(f / 3.6) / HUNTING_LOG_SD, rel=1e-9
    )
    # The floor depth enters the accelerations only; it cannot move the eigenvalues or |u|.
    j = OBSERVABLES.index
    col = list(problem.names).index("h_floor")
    assert jac[j("hunting_hz"), col] == 0.0 and jac[j("u_below_6mm"), col] == pytest.approx(0.0)


def test_jacobian_matches_central_differences(problem, at_start):
    _, _, jac = at_start
    z0 = problem.tunable.z0()
    h = 1e-4  # sigmoid coordinates: 1e-4 moves a value by ~1e-5 relative
    for i in range(len(z0)):
        e = np.zeros_like(z0)
        e[i] = h
        fd = (problem.evaluate(z0 + e)[0] - problem.evaluate(z0 - e)[0]) / (2 * h)
        scale = max(np.max(np.abs(jac[:, i])), 1e-9)
        assert np.max(np.abs(fd - jac[:, i])) / scale < 1e-4, problem.names[i]


def test_recovers_known_parameters_from_its_own_observables(problem):
    """Targets made by the model at a known car: the fit returns to it from a moved start."""
    truth = {"conicity": 0.12, "h_floor": 1.10, "alignment_scale": 0.8}
    zt = problem.tunable.coordinates([truth[n] for n in problem.names])
    _, aux = problem.evaluate(zt)
    synthetic = dataclasses.replace(problem, table2_target=tuple(aux["median"].tolist()),
                                    hunting_target_hz=float(aux["hunting_hz"]))  # fmt: skip
    r, _ = synthetic.evaluate(zt)
    assert np.max(np.abs(r[: N_TABLE + 1])) < 1e-9  # zero residual at the truth
    z, r, _, jac, history = _lm(synthetic, problem.tunable.z0(), iterations=12, progress=False)
    found = synthetic.values(z)
    for n, v in truth.items():
        assert found[n] == pytest.approx(v, rel=2e-3), (n, found, history[-1])
    r_truth, _ = synthetic.evaluate(zt)  # the one-sided penalties keep their own values there
    assert float(r @ r) <= float(r_truth @ r_truth) + 1e-6 * history[0]["loss"]


def test_identifiability_names_what_the_data_cannot_separate():
    rng = np.random.default_rng(0)
    a = rng.normal(size=20)
    jac = np.stack([a, 2.0 * a, rng.normal(size=20)], axis=1)  # p1, p2 act only as p1 + 2 p2
    info = identifiability(jac, ("p1", "p2", "p3"))
    corr = np.asarray(info["correlation"])
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    assert info["eigenvalues"][0] < 1e-10 * info["eigenvalues"][-1]
    v = np.asarray(info["eigenvectors"][0])  # the flat direction: p1 - p2 / 2 (normalised)
    assert abs(abs(v @ np.array([2.0, -1.0, 0.0]) / math.sqrt(5))) == pytest.approx(1.0)
    info = identifiability(np.eye(3) * np.array([1.0, 10.0, 100.0]), ("a", "b", "c"))
    np.testing.assert_allclose(info["log_sd"], [1.0, 0.1, 0.01])
    np.testing.assert_allclose(info["correlation"], np.eye(3), atol=1e-12)


def test_cli_identifies_writes_a_loadable_preset_and_reports_bounds(tmp_path, capsys, params):
    out, plot = tmp_path / "identified.json", tmp_path / "residuals.png"
    rc = main(["identify", "--params", *UNKNOWNS, "--seeds", "3", "--length-m", "60",
               "--lead-in-m", "40", "--iterations", "2", "--band-grid", "none", "--json",
               "--out", str(out), "--plot", str(plot), "--no-progress"])  # fmt: skip
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["unknowns"] == list(UNKNOWNS) and report["loss"] <= report["loss_start"]
    assert report["scenario"]["preset"] == "dumitriu2016" and not report["scenario"]["applied"]
    assert report["alignment_scale_fixed"] == 1.0
    assert set(report["information"]) >= {"correlation", "log_sd", "eigenvalues", "fisher"}
    assert plot.stat().st_size > 0
    car = railjax.load_preset(out)
    assert car.contact.conicity == pytest.approx(report["values"]["conicity"])
    doc = json.loads(out.read_text())
    src = doc["parameters"]["contact"]["conicity"]["source"]
    assert src.startswith("identified from the paper's Table 2") and "range 0.05-0.4" in src
    assert doc["parameters"]["contact"]["mu"]["source"].startswith("Not in the paper")  # kept
    scenario = doc["scenario"]
    assert scenario["alignment_scale"]["value"] == pytest.approx(
        report["values"]["alignment_scale"]
    )
    assert (scenario["lambda_min_m"]["value"], scenario["lambda_max_m"]["value"]) == (1.0, 120.0)


def test_at_bound_is_reported(problem):
    z = problem.tunable.coordinates([0.0505, 1.0, 1.0])  # conicity 1 % above its lower bound
    res = IdentifyResult(
        problem=problem, z=z, values=problem.values(z), start=problem.values(z), band=(1.0, 120.0),
        band_scores=[], residuals_start=np.zeros(3), residuals=np.zeros(3),
        median_start=np.zeros(12), median=np.zeros(12), hunting_hz_start=0.0, hunting_hz=0.0,
        u_start_m=np.zeros(4), u_m=np.zeros(4), jacobian=np.eye(3), history=[],
    )  # fmt: skip
    assert res.at_bound() == {"conicity": "lower"}
    info = res.information()  # the Fisher information over the two free unknowns only
    assert info["names"] == ["h_floor", "alignment_scale"]
    assert info["at_bound"]["conicity"]["bound"] == "lower"
    assert "AT THE LOWER BOUND" in identified_source(res, "conicity")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(unknowns=["nope"]), "unknown parameter 'nope'"),
        (dict(unknowns=["conicity", "conicity"]), "named twice"),
        (dict(unknowns=["c_yc"]), "has no default range"),
        (dict(unknowns=["conicity"], bounds={"mu": (0.2, 0.4)}), "not identified: mu"),
        (dict(unknowns=["conicity"], bounds={"conicity": (0.3, 0.1)}), "0 < lo < hi"),
        (dict(n_seeds=2), "at least 3"),
    ],
)
def test_bad_problems_are_refused(params, kwargs, message):
    with pytest.raises(ConfigError, match=message):
        identification_problem(params, **{"unknowns": None, **TINY, **kwargs})


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--band-grid", "1:x"], "--band-grid expects"),
        (["--band-grid", "1,2"], "--band-grid expects"),
        (["--params", "foo"], "unknown parameter 'foo'"),
        (["--bounds", "mu=0.2:0.4"], "not identified: mu"),
        (["--out", "x.txt"], "--out must end in .json"),
        (["--iterations", "0"], "--iterations must be at least 1"),
        (["--seed0", "-1"], "--seed0"),
        (["--seeds", "100000", "--length-m", "1e7"], "identification needs about"),  # no alloc
    ],
)
def test_cli_bad_arguments(capsys, argv, message):
    assert main(["identify", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("railjax: error:") and message in err[0], err
