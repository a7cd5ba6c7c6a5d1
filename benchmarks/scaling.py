"""Scaling of railjax sweeps: batch size, host devices, simulated length, and compile time.

Every figure is one metrics-only :func:`railjax.solve.sweep.sweep` (its defaults: Polach creep,
exact flange, the default step, QN2 tracks synthesised from seeds inside the compiled call) at one
speed, ``--speed-kmh`` (200), over ``--lead-in-m`` + the evaluated length. The first call of
each configuration is timed apart (compile + run), then ``--repeats`` runs on fresh seeds,
median; ``compile_s`` is the sum of JAX's own tracing, lowering and XLA compile timers
(``jax.monitoring``) during the first call. Four tables:

* **batch size**: members 1, b, b^2, ... up to ``--max-batch`` (``--batch-base`` b = 4), all in
  one chunk (``chunk_size`` = members, rounded up to the devices: a batch of 1 on 2 devices runs
  2 lanes), at ``--length-m``;
* **host devices**: ``--device-batch`` members in chunks of ``--device-chunk`` with
  ``RAILJAX_HOST_DEVICES`` = each of ``--devices``, each count in a fresh subprocess of this
  script (JAX takes the count only before its first computation);
* **length**: each of ``--lengths-m`` at ``--length-batch`` members: the cost must grow
  linearly, so the time per trajectory-metre (of lead-in + length) must stay flat;
* **compile time vs length** (same runs): one program whatever the length (the time loop is a
  loop, not unrolled), so it must stay flat too.

The figures are wall times of a machine that may be shared: the JSON records the load average
before and after. No figure is checked here; ``tests/test_benchmarks.py`` runs a tiny version.

    python benchmarks/scaling.py [--json] [--max-batch 4096] [--lengths-m 50 100 200 400]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

import jax
import numpy as np

import railjax
from railjax.common.units import kmh_to_ms
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.sweep import sweep


def _log(*args):
    print(*args, file=sys.stderr, flush=True)


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
"""JAX's own timers of tracing, lowering and XLA compilation: their sum is the compile time."""
_compile_s = [0.0]
_listening = []


def _on_event(event: str, duration_s: float, **_) -> None:
    if event in COMPILE_EVENTS:
        _compile_s[0] += duration_s


def _measure(params, a, *, members: int, chunk: int, length_m: float, fresh=False) -> dict:
    """Compile + first run, then the median of ``a.repeats`` runs, of one sweep configuration.

    ``fresh``: empty JAX's caches first, so that the first call compiles even a program an
    earlier table already made (the length table's compile times).
    """
    if fresh:
        jax.clear_caches()
    options = railjax.ModelOptions(creep_law=a.creep_law)
    config = RunConfig(length_m=length_m, lead_in_m=a.lead_in_m, options=options)
    plan = make_plan(config, params, [a.speed_kmh])

    def run(seed0):
        t0 = time.perf_counter()
        res = sweep(params, speeds_kmh=[a.speed_kmh], n_seeds=members, seed0=seed0,
                    config=config, chunk_size=chunk)  # fmt: skip
        assert res.metrics.acc_rms.shape[2] == members  # numpy: the work has finished
        return time.perf_counter() - t0

    before = _compile_s[0]
    first = run(0)
    compile_s = _compile_s[0] - before
    runs = [run(1000 * (k + 1)) for k in range(a.repeats)]
    run_s = statistics.median(runs)
    sim_s = plan.distance_m / kmh_to_ms(a.speed_kmh)
    n_dev = jax.local_device_count()
    return {
        "members": members,
        "chunk": -(-min(chunk, members) // n_dev) * n_dev,  # as sweep rounds it
        "length_m": length_m,
        "distance_m": plan.distance_m,
        "steps": plan.n_steps,
        "step_m": plan.step_m,
        "first_call_s": first,
        "compile_s": compile_s,
        "run_s": run_s,
        "runs_s": runs,
        "traj_sim_s_per_s": members * sim_s / run_s,
        "us_per_traj_step": run_s / (members * plan.n_steps) * 1e6,
        "us_per_traj_m": run_s / (members * plan.distance_m) * 1e6,
    }


def _batch_sizes(a) -> list[int]:
    sizes, n = [], 1
    while n <= a.max_batch:
        sizes.append(n)
        n *= a.batch_base
    return sizes


def _devices_table(a) -> list[dict]:
    """One fresh subprocess of this script per device count (``--devices-worker``)."""
    rows = []
    for d in a.devices:
        argv = [sys.executable, os.path.abspath(__file__), "--devices-worker",
                "--speed-kmh", str(a.speed_kmh), "--lead-in-m", str(a.lead_in_m),
                "--length-m", str(a.length_m), "--device-batch", str(a.device_batch),
                "--device-chunk", str(a.device_chunk), "--repeats", str(a.repeats),
                "--creep-law", a.creep_law]  # fmt: skip
        env = {**os.environ, "RAILJAX_HOST_DEVICES": str(d)}
        t0 = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True, text=True, env=env, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"devices={d} worker failed:\n{proc.stderr[-3000:]}")
        row = json.loads(proc.stdout)
        row["process_s"] = time.perf_counter() - t0
        rows.append(row)
        _log(f"devices {row['devices']}: {row['us_per_traj_step']:.2f} us per trajectory-step")
    base = rows[0]["run_s"] if rows else None
    for row in rows:
        row["speedup"] = base / row["run_s"]
    return rows


