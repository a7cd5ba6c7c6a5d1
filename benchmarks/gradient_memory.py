"""Gradient of the tuning objective: time and memory of reverse and forward mode vs a forward run.

The objective is :mod:`railjax.studies.tune`'s (mean over seeds of the worst-point rms floor
acceleration at 200 km/h on QN2 track, plus the stability penalty), through the same compiled
programs the tuner runs: ``problem.compiled("loss")`` (forward objective), ``"value_and_grad"`` in
``"reverse"`` mode (``jax.grad`` through the checkpointed time loop, memory O(sqrt(steps))) and
in ``"forward"`` mode (one batched ``jax.jvp`` tangent per parameter, memory independent of the
length). For each length and parameter count it reports XLA's temporary memory of the compiled
program (``compile().memory_analysis().temp_size_in_bytes``) and the median wall time of repeated
runs (compilation excluded), all in one process on one XLA device. ``--compile-only`` reports the
memory without running (for sizes too slow to time here).

``--vector-field B`` adds what bounds the time loop's ratio from below: one evaluation of the
model's vector field for ``B`` members (``jax.vmap``, random states near the centre, one QN2
track) against its JVP (one tangent in the state), its VJP in the state, and its VJP in the
state and the damping matrices (what a step's reverse pass computes when dampers are tuned), and
its VJP in the state and every leaf of the prepared model.

    python benchmarks/gradient_memory.py [--seeds 16] [--lengths-m 500] [--n-params 2 6] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import railjax

PARAMS = ("c_yc", "c_xc", "c_zc", "c_yb", "c_zb", "c_xb")
"""Tuned parameters, the first ``n`` of them: the carbody then the bogie dampers."""

MODES = ("reverse", "forward")


def vector_field_costs(n_members: int, repeats: int, creep_law: str = "polach") -> dict:
    """Seconds per member of the vector field and its derivatives' ratios to it (one device)."""
    from railjax.common.units import kmh_to_ms
    from railjax.model.dynamics import evaluate_model, initial_state, prepare
    from railjax.model.track import sample_alignment

    model = prepare(railjax.load_preset())
    options = railjax.ModelOptions(creep_law=creep_law)
    track = sample_alignment(jax.random.key(1), 1e-3, length_m=300.0, dx_m=0.25)
    ys = 3e-3 * jax.random.normal(jax.random.key(0), (n_members, *initial_state().shape))
    ts = jnp.linspace(0.1, 3.0, n_members)
    speed = jnp.float64(kmh_to_ms(200.0))

    def f(m, t, y):
        return evaluate_model(m, track, speed, t, y, options).dstate

    def with_damping(m, c, c_roll):
        mats = dataclasses.replace(m.matrices, damping=c, wheelset_roll_damping=c_roll)
        return dataclasses.replace(m, matrices=mats)

    def vjp(wrt):
        def one(m, t, y):
            if wrt == "model":
                out, pull = jax.vjp(lambda mm, yy: f(mm, t, yy), m, y)
            elif wrt == "damping":  # what the dampers reach: the damping matrices
                out, pull = jax.vjp(
                    lambda c, cr, yy: f(with_damping(m, c, cr), t, yy),
                    m.matrices.damping,
                    m.matrices.wheelset_roll_damping,
                    y,
                )
            else:
                out, pull = jax.vjp(lambda yy: f(m, t, yy), y)
            return pull(out)

        return jax.vmap(one, (None, 0, 0))

    fns = {
        "evaluation": jax.vmap(f, (None, 0, 0)),
        "jvp_state": jax.vmap(
            lambda m, t, y: jax.jvp(lambda yy: f(m, t, yy), (y,), (y,)), (None, 0, 0)
        ),  # fmt: skip
        "vjp_state": vjp("state"),
        "vjp_state_and_damping": vjp("damping"),
        "vjp_state_and_model": vjp("model"),
    }
    times = {}
    for name, fn in fns.items():
        compiled = jax.jit(fn)
        jax.block_until_ready(compiled(model, ts, ys))
        n = 50
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                out = compiled(model, ts, ys)
            jax.block_until_ready(out)
            best = min(best, (time.perf_counter() - t0) / n)
        times[name] = best
    base = times["evaluation"]
    return {
        "n_members": n_members,
        "evaluation_s_per_member": base / n_members,
        **{f"{k}_x_evaluation": v / base for k, v in times.items() if k != "evaluation"},
    }


