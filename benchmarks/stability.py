"""The bifurcation diagram's wall time: speeds x disturbances in one compiled call, against a loop.

(a) ``railjax.stability``: ``--speeds`` speeds from ``--lo`` to ``--hi`` km/h x the disturbances,
``--duration-s`` runs on ideal track, the refinement batch and the linear critical speed included;
timed from a cold start (first call: tracing, compilation, the runs) and again (the programs
compiled). (b) The baseline, in the same process: the same members one trajectory at a time
(``hunting_run``, one compiled program reused), as the established tools run them; timed on
``--loop-members`` members and scaled to the grid. Printed: both, their ratio, the critical speeds.

    python benchmarks/stability.py [--speeds 41] [--duration-s 20] [--json]

Run with ``RAILJAX_CACHE_DIR`` unset for a cold compile (the figures in benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import numpy as np

import railjax
from railjax.studies.stability import hunting_run


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lo", type=float, default=180.0, help="lowest speed [km/h]")
    ap.add_argument("--hi", type=float, default=280.0, help="highest speed [km/h]")
    ap.add_argument("--speeds", type=int, default=41)
    ap.add_argument("--amplitudes-mm", type=float, nargs="+", default=[1.0, 3.0, 6.0])
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--loop-members", type=int, default=4)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    car = railjax.load_preset("dumitriu2016")
    speeds = np.linspace(a.lo, a.hi, a.speeds)
    amps = [x * 1e-3 for x in a.amplitudes_mm]

    t0 = time.perf_counter()
    res = railjax.stability(car, speeds, amps, duration_s=a.duration_s, progress=False)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    railjax.stability(car, speeds, amps, duration_s=a.duration_s, progress=False)
    second_s = time.perf_counter() - t0
    n_members = speeds.size * len(amps) * (2 if res.refinement is not None else 1)
    steps = round(res.settings["distance_m"] / res.settings["step_m"])

    # The loop: one member after the other through one compiled program (compiled first).
    dist = res.settings["distance_m"]
    hunting_run(car, float(speeds[0]), amps[0], distance_m=dist, step_m=res.settings["step_m"])
    picks = np.linspace(0, speeds.size - 1, a.loop_members).round().astype(int)
    t0 = time.perf_counter()
    for i in picks:
        hunting_run(car, float(speeds[i]), amps[-1], distance_m=dist, step_m=res.settings["step_m"])
    loop_per_member = (time.perf_counter() - t0) / len(picks)
    loop_s = loop_per_member * n_members
    out = {
        "members": n_members,
        "steps_per_member": steps,
        "duration_s": a.duration_s,
        "first_call_s": first_s,
        "second_call_s": second_s,
        "us_per_traj_step_second_call": 1e6 * second_s / (n_members * steps),
        "loop_s_scaled": loop_s,
        "loop_per_member_s": loop_per_member,
        "ratio_loop_vs_batched": loop_s / second_s,
        "nonlinear_critical_speed_kmh": res.nonlinear_critical_speed_kmh,
        "linear_critical_speed_kmh": res.linear.speed_kmh,
        "bifurcation": res.bifurcation,
        "device": f"{jax.devices()[0].device_kind} x{jax.local_device_count()}",
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "jax_version": jax.__version__,
        "cache": os.environ.get("RAILJAX_CACHE_DIR") is not None,
    }
    if a.json:
        print(json.dumps(out))
        return out
    print(f"{n_members} members x {steps} steps ({a.duration_s:g} s at {a.hi:g} km/h), "
          f"{out['device']}, {out['cores']} cores, jax {jax.__version__}")  # fmt: skip
    print(f"railjax.stability, first call (compile included): {first_s:.1f} s")
    print(f"railjax.stability, second call: {second_s:.1f} s "
          f"({out['us_per_traj_step_second_call']:.2f} us per trajectory-step)")  # fmt: skip
    print(f"one trajectory at a time: {loop_per_member:.2f} s per member, {loop_s:.1f} s for "
          f"the diagram: {out['ratio_loop_vs_batched']:.1f}x the batched call")  # fmt: skip
    print(f"non-linear critical speed {res.nonlinear_critical_speed_kmh:.1f} km/h "
          f"({res.bifurcation}); linear {res.linear.speed_kmh:.1f} km/h")  # fmt: skip
    return out


if __name__ == "__main__":
    main()
