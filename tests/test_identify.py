"""Identification of unstated parameters (railjax.identify): gradients, recovery, information, CLI.

Tiny runs (3 seeds x 60 m at 100 and 200 km/h): every test shares the module's compiled programs
(one static key), so the module compiles one forward and one Jacobian program.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from json_units import missing_units

import railjax
from railjax.cli import main
from railjax.common.errors import ConfigError
from railjax.studies import identification as identification_mod
from railjax.studies import identify as identify_mod

TINY = dict(n_seeds=3, length_m=60.0, lead_in_m=40.0)
UNKNOWNS = ("conicity", "h_floor", "alignment_scale")


@pytest.fixture(scope="module")
def problem(params):
    return identification_mod.identification_problem(params, UNKNOWNS, **TINY)


@pytest.fixture(scope="module")
def at_start(problem):
    return problem.evaluate(problem.tunable.z0(), jacobian=True)


# The paper's Table 2 as docs/validation.md §2 prints it: {(speed, stat): (centre, front, rear)}
# [m/s^2], typed from that page, not from railjax.studies.identify.
SPEC_TABLE2 = {
    (100, "max"): (0.29, 0.28, 0.38),
    (100, "rms"): (0.08, 0.10, 0.12),
    (200, "max"): (0.32, 0.40, 0.44),
    (200, "rms"): (0.09, 0.14, 0.12),
}
POINTS = ("centre", "front", "rear")


def _spec_cells():
    """(12,) the paper's Table 2 in OBSERVABLES order (looked up by name)."""
    out = np.full(identification_mod.N_TABLE, np.nan)
    for (v, q), row in SPEC_TABLE2.items():
        for p, value in zip(POINTS, row, strict=True):
            out[identification_mod.OBSERVABLES.index(f"table2/{v}/{p}/{q}")] = value
    return out


def _softplus_bounds(r, x):
    """``r`` is ``softplus(x)``: in ``(max(x, 0), max(x, 0) + log 2]`` and at most ``e^x``."""
    assert max(x, 0.0) < r <= max(x, 0.0) + math.log(2.0) * (1 + 1e-12), (r, x)
    assert r <= math.exp(x) * (1 + 1e-9), (r, x)