def _length_fit(rows) -> dict:
    """Least squares ``run_s = fixed_s + distance x slope``: linear cost, a fixed part per call.

    ``max_rel_residual`` is the worst misfit relative to the measured run time (0: exactly
    affine); the compile times' spread says whether they stay flat.
    """
    d = np.array([r["distance_m"] for r in rows])
    t = np.array([r["run_s"] for r in rows])
    comp = [r["compile_s"] for r in rows]
    fit = {"compile_min_s": min(comp), "compile_max_s": max(comp)}
    if len(rows) < 2:
        return fit
    slope, fixed = np.polyfit(d, t, 1)
    n = rows[0]["members"]
    return {
        **fit,
        "fixed_s": float(fixed),
        "us_per_traj_m_marginal": float(slope / n * 1e6),
        "max_rel_residual": float(np.max(np.abs(fixed + slope * d - t) / t)),
    }


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--lead-in-m", type=float, default=30.0, help="lead-in [m] (>= taper 20 m)")
    ap.add_argument("--length-m", type=float, default=50.0, help="evaluated length [m] of the "
                    "batch and device tables")  # fmt: skip
    ap.add_argument("--max-batch", type=int, default=4096, help="largest batch (members)")
    ap.add_argument("--batch-base", type=int, default=4, help="batch sizes: powers of this")
    ap.add_argument("--devices", type=int, nargs="*", default=[1, 2], help="host device counts")
    ap.add_argument("--device-batch", type=int, default=512, help="members per device run")
    ap.add_argument("--device-chunk", type=int, default=128, help="chunk of the device runs")
    ap.add_argument("--lengths-m", type=float, nargs="*", default=[50.0, 100.0, 200.0, 400.0])
    ap.add_argument("--length-batch", type=int, default=64, help="members per length run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout, rest stderr")
    ap.add_argument("--devices-worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.batch_base < 2 or a.max_batch < 1 or a.repeats < 1:
        ap.error("--batch-base must be >= 2, --max-batch and --repeats >= 1")
    return a


def main(argv=None):
    a = _args(argv)
    # Before any JAX computation: every core as the CLI does, or the worker's count.
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    if not _listening:  # once per process (the tests call main more than once)
        jax.monitoring.register_event_duration_secs_listener(_on_event)
        _listening.append(True)
    params = railjax.load_preset()
    if a.devices_worker:
        row = _measure(params, a, members=a.device_batch, chunk=a.device_chunk,
                       length_m=a.length_m)  # fmt: skip
        print(json.dumps({"devices": jax.local_device_count(), **row}))
        return

    load = [os.getloadavg()]
    head = {
        "device": f"{_cpu_name()}, {os.cpu_count()} cores, {jax.default_backend()}",
        "jax_version": jax.__version__,
        "host_devices": jax.local_device_count(),
        "speed_kmh": a.speed_kmh,
        "lead_in_m": a.lead_in_m,
        "creep_law": a.creep_law,
        "repeats": a.repeats,
    }
    _log(f"# scaling: {head['device']}, {head['host_devices']} devices, jax {jax.__version__}")
    batch = []
    for n in _batch_sizes(a):
        batch.append(_measure(params, a, members=n, chunk=n, length_m=a.length_m))
        _log(f"batch {n}: {batch[-1]['us_per_traj_step']:.2f} us per trajectory-step")
    devices = _devices_table(a)
    length = []
    for L in a.lengths_m:
        length.append(_measure(params, a, members=a.length_batch, chunk=a.length_batch,
                               length_m=L, fresh=True))  # fmt: skip
        _log(f"length {L:g} m: {length[-1]['us_per_traj_m']:.2f} us per trajectory-metre")
    load.append(os.getloadavg())
    out = {**head, "load_avg": load, "batch": batch, "devices": devices, "length": length}
    if length:
        out["length_fit"] = _length_fit(length)
    if a.json:
        print(json.dumps(out))
    _tables(out, sys.stderr if a.json else sys.stdout)


def _tables(o, f):
    def p(*s):
        print(*s, file=f)

    p(f"\n{o['device']}, {o['host_devices']} XLA host devices, JAX {o['jax_version']}, "
      f"{o['speed_kmh']:g} km/h, {o['creep_law']}, median of {o['repeats']}; load average "
      f"{o['load_avg'][0][0]:.1f} before, {o['load_avg'][-1][0]:.1f} after\n")  # fmt: skip
    p("| members | chunk | steps | compile s | run s | traj·sim-s per s | µs per traj-step |")
    p("|---|---|---|---|---|---|---|")
    for r in o["batch"]:
        p(f"| {r['members']} | {r['chunk']} | {r['steps']} | {r['compile_s']:.1f} | "
          f"{r['run_s']:.3g} | {r['traj_sim_s_per_s']:.3g} | "
          f"{r['us_per_traj_step']:.3g} |")  # fmt: skip
    if o["devices"]:
        p("\n| host devices | members | chunk | run s | traj·sim-s per s | µs per traj-step | "
          "speed-up |")  # fmt: skip
        p("|---|---|---|---|---|---|---|")
        for r in o["devices"]:
            p(f"| {r['devices']} | {r['members']} | {r['chunk']} | {r['run_s']:.3g} | "
              f"{r['traj_sim_s_per_s']:.3g} | {r['us_per_traj_step']:.3g} | "
              f"{r['speedup']:.2f} |")  # fmt: skip
    if o["length"]:
        p("\n| length m | lead-in + length m | steps | compile s | run s | µs per traj-metre | "
          "µs per traj-step |")  # fmt: skip
        p("|---|---|---|---|---|---|---|")
        for r in o["length"]:
            p(f"| {r['length_m']:g} | {r['distance_m']:g} | {r['steps']} | "
              f"{r['compile_s']:.1f} | {r['run_s']:.3g} | {r['us_per_traj_m']:.3g} | "
              f"{r['us_per_traj_step']:.3g} |")  # fmt: skip
        fit = o["length_fit"]
        if "fixed_s" in fit:
            p(f"\nfit: run s = {fit['fixed_s']:.3g} s + {fit['us_per_traj_m_marginal']:.3g} µs "
              f"per trajectory-metre (worst residual {fit['max_rel_residual']:.1%}); compile "
              f"{fit['compile_min_s']:.1f}-{fit['compile_max_s']:.1f} s")  # fmt: skip


if __name__ == "__main__":
    main()
