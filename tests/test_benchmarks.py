"""Tiny runs of the benchmark scripts, so that they cannot rot (their numbers are not checked)."""

import contextlib
import importlib.util
import io
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


THROUGHPUT_TINY = ["--speeds-kmh", "200", "--length-m", "40", "--lead-in-m", "20", "--repeats", "1"]


@pytest.mark.slow
def test_throughput_script_runs(capsys):
    _load("throughput").main(
        [*THROUGHPUT_TINY, "--seeds", "2", "--loop-seeds", "1", "--reference-seeds", "1",
         "--scipy-length-m", "1", "--scipy-methods", "RK45", "--matmul-n", "128",
         "--no-chunk-memory", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)  # exactly one JSON object on stdout
    for key in ("ratio_vs_scipy", "ratio_vs_loop", "ratio_vs_vmap", "baseline_ratio",
                "traj_sim_s_per_s"):  # fmt: skip
        assert set(out[key]) == {"200"} and math.isfinite(out[key]["200"]) and out[key]["200"] > 0
    for key in (
        "us_per_traj_step",
        "accuracy_rel_err",
        "flops_per_eval",
        "transcendentals_per_eval",
        "peak_fraction",
        "compile_s",
        "peak_memory_bytes",
    ):
        assert math.isfinite(out[key]) and out[key] > 0, key
    assert out["accuracy_rel_err"] < 1e-3  # RK4 at 50 mm against Dopri8
    assert out["device"] and out["jax_version"]


@pytest.mark.slow
def test_throughput_profile_runs(capsys):
    _load("throughput").main(
        [
            *THROUGHPUT_TINY,
            "--profile-only",
            "--profile-iters",
            "2",
            "--profile-repeats",
            "1",
            "--json",
        ]
    )
    stages = json.loads(capsys.readouterr().out)["profile"]["stages"]
    assert {"track lookup", "polach forces", "normal loads", "evaluate_model"} <= set(stages)
    assert all(s["ns_per_member"] > 0 for s in stages.values())


@pytest.mark.slow
def test_step_convergence_script_runs(capsys):
    _load("step_convergence").main(
        ["--length-m", "4", "--lead-in-m", "2", "--speeds-kmh", "200", "--steps", "0.08", "0.04"]
    )
    out = capsys.readouterr().out
    assert out.count("| 200 |") == 2


@pytest.mark.slow
def test_gradient_memory_script_runs(capsys):
    _load("gradient_memory").main(
        ["--seeds", "1", "--lengths-m", "5", "--n-params", "1", "--modes", "forward",
         "--repeats", "1", "--creep-law", "kalker", "--vector-field", "2", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["rows"][0]["forward"]["temp_bytes"] > 0
    v = out["vector_field"]
    assert v["n_members"] == 2 and v["evaluation_s_per_member"] > 0
    ratios = [
        v[f"{k}_x_evaluation"]
        for k in ("jvp_state", "vjp_state", "vjp_state_and_damping", "vjp_state_and_model")
    ]
    assert all(math.isfinite(r) and r > 0 for r in ratios)


@pytest.mark.slow
def test_tuning_script_runs(capsys):
    # Two dampers and adam only: the programs test_tune.py compiles at these sizes; CMA-ES
    # where evosax is installed (the bench extra).
    _load("tuning").main(
        ["--params", "c_yc", "c_xc", "--optimizers", "adam", "--seeds", "1",
         "--validation-seeds", "1", "--length-m", "5", "--steps", "2", "--nm-maxfev", "4",
         "--popsize", "2", "--generations", "2", "--creep-law", "kalker", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert set(out["methods"]) == {"gradient", "nelder_mead", "cmaes"} and out["n_params"] == 2
    ran = {k: m for k, m in out["methods"].items() if m is not None}
    assert set(ran) >= {"gradient", "nelder_mead"}
    assert (ran.get("cmaes") is None) == (importlib.util.find_spec("evosax") is None)
    best = min(m["validation_objective"] for m in ran.values())
    assert out["best_validation_objective"] == best <= out["initial_validation_objective"]
    for m in ran.values():
        assert set(m["params"]) == {"c_yc", "c_xc"} and m["critical_speed_kmh"] > 0
        if m["validation_objective"] == best:  # the best reached the target, at a cost
            assert 0 < m["forward_equivalents"] <= m["forward_equivalents_total"]
            assert 0 <= m["wall_s"] <= m["wall_s_total"]
    assert ran["nelder_mead"]["forward_equivalents_total"] == ran["nelder_mead"]["evaluations"]
    # Two steps of a value and gradient and a held-out evaluation each, three entries.
    g = ran["gradient"]
    assert g["forward_equivalents_total"] == pytest.approx(3 * (out["gradient_cost"] + 1))


@pytest.mark.slow
def test_parameter_sweep_script_runs(capsys):
    _load("parameter_sweep").main(
        [
            "--sets",
            "2",
            "--seeds",
            "2",
            "--length-m",
            "4",
            "--repeats",
            "1",
            "--creep-law",
            "kalker",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert out["members"] == 4 and out["ratio_grid_vs_seeds"] > 0


@pytest.mark.slow
def test_assessment_script_runs(capsys):
    _load("assessment").main(
        ["--seeds", "1", "--length-m", "5", "--repeats", "1", "--lengths-m", "5",
         "--memory-members", "1", "--creep-law", "kalker", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["run_s"]["assess"] > 0 and out["memory"][0]["assess_temp_bytes"] > 0


@pytest.mark.slow
def test_scaling_script_runs(capsys, monkeypatch):
    mod = _load("scaling")
    workers = []

    def worker(argv, env, **_):  # the per-device-count subprocess, run here (no new compile)
        assert argv[1].endswith("scaling.py") and env["RAILJAX_HOST_DEVICES"] == "1"
        workers.append(argv)
        with contextlib.redirect_stdout(io.StringIO()) as out:
            mod.main(argv[2:])
        return subprocess.CompletedProcess(argv, 0, out.getvalue(), "")

    monkeypatch.setattr(mod.subprocess, "run", worker)
    mod.main(
        ["--max-batch", "2", "--batch-base", "2", "--length-m", "50", "--lead-in-m", "30",
         "--lengths-m", "50", "--length-batch", "2", "--devices", "1", "--device-batch", "2",
         "--device-chunk", "2", "--repeats", "1", "--creep-law", "kalker", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert len(workers) == 1 and "--devices-worker" in workers[0]
    assert [r["members"] for r in out["batch"]] == [1, 2]
    assert out["devices"][0]["members"] == 2 and out["devices"][0]["speedup"] == 1.0
    assert out["length"][0]["steps"] > 0 and out["device"] and out["jax_version"]
    for r in out["batch"] + out["devices"] + out["length"]:
        assert math.isfinite(r["us_per_traj_step"]) and r["us_per_traj_step"] > 0


@pytest.mark.slow
def test_chunk_size_script_runs(capsys):
    _load("chunk_size").main(
        ["--members", "4", "--chunks", "2", "4", "--length-m", "40", "--lead-in-m", "30",
         "--repeats", "1", "--creep-law", "kalker", "--no-rss", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert [r["chunk"] for r in out["rows"]] == [2, 4] and out["rows"][0]["time_vs_first"] == 1.0
    assert all(r["xla"]["temp_bytes"] > 0 and r["us_per_traj_step"] > 0 for r in out["rows"])


@pytest.mark.slow
def test_batch_layout_script_runs(capsys):
    _load("batch_layout").main(
        ["--chunks", "2", "--length-m", "40", "--lead-in-m", "30", "--repeats", "1",
         "--creep-law", "kalker", "--json"]
    )  # fmt: skip
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["variant"] for r in rows] == ["engine", "outer_first", "outer_last"]
    # The same step code in another loop structure and layout: the same metrics.
    assert all(r["max_rel_diff"] < 1e-12 and r["same_status"] for r in rows)


def test_gpu_script_parses_and_refuses_without_a_gpu(tmp_path):
    script = BENCH / "gpu.sh"
    assert subprocess.run(["bash", "-n", str(script)], check=False).returncode == 0
    if shutil.which("nvidia-smi"):
        pytest.skip("a GPU machine: the script would install and run the benchmark")
    env = {k: v for k, v in os.environ.items() if k not in ("ALLOW_CPU", "PYTHON")}
    proc = subprocess.run(["bash", str(script), str(tmp_path)], capture_output=True, text=True,
                          env=env, timeout=60, check=False)  # fmt: skip
    assert proc.returncode == 1 and "no NVIDIA GPU" in proc.stderr


@pytest.mark.slow
def test_exponential_script_runs(capsys):
    _load("exponential").main(
        ["--speeds-kmh", "150", "--length-m", "10", "--lead-in-m", "20", "--batch", "2",
         "--repeats", "1", "--accuracy-seeds", "1", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)  # exactly one JSON object on stdout
    run = out["speeds"]["150"]
    assert run["etdrk4"]["step_m"] == 0.25 and run["rk4"]["step_m"] == 0.125
    for name in ("rk4", "etdrk4", "etdrk4_shared"):
        assert math.isfinite(run[name]["accuracy_rel_err"]) and run[name]["wall_s"] > 0
    assert run["speedup_shared"] > 0


def test_compile_mode_script_runs(capsys):
    _load("compile_mode").main(["--tiny", "--json"])
    out = json.loads(capsys.readouterr().out)
    [row] = out["rows"]
    assert row["members"] == 2 and row["numbers_compared"] == 12
    assert row["max_rel_diff"] < 1e-9  # the same numbers to rounding


def test_table_cost_script_runs(capsys):
    _load("table_cost").main(["--tiny", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["table_points"] == 57  # the 0.25 mm table over +/- 7 mm
    assert out["field_ratio_table_vs_linear"] > 0 and out["sweep_ratio_table_vs_linear"] > 0


@pytest.mark.slow
def test_stability_script_runs(capsys):
    _load("stability").main(
        ["--lo", "230", "--hi", "240", "--speeds", "2", "--amplitudes-mm", "6", "--duration-s",
         "1", "--loop-members", "1", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["ratio_loop_vs_batched"] > 0 and out["first_call_s"] > 0
    assert out["linear_critical_speed_kmh"] == pytest.approx(233.7, abs=0.1)
