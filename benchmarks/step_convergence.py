"""Convergence study of the fixed step: RK4 at several distance steps against adaptive Dopri8.

For the lowest and highest speed of the paper's study (100 and 200 km/h), one QN2 track, the
floor accelerations and wheelset displacements of RK4 runs at steps ``step_m`` are compared with
an adaptive float64 Dopri8 reference (rtol 1e-10) on the same save grid. Printed: the relative
error of the max and rms of the floor acceleration (the paper's quantities), the worst
instantaneous acceleration error relative to the range, and the wall time per run.

    python benchmarks/step_convergence.py [--length-m 300] [--steps 0.08 0.04 0.02 0.01]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import numpy as np

import railjax
from railjax.common.units import kmh_to_ms
from railjax.model.spectrum import quality_sigma
from railjax.model.track import sample_alignment
from railjax.solve.reference import simulate_adaptive
from railjax.solve.simulate import simulate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length-m", type=float, default=300.0)
    ap.add_argument("--lead-in-m", type=float, default=100.0)
    ap.add_argument("--speeds-kmh", type=float, nargs="+", default=[100.0, 200.0])
    ap.add_argument("--steps", type=float, nargs="+", default=[0.08, 0.04, 0.02, 0.01])
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)

    # Before any JAX computation; RAILJAX_HOST_DEVICES=1 compares with one device.
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    dist = a.lead_in_m + a.length_m
    track = sample_alignment(
        jax.random.key(a.seed),
        quality_sigma("QN2", 200.0),
        length_m=max(dist + 20.0, 100.0),
        dx_m=0.25,
    )
    print(
        f"# step convergence, CPU: {platform.processor() or platform.machine()}, "
        f"jax {jax.__version__}, devices {jax.devices()}"
    )
    print("| speed km/h | step m | dt ms | max err % | rms err % | worst inst. err % | s/run |")
    print("|---|---|---|---|---|---|---|")
    save_m = max(a.steps)  # every step size saves on this distance grid (steps divide it)
    for v in a.speeds_kmh:

        def run(h, v=v):
            return simulate(
                params,
                track,
                v,
                length_m=a.length_m,
                lead_in_m=a.lead_in_m,
                step_m=h,
                save_spacing_m=save_m,
            )

        times = run(max(a.steps)).series.time
        t0 = time.perf_counter()
        ref = simulate_adaptive(params, track, v, times, rtol=1e-10, atol=1e-13)
        t_ref = time.perf_counter() - t0
        mask = ref.distance >= a.lead_in_m
        ref_a = ref.acc[mask]
        ref_max, ref_rms = np.abs(ref_a).max(0), np.sqrt((ref_a**2).mean(0))
        for h in a.steps:
            run(h)  # compile
            t0 = time.perf_counter()
            r = run(h)
            wall = time.perf_counter() - t0
            assert np.allclose(r.series.time, times, rtol=1e-12, atol=1e-12)
            acc = r.series.acc[mask]
            e_max = np.abs(np.abs(acc).max(0) - ref_max).max() / ref_max.min() * 100
            e_rms = np.abs(np.sqrt((acc**2).mean(0)) - ref_rms).max() / ref_rms.min() * 100
            e_inst = np.abs(acc - ref_a).max() / np.abs(ref_a).max() * 100
            dt_ms = h / kmh_to_ms(v) * 1e3
            print(
                f"| {v:g} | {h:g} | {dt_ms:.3f} | {e_max:.2e} | {e_rms:.2e} | {e_inst:.2e} "
                f"| {wall:.2f} |"
            )
        print(f"(adaptive Dopri8 reference at {v:g} km/h: {t_ref:.1f} s)")


if __name__ == "__main__":
    main()