def programs(problem) -> dict:
    """Name -> ``z, members -> ...`` (un-jitted; compiled here so the memory can be read)."""
    return {
        "objective": problem.evaluate,
        "reverse": problem.value_and_grad("reverse"),
        "forward": problem.value_and_grad("forward"),
    }


def measure(fn, args, repeats: int, compile_only: bool) -> dict:
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    out = {
        "compile_s": time.perf_counter() - t0,
        "temp_bytes": int(compiled.memory_analysis().temp_size_in_bytes),
    }
    if compile_only:
        return out
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    out["wall_s"] = float(np.median(times))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--lengths-m", type=float, nargs="+", default=[500.0])
    ap.add_argument("--n-params", type=int, nargs="+", default=[2, 6], choices=range(1, 7))
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--compile-only", action="store_true", help="memory only, no timing")
    ap.add_argument(
        "--vector-field",
        type=int,
        metavar="B",
        default=0,
        help="also time the vector field's derivatives over B members",
    )
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    railjax.configure()  # float64; one device, so the memory figures are per program
    params = railjax.load_preset()
    device = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    rows = []
    for length in a.lengths_m:
        for n in a.n_params:
            problem = railjax.tuning_problem(
                params,
                PARAMS[:n],
                speeds_kmh=[a.speed_kmh],
                n_seeds=a.seeds,
                n_validation_seeds=1,
                length_m=length,
                options=railjax.ModelOptions(creep_law=a.creep_law),
            )
            args = (jnp.asarray(problem.tunable.z0()), problem.members(problem.seeds))
            row = {"length_m": length, "n_params": n, "n_steps": problem.plan.n_steps,
                   "n_seeds": a.seeds}  # fmt: skip
            fns = programs(problem)
            for mode in ("objective", *a.modes):
                row[mode] = measure(fns[mode], args, a.repeats, a.compile_only)
                m = row[mode]
                print(f"{length:g} m, {n} params, {mode}: {m['temp_bytes'] / 1e6:.1f} MB"
                      + (f", {m['wall_s']:.2f} s" if "wall_s" in m else ""),
                      file=sys.stderr)  # fmt: skip
            for mode in a.modes:
                m = row[mode]
                m["bytes_per_traj_step"] = m["temp_bytes"] / (a.seeds * problem.plan.n_steps)
                if not a.compile_only:
                    m["x_forward_time"] = m["wall_s"] / row["objective"]["wall_s"]
            rows.append(row)
    out = {
        "device": device,
        "jax_version": jax.__version__,
        "params": list(PARAMS),
        "creep_law": a.creep_law,
        "speed_kmh": a.speed_kmh,
        "rows": rows,
    }
    if a.vector_field:
        out["vector_field"] = vector_field_costs(a.vector_field, a.repeats, a.creep_law)
    if a.json:
        print(json.dumps(out))
        return
    print(f"# gradient time and memory: {device}, jax {jax.__version__}, {a.creep_law}")
    print("| length m | steps | seeds | params | program | temp MB | B per traj-step | wall s "
          "| × forward |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        for mode in ("objective", *a.modes):
            m = r[mode]
            per = m["temp_bytes"] / (r["n_seeds"] * r["n_steps"])
            wall = f"{m['wall_s']:.2f}" if "wall_s" in m else "-"
            ratio = f"{m.get('x_forward_time', 1.0):.2f}" if "wall_s" in m else "-"
            mb = m["temp_bytes"] / 1e6
            print(f"| {r['length_m']:g} | {r['n_steps']} | {r['n_seeds']} | {r['n_params']} "
                  f"| {mode} | {mb:.1f} | {per:.0f} | {wall} | {ratio} |")  # fmt: skip
    if a.vector_field:
        v = out["vector_field"]
        ratios = ", ".join(f"{k.removesuffix('_x_evaluation')} {x:.2f}x"
                           for k, x in v.items() if k.endswith("_x_evaluation"))  # fmt: skip
        print(f"vector field, {v['n_members']} members: "
              f"{1e6 * v['evaluation_s_per_member']:.2f} us per member; {ratios}")  # fmt: skip


if __name__ == "__main__":
    main()
