"""Gradient of a Monte Carlo objective through the public core: memory and time vs a forward run.

The objective is the mean over seeds of the rms floor acceleration at the worst point, through
``railjax.engine.sweep_members`` (tracks synthesised from seeds inside the computation), as a
function of damper constants. For each length it reports, for the forward objective, the
checkpointed reverse-mode gradient and the forward-mode gradient (``jax.jacfwd``, one tangent per
parameter), XLA's temporary memory of the compiled program
(``compile().memory_analysis().temp_size_in_bytes``) and the median wall time of repeated runs
(compilation excluded), all in one process.

    python benchmarks/gradient_memory.py [--seeds 4] [--lengths-m 500 2000] [--json]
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

import railjax
from railjax.dynamics import prepare
from railjax.engine import RunConfig, TrackSpec, sweep_members
from railjax.plan import make_plan

MODES = ("forward", "reverse", "jacfwd")


def objective_for(params, plan, names, n_seeds, speed_kmh, sigma_m):
    seeds = jnp.arange(n_seeds)
    sigmas = jnp.full(n_seeds, sigma_m)
    speeds = jnp.full(n_seeds, speed_kmh)

    def objective(theta):
        p = railjax.with_values(params, **dict(zip(names, theta, strict=True)))
        metrics, _ = sweep_members(plan, TrackSpec(), prepare(p), seeds, sigmas, speeds)
        return metrics.acc_rms.max(axis=-1).mean()

    return objective


def measure(fn, arg, repeats):
    compiled = jax.jit(fn).lower(arg).compile()
    temp = compiled.memory_analysis().temp_size_in_bytes
    jax.block_until_ready(compiled(arg))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(arg))
        times.append(time.perf_counter() - t0)
    return temp, float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--lengths-m", type=float, nargs="+", default=[500.0, 2000.0])
    ap.add_argument("--params", nargs="+", default=["c_yc", "c_xc"])
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=["reverse", "jacfwd"], choices=MODES[1:])
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    railjax.configure()  # float64; one device, so the memory figures are per program
    params = railjax.load_preset()
    theta0 = jnp.array([float(railjax.params.to_dict(params)[n]) for n in a.params])
    device = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    rows = []
    for length in a.lengths_m:
        options = railjax.ModelOptions(creep_law=a.creep_law)
        plan = make_plan(RunConfig(length_m=length, options=options), params, a.speed_kmh)
        f = objective_for(params, plan, a.params, a.seeds, a.speed_kmh, 1.1e-3)
        row = {"length_m": length, "n_steps": plan.n_steps, "n_seeds": a.seeds}
        fns = {"forward": f, "reverse": jax.grad(f), "jacfwd": jax.jacfwd(f)}
        for mode in ("forward", *a.modes):
            temp, wall = measure(fns[mode], theta0, a.repeats)
            row[mode] = {"temp_bytes": temp, "wall_s": wall}
            print(f"{length:g} m {mode}: {temp / 1e6:.1f} MB, {wall:.2f} s", file=sys.stderr)
        for mode in a.modes:
            row[mode]["x_forward_time"] = row[mode]["wall_s"] / row["forward"]["wall_s"]
            row[mode]["bytes_per_traj_step"] = row[mode]["temp_bytes"] / (a.seeds * plan.n_steps)
        rows.append(row)
    out = {
        "device": device,
        "jax_version": jax.__version__,
        "params": a.params,
        "creep_law": a.creep_law,
        "rows": rows,
    }
    if a.json:
        print(json.dumps(out))
        return
    print(f"# gradient memory and time: {device}, jax {jax.__version__}, params {a.params}")
    print("| length m | steps | mode | temp MB | B per traj-step | wall s | x forward |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        for mode in ("forward", *a.modes):
            m = r[mode]
            per = m["temp_bytes"] / (r["n_seeds"] * r["n_steps"])
            ratio = m.get("x_forward_time", 1.0)
            print(
                f"| {r['length_m']:g} | {r['n_steps']} | {mode} | {m['temp_bytes'] / 1e6:.1f} "
                f"| {per:.0f} | {m['wall_s']:.2f} | {ratio:.2f} |"
            )


if __name__ == "__main__":
    main()
