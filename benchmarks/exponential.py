"""Exponential integrator (ETDRK4) against RK4 at its default step: accuracy and throughput.

For each speed, QN2 tracks (200 km/h class): the worst relative error of the max and rms floor
accelerations (3 points, ``--accuracy-seeds`` tracks) against an adaptive Dopri8 reference
(rtol 1e-10) for RK4 at its default step and for ETDRK4 at ``--step-m``; then the throughput of
``jit(vmap(integrate))`` over ``--batch`` members on one device, both integrators interleaved in
one process (median of ``--repeats``, compilation timed separately). ``etdrk4_shared`` is ETDRK4
with one set of operators for the whole batch (members of one speed and parameter set, as a
sweep's chunks run them: :func:`railjax.solve.integrate.member_operators`).

    python benchmarks/exponential.py [--speeds-kmh 100 140 200] [--json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import railjax
from railjax.common.units import kmh_to_ms
from railjax.model.dynamics import prepare
from railjax.model.spectrum import quality_sigma
from railjax.model.track import sample_alignment
from railjax.solve.integrate import integrate, member_operators
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.reference import simulate_adaptive
from railjax.solve.simulate import simulate
from railjax.solve.step import default_step_m


def _track(seed, length_m):
    return sample_alignment(
        jax.random.key(seed), quality_sigma("QN2", 200.0), length_m=length_m, dx_m=0.25
    )


def accuracy(params, v, variants, a):
    """Worst relative error of max/rms floor acceleration per variant, over the seeds."""
    worst = {name: 0.0 for name, _, _ in variants}
    save_m = max(h for _, _, h in variants)
    for seed in range(1, 1 + a.accuracy_seeds):
        track = _track(seed, max(a.lead_in_m + a.length_m + 20.0, 70.0))
        runs = {
            name: simulate(
                params, track, v, length_m=a.length_m, lead_in_m=a.lead_in_m, step_m=h,
                save_spacing_m=save_m, integrator=integ,
            )
            for name, integ, h in variants
        }  # fmt: skip
        times = next(iter(runs.values())).series.time
        ref = simulate_adaptive(params, track, v, times, rtol=1e-10, atol=1e-13)
        mask = ref.distance >= a.lead_in_m
        r = np.asarray(ref.acc)[mask]
        for name, run in runs.items():
            x = np.asarray(run.series.acc)[mask]
            e_max = np.abs(np.abs(x).max(0) / np.abs(r).max(0) - 1).max()
            e_rms = np.abs(np.sqrt((x**2).mean(0) / (r**2).mean(0)) - 1).max()
            worst[name] = max(worst[name], float(e_max), float(e_rms))
    return worst


def throughput(params, v, variants, a):
    """Median wall time per batch, compile time, steps per variant (interleaved repeats)."""
    model = prepare(params)
    keys = jax.random.split(jax.random.key(0), a.batch)
    length = max(a.lead_in_m + a.length_m + 20.0, 70.0)  # the sampler needs 70 m
    tracks = jax.vmap(
        lambda k: sample_alignment(k, quality_sigma("QN2", 200.0), length_m=length, dx_m=0.25)
    )(keys)
    speeds = jnp.full(a.batch, v)
    fns = {}
    for name, integ, h in variants:
        plan = make_plan(
            RunConfig(length_m=a.length_m, lead_in_m=a.lead_in_m, step_m=h, integrator=integ),
            params,
            v,
        )
        if name == "etdrk4_shared":  # one set of operators for the batch, as sweep's chunks

            def f(tracks, speeds, plan=plan):
                ops = member_operators(plan, model, speeds[0])
                run = jax.vmap(lambda tr, s: integrate(plan, model, tr, s, operators=ops))
                return run(tracks, speeds)[0].acc_rms

            f = jax.jit(f)
        else:
            f = jax.jit(jax.vmap(lambda tr, s, plan=plan: integrate(plan, model, tr, s)[0].acc_rms))
        t0 = time.perf_counter()
        jax.block_until_ready(f(tracks, speeds))
        fns[name] = (f, plan, time.perf_counter() - t0)
    walls = {name: [] for name in fns}
    for _ in range(a.repeats):
        for name, (f, _, _) in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(tracks, speeds))
            walls[name].append(time.perf_counter() - t0)
    sim_s = (a.lead_in_m + a.length_m) / kmh_to_ms(v)
    out = {}
    for name, (_, plan, first) in fns.items():
        med = float(np.median(walls[name]))
        out[name] = {
            "step_m": plan.step_m,
            "n_steps": plan.n_steps,
            "wall_s": med,
            "compile_s": first - med,
            "traj_sim_s_per_s": a.batch * sim_s / med,
            "us_per_traj_step": med / a.batch / plan.n_steps * 1e6,
        }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds-kmh", type=float, nargs="+", default=[100.0, 140.0, 200.0])
    ap.add_argument("--step-m", type=float, default=0.25, help="ETDRK4 step [m]")
    ap.add_argument("--length-m", type=float, default=300.0)
    ap.add_argument("--lead-in-m", type=float, default=100.0)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--accuracy-seeds", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)

    railjax.configure()  # float64; the jit(vmap) variants run on one device whatever the count
    params = railjax.load_preset()
    result = {
        "hardware": f"{platform.machine()}, jax {jax.__version__}, {jax.devices()[0].platform}",
        "speeds": {},
    }
    for v in a.speeds_kmh:
        variants = [("rk4", "rk4", default_step_m(params, v)), ("etdrk4", "etdrk4", a.step_m)]
        err = accuracy(params, v, variants, a) if a.accuracy_seeds else {}
        err["etdrk4_shared"] = err.get("etdrk4", float("nan"))  # the same steps, to rounding
        thr = throughput(params, v, [*variants, ("etdrk4_shared", "etdrk4", a.step_m)], a)
        for name in thr:
            thr[name]["accuracy_rel_err"] = err.get(name, float("nan"))
        thr["speedup"] = thr["rk4"]["wall_s"] / thr["etdrk4"]["wall_s"]
        thr["speedup_shared"] = thr["rk4"]["wall_s"] / thr["etdrk4_shared"]["wall_s"]
        result["speeds"][f"{v:g}"] = thr
        if not a.json:
            for name in ("rk4", "etdrk4", "etdrk4_shared"):
                r = thr[name]
                print(
                    f"| {v:g} | {name} | {r['step_m']:g} | {r['n_steps']} | "
                    f"{r['accuracy_rel_err']:.1e} | {r['traj_sim_s_per_s']:.0f} | "
                    f"{r['us_per_traj_step']:.2f} | {r['compile_s']:.1f} |"
                )
            print(
                f"speed-up of etdrk4 at {v:g} km/h: {thr['speedup']:.2f} "
                f"(operators shared by the batch: {thr['speedup_shared']:.2f})"
            )
    if a.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
