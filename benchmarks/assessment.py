"""Cost of the assessment by the standards in the time loop, and its memory against the length.

(a) Time: the same sweep (metrics only, no series) with and without ``assess=True``, compiled
once each (timed apart), then run interleaved ``--repeats`` times on new seeds; the medians and
their ratio are printed. (b) Memory: XLA's temporaries of one compiled sweep chunk that assesses
in its loop, at each of ``--lengths-m``, against the same chunk keeping series on the default
0.25 m grid (what assessing stored series needs).

    python benchmarks/assessment.py [--seeds 16] [--length-m 1000] [--lengths-m 500 2000 8000]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import railjax
from railjax.model.dynamics import prepare
from railjax.model.options import ModelOptions
from railjax.model.trackspec import TrackSpec
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.simulate import sweep_chunk
from railjax.solve.sweep import sweep


def _temp_bytes(params, config: RunConfig, speed_kmh: float, n_members: int) -> int:
    plan = make_plan(config, params, speed_kmh)
    args = (
        jnp.arange(n_members),
        jnp.full(n_members, 1e-3),
        jnp.full(n_members, speed_kmh),
        jnp.full(n_members, 4.4),
    )
    compiled = sweep_chunk.lower(plan, TrackSpec(), prepare(params), *args).compile()
    return int(compiled.memory_analysis().temp_size_in_bytes)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--length-m", type=float, default=1000.0)
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--lengths-m", type=float, nargs="+", default=[500.0, 2000.0, 8000.0])
    ap.add_argument("--memory-members", type=int, default=4)
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    a = ap.parse_args(argv)

    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    options = ModelOptions(creep_law=a.creep_law)
    hw = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    kw = dict(speeds_kmh=[a.speed_kmh], n_seeds=a.seeds, length_m=a.length_m, options=options)

    compile_s, times = {}, {"plain": [], "assess": []}
    for name, on in (("plain", False), ("assess", True)):
        t0 = time.perf_counter()
        sweep(params, assess=on, **kw)
        compile_s[name] = time.perf_counter() - t0
    for rep in range(a.repeats):  # interleaved: the machine's drift hits both alike
        for name, on in (("plain", False), ("assess", True)):
            t0 = time.perf_counter()
            res = sweep(params, assess=on, seed0=1000 + rep * a.seeds, **kw)
            times[name].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}

    rows = []
    for length in a.lengths_m:
        base = RunConfig(length_m=length, options=options)
        assess_cfg = RunConfig(length_m=length, options=options, assess=True)
        series_cfg = RunConfig(length_m=length, options=options, save_spacing_m=0.25)
        n = a.memory_members
        rows.append(
            {
                "length_m": length,
                "plain_temp_bytes": _temp_bytes(params, base, a.speed_kmh, n),
                "assess_temp_bytes": _temp_bytes(params, assess_cfg, a.speed_kmh, n),
                "series_temp_bytes": _temp_bytes(params, series_cfg, a.speed_kmh, n),
            }
        )
    out = {
        "hardware": hw,
        "jax_version": jax.__version__,
        "devices": len(jax.local_devices()),
        "speed_kmh": a.speed_kmh,
        "seeds": a.seeds,
        "length_m": a.length_m,
        "step_m": res.plan.step_m,
        "creep_law": a.creep_law,
        "compile_s": compile_s,
        "run_s": med,
        "time_ratio": med["assess"] / med["plain"],
        "memory_members": a.memory_members,
        "memory": rows,
    }
    if a.json:
        print(json.dumps(out))
        return
    print(f"# assessment in the time loop: {hw}, jax {jax.__version__}")
    print(f"{a.seeds} seeds x {a.length_m:g} m at {a.speed_kmh:g} km/h ({a.creep_law}):")
    c_plain, c_assess = compile_s["plain"], compile_s["assess"]
    print(f"  compile plain {c_plain:.1f} s, with assessment {c_assess:.1f} s")
    print(f"  run plain {med['plain']:.2f} s, with assessment {med['assess']:.2f} s "
          f"(ratio {out['time_ratio']:.3f})")  # fmt: skip
    print(f"XLA temporaries of one chunk of {a.memory_members} members [MB]:")
    print("| length [m] | metrics only | + assessment | series kept (0.25 m) |")
    print("|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['length_m']:g} | {r['plain_temp_bytes'] / 1e6:.2f} | "
            f"{r['assess_temp_bytes'] / 1e6:.2f} | {r['series_temp_bytes'] / 1e6:.2f} |"
        )


if __name__ == "__main__":
    main()
