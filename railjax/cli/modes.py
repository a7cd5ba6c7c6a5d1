"""``railjax modes``: modes of the linearised car at given speeds, and its linear critical speed."""

from __future__ import annotations

import argparse
from pathlib import Path

from railjax.cli._common import (
    CliError,
    add_vehicle_arguments,
    log,
    print_json,
    save_figure,
    vehicle_params,
)
from railjax.errors import ConfigError
from railjax.units import SPEED_MAX_KMH, SPEED_MIN_KMH, check_speeds_kmh


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``modes`` sub-command."""
    p = subparsers.add_parser(
        "modes",
        help="natural frequencies, damping ratios and critical speed of the linearised car",
        description=(
            "Linearise the model (linear Kalker creep, centred wheelsets, zero track) at each "
            "speed and report the oscillatory modes: damped frequency |Im lam|/2pi, damping ratio "
            "-Re lam/|lam| and the dominant body/DOF by kinetic energy. Also the linear critical "
            f"speed, searched from {SPEED_MIN_KMH:g} to {SPEED_MAX_KMH:g} km/h."
        ),
    )
    p.add_argument(
        "--speed-kmh", type=float, nargs="+", default=[100.0, 200.0], metavar="V",
        help=f"speeds [km/h], each in [{SPEED_MIN_KMH:g}, {SPEED_MAX_KMH:g}] (default: 100 200)",
    )  # fmt: skip
    add_vehicle_arguments(p)
    p.add_argument("--plot", type=Path, default=None, help="write a Campbell diagram (.png)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(run=run)
    return p


def _check_args(args) -> None:
    try:
        check_speeds_kmh(args.speed_kmh, name="--speed-kmh")
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise CliError(f"--plot must end in .png, got {args.plot.name!r}")


def _write_campbell(path: Path, params, speeds_kmh, crit) -> None:
    """The Campbell diagram over the requested speeds widened to 20-300 km/h, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from railjax.modes import modes_vs_speed
    from railjax.plotting import plot_campbell

    # The Campbell diagram needs more than the requested speeds to show trends.
    lo, hi = float(min(speeds_kmh.min(), 20.0)), float(max(speeds_kmh.max(), 300.0))
    curve = modes_vs_speed(params, np.linspace(lo, min(hi, SPEED_MAX_KMH), 60))
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True, layout="constrained")
    plot_campbell(curve, axes=axes)
    if crit.found:
        for ax in axes:
            ax.axvline(crit.speed_kmh, color="r", ls="--", lw=0.8)
    save_figure(fig, path)


def _json_doc(speeds_kmh, result, crit) -> dict:
    """The ``--json`` object."""
    return {
        "speed_kmh": speeds_kmh.tolist(),
        "modes": [ms.records() for ms in result.mode_sets],
        "max_real_part": [ms.max_real_part for ms in result.mode_sets],
        "critical_speed_kmh": crit.speed_kmh if crit.found or crit.unstable_at_v_min else None,
        "critical_mode": crit.mode or None,
        "critical_frequency_hz": crit.frequency_hz if crit.found else None,
        "unstable_at_search_start": crit.unstable_at_v_min,
        "critical_search_kmh": [crit.v_min_kmh, crit.v_max_kmh],
        "creep_law": "kalker",
    }


def _print_text(result, crit) -> None:
    """The mode tables and the critical speed, for reading."""
    for ms in result.mode_sets:
        print(ms.table())
        print()
    lo_kmh, hi_kmh = crit.v_min_kmh, crit.v_max_kmh
    if crit.unstable_at_v_min:
        print(f"linear critical speed: unstable already at {lo_kmh:g} km/h ({crit.mode})")
    elif crit.found:
        print(
            f"linear critical speed: {crit.speed_kmh:.1f} km/h "
            f"({crit.mode}, {crit.frequency_hz:.2f} Hz)"
        )
    else:
        print(f"linear critical speed: none in {lo_kmh:g}-{hi_kmh:g} km/h (stable)")


def run(args) -> int:
    """Execute ``railjax modes``; returns the exit status."""
    _check_args(args)
    import numpy as np

    from railjax import modes as M

    params = vehicle_params(args)

    speeds_kmh = np.asarray(args.speed_kmh, dtype=float)
    log(f"linearising at {len(speeds_kmh)} speed(s)")
    result = M.modes_vs_speed(params, speeds_kmh)
    log("searching the linear critical speed")
    crit = M.find_critical_speed(params)
    if args.plot is not None:
        _write_campbell(args.plot, params, speeds_kmh, crit)
    if args.json:
        print_json(_json_doc(speeds_kmh, result, crit))
    else:
        _print_text(result, crit)
    return 0
