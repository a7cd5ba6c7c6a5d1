"""Throughput of batched sweeps against the same model through scipy's solve_ivp, one process.

Prints compile time, run time, runs/s, simulated km/s and microseconds per trajectory-step of
``railjax.sweep`` (fixed-step RK4, vmapped, chunked), and the same per-run figures for the
baseline a user would otherwise write: ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6) calling the
jitted vector field of one run; plus the ratio of the two per simulated km.

    python benchmarks/throughput.py [--seeds 32] [--length-m 500] [--baseline-length-m 60]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import railjax
from railjax import conventions as cv
from railjax.dynamics import make_vector_field, prepare
from railjax.engine import sweep
from railjax.track import quality_sigma, sample_alignment
from railjax.units import kmh_to_ms


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--speeds-kmh", type=float, nargs="+", default=[100.0, 200.0])
    ap.add_argument("--length-m", type=float, default=500.0)
    ap.add_argument("--chunk-size", type=int, default=64)
    ap.add_argument("--baseline-length-m", type=float, default=60.0)
    a = ap.parse_args(argv)

    # Before any JAX computation; RAILJAX_HOST_DEVICES=1 compares with one device.
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    cpu = platform.processor() or platform.machine()
    print(f"# throughput: {cpu}, {os.cpu_count()} cores, jax {jax.__version__} {jax.devices()}")

    kw = dict(
        speeds_kmh=a.speeds_kmh,
        qualities=("QN2",),
        n_seeds=a.seeds,
        length_m=a.length_m,
        chunk_size=a.chunk_size,
    )
    t0 = time.perf_counter()
    res = sweep(params, **kw)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = sweep(params, seed0=1000, **kw)
    t_run = time.perf_counter() - t0
    n_runs = res.metrics.status.size
    steps = res.plan.n_steps
    km = n_runs * res.plan.distance_m / 1e3
    us_traj_step = t_run / (n_runs * steps) * 1e6
    print(f"railjax sweep: {n_runs} runs x {steps} steps ({res.plan.distance_m:g} m each)")
    print(
        f"  compile+first run {t_first:.1f} s, run {t_run:.2f} s, {n_runs / t_run:.1f} runs/s, "
        f"{km / t_run:.2f} km/s, {us_traj_step:.2f} us per trajectory-step"
    )

    # Baseline: scipy solve_ivp on one run, same vector field (jitted), shorter stretch.
    v = kmh_to_ms(a.speeds_kmh[0])
    dist = a.baseline_length_m
    sigma = quality_sigma("QN2", 200.0)
    track_m = max(dist + 30.0, 100.0)
    track = sample_alignment(jax.random.key(0), sigma, length_m=track_m, dx_m=0.25)
    f = jax.jit(make_vector_field())
    args = (prepare(params), track, jnp.asarray(v))
    f(0.0, jnp.zeros(cv.N_STATE), args).block_until_ready()
    t0 = time.perf_counter()
    sol = solve_ivp(
        lambda t, y: np.asarray(f(t, jnp.asarray(y), args)),
        (0.0, dist / v),
        np.zeros(cv.N_STATE),
        method="RK45",
        rtol=1e-6,
        atol=1e-9,
    )
    t_base = time.perf_counter() - t0
    base_s_per_km = t_base / (dist / 1e3)
    ours_s_per_km = t_run / km
    print(
        f"scipy solve_ivp RK45 (1 run, {dist:g} m at {a.speeds_kmh[0]:g} km/h): {t_base:.2f} s, "
        f"{sol.nfev} evaluations, {base_s_per_km:.1f} s per simulated km"
    )
    print(f"ratio (scipy s/km) / (railjax s/km): {base_s_per_km / ours_s_per_km:.0f}x")


if __name__ == "__main__":
    main()
