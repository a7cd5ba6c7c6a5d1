"""Gradient tuning against derivative-free search on the same problem: Nelder-Mead and a grid.

The problem: ``c_yc`` and ``c_xc`` of the reference car, box-bounded, the mean over training
seeds of the worst-point rms floor acceleration at 200 km/h on QN2 track plus the stability
penalty (``railjax.studies.tune``), the same seeds and the same compiled forward objective for every
method. Reported per method: the final training objective, the held-out objective at the final
point, the wall time (compilation included, measured separately for the forward and the
gradient program) and the number of forward and gradient evaluations.

* gradient: ``railjax.studies.tune.tune`` (adam in log coordinates, ``--steps`` steps, the step with
  the best held-out objective kept);
* Nelder-Mead: ``scipy.optimize.minimize(method="Nelder-Mead")`` on the same log coordinates,
  at most ``--nm-maxfev`` evaluations;
* grid: ``--grid`` x ``--grid`` log-spaced points over the bounds, the best kept.

    python benchmarks/tuning.py [--seeds 16] [--length-m 500] [--grid 7] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

import railjax

BOUNDS = {"c_yc": (4e3, 6e4), "c_xc": (5e3, 2e5)}
"""Search box [N s/m]: about 1/4 to 4 times the reference lateral damper, 1/5 to 8 times the
anti-yaw damper."""


class Counted:
    """The compiled forward objective on the training members, counting its calls."""

    def __init__(self, problem):
        self.loss = problem.compiled("loss")
        self.members = problem.members(problem.seeds)
        self.calls = 0

    def __call__(self, z) -> float:
        self.calls += 1
        return float(self.loss(jnp.asarray(z, dtype=jnp.float64), self.members)[0])


def held_out(problem, z) -> float:
    return float(
        problem.compiled("loss")(jnp.asarray(z), problem.members(problem.validation_seeds))[0]
    )


def run_grid(problem, n: int) -> dict:
    f = Counted(problem)
    # Just inside the box: its faces map to z = +-inf.
    axes = [np.geomspace(lo * (1 + 1e-9), hi * (1 - 1e-9), n) for lo, hi in BOUNDS.values()]
    t0 = time.perf_counter()
    best = (np.inf, None)
    for a in axes[0]:
        for b in axes[1]:
            z = problem.tunable.coordinates([a, b])
            val = f(z)
            if val < best[0]:
                best = (val, z)
    wall = time.perf_counter() - t0
    return _row("grid", problem, best[1], best[0], wall, f.calls, 0)


def run_nelder_mead(problem, maxfev: int) -> dict:
    f = Counted(problem)
    t0 = time.perf_counter()
    res = scipy.optimize.minimize(
        f, problem.tunable.z0(), method="Nelder-Mead",
        options={"maxfev": maxfev, "xatol": 1e-3, "fatol": 1e-6},
    )  # fmt: skip
    wall = time.perf_counter() - t0
    return _row("nelder-mead", problem, res.x, float(res.fun), wall, f.calls, 0)


def run_gradient(problem, steps: int, lr: float) -> dict:
    t0 = time.perf_counter()
    r = railjax.tune(problem, steps=steps, learning_rate=lr, patience=None)
    wall = time.perf_counter() - t0
    z = problem.tunable.coordinates(list(r.final["params"].values()))
    n = len(r.history)
    row = _row("gradient (adam)", problem, z, r.final["objective"], wall, n, n)
    row["best_training_objective"] = min(h["objective"] for h in r.history)
    return row


def _row(method, problem, z, objective, wall, n_forward, n_gradient) -> dict:
    return {
        "method": method,
        "params": problem.tunable.as_dict(z),
        "objective": float(objective),
        "validation_objective": held_out(problem, z),
        "wall_s": wall,
        "forward_evaluations": int(n_forward),
        "gradient_evaluations": int(n_gradient),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--validation-seeds", type=int, default=16)
    ap.add_argument("--length-m", type=float, default=500.0)
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--grid", type=int, default=7)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--lr", type=float, default=0.1)
    ap.add_argument("--nm-maxfev", type=int, default=100)
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    problem = railjax.tuning_problem(
        railjax.load_preset(),
        ["c_yc", "c_xc"],
        bounds=BOUNDS,
        speeds_kmh=[a.speed_kmh],
        n_seeds=a.seeds,
        n_validation_seeds=a.validation_seeds,
        length_m=a.length_m,
        options=railjax.ModelOptions(creep_law=a.creep_law),
    )
    z0 = jnp.asarray(problem.tunable.z0())
    compile_s = {}
    for kind in ("loss", "value_and_grad"):
        t0 = time.perf_counter()
        problem.compiled(kind)(z0, problem.members(problem.seeds))[0]
        compile_s[kind] = time.perf_counter() - t0
    held_out(problem, z0)  # the held-out member count compiles once too
    rows = [
        run_gradient(problem, a.steps, a.lr),
        run_nelder_mead(problem, a.nm_maxfev),
        run_grid(problem, a.grid),
    ]
    device = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    grid_best = rows[2]["objective"]
    out = {
        "device": device,
        "jax_version": jax.__version__,
        "problem": problem.settings(),
        "initial_objective": Counted(problem)(z0),
        "initial_validation_objective": held_out(problem, z0),
        "compile_s": compile_s,
        "rows": rows,
        "gradient_at_least_as_good_as_grid": rows[0]["objective"] <= grid_best,
    }
    if a.json:
        print(json.dumps(out))
        return
    print(f"# tuning c_yc, c_xc: {device}, jax {out['jax_version']}; {a.seeds} + "
          f"{a.validation_seeds} seeds x {a.length_m:g} m at {a.speed_kmh:g} km/h, "
          f"{a.creep_law}")  # fmt: skip
    print(f"start: objective {out['initial_objective']:.5f}, held out "
          f"{out['initial_validation_objective']:.5f} m/s^2; compile forward "
          f"{compile_s['loss']:.1f} s, gradient {compile_s['value_and_grad']:.1f} s")  # fmt: skip
    print("| method | c_yc N s/m | c_xc N s/m | objective m/s^2 | held out m/s^2 | wall s "
          "| forward evals | gradient evals |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        p = r["params"]
        print(f"| {r['method']} | {p['c_yc']:.0f} | {p['c_xc']:.0f} | {r['objective']:.5f} "
              f"| {r['validation_objective']:.5f} | {r['wall_s']:.1f} "
              f"| {r['forward_evaluations']} | {r['gradient_evaluations']} |")  # fmt: skip
    print(f"gradient result at least as good as the grid's best: "
          f"{out['gradient_at_least_as_good_as_grid']}", file=sys.stderr)  # fmt: skip


if __name__ == "__main__":
    main()
