"""Chunk size of a long sweep: time, XLA memory and process memory per chunk size, one process.

One metrics-only :func:`railjax.solve.sweep.sweep` (its defaults: Polach creep, exact flange, the
default step, QN2 tracks synthesised from seeds inside the compiled call, every host device) of
``--members`` members x (``--lead-in-m`` + ``--length-m``) at ``--speed-kmh``, run with each of
``--chunks`` as ``chunk_size``. The first call of each chunk size (compile + run) is timed apart;
then ``--repeats`` rounds, the chunk sizes interleaved inside each round (so that the load of a
shared machine hits them alike), median and ratio to the first chunk size (also the median of
the per-round ratios, and the same for the process's CPU time, ``time.process_time``, which the
other jobs of a shared machine inflate less than the wall time). Memory per chunk size:
XLA's figures of the compiled chunk (temporaries, arguments, outputs) and, with ``--rss`` (default),
the resident memory of a fresh subprocess that runs the same sweep once (its growth from before
the sweep to after it, and the process's peak).

    python benchmarks/chunk_size.py [--json] [--members 512] [--chunks 32 64 128 256]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import railjax
from railjax.model.dynamics import prepare
from railjax.model.spectrum import quality_sigma
from railjax.model.trackspec import TrackSpec
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.simulate import batch_sharding, sweep_chunk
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


def _rss_bytes() -> int:
    """Resident memory now [B] (Linux), else the peak."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return _peak_rss_bytes()


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=512)
    ap.add_argument("--chunks", type=int, nargs="+", default=[32, 64, 128, 256])
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--length-m", type=float, default=300.0, help="evaluated length [m]")
    ap.add_argument("--lead-in-m", type=float, default=100.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--creep-law", default="polach")
    ap.add_argument("--rss", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--rss-worker", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout, rest stderr")
    return ap.parse_args(argv)


def _config(a) -> RunConfig:
    from railjax.model.options import ModelOptions

    return RunConfig(
        length_m=a.length_m, lead_in_m=a.lead_in_m, options=ModelOptions(creep_law=a.creep_law)
    )


def _run(params, a, chunk):
    res = sweep(params, speeds_kmh=[a.speed_kmh], n_seeds=a.members, config=_config(a),
                chunk_size=chunk)  # fmt: skip
    return res.metrics


def _xla_memory(params, a, chunk) -> dict:
    """XLA's memory figures of the compiled chunk (as the sweep pads and shards it)."""
    n_dev = jax.local_device_count()
    chunk = -(-min(chunk, a.members) // n_dev) * n_dev
    plan = make_plan(_config(a), params, [a.speed_kmh])
    sigma = quality_sigma("QN2", 200.0)
    args = [jnp.arange(chunk), jnp.full(chunk, sigma), jnp.full(chunk, a.speed_kmh)]
    sharding = batch_sharding()
    if sharding is not None:
        args = jax.device_put(args, sharding)
    mem = sweep_chunk.lower(plan, TrackSpec(), prepare(params), *args).compile().memory_analysis()
    return {
        "temp_bytes": int(mem.temp_size_in_bytes),
        "argument_bytes": int(mem.argument_size_in_bytes),
        "output_bytes": int(mem.output_size_in_bytes),
    }


def _rss_worker(params, a) -> None:
    before = _rss_bytes()
    _run(params, a, a.rss_worker)
    after = _rss_bytes()
    print(json.dumps({"rss_before_bytes": before, "rss_after_bytes": after,
                      "rss_peak_bytes": _peak_rss_bytes()}))  # fmt: skip


def _rss_of(argv, chunk) -> dict:
    """Peak RSS of a fresh process running the sweep once with ``chunk``."""
    cmd = [sys.executable, os.path.abspath(__file__), *argv, "--rss-worker", str(chunk)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["rss_growth_bytes"] = out["rss_after_bytes"] - out["rss_before_bytes"]
    return out


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    a = _args(argv)
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    if a.rss_worker:
        return _rss_worker(params, a)
    n_dev = jax.local_device_count()
    device = f"{_cpu_name()}, {os.cpu_count()} cores, {n_dev} XLA {jax.default_backend()} devices"
    plan = make_plan(_config(a), params, [a.speed_kmh])
    steps = plan.n_steps
    _log(f"# chunk size: {device}, jax {jax.__version__}; {a.members} members x {steps} steps")
    load_before = os.getloadavg()

    first, ref = {}, None
    for c in a.chunks:
        t0 = time.perf_counter()
        res = _run(params, a, c)
        first[c] = time.perf_counter() - t0
        _log(f"chunk {c}: first call {first[c]:.1f} s")
        # Same members, same numerics: only the batching differs.
        if ref is None:
            ref = res
        else:
            diff = float(np.max(np.abs(res.acc_rms - ref.acc_rms)))
            assert diff <= 1e-12 * float(np.max(np.abs(ref.acc_rms))), diff

    walls, cpus = {c: [] for c in a.chunks}, {c: [] for c in a.chunks}
    for r in range(a.repeats):
        for c in a.chunks:
            c0, t0 = time.process_time(), time.perf_counter()
            _run(params, a, c)
            walls[c].append(time.perf_counter() - t0)
            cpus[c].append(time.process_time() - c0)
        _log(
            f"repeat {r + 1}/{a.repeats}: "
            + ", ".join(f"{c}: {walls[c][-1]:.2f} s" for c in a.chunks)
        )
    load_after = os.getloadavg()

    base = float(np.median(walls[a.chunks[0]]))
    rows = []
    for c in a.chunks:
        med = float(np.median(walls[c]))
        row = {
            "chunk": c,
            "n_chunks": -(-a.members // c),
            "first_call_s": first[c],
            "run_s": med,
            "run_s_all": walls[c],
            "us_per_traj_step": med / (a.members * steps) * 1e6,
            "time_vs_first": med / base,
            "time_vs_first_per_round": float(
                np.median(np.array(walls[c]) / np.array(walls[a.chunks[0]]))
            ),
            "cpu_s": float(np.median(cpus[c])),
            "cpu_s_all": cpus[c],
            "cpu_vs_first_per_round": float(
                np.median(np.array(cpus[c]) / np.array(cpus[a.chunks[0]]))
            ),
            "chunk_s": med / -(-a.members // c),
            "xla": _xla_memory(params, a, c),
        }
        if a.rss:
            row["rss"] = _rss_of(argv, c)
        rows.append(row)
    out = {
        "device": device,
        "jax_version": jax.__version__,
        "members": a.members,
        "speed_kmh": a.speed_kmh,
        "step_m": plan.step_m,
        "steps_per_traj": steps,
        "repeats": a.repeats,
        "load_avg_before_after": [load_before, load_after],
        "rows": rows,
    }
    if a.json:
        print(json.dumps(out))
    _table(out, sys.stderr if a.json else sys.stdout)


def _table(o, out):
    def p(*s):
        print(*s, file=out)

    p(f"# chunk size: {o['device']}, jax {o['jax_version']}")
    p(
        f"{o['members']} members x {o['steps_per_traj']} steps of {o['step_m']:g} m at "
        f"{o['speed_kmh']:g} km/h, median of {o['repeats']} interleaved rounds"
    )
    p(
        "| chunk | chunks | run s | µs/traj-step | time ÷ first (per round) | CPU s | "
        "CPU ÷ first (per round) | XLA temp MB | RSS growth MB | peak RSS MB |"
    )
    p("|---|---|---|---|---|---|---|---|---|---|")
    for r in o["rows"]:
        rss = r.get("rss")
        rss = "– | –" if rss is None else (
            f"{rss['rss_growth_bytes'] / 1e6:.0f} | {rss['rss_peak_bytes'] / 1e6:.0f}"
        )  # fmt: skip
        p(
            f"| {r['chunk']} | {r['n_chunks']} | {r['run_s']:.3g} | {r['us_per_traj_step']:.3g} | "
            f"{r['time_vs_first']:.3f} ({r['time_vs_first_per_round']:.3f}) | {r['cpu_s']:.3g} | "
            f"{r['cpu_vs_first_per_round']:.3f} | {r['xla']['temp_bytes'] / 1e6:.2f} | {rss} |"
        )


if __name__ == "__main__":
    main()
