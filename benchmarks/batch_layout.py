"""Batch-first against batch-last time-loop carry of one compiled chunk, interleaved, one process.

The engine's chunk (:data:`railjax.solve.simulate.sweep_chunk`) is ``vmap`` over members of
:func:`railjax.solve.integrate.integrate`: the time loop's carry (state and running metrics) has the
batch axis first, ``(B, 38)``. Two variants with the time loop written outside the ``vmap``, a
``lax.scan`` over all steps whose body is one step (:func:`railjax.solve.integrate._step_function`,
the very code the engine runs) vmapped over the members:

* ``outer_first``: the carry batch-first, ``vmap(..., in_axes=0, out_axes=0)`` (the control: same
  loop structure as ``outer_last``, same layout as the engine);
* ``outer_last``: the carry batch-last, ``(38, B)``, ``vmap(..., in_axes=-1, out_axes=-1)``.

All three run metrics-only chunks of ``--chunks`` members (QN2 tracks synthesised from seeds in
the call, Polach, exact flange, the default step at ``--speed-kmh``) on every host device (the
batch axis sharded, as the engine shards it); ``--repeats`` rounds with the variants interleaved
inside each round, median, ratio to the engine; also the process's CPU time of each run
(``time.process_time``, all threads), which a machine shared with other jobs inflates less
than the wall time. Each variant's metrics are checked against the
engine's (largest relative difference).

    python benchmarks/batch_layout.py [--json] [--chunks 64 256] [--length-m 300]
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
from railjax.common.units import kmh_to_ms
from railjax.model import conventions as cv
from railjax.model.dynamics import prepare
from railjax.model.options import ModelOptions
from railjax.model.spectrum import quality_sigma
from railjax.model.trackspec import TrackSpec
from railjax.solve.integrate import _finish_metrics, _step_function, _zero_accumulator
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.simulate import batch_sharding, sweep_chunk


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


def _outer(plan, spec, model, seeds, sigmas_m, speeds_kmh, *, axis: int):
    """Metrics of the members, the time loop outside a per-step ``vmap`` on batch axis ``axis``."""
    length = plan.track_length_m
    tracks = jax.vmap(lambda s, sg: spec.sample(jax.random.key(s), sg, length))(seeds, sigmas_m)
    speeds = kmh_to_ms(speeds_kmh)
    b = seeds.shape[0]
    sharding = batch_sharding()

    def batched(a):  # one leaf of the carry with the batch axis at ``axis``
        a = jnp.broadcast_to(a, (b,) + a.shape)
        a = jnp.moveaxis(a, 0, axis)
        if sharding is not None:  # the batch axis split over the devices, as the inputs are
            spec_ = [None] * a.ndim
            spec_[axis] = "batch"
            ps = jax.sharding.PartitionSpec(*spec_)
            a = jax.lax.with_sharding_constraint(a, jax.sharding.NamedSharding(sharding.mesh, ps))
        return a

    carry = jax.tree_util.tree_map(batched, (jnp.zeros(cv.N_STATE), _zero_accumulator()))

    def member(c, k, tr, v):
        return _step_function(plan, model, tr, v, None)(c, k)[0]

    def body(c, k):
        step = jax.vmap(member, in_axes=(axis, None, 0, 0), out_axes=axis)
        return step(c, k, tracks, speeds), None

    (_, acc), _ = jax.lax.scan(body, carry, jnp.arange(plan.n_steps))
    return jax.vmap(_finish_metrics, in_axes=axis)(acc)


_outer_jit = jax.jit(_outer, static_argnames=("plan", "spec", "axis"))


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, nargs="+", default=[64, 256])
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--length-m", type=float, default=300.0, help="evaluated length [m]")
    ap.add_argument("--lead-in-m", type=float, default=100.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--creep-law", default="polach")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout, rest stderr")
    return ap.parse_args(argv)


def main(argv=None):
    a = _args(argv)
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    n_dev = jax.local_device_count()
    device = f"{_cpu_name()}, {os.cpu_count()} cores, {n_dev} XLA {jax.default_backend()} devices"
    config = RunConfig(
        length_m=a.length_m, lead_in_m=a.lead_in_m, options=ModelOptions(creep_law=a.creep_law)
    )
    plan = make_plan(config, params, [a.speed_kmh])
    spec, model = TrackSpec(), prepare(params)
    sigma = quality_sigma("QN2", 200.0)
    _log(f"# batch layout: {device}, jax {jax.__version__}; {plan.n_steps} steps per member")
    load_before = os.getloadavg()

    variants = {
        "engine": lambda *x: sweep_chunk(plan, spec, model, *x),
        "outer_first": lambda *x: _outer_jit(plan, spec, model, *x, axis=0),
        "outer_last": lambda *x: _outer_jit(plan, spec, model, *x, axis=-1),
    }
    rows = []
    for chunk in a.chunks:
        chunk = -(-chunk // n_dev) * n_dev
        args = [jnp.arange(chunk), jnp.full(chunk, sigma), jnp.full(chunk, a.speed_kmh)]
        sharding = batch_sharding()
        if sharding is not None:
            args = jax.device_put(args, sharding)

        def run(name, args=args):
            out = variants[name](*args)
            return jax.tree_util.tree_map(np.asarray, out[0] if name == "engine" else out)

        first, results = {}, {}
        for name in variants:
            t0 = time.perf_counter()
            results[name] = run(name)
            first[name] = time.perf_counter() - t0
            _log(f"chunk {chunk} {name}: first call {first[name]:.1f} s")
        ref = results["engine"]
        diff = {}
        for name, res in results.items():
            worst = 0.0
            for field in ("acc_max", "acc_rms", "u_max", "sum_y_max", "y_over_q_max", "q_min"):
                x, y = getattr(res, field), getattr(ref, field)
                worst = max(worst, float(np.max(np.abs(x - y) / np.maximum(np.abs(y), 1e-300))))
            same = np.array_equal(res.status, ref.status)
            diff[name] = {"max_rel_diff": worst, "same_status": bool(same)}
        walls, cpus = {name: [] for name in variants}, {name: [] for name in variants}
        for r in range(a.repeats):
            for name in variants:
                c0, t0 = time.process_time(), time.perf_counter()
                run(name)
                walls[name].append(time.perf_counter() - t0)
                cpus[name].append(time.process_time() - c0)
            _log(f"chunk {chunk} repeat {r + 1}/{a.repeats}: " + ", ".join(
                f"{name} {w[-1]:.2f} s" for name, w in walls.items()))  # fmt: skip
        base = float(np.median(walls["engine"]))
        for name in variants:
            med = float(np.median(walls[name]))
            # Per-round ratio to the engine, median: steadier than the ratio of medians.
            per_round = np.median(np.array(walls[name]) / np.array(walls["engine"]))
            cpu = float(np.median(cpus[name]))
            cpu_ratio = np.median(np.array(cpus[name]) / np.array(cpus["engine"]))
            rows.append({
                "chunk": chunk,
                "variant": name,
                "first_call_s": first[name],
                "run_s": med,
                "run_s_all": walls[name],
                "us_per_traj_step": med / (chunk * plan.n_steps) * 1e6,
                "time_vs_engine": med / base,
                "time_vs_engine_per_round": float(per_round),
                "cpu_s": cpu,
                "cpu_s_all": cpus[name],
                "cpu_vs_engine_per_round": float(cpu_ratio),
                **diff[name],
            })  # fmt: skip
    out = {
        "device": device,
        "jax_version": jax.__version__,
        "speed_kmh": a.speed_kmh,
        "step_m": plan.step_m,
        "steps_per_traj": plan.n_steps,
        "repeats": a.repeats,
        "load_avg_before_after": [load_before, os.getloadavg()],
        "rows": rows,
    }
    if a.json:
        print(json.dumps(out))
    _table(out, sys.stderr if a.json else sys.stdout)


def _table(o, out):
    def p(*s):
        print(*s, file=out)

    p(f"# batch layout: {o['device']}, jax {o['jax_version']}")
    p(
        f"{o['steps_per_traj']} steps of {o['step_m']:g} m at {o['speed_kmh']:g} km/h per member, "
        f"median of {o['repeats']} interleaved rounds"
    )
    p(
        "| chunk | variant | run s | µs/traj-step | time ÷ engine | per round | CPU s | "
        "CPU ÷ engine | max rel diff |"
    )
    p("|---|---|---|---|---|---|---|---|---|")
    for r in o["rows"]:
        p(
            f"| {r['chunk']} | {r['variant']} | {r['run_s']:.3g} | {r['us_per_traj_step']:.3g} | "
            f"{r['time_vs_engine']:.3f} | {r['time_vs_engine_per_round']:.3f} | "
            f"{r['cpu_s']:.3g} | {r['cpu_vs_engine_per_round']:.3f} | "
            f"{r['max_rel_diff']:.1e} |"
        )


if __name__ == "__main__":
    main()
