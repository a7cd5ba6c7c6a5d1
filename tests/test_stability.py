"""Running stability (railjax.studies.stability*), held to the checks of docs/stability.md §5.

Three cars, each in one compiled program of a few members: the reference car with linear Kalker
creep and the smooth hinge near its linear critical speed (the runs' small motion is the
linearised car's), the reference car at friction 0.15 (saturating creep: flange hunting below the
linear critical speed while small disturbances die out) and at conicity 0.3 (a limit cycle that
grows from zero with the speed).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from json_units import missing_units

import railjax
from railjax.analysis import limit_cycle as lc
from railjax.analysis.critical_speed import find_critical_speed
from railjax.analysis.modes import modes_vs_speed
from railjax.studies import stability as st

KALKER_SMOOTH = railjax.ModelOptions(creep_law="kalker", flange="smooth")
# The low-friction grid; notebooks/05 runs the same shapes at reduced size (shared programs).
SUBCRITICAL = {"speeds_kmh": [232.0, 248.0], "amplitudes_m": [5e-4, 6e-3]}


@pytest.fixture(scope="module")
def near_linear(params):
    """Kalker + smooth hinge, a 0.2 mm disturbance at the linear critical speed -2..+2 km/h."""
    lin = find_critical_speed(params, options=KALKER_SMOOTH)
    speeds = lin.speed_kmh + np.array([-2.0, -1.0, 1.0, 2.0])
    return lin, st.stability(params, speeds, [2e-4], options=KALKER_SMOOTH, duration_s=20.0)


@pytest.fixture(scope="module")
def low_friction(params):
    car = railjax.with_values(params, mu=0.15)
    return car, st.stability(car, **SUBCRITICAL, duration_s=20.0, refine=False)


def test_small_disturbance_onset_is_the_linear_critical_speed(near_linear):
    lin, res = near_linear
    assert res.linear.speed_kmh == pytest.approx(lin.speed_kmh, abs=1e-9)
    # The refinement splits the 2 km/h bracket around it into 5: the onset lies within one part
    # (measured 0.07 km/h below it: a 2 % decay per 5 s window still counts as settled).
    lo, hi = res.onset_bracket_kmh
    assert lo < lin.speed_kmh + 0.05 and hi > lin.speed_kmh - 0.5
    assert abs(res.nonlinear_critical_speed_kmh - lin.speed_kmh) < 0.5
    assert res.small_disturbance_onset_kmh == res.nonlinear_critical_speed_kmh
    assert res.bifurcation == "supercritical"
    assert res.cycle()["reaches_flange"] is False


def test_growth_rate_is_the_least_damped_eigenvalue(near_linear, params):
    _, res = near_linear
    sigma = [ms.max_real_part for ms in modes_vs_speed(params, res.grid.speeds_kmh,
                                                       KALKER_SMOOTH).mode_sets]  # fmt: skip
    # Eigenvalues -0.115, -0.058, +0.056, +0.113 1/s; the estimate from the two 5 s windows'
    # peaks is within 0.0035 1/s of each (the other, faster-decaying modes still in the peaks).
    np.testing.assert_allclose(res.grid.growth_rate[:, 0], sigma, rtol=0, atol=0.005)
    names = [lc.OUTCOMES[o] for o in res.grid.outcome[:, 0]]
    assert names[:2] == ["decaying", "decaying"] and set(names[2:]) == {"growing"}


def test_small_cycle_frequency_is_the_critical_modes(near_linear):
    lin, res = near_linear
    # 1 km/h above: a 0.2 mm motion still growing, off the flange; measured within 0.05 %.
    assert res.grid.amplitude_m[2, 0] < 1e-3
    assert res.grid.frequency_hz[2, 0] == pytest.approx(lin.frequency_hz, rel=5e-3)


def test_flange_hunting_below_the_linear_critical_speed_is_subcritical(low_friction):
    car, res = low_friction
    out = [[lc.OUTCOMES[o] for o in row] for row in res.grid.outcome]
    # At 232 km/h the 0.5 mm disturbance dies out and the 6 mm one hunts on the flange.
    assert out[0][0] in ("decayed", "decaying") and out[0][1] == "flange hunting"
    assert res.nonlinear_critical_speed_kmh == 232.0 < res.linear.speed_kmh
    assert res.bifurcation == "subcritical"
    cycle = res.cycle()
    assert cycle["reaches_flange"] and cycle["disturbance_mm"] == 6.0
    # A flange cycle: a little beyond the half clearance, at a hunting frequency.
    assert 6.0 < cycle["amplitude_mm"] < 6.6 and 3.0 < cycle["frequency_hz"] < 5.0


def test_a_cycle_that_grows_from_zero_is_supercritical(params):
    car = railjax.with_values(params, conicity=0.3)
    res = st.stability(car, [158.0, 166.0, 168.0, 170.0], [5e-4, 3e-3], duration_s=20.0,
                       refine=False)  # fmt: skip
    assert res.bifurcation == "supercritical"
    assert res.nonlinear_critical_speed_kmh == 166.0
    assert not res.grid.sustained[0].any() and res.grid.sustained[1:].all()
    amp = res.grid.amplitude_m[1:]
    # One attractor: both disturbances end on the same cycle, which grows with the speed from
    # about 2 mm, off the flange (measured 2.2, 3.1, 3.8 mm; the linear critical speed with
    # Polach's one-sided slopes is 159.9 km/h).
    np.testing.assert_allclose(amp[:, 0], amp[:, 1], rtol=0.02)
    assert np.all(np.diff(amp[:, 0]) > 0) and amp.max() < 0.5 * float(car.track.clearance)


def test_a_member_is_the_single_run_and_repeats_exactly(low_friction):
    car, res = low_friction
    run = st.hunting_run(
        car, 232.0, 6e-3, distance_m=res.settings["distance_m"], step_m=res.settings["step_m"]
    )
    n = round(res.settings["window_m"] / run.plan.save_spacing_m)
    assert run.plan.step_m == res.settings["step_m"]
    final = np.abs(run.series.u[-n:]).max()
    assert final == pytest.approx(res.grid.amplitude_m[0, 1], rel=1e-12)
    again = st.stability(car, **SUBCRITICAL, duration_s=20.0, refine=False)
    for name in ("outcome", "amplitude_m", "growth_rate", "frequency_hz"):
        np.testing.assert_array_equal(getattr(again.grid, name), getattr(res.grid, name))


def test_classify_follows_the_stated_decay_test():
    a = np.array([5e-6, 1.0e-3, 1.0e-3, 1.0e-3, 6.5e-3, 6.5e-3, 2e-3])
    p = np.array([1e-5, 1.1e-3, 1.0e-3, 0.9e-3, 6.5e-3, 7.0e-3, 2e-3])
    dv = np.array([False] * 6 + [True])
    got = lc.classify(a, p, dv, 6e-3, floor_m=1e-5, settle_tol=0.02)
    assert [lc.OUTCOMES[g] for g in got] == [
        "decayed", "decaying", "limit cycle", "growing", "flange hunting", "decaying", "diverged"
    ]  # fmt: skip


def test_crossing_frequency_of_a_sampled_sine():
    t = np.arange(0, 3.0, 1e-3)
    x = 0.3 + np.sin(2 * np.pi * 4.3 * t + 0.4)
    assert float(lc.crossing_frequency(x, 1e-3)) == pytest.approx(4.3, rel=1e-4)
    assert np.isnan(float(lc.crossing_frequency(np.ones(50), 1e-3)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"amplitudes_m": [0.0]}, "outside"),
        ({"amplitudes_m": [7e-3]}, "half clearance"),
        ({"amplitudes_m": [float("nan")]}, "outside"),
        ({"amplitudes_m": ["1"]}, "numbers"),
        ({"duration_s": 0.05}, "too short"),
        ({"settle_tol": 1.5}, "settle_tol"),
        ({"speeds_kmh": [1000.0]}, "outside"),
    ],
)
def test_bad_arguments_are_refused_before_any_run(params, kwargs, match, no_work):
    args = {"speeds_kmh": [200.0], "amplitudes_m": [1e-3], **kwargs}
    with pytest.raises(railjax.ConfigError, match=match):
        st.stability(params, **args)


def test_command_line_json_and_figures(low_friction, tmp_path, capsys):
    from railjax.cli import main

    speeds = ",".join(f"{v:g}" for v in SUBCRITICAL["speeds_kmh"])
    amps = ",".join(f"{a * 1e3:g}" for a in SUBCRITICAL["amplitudes_m"])
    argv = ["stability", "--speed-kmh", speeds, "--amplitudes-mm", amps, "--set", "mu=0.15",
            "--no-refine", "--ramp", "--ramp-rate-kmh-s", "4", "--continuation", "--json",
            "--plot", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    _, res = low_friction
    assert doc["nonlinear_critical_speed_kmh"] == res.nonlinear_critical_speed_kmh
    assert doc["linear_critical_speed_kmh"] == pytest.approx(res.linear.speed_kmh)
    assert doc["bifurcation"] == "subcritical"
    assert len(doc["members"]) == 4 and {m["outcome"] for m in doc["members"]} <= set(lc.OUTCOMES)
    assert missing_units(doc) == []
    # 248 -> 232 km/h: the flange orbit outlives the ramp; continuation holds it at both speeds.
    assert doc["ramp"]["rates_kmh_s"] == [4.0, 2.0] and doc["ramp"]["persists"] == [True, True]
    assert doc["continuation"]["collapse_kmh"] == 232.0
    for name in ("bifurcation.png", "hunting.png", "ramp.png"):
        assert (tmp_path / name).stat().st_size > 20_000, name
    assert "wrote" in err


def test_command_line_refusals(capsys, tmp_path):
    from test_cli_guards import refused

    base = ["stability", "--speed-kmh", "200"]
    assert "--speed-kmh" in refused(capsys, ["stability", "--speed-kmh", "1:2:x"])
    assert "--amplitudes-mm 7" in refused(capsys, [*base, "--amplitudes-mm", "7"], eager_ok=True)
    assert "--duration-s" in refused(capsys, [*base, "--duration-s", "0.05"], eager_ok=True)
    line = refused(capsys, ["stability", "--speed-kmh", "180:280:41", "--max-memory-gb", "1e-4"],
                   eager_ok=True)  # fmt: skip
    assert "memory" in line


def test_ramp_at_the_slower_rate_agrees_with_brute_force(low_friction):
    from railjax.studies.stability_paths import speed_ramp

    car, res = low_friction
    ramp = speed_ramp(car, 245.0, 215.0, rate_kmh_s=2.0)
    assert not ramp.persists.any() and not ramp.diverged.any()
    v_nl = res.nonlinear_critical_speed_kmh  # 232 km/h on this grid, 231.8 refined
    # The orbit lags behind the falling speed (slowly near the fold): measured 224.8 km/h at
    # 2 km/h per s and 227.5 at 1, 230.2 extrapolated to rate zero.
    assert ramp.estimate_kmh[0] < ramp.estimate_kmh[1] < v_nl
    assert ramp.estimate_kmh[1] == pytest.approx(v_nl, rel=0.03)
    assert ramp.extrapolated_kmh == pytest.approx(v_nl, rel=0.01)
    assert ramp.rate_bias_kmh == pytest.approx(ramp.estimate_kmh[0] - ramp.estimate_kmh[1])
    assert not ramp.died_early.any()
    # Started below the onset, the flange start dies within seconds: no estimate.
    below = speed_ramp(car, 226.0, 220.0, rate_kmh_s=2.0)
    assert below.died_early.all() and np.isnan(below.estimate_kmh).all()


def test_continuation_collapses_where_brute_force_finds_the_onset(low_friction, params):
    from railjax.studies.stability_paths import continuation

    car, res = low_friction
    # Two cars, one compiled call: the friction-0.15 car and the reference car (brute force:
    # 232 and 241.6 km/h).
    cont = continuation([car, params], np.arange(246.0, 226.0, -2.0), duration_s=10.0)
    assert cont.collapse_kmh.tolist() == [232.0, 242.0]
    assert cont.collapsed.all() and not cont.diverged.any()
    held = cont.outcome[0] >= lc.LIMIT_CYCLE
    assert held[: list(cont.speeds_kmh).index(232.0) + 1].all() and not held[-1]


def test_tune_takes_the_stability_term_with_a_passing_gradient_check(capsys):
    from railjax.cli import main

    # At 220 km/h (1.1 x vmax) the reference car's flange-reaching disturbance dies out.
    args = ["tune", "--params", "c_xc", "--seeds", "1", "--validation-seeds", "1", "--length-m",
            "20", "--lead-in-m", "60", "--stability-kmh", "220", "--stability-weight", "2",
            "--steps", "1", "--check-gradient", "--json"]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["gradient_check_rel_err"] < 1e-5  # measured 5e-9 with c_xc and c_yc
    assert doc["settings"]["objective"]["stability_kmh"] == 220.0
    decay = [h["stability_decay"] for h in doc["history"]]
    assert len(decay) == 2 and all(0.0 < d < 0.2 for d in decay)
    assert missing_units(doc) == []


def test_en14363_view_finds_the_speed_where_the_instability_rms_exceeds_its_limit(params):
    from railjax.studies.stability_track import en14363_stability

    # QN2, 2 seeds x 300 m: measured 12.8 kN at 200 km/h (about half the 24.2 kN limit) and
    # 24.4 kN at 260 km/h; on ideal track the car hunts from 241.6 km/h.
    r = en14363_stability(params, [200.0, 260.0], n_seeds=2, length_m=300.0, progress=False)
    assert r.limit_n == pytest.approx(24.2e3, rel=0.01)
    assert 0.4 < r.instability_rms_n[0] / r.limit_n < 0.65
    assert r.unstable_from_kmh == 260.0 and r.n_diverged.tolist() == [0, 0]
    assert r.to_dict()["unstable_from_kmh"] == 260.0


def test_map_over_friction_is_each_cars_own_study_in_one_program(low_friction, params, tmp_path,
                                                                 capsys):  # fmt: skip
    from railjax.cli import main

    # Both sets through one program, on the low-friction car's grid: the mu = 0.15 set is that
    # car's study to the bit (the same plan: the step of 232 km/h is the same for both).
    _, res = low_friction
    argv = ["stability", "--speed-kmh", "232,248", "--amplitudes-mm", "0.5,6", "--vary",
            "mu=0.15,0.35", "--no-refine", "--json", "--plot", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    low, ref = doc["sets"]["mu"]["0.15"], doc["sets"]["mu"]["0.35"]
    assert low["nonlinear_critical_speed_kmh"] == res.nonlinear_critical_speed_kmh == 232.0
    assert low["bifurcation"] == "subcritical"
    assert low["critical_speed_kmh"] == pytest.approx(res.linear.speed_kmh, abs=0.1)
    # mu = 0.35 is the reference car: sustained motion at 248 only (brute force: 241.6).
    assert ref["nonlinear_critical_speed_kmh"] == 248.0
    assert missing_units(doc) == []
    assert (tmp_path / "stability_map.png").stat().st_size > 10_000


def test_ctrl_c_during_the_runs_ends_with_130_and_no_figure(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    # As for the other commands (tests/test_interrupts.py): the signal layer of railjax.cli.
    argv = [sys.executable, "-m", "railjax", "stability", "--speed-kmh", "200:280:9",
            "--duration-s", "20", "--plot", str(tmp_path / "figs")]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "RAILJAX_NO_CACHE": "1"})  # fmt: skip
    deadline = time.monotonic() + 60
    line = ""
    while "stability" not in line and time.monotonic() < deadline:
        line = proc.stderr.readline()  # the progress line: the runs have started
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "railjax: interrupted (SIGINT)" in err and out == ""
    assert not (tmp_path / "figs" / "bifurcation.png").exists()


def test_api_guide_stability_example_runs_at_reduced_size(low_friction):
    # docs/api.md's example as printed, at this module's sizes (its programs, compiled already).
    import re
    from pathlib import Path

    api = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    (code,) = [b for b in re.findall(r"```python\n(.*?)```", api, re.S)
               if "railjax.stability(" in b]  # fmt: skip
    sizes = {"railjax.configure()\n": "",  # the suite's configuration stands
             "np.linspace(180.0, 280.0, 21), [1e-3, 3e-3, 6e-3]": "[232.0, 248.0], [5e-4, 6e-3]",
             "speed_ramp(car, 280.0, 200.0,": "speed_ramp(car, 245.0, 215.0,",
             "np.arange(250.0, 225.0, -2.0)": "np.arange(246.0, 226.0, -2.0)"}  # fmt: skip
    for printed, reduced in sizes.items():
        assert code.count(printed) == 1, printed
        code = code.replace(printed, reduced)
    namespace: dict = {}
    exec(compile(code, "docs/api.md", "exec"), namespace)  # noqa: S102
    res, ramp, cont = namespace["res"], namespace["ramp"], namespace["cont"]
    # The reference car: 232 decays, 248 hunts; the refinement finds the onset between.
    assert 232.0 < res.nonlinear_critical_speed_kmh < 248.0
    assert res.linear.speed_kmh == pytest.approx(233.7, abs=0.1)
    assert res.cycle()["reaches_flange"]
    assert np.all(np.isfinite(ramp.estimate_kmh)) and np.isfinite(ramp.extrapolated_kmh)
    assert cont.collapse_kmh.tolist() == [242.0, 232.0]


def test_ramp_reads_the_track_at_the_travelled_distance(params):
    import jax

    from railjax.model.track import sample_alignment
    from railjax.solve.plan import RunConfig
    from railjax.solve.simulate import simulate
    from railjax.studies.stability_paths import (
        BLOCK_S,
        ENVELOPE_S,
        speed_ramp,
        travelled_m,
    )

    assert float(travelled_m(3.0, 60.0, 50.0, 5.0)) == 60.0 * 2 - 5.0 * 2**2 / 2 + 50.0 * 1
    # A ramp whose speed hardly moves (1e-6 km/h) on a QN2-like track: its envelope is that of
    # the run at constant speed, step for step (the same time step, start and track): the track
    # is read where the run is. (That the distance is the ramp's is the formula above.)
    track = sample_alignment(jax.random.key(3), 1.1e-3, length_m=200.0, dx_m=0.25)
    ramp = speed_ramp(params, 200.0, 200.0 - 1e-6, track=track)
    dt = ramp.settings["time_step_s"]
    n_sub = max(1, round(BLOCK_S / dt))
    n = ramp.time_s.size * n_sub
    run = simulate(params, track, 200.0, RunConfig(length_m=n * 0.25, lead_in_m=0.0,
                   save_spacing_m=0.25), initial_state=st.disturbance_state(6e-3))  # fmt: skip
    peaks = np.abs(run.series.u[:n]).max(axis=1).reshape(-1, n_sub).max(axis=1)
    width = max(1, round(ENVELOPE_S / (n_sub * dt)))
    env = np.array([peaks[max(0, k - width + 1) : k + 1].max() for k in range(peaks.size)])
    np.testing.assert_allclose(ramp.envelope_m[0], env, rtol=1e-6)
    assert ramp.settings["track"] == "given"
