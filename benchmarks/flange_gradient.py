"""Is the gradient usable through the exact dead-band flange? AD against central differences.

The tuning objective (``railjax.studies.tune``: mean over seeds of the worst-point rms floor
acceleration, here without the stability penalty) on QN2 track at 200 km/h, where the leading
wheelsets of every run reach the flange, with the exact flange (paper eq. (3), kinked at the half
clearance) and with the smooth softplus hinge. For each: the forward-mode gradient in the log
coordinates of ``c_yc`` and ``c_xc`` against central differences at several steps ``h``, and the
largest ``|u|`` per run (flange contact at 6 mm).

    python benchmarks/flange_gradient.py [--seeds 4] [--length-m 300] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys

import jax
import jax.numpy as jnp
import numpy as np

import railjax
from railjax.studies import objective as objective_mod


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--length-m", type=float, default=300.0)
    ap.add_argument("--steps-h", type=float, nargs="+", default=[1e-2, 1e-3, 1e-4, 1e-5])
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    rows = []
    for flange in ("exact", "smooth"):
        problem = railjax.tuning_problem(
            params, ["c_yc", "c_xc"], n_seeds=a.seeds, n_validation_seeds=1,
            objective=objective_mod.Objective(), length_m=a.length_m,
            options=railjax.ModelOptions(creep_law=a.creep_law, flange=flange),
        )  # fmt: skip
        members = problem.members(problem.seeds)
        loss = problem.compiled("loss")
        z = jnp.zeros(2)
        (_, aux), g = problem.compiled("value_and_grad", "forward")(z, members)
        g = np.asarray(g)
        row = {"flange": flange, "gradient": g.tolist(), "u_max_mm": float(aux["u_max_m"]) * 1e3,
               "checks": []}  # fmt: skip
        for h in a.steps_h:
            fd = np.array([(float(loss(z.at[i].add(h), members)[0])
                            - float(loss(z.at[i].add(-h), members)[0])) / (2 * h)
                           for i in range(2)])  # fmt: skip
            rel = np.abs(g - fd) / np.abs(fd)
            row["checks"].append(
                {"h": h, "finite_difference": fd.tolist(), "rel_err": rel.tolist()}
            )
            print(f"{flange}: h {h:g}: rel err {rel}", file=sys.stderr)
        rows.append(row)
    out = {
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "jax_version": jax.__version__,
        "seeds": a.seeds,
        "length_m": a.length_m,
        "creep_law": a.creep_law,
        "rows": rows,
    }
    if a.json:
        print(json.dumps(out))
        return
    print(f"# gradient through the flange: {a.seeds} seeds x {a.length_m:g} m, QN2, 200 km/h")
    print("| flange | max |u| mm | h | rel. err c_yc | rel. err c_xc |")
    print("|---|---|---|---|---|")
    for r in rows:
        for c in r["checks"]:
            e = c["rel_err"]
            print(f"| {r['flange']} | {r['u_max_mm']:.2f} | {c['h']:g} | {e[0]:.1e} | {e[1]:.1e} |")


if __name__ == "__main__":
    main()
