"""Gradient tuning: the parametrisation, the gradient, failures, the loop, the CLI.

The model runs are small (2 + 2 seeds, 30 m, linear Kalker creep):
the tuning machinery is the subject, and it is the same for any creep law.
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from json_units import missing_units
from tracing import traces

import railjax
from railjax.cli import main
from railjax.common.errors import ConfigError
from railjax.studies import tune as tune_mod
from railjax.studies.objective import DIVERGED_PENALTY, Objective, soft_growth_rate
from railjax.studies.optimize import make_optimizer, minimise
from railjax.studies.tuning_problem import check_gradient, tuning_problem

LIGHT = railjax.ModelOptions(creep_law="kalker")  # what `railjax tune --creep-law kalker` runs
SMALL_RUN = dict(length_m=30.0, lead_in_m=45.0, options=LIGHT)


@pytest.fixture(scope="module")
def problem(params):
    # 232 km/h lies just below the car's linear critical speed (233 km/h): the stability
    # penalty is active and its eigenvalue gradient enters the checked gradient; so does the
    # flange penalty.
    return tuning_problem(
        params,
        ["c_yc", "c_xc"],
        bounds={"c_xc": (5e3, 2e5)},
        n_seeds=2,
        n_validation_seeds=2,
        min_critical_kmh=232.0,
        flange_weight=0.1,
        **SMALL_RUN,
    )


def test_log_coordinates_round_trip_and_stay_inside_the_bounds(params):
    t = tuning_problem(params, ["c_yc", "k_yc"], bounds={"k_yc": (1e4, 1e6)}).tunable
    np.testing.assert_allclose(t.z0()[0], 0.0)  # unbounded: z = log(p / p0)
    values = np.array([2.0 * t.initial[0], 3.0e5])
    np.testing.assert_allclose(np.asarray(t.values(t.coordinates(values))), values, rtol=1e-12)
    far = np.asarray(t.values(jnp.array([0.0, 40.0]))), np.asarray(t.values(jnp.array([0, -40.0])))
    assert 1e4 <= far[1][1] < far[0][1] <= 1e6
    np.testing.assert_allclose(np.asarray(t.values(jnp.array([math.log(2.0), 0.0])))[0],
                               2.0 * t.initial[0])  # fmt: skip


def test_the_plan_is_stable_for_every_car_of_the_box(params):
    # A lighter wheelset stiffens the creep modes: m_w = 1000 kg needs 0.125 m at 200 km/h, the
    # preset's 1650 kg takes 0.25 m. The step follows the box, not the starting car.
    free = tuning_problem(params, ["m_w"], n_seeds=1, n_validation_seeds=1)
    boxed = tuning_problem(params, ["m_w"], bounds={"m_w": (1000.0, 2000.0)}, n_seeds=1,
                           n_validation_seeds=1)  # fmt: skip
    assert free.plan.step_m == 0.25 and boxed.plan.step_m == 0.125


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"names": ["c_yq"]}, "unknown parameter"),
        ({"names": []}, "at least one"),
        ({"names": ["c_yc", "c_yc"]}, "twice"),
        ({"bounds": {"c_yc": (3e4, 1e4)}}, "0 < lo < hi"),
        ({"bounds": {"c_yc": (0.0, 1e5)}}, "0 < lo < hi"),
        ({"bounds": {"c_yc": (3e4, 1e5)}}, "outside its bounds"),
        ({"bounds": {"k_yc": (1.0, 2.0)}}, "not tuned"),
        ({"n_seeds": 0}, "n_seeds"),
        ({"n_validation_seeds": 1.5}, "n_validation_seeds"),
        ({"objective": "nmv_best"}, "unknown objective"),
        ({"objective": {"rms_worst": -1.0}}, ">= 0"),
        ({"min_critical_kmh": 0.0}, "min_critical_kmh"),
        ({"flange_weight": -1.0}, "flange_weight"),
        ({"quality": "QN9"}, "QN9"),
        ({"n_seeds": 10**9}, "GB of memory"),  # refused before any seed or array is made
    ],
)
def test_bad_problems_are_refused_with_the_reason(params, kwargs, match):
    kwargs = {"names": ["c_yc", "c_xc"], **kwargs}
    with pytest.raises((ConfigError, ValueError), match=match):
        tuning_problem(params, kwargs.pop("names"), **kwargs)


@pytest.mark.parametrize("name, lr", [("adamm", 0.1), ("adam", 0.0), ("adam", float("nan"))])
def test_bad_optimizers_are_refused(name, lr):
    with pytest.raises(ConfigError):
        make_optimizer(name, lr)


def test_gradient_of_the_monte_carlo_objective_matches_central_differences(problem):
    check = check_gradient(problem, mode="forward")
    assert check["rel_err"] < 1e-5, check
    loss, aux = problem.compiled("loss")(jnp.zeros(2), problem.members(problem.seeds))
    # Every part carries gradient: the ride term and the active penalties.
    assert aux["critical_penalty"] > 1e-3 and aux["rms_worst"] > 0.05
    assert aux["flange_penalty"] > 1e-4
    total = aux["rms_worst"] + aux["critical_penalty"] + aux["flange_penalty"]
    assert float(loss) == pytest.approx(float(total))


def test_soft_growth_rate_bounds_the_least_damped_eigenvalue(params):
    from railjax.analysis.modes import modes
    from railjax.model.dynamics import prepare

    model = prepare(params)
    hard = float(np.max(modes(params, 232.0).eigenvalues.real))
    soft = float(jax.jit(soft_growth_rate, static_argnums=2)(model, 232.0, 0.02))
    assert hard <= soft <= hard + 0.02 * math.log(38.0)


def test_reverse_mode_equals_forward_mode_and_a_diverged_member_costs_a_finite_penalty(problem):
    z = jnp.array([0.1, -0.2])
    seeds, sigmas, speeds = problem.members(problem.seeds)
    ok = (seeds, sigmas, speeds)
    # The second member on track 40 times rougher than QN2: it derails in the lead-in.
    mixed = (seeds, sigmas.at[1].multiply(40.0), speeds)
    fwd = problem.compiled("value_and_grad", "forward")
    rev = problem.compiled("value_and_grad", "reverse")
    (l_f, _), g_f = fwd(z, ok)
    (l_r, _), g_r = rev(z, ok)
    np.testing.assert_allclose(float(l_r), float(l_f), rtol=1e-13)
    np.testing.assert_allclose(np.asarray(g_r), np.asarray(g_f), rtol=1e-8)

    for vg in (fwd, rev):
        (loss, aux), g = vg(z, mixed)
        assert int(aux["n_diverged"]) == 1
        assert float(aux["rms_worst"]) > 0.05  # the mean over the member that ran
        assert np.all(np.isfinite(np.asarray(g)))
        # The survivor's ride term, halved, plus the penalty: the diverged member adds only
        # its constant.
        (_, aux_ok), _ = vg(z, ok)
        first_twice = (seeds[jnp.array([0, 0])], sigmas[jnp.array([0, 0])], speeds[:2])
        survivor = problem.compiled("loss")(z, first_twice)[1]
        expected = (
            0.5 * (survivor["rms_worst"] + survivor["flange_penalty"] + DIVERGED_PENALTY)
            + aux["critical_penalty"]
        )
        assert float(loss) == pytest.approx(float(expected), rel=1e-12)
        assert aux_ok["n_diverged"] == 0


def test_tuning_descends_records_both_objectives_and_never_retraces(problem, tmp_path):
    with traces() as first:
        r1 = tune_mod.tune(problem, steps=2, learning_rate=0.05)
    with traces() as later:
        r2 = tune_mod.tune(problem, steps=4, learning_rate=0.05)
    assert "update" in first  # the probe sees the first run's compilations
    assert later == []
    # A new starting car, new bounds and new seeds of the same counts reuse every program.
    other = tuning_problem(problem.params, ["c_yc", "c_xc"], bounds={"c_xc": (6e3, 1e5)},
                             n_seeds=2, n_validation_seeds=2, seed0=7, min_critical_kmh=232.0,
                             flange_weight=0.1, **SMALL_RUN)  # fmt: skip
    with traces() as again:
        tune_mod.tune(other, steps=1, learning_rate=0.05)
    assert again == []
    h = r2.history
    assert [e["step"] for e in h] == list(range(5))
    assert all(np.isfinite([e["objective"], e["validation_objective"]]).all() for e in h)
    assert h[1]["objective"] < h[0]["objective"]  # a step along -gradient descends

    def timeless(history):  # the clock is the one thing that differs between two runs
        return [{k: v for k, v in e.items() if k != "wall_s"} for e in history]

    assert timeless(r1.history) == timeless(h[:3])  # deterministic: same seeds, same steps
    best = min(range(5), key=lambda k: h[k]["validation_objective"])
    assert r2.best_step == best and r2.final["params"] == h[best]["params"]

    path = r2.save_preset(tmp_path / "tuned.json")
    tuned = railjax.load_preset(path)
    assert float(tuned.dampers.c_yc) == pytest.approx(r2.final["params"]["c_yc"], rel=1e-15)
    meta = railjax.model.presets.preset_metadata(path)
    assert meta["c_yc"]["source"].startswith("tuned by railjax tune from 15205 N s/m")
    assert "2 training seeds" in meta["c_xc"]["source"]
    assert meta["m_c"]["source"] == railjax.model.presets.preset_metadata()["m_c"]["source"]
    assert railjax.preset_scenario(path) == {}  # tuned on the standard track: no scenario
    # Tuned on a preset's track scenario: the preset carries what of it applied.
    from railjax.model.scenario import track_scenario

    sc = track_scenario("dumitriu2016-identified", overridden={"band_m": "--band-m"})
    path = r2.save_preset(tmp_path / "tuned-on-scenario.json", scenario=sc)
    assert (
        railjax.preset_scenario(path)
        == sc.applied_values()
        == {
            "alignment_scale": railjax.preset_scenario("dumitriu2016-identified")["alignment_scale"]
        }
    )


def test_minimise_lbfgs_and_early_stopping_on_a_quadratic():
    a = jnp.array([1.0, 10.0])

    def f(z):
        return jnp.sum(a * (z - 1.0) ** 2)

    calls = []

    def searched(z):  # f, counting the line search's evaluations as they run
        jax.debug.callback(lambda: calls.append(1))
        return f(z)

    vg = jax.jit(lambda z: ((f(z), {"n": jnp.zeros(())}), jax.grad(f)(z)))
    run = minimise(vg, np.zeros(2), loss_fn=searched, steps=8, optimizer="lbfgs", patience=None)
    assert run.history[-1]["objective"] < 1e-12
    np.testing.assert_allclose(run.best_z, [1.0, 1.0], atol=1e-6)
    # The history counts what the line search cost: one evaluation at least per update.
    counted = [e["linesearch_evaluations"] for e in run.history]
    assert counted[-1] == len(calls) >= len(run.history) - 1
    assert counted == sorted(counted) and counted[0] == 0
    walls = [e["wall_s"] for e in run.history]
    assert walls == sorted(walls) and walls[0] >= 0.0

    # The line search's arrays come in as loss_args, not as constants of the compiled update:
    # a new target (as tune's new seeds, bounds or car) reuses it and is found all the same.
    def shifted(z, target):
        return jnp.sum(a * (z - target) ** 2)

    vg_at = jax.jit(lambda z, t: ((shifted(z, t), {}), jax.grad(shifted)(z, t)))
    updates = []
    for target in (1.0, 2.0):
        t = jnp.asarray(target)
        with traces() as traced:
            run = minimise(lambda z, t=t: vg_at(z, t), np.zeros(2), loss_fn=shifted,
                           loss_args=(t,), steps=8, optimizer="lbfgs", patience=None)  # fmt: skip
        updates.append(traced.count("update"))
        np.testing.assert_allclose(run.best_z, [target, target], atol=1e-6)
    assert updates == [1, 0]
    # A held-out objective whose minimum lies half-way: adam passes it and stops early there.
    held = jax.jit(lambda z: jnp.sum((z - 0.5) ** 2))
    run = minimise(vg, np.zeros(2), held_out=held, steps=200, learning_rate=0.05, patience=5)
    assert run.stopped_early and len(run.history) < 200
    assert all(e["linesearch_evaluations"] == 0 for e in run.history)
    assert run.history[run.best_step]["validation_objective"] == min(
        e["validation_objective"] for e in run.history
    )
    with pytest.raises(FloatingPointError):
        minimise(jax.jit(lambda z: ((jnp.nan, {}), z)), np.zeros(1), steps=1)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--params", "c_yq"], "unknown parameter"),
        (["--bounds", "c_yc=4:3"], "0 < lo < hi"),
        (["--bounds", "c_yc=-1:3e4"], "0 < lo < hi"),
        (["--bounds", "c_yc"], "NAME=LO:HI"),
        (["--seeds", "0"], "n_seeds"),
        (["--validation-seeds", "0"], "n_validation_seeds"),
        (["--optimizer", "adamm"], "unknown optimizer"),
        (["--objective", "nmv"], "unknown objective"),
        (["--lr", "-1"], "learning rate"),
        (["--steps", "0"], "--steps"),
        (["--out", "tuned.txt"], ".json"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(args, match, capsys):
    assert main(["tune", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err


def test_cli_tune_json_preset_and_plot(problem, tmp_path, capsys):
    out, png = tmp_path / "tuned.json", tmp_path / "tune.png"
    # The fixture's problem through the command line: its compiled programs are reused.
    args = ["tune", "--seeds", "2", "--validation-seeds", "2", "--length-m", "30",
            "--lead-in-m", "45", "--min-critical-kmh", "232", "--bounds", "c_xc=5e3:2e5",
            "--flange-weight", "0.1",
            "--steps", "1", "--creep-law",
            "kalker", "--check-gradient", "--out", str(out), "--plot", str(png),
            "--json"]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) >= {"initial", "final", "history", "gradient_check_rel_err", "settings"}
    assert missing_units(doc) == [] and doc["units"]["objective"] == "m/s^2"
    assert doc["gradient_check_rel_err"] < 1e-5
    for key in ("params", "objective", "validation_objective", "critical_speed_kmh"):
        assert key in doc["initial"] and key in doc["final"]
    assert doc["initial"]["critical_speed_kmh"] == pytest.approx(233.0, abs=1.0)
    assert [set(h) >= {"step", "objective", "validation_objective", "params"}
            for h in doc["history"]] == [True, True]  # fmt: skip
    assert doc["settings"]["options"]["creep_law"] == "kalker"
    assert doc["scenario"]["preset"] == "dumitriu2016" and doc["scenario"]["applied"] is False
    assert "scenario" not in json.loads(out.read_text())
    assert png.stat().st_size > 10_000
    # Every command reads the written preset.
    assert main(["modes", "--preset", str(out), "--speed-kmh", "100", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)
    from railjax.cli import build_parser
    from railjax.cli.common import vehicle_params

    for cmd in ("simulate", "modes", "paper"):
        ns = build_parser().parse_args([cmd, "--preset", str(out)])
        assert float(vehicle_params(ns).dampers.c_yc) == doc["final"]["params"]["c_yc"]


def test_paper_report_names_a_changed_car():
    from railjax.studies.paper.markdown import _md_intro

    st = {"preset": "tuned.json", "changed_from_reference": ["c_xc", "c_yc"],
          "preset_values": railjax.model.params.to_dict(railjax.load_preset()),
          "include_gravity": False,
          "vmax_kmh": 200.0, "sigmas_mm": {"QN1": 0.8, "QN2": 1.1}, "lambda_band_m": [1, 120],
          "n_seeds": 2, "length_m": 60.0, "lead_in_m": 100.0, "speeds_kmh": [100, 200],
          "options": {"creep_law": "polach"}}  # fmt: skip
    text = "".join(_md_intro({"settings": st}))
    assert "c_xc, c_yc differ from the reference preset" in text
    assert "unmodified" not in text


def test_nmv_objective_gradient_matches_central_differences(params):
    # One 5 s comfort block of evaluated stretch at 200 km/h: 280 m; track smooth enough that
    # no wheelset reaches the flange (whose kinks would blur the finite differences).
    nmv = Objective(terms="nmv_worst")  # no stability penalty
    p = tuning_problem(params, ["c_yc"], objective=nmv, sigma_m=0.5e-3, n_seeds=2,
                         n_validation_seeds=1, length_m=280.0, lead_in_m=45.0,
                         options=LIGHT)  # fmt: skip
    loss, aux = p.compiled("loss")(jnp.zeros(1), p.members(p.seeds))
    assert 0.05 < float(aux["nmv_worst"]) < 3.0  # N_MV lateral of a good track: comfortable
    assert float(aux["u_max_m"]) < 0.5 * float(params.track.clearance)
    assert float(loss) == pytest.approx(float(aux["nmv_worst"]))
    check = check_gradient(p, mode="forward", h=1e-4)
    assert check["rel_err"] < 1e-5, check
    with pytest.raises(ConfigError, match="5 s comfort block"):
        tuning_problem(params, ["c_yc"], objective="nmv_worst", length_m=200.0)
    # 4.99 s of evaluated run at 100 km/h: no block (138.6 m).
    with pytest.raises(ConfigError, match="5 s comfort block"):
        tuning_problem(params, ["c_yc"], objective="nmv_worst", speeds_kmh=[100.0],
                         length_m=138.6, lead_in_m=100.0)  # fmt: skip


def test_api_guide_tuning_example_runs_at_reduced_size(problem, tmp_path, monkeypatch, capsys):
    # docs/api.md's tuning example as printed, at this module's sizes (the fixture's programs,
    # compiled already): checks its gradient, tunes, reports and writes its preset.
    import re
    from pathlib import Path

    api = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    (code,) = [b for b in re.findall(r"```python\n(.*?)```", api, re.S) if "railjax.tune(" in b]
    small = ("length_m=30.0, lead_in_m=45.0, options=LIGHT, min_critical_kmh=232.0, "
             "flange_weight=0.1,")  # fmt: skip
    sizes = {" n_seeds=16,": " n_seeds=2,", "n_validation_seeds=16,": "n_validation_seeds=2,",
             "length_m=500.0,": small, "steps=30,": "steps=2,"}  # fmt: skip
    for printed, reduced in sizes.items():
        assert code.count(printed) == 1, printed
        code = code.replace(printed, reduced)
    monkeypatch.chdir(tmp_path)
    namespace = {"railjax": railjax, "params": problem.params, "LIGHT": LIGHT}
    exec(compile(code, "docs/api.md", "exec"), namespace)  # noqa: S102
    printed = capsys.readouterr()
    assert float(printed.out.strip().splitlines()[-1]) < 1e-5  # the gradient check's rel_err
    assert "tune" in printed.err  # progress=True reports the steps on stderr
    result = namespace["result"]
    assert [e["step"] for e in result.history] == [0, 1, 2]
    assert set(result.final) >= {"params", "objective", "validation_objective"}
    tuned = railjax.load_preset(tmp_path / "tuned.json")
    assert float(tuned.dampers.c_xc) == pytest.approx(result.final["params"]["c_xc"], rel=1e-15)
