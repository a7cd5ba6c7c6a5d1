"""A parameter grid costs what a seed batch costs: the same members two ways, in one process.

(a) ``n_sets * n_seeds`` members as seeds of one parameter set; (b) ``n_sets`` parameter sets
(``c_yc`` x ``c_xc`` grid) x ``n_seeds`` seeds through ``sweep(vary=...)``. Both compile once
(timed apart), then run interleaved ``--repeats`` times; the medians and their ratio are printed.

    python benchmarks/parameter_sweep.py [--sets 8] [--seeds 8] [--length-m 500] [--json]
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
from railjax.solve.plan import RunConfig
from railjax.solve.sweep import sweep


def _grid(n_sets: int) -> dict:
    n_a = max(1, int(np.sqrt(n_sets)))
    while n_sets % n_a:
        n_a -= 1
    return {"c_yc": np.linspace(8e3, 30e3, n_a), "c_xc": np.linspace(15e3, 60e3, n_sets // n_a)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", type=int, default=8)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--length-m", type=float, default=500.0)
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chunk-size", type=int, default=64)
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    # Before any JAX computation; RAILJAX_HOST_DEVICES=1 compares with one device.
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    common = dict(
        speeds_kmh=[a.speed_kmh],
        config=RunConfig(length_m=a.length_m, options=railjax.ModelOptions(creep_law=a.creep_law)),
        chunk_size=a.chunk_size,
    )
    runs = {
        "seeds": lambda s0: sweep(params, n_seeds=a.sets * a.seeds, seed0=s0, **common),
        "grid": lambda s0: sweep(params, n_seeds=a.seeds, seed0=s0, vary=_grid(a.sets), **common),
    }
    compile_s, times = {}, {k: [] for k in runs}
    for name, run in runs.items():
        t0 = time.perf_counter()
        res = run(0)
        compile_s[name] = time.perf_counter() - t0
        assert res.metrics.status.size == a.sets * a.seeds
    for r in range(a.repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run(100 + r)
            times[name].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    out = {
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"{jax.local_device_count()} XLA devices",
        "jax_version": jax.__version__,
        "members": a.sets * a.seeds,
        "length_m": a.length_m,
        "creep_law": a.creep_law,
        "first_call_s": compile_s,
        "run_s": med,
        "ratio_grid_vs_seeds": med["grid"] / med["seeds"],
    }
    if a.json:
        print(json.dumps(out))
        return
    print(f"# parameter sweep vs seed batch: {out['device']}, jax {jax.__version__}")
    print(f"{out['members']} members x {a.length_m:g} m at {a.speed_kmh:g} km/h")
    for k in runs:
        print(f"  {k:5s}: first call {compile_s[k]:.1f} s, run {med[k]:.2f} s (median)")
    print(f"ratio grid / seeds: {out['ratio_grid_vs_seeds']:.3f}")


if __name__ == "__main__":
    main()
