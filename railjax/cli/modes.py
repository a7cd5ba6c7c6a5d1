"""``railjax modes``: modes of the linearised car at given speeds, and its linear critical speed."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from railjax.cli._common import CliError, add_vehicle_arguments, log, print_json, vehicle_params

_SPEED_MAX_KMH = 600.0  # same as railjax.modes.SPEED_MAX_KMH (not imported: keeps --help light)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``modes`` sub-command."""
    p = subparsers.add_parser(
        "modes",
        help="natural frequencies, damping ratios and critical speed of the linearised car",
        description=(
            "Linearise the model (linear Kalker creep, centred wheelsets, zero track) at each "
            "speed and report the oscillatory modes: damped frequency |Im lam|/2pi, damping ratio "
            "-Re lam/|lam| and the dominant body/DOF by kinetic energy. Also the linear critical "
            f"speed, searched from 5 to {_SPEED_MAX_KMH:g} km/h."
        ),
    )
    p.add_argument(
        "--speed-kmh", type=float, nargs="+", default=[100.0, 200.0], metavar="V",
        help=f"speeds [km/h], each in (0, {_SPEED_MAX_KMH:g}] (default: 100 200)",
    )  # fmt: skip
    add_vehicle_arguments(p)
    p.add_argument("--plot", type=Path, default=None, help="write a Campbell diagram (.png)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(run=run)
    return p


def _check_args(args) -> None:
    for v in args.speed_kmh:
        if not (math.isfinite(v) and 0.0 < v <= _SPEED_MAX_KMH):
            raise CliError(f"--speed-kmh must lie in (0, {_SPEED_MAX_KMH:g}] km/h, got {v:g}")
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise CliError(f"--plot must end in .png, got {args.plot.name!r}")


def run(args) -> int:
    """Execute ``railjax modes``; returns the exit status."""
    _check_args(args)
    import numpy as np

    from railjax import modes as M

    params = vehicle_params(args)

    speeds_kmh = np.asarray(args.speed_kmh, dtype=float)
    log(f"linearising at {len(speeds_kmh)} speed(s)")
    result = M.modes_vs_speed(params, speeds_kmh / 3.6)
    log("searching the linear critical speed")
    crit = M.find_critical_speed(params)

    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from railjax.plotting import plot_campbell

        # The Campbell diagram needs more than the requested speeds to show trends.
        lo, hi = float(min(speeds_kmh.min(), 20.0)), float(max(speeds_kmh.max(), 300.0))
        curve = M.modes_vs_speed(params, np.linspace(lo, min(hi, _SPEED_MAX_KMH), 60) / 3.6)
        fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True, layout="constrained")
        plot_campbell(curve, axes=axes)
        if crit.found:
            for ax in axes:
                ax.axvline(crit.speed_kmh, color="r", ls="--", lw=0.8)
        try:
            fig.savefig(args.plot, dpi=120)
        except OSError as exc:
            raise CliError(f"cannot write {args.plot}: {exc.strerror or exc}") from None
        finally:
            plt.close(fig)
        log(f"wrote {args.plot}")

    crit_kmh = crit.speed_kmh if crit.found or crit.unstable_at_v_min else None
    if args.json:
        print_json(
            {
                "speed_kmh": speeds_kmh.tolist(),
                "modes": [ms.records() for ms in result.mode_sets],
                "max_real_part": [ms.max_real_part for ms in result.mode_sets],
                "critical_speed_kmh": crit_kmh,
                "critical_mode": crit.mode or None,
                "critical_frequency_hz": crit.frequency_hz if crit.found else None,
                "unstable_at_search_start": crit.unstable_at_v_min,
                "critical_search_kmh": [crit.v_min * 3.6, crit.v_max * 3.6],
                "creep_law": "kalker",
            }
        )
        return 0
    for ms in result.mode_sets:
        print(ms.table())
        print()
    lo_kmh, hi_kmh = crit.v_min * 3.6, crit.v_max * 3.6
    if crit.unstable_at_v_min:
        print(f"linear critical speed: unstable already at {lo_kmh:g} km/h ({crit.mode})")
    elif crit.found:
        print(
            f"linear critical speed: {crit.speed_kmh:.1f} km/h "
            f"({crit.mode}, {crit.frequency_hz:.2f} Hz)"
        )
    else:
        print(f"linear critical speed: none in {lo_kmh:g}-{hi_kmh:g} km/h (stable)")
    return 0