def test_residual_vector_and_weights(problem, at_start):
    r, aux, jac = at_start
    j = identification_mod.OBSERVABLES.index
    assert r.shape == (len(identification_mod.OBSERVABLES),) and jac.shape == (
        len(identification_mod.OBSERVABLES),
        3,
    )
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(jac))
    # The median over seeds is Harrell-Davis: for 3 values the Beta(2, 2) weights are
    # I_{1/3} = 7/27, I_{2/3} - I_{1/3} = 13/27, 7/27 (I_x(2, 2) = 3x^2 - 2x^3), after sorting.
    assert float(identification_mod._median(jnp.array([10.0, 1.0, 2.0]))) == pytest.approx(
        103 / 27, rel=1e-12
    )
    # The weights are the seeds' spread of log(cell) at the start.
    np.testing.assert_allclose(problem.log_sd, aux["log_spread"], rtol=1e-12)
    assert np.all(np.asarray(problem.log_sd) > 0)
    # Default targets: the paper's Table 2 cell by cell and its 3.6 Hz line.
    np.testing.assert_array_equal(identification_mod.paper_cells(), _spec_cells())
    expect = np.log(aux["median"] / _spec_cells()) / np.asarray(problem.log_sd)
    np.testing.assert_allclose(r[: identification_mod.N_TABLE], expect, rtol=1e-12)
    # Targets at a known ratio to the model's own medians and weights of our choosing: each cell's
    # residual is log(e^d) / s = d / s (0 where the target is the median), the hunting line's
    # log(e^0.06) / 0.03 = 2; the other residuals do not depend on the targets or weights.
    d = np.array([0.0, 0.3, -0.3, 1.0, -1.0, 0.0, 0.05, -2.0, 2.0, 0.7, -0.1, 0.0])
    s = np.linspace(0.1, 1.2, identification_mod.N_TABLE)
    known = dataclasses.replace(
        problem,
        table2_target=tuple(aux["median"] * np.exp(-d)),
        log_sd=tuple(s),
        hunting_target_hz=float(aux["hunting_hz"]) * math.exp(-0.06),
    )
    rk, aux_k = known.evaluate(problem.tunable.z0())
    np.testing.assert_allclose(rk[: identification_mod.N_TABLE], d / s, rtol=1e-9, atol=1e-12)
    assert rk[j("hunting_hz")] == pytest.approx(2.0, rel=1e-9)
    np.testing.assert_allclose(
        rk[identification_mod.N_TABLE + 1 :],
        r[identification_mod.N_TABLE + 1 :],
        rtol=1e-9,
        atol=1e-15,
    )
    np.testing.assert_allclose(aux_k["median"], aux["median"], rtol=1e-12)
    # The hunting residual is the frequency of the least-damped bogie/wheelset mode (modes).
    ms = railjax.analysis.modes.modes(
        problem.car(problem.tunable.z0()), 200.0, problem.modes_options
    )
    f = railjax.analysis.modes.hunting_mode_frequency(ms)
    assert aux["hunting_hz"] == pytest.approx(f, rel=1e-9)
    assert problem.hunting_target_hz == 3.6
    assert r[j("hunting_hz")] == pytest.approx(math.log(f / 3.6) / 0.03, rel=1e-9)
    # One-sided penalties, softplus of the violation in units of its scale (module docstring):
    # |u| < 6 mm, soft from 5.75 mm by 0.1 mm. At the start the largest seed median of |u| at
    # 200 km/h sits in that margin (violated: above max(x, 0)); with the track at half its
    # amplitude it is below 5.5 mm and the penalty about 0 (< softplus(-2.5) = 0.08).
    u = aux["u_median_200_m"]
    x_u = (u.max() - 5.75e-3) / 1e-4
    assert 5.75e-3 < u.max() < 6.5e-3
    _softplus_bounds(r[j("u_below_6mm")], x_u)
    # Leading wheelsets (1 and 3, of the front and rear bogie) above the trailing ones by more
    # than 10 scales of 0.1 mm: satisfied, so about 0 (a swap of leading and trailing gives ~20).
    for k, (lead, trail) in enumerate(((0, 1), (2, 3)), start=1):
        x = (u[trail] - u[lead]) / 1e-4
        assert x < -10
        _softplus_bounds(r[j(f"leading_above_trailing/bogie{k}")], x)
    # The carbody centre below both bogie points (scale 5e-3 m/s^2) on the medians: satisfied at
    # the start by more than 3 scales in every cell, so each penalty is below e^-3.
    med = aux["median"]
    for v in (100, 200):
        for q in ("max", "rms"):
            a = {p: med[j(f"table2/{v}/{p}/{q}")] for p in POINTS}
            x = (a["centre"] - min(a["front"], a["rear"])) / 5e-3
            assert x < -3
            _softplus_bounds(r[j(f"centre_below_bogies/{v}/{q}")], x)
    # The |u| penalty falls with |u|: half the track amplitude.
    start = problem.values(problem.tunable.z0())
    half = problem.tunable.coordinates(
        [0.5 if n == "alignment_scale" else start[n] for n in problem.names]
    )
    r_half, aux_half = problem.evaluate(half)
    assert aux_half["u_median_200_m"].max() < 5.5e-3
    assert r_half[j("u_below_6mm")] < 0.08 < r[j("u_below_6mm")]
    # The floor depth enters the accelerations only; it cannot move the eigenvalues or |u|.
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
    assert np.max(np.abs(r[: identification_mod.N_TABLE + 1])) < 1e-9  # zero residual at the truth
    z, r, _, jac, history = identify_mod._lm(
        synthetic, problem.tunable.z0(), iterations=12, progress=False
    )
    found = synthetic.values(z)
    for n, v in truth.items():
        assert found[n] == pytest.approx(v, rel=2e-3), (n, found, history[-1])
    r_truth, _ = synthetic.evaluate(zt)  # the one-sided penalties keep their own values there
    assert float(r @ r) <= float(r_truth @ r_truth) + 1e-6 * history[0]["loss"]


def test_identifiability_names_what_the_data_cannot_separate():
    rng = np.random.default_rng(0)
    a = rng.normal(size=20)
    jac = np.stack([a, 2.0 * a, rng.normal(size=20)], axis=1)  # p1, p2 act only as p1 + 2 p2
    info = identify_mod.identifiability(jac, ("p1", "p2", "p3"))
    corr = np.asarray(info["correlation"])
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    assert info["eigenvalues"][0] < 1e-10 * info["eigenvalues"][-1]
    v = np.asarray(info["eigenvectors"][0])  # the flat direction: p1 - p2 / 2 (normalised)
    assert abs(abs(v @ np.array([2.0, -1.0, 0.0]) / math.sqrt(5))) == pytest.approx(1.0)
    info = identify_mod.identifiability(np.eye(3) * np.array([1.0, 10.0, 100.0]), ("a", "b", "c"))
    np.testing.assert_allclose(info["log_sd"], [1.0, 0.1, 0.01])
    np.testing.assert_allclose(info["correlation"], np.eye(3), atol=1e-12)


def test_cli_identifies_writes_a_loadable_preset_and_reports_bounds(
    tmp_path, capsys, params, at_start
):
    out, plot = tmp_path / "identified.json", tmp_path / "residuals.png"
    rc = main(["identify", "--params", *UNKNOWNS, "--seeds", "3", "--length-m", "60",
               "--lead-in-m", "40", "--iterations", "2", "--band-grid", "none", "--json",
               "--out", str(out), "--plot", str(plot), "--no-progress"])  # fmt: skip
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["unknowns"] == list(UNKNOWNS)
    assert missing_units(report) == [] and report["units"]["table2"] == "m/s^2"
    assert report["scenario"]["preset"] == "dumitriu2016" and not report["scenario"]["applied"]
    assert report["alignment_scale_fixed"] == 1.0
    # The command fits the problem the API builds from the same settings: its start is ours.
    r0 = at_start[0]
    np.testing.assert_allclose(report["residuals_start"], r0, rtol=1e-9, atol=1e-15)
    assert report["loss_start"] == pytest.approx(float(r0 @ r0), rel=1e-12)
    assert report["loss"] == pytest.approx(float(np.sum(np.square(report["residuals"]))))
    # Both Levenberg-Marquardt iterations took a step, each lowering the loss (measured 200.5 ->
    # 99.4 -> 59.6): a fit that rejects every step, or accepts one that raises the loss, fails.
    steps, last = report["history"][:-1], report["history"][-1]
    assert len(steps) == 2 and all(h["accepted"] for h in steps), steps
    losses = np.array([h["loss"] for h in report["history"]])
    assert np.all(np.diff(losses) < 0), losses
    for h, after in zip(steps, losses[1:], strict=True):  # the accepted trial is the next point
        assert h["loss_trial"] == pytest.approx(after, rel=1e-12)
    assert last["loss"] == pytest.approx(report["loss"]) and last["values"] == report["values"]
    # Measured: 0.30 of the start loss; half leaves room for another machine's rounding.
    assert report["loss"] < 0.5 * report["loss_start"]
    # The hunting line (4.36 Hz at the start, residual 6.4) moves most of the way to 3.6 Hz.
    hz = report["hunting_hz"]
    assert abs(hz["fit"] - 3.6) < 0.5 * abs(hz["start"] - 3.6)
    assert report["values"] != report["start"]
    for n, (lo, hi) in report["bounds"].items():
        assert lo < report["values"][n] < hi, n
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
    res = identify_mod.IdentifyResult(
        problem=problem, z=z, values=problem.values(z), start=problem.values(z), band=(1.0, 120.0),
        band_scores=[], residuals_start=np.zeros(3), residuals=np.zeros(3),
        median_start=np.zeros(12), median=np.zeros(12), hunting_hz_start=0.0, hunting_hz=0.0,
        u_start_m=np.zeros(4), u_m=np.zeros(4), jacobian=np.eye(3), history=[],
    )  # fmt: skip
    assert res.at_bound() == {"conicity": "lower"}
    info = res.information()  # the Fisher information over the two free unknowns only
    assert info["names"] == ["h_floor", "alignment_scale"]
    assert info["at_bound"]["conicity"]["bound"] == "lower"
    assert "AT THE LOWER BOUND" in identify_mod.identified_source(res, "conicity")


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
        identification_mod.identification_problem(params, **{"unknowns": None, **TINY, **kwargs})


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


def test_settings_object_and_keywords_are_one_definition(params):
    """identify and identification_problem share IdentifySettings: keywords are its fields."""
    S = railjax.IdentifySettings
    s = S.of(n_seeds=5, length_m=300.0)
    assert (s.n_seeds, s.length_m, s.lead_in_m) == (5, 300.0, S().lead_in_m)
    assert S.of(s, seed0=3) == dataclasses.replace(s, seed0=3)
    with pytest.raises(TypeError, match="unknown identification setting.*n_seed;"):
        railjax.identification_problem(params, n_seed=4)
    with pytest.raises(TypeError, match="unknown identification setting"):
        railjax.identify(params, iteration=3)
    with pytest.raises(railjax.ConfigError, match="settings must be an IdentifySettings"):
        railjax.identify(params, settings={"n_seeds": 4})
    with pytest.raises(railjax.ConfigError, match="n_seeds must be at least 3"):
        railjax.identify(params, settings=s, n_seeds=2)
    # The runner's own keywords are not settings, and no setting is spelt twice.
    runner = set(inspect.signature(railjax.identify).parameters) - {"settings", "changes"}
    assert runner.isdisjoint({f.name for f in dataclasses.fields(S)} - {"unknowns"})


def test_api_guide_identification_example_runs_at_reduced_size(params, tmp_path, monkeypatch):
    # docs/api.md's identification example as printed, at this module's sizes (its programs are
    # compiled already) and without the band search: fits, reports and writes its preset.
    import re
    from pathlib import Path

    api = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    (code,) = [b for b in re.findall(r"```python\n(.*?)```", api, re.S) if "railjax.identify(" in b]
    small = "length_m=60.0, lead_in_m=40.0, band_grid=None, iterations=2,"
    sizes = {"n_seeds=8,": "n_seeds=3,", "length_m=1000.0,": small}
    for printed, reduced in sizes.items():
        assert code.count(printed) == 1, printed
        code = code.replace(printed, reduced)
    monkeypatch.chdir(tmp_path)
    namespace = {"railjax": railjax, "params": params}  # as the guide's first example leaves them
    exec(compile(code, "docs/api.md", "exec"), namespace)  # noqa: S102
    result = namespace["result"]
    assert tuple(result.problem.names) == UNKNOWNS and result.loss < result.loss_start
    assert all(np.isfinite(list(result.values.values())))
    saved = railjax.load_preset(tmp_path / "identified.json")
    assert float(saved.contact.conicity) == pytest.approx(result.values["conicity"], rel=1e-12)
