"""``railjax stability``: the bifurcation diagram on ideal track and the non-linear critical speed.

Runs every ``--speed-kmh`` x ``--amplitudes-mm`` member in one compiled program
(:func:`railjax.studies.stability.stability`), then a refinement batch below the first sustained
motion. ``--json`` prints ``nonlinear_critical_speed_kmh``, ``onset_bracket_kmh``,
``linear_critical_speed_kmh`` (same creep law), ``bifurcation`` (``"subcritical"`` or
``"supercritical"``, null without sustained motion), ``cycle`` (amplitude, frequency, outcome and
whether it reaches the flange, at the non-linear critical speed), ``runs`` (durations, windows, the
decay test) and ``members``, one record per run (``speed_kmh``, ``disturbance_mm``, ``outcome``,
``amplitude_mm``, ``growth_rate`` [1/s], ``frequency_hz``, ``refinement``). ``--ramp`` adds
``ramp`` (:func:`railjax.studies.stability_paths.speed_ramp` from the highest to the lowest speed:
``estimate_kmh`` at the rate and at half of it, ``rate_bias_kmh``, ``extrapolated_kmh``) and
``--continuation`` adds ``continuation`` (``collapse_kmh``: the lowest speed the orbit held).
``--en14363`` adds ``en14363`` (:func:`railjax.studies.stability_track.en14363_stability` at the
same speeds on ``--quality`` track: ``instability_rms_kn`` per speed, ``instability_limit_kn``,
``unstable_from_kmh``).
``--plot DIR`` writes ``bifurcation.png``, ``hunting.png`` (time histories below and at the
onset) and, with ``--ramp``, ``ramp.png``. With ``--vary NAME=LO:HI:N`` (repeatable) the brute
force runs for every set of the grid in one compiled program
(:func:`railjax.studies.stability_map.stability_map`); ``--json`` is then the linear
critical-speed map of ``railjax modes --vary`` (same creep law) whose records also hold
``nonlinear_critical_speed_kmh``, ``onset_bracket_kmh`` and ``bifurcation``, and ``--plot DIR``
writes ``stability_map.png``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from railjax.cli.common import (
    CliError,
    add_memory_argument,
    add_report_arguments,
    add_vary_argument,
    add_vehicle_arguments,
    check_output_dir,
    print_json,
    save_figure,
    vary_grid,
    vehicle_params,
)

DEFAULT_AMPLITUDES = "1,3,6"


def _speeds(text: str):
    """``LO:HI:N`` (N speeds, linearly spaced) or ``V1,V2,...`` [km/h]."""
    import numpy as np

    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            values = np.linspace(float(lo), float(hi), int(n))
            if int(n) < 1:
                raise ValueError
        else:
            values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected LO:HI:N or V1,V2,... [km/h], got {text!r}"
        ) from None
    return values


def _amplitudes(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A1,A2,... [mm], got {text!r}") from None


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``stability`` sub-command."""
    p = subparsers.add_parser(
        "stability",
        help="non-linear critical speed: bifurcation diagram by brute force on ideal track",
        description=(
            "Run the car on ideal track from lateral disturbances (wheelsets and bogies displaced "
            "by each amplitude) at every speed, all in one compiled program; classify each run "
            "by its final window (decayed, decaying, limit cycle, growing, flange hunting, "
            "diverged); report the lowest speed with sustained motion (non-linear critical "
            "speed), the linear one with the same creep law, and the kind of bifurcation "
            "(docs/stability.md)."
        ),
    )
    p.add_argument(
        "--speed-kmh", type=_speeds, required=True, metavar="LO:HI:N|V1,V2,...",
        help="speeds [km/h]: N from LO to HI, or a list, e.g. 180:280:21",
    )  # fmt: skip
    p.add_argument(
        "--amplitudes-mm", type=_amplitudes, default=_amplitudes(DEFAULT_AMPLITUDES),
        metavar="A1,A2,...",
        help="lateral disturbances [mm]; include one that reaches the flange "
        f"(default: {DEFAULT_AMPLITUDES})",
    )  # fmt: skip
    p.add_argument(
        "--duration-s", type=float, default=20.0,
        help="run length at the highest speed [s]; all runs cover the same distance "
        "(default: %(default)g)",
    )  # fmt: skip
    p.add_argument("--creep-law", choices=("polach", "kalker"), default="polach",
                   help="creep law of the runs and of the linear critical speed "
                   "(default: %(default)s)")  # fmt: skip
    p.add_argument("--flange", choices=("exact", "smooth"), default="exact",
                   help="flange reaction: dead-band spring or its smooth hinge "
                   "(default: %(default)s)")  # fmt: skip
    p.add_argument(
        "--no-refine",
        action="store_true",
        help="no refinement batch below the first sustained motion",
    )
    p.add_argument("--ramp", action="store_true",
                   help="also a speed ramp from the highest to the lowest speed, at "
                   "--ramp-rate-kmh-s and at half of it, from the flange (JSON: ramp)")  # fmt: skip
    p.add_argument("--ramp-rate-kmh-s", type=float, default=2.0, metavar="A",
                   help="deceleration of --ramp [km/h per s] (default: %(default)g; GENSYS's "
                   "recipe uses 5, whose lag is larger: docs/stability.md)")  # fmt: skip
    p.add_argument("--continuation", action="store_true",
                   help="also lower the speed over the speeds given, each run starting from "
                   "the last one's end, from the flange at the highest (JSON: "
                   "continuation)")  # fmt: skip
    p.add_argument("--en14363", action="store_true",
                   help="also EN 14363's view on irregular track at the same speeds: the "
                   "instability rms (sum Y at f0 +- 2 Hz, 100 m windows) against half the "
                   "Prud'homme limit (JSON: en14363)")  # fmt: skip
    p.add_argument(
        "--quality",
        choices=("QN1", "QN2"),
        default="QN2",
        help="track quality of --en14363 (200 km/h class; default: %(default)s)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=4,
        help="track realisations per speed of --en14363 (default: %(default)s)",
    )
    p.add_argument(
        "--length-m",
        type=float,
        default=500.0,
        help="evaluated length per run of --en14363 [m] (default: %(default)g)",
    )
    add_vehicle_arguments(p)
    add_vary_argument(p)
    p.add_argument(
        "--plot", type=Path, default=None, metavar="DIR",
        help="write bifurcation.png and hunting.png into DIR (default: none)",
    )  # fmt: skip
    add_memory_argument(p)
    add_report_arguments(p)
    p.set_defaults(run=run)
    return p


def _print_text(doc: dict) -> None:
    v_nl, v_lin = doc["nonlinear_critical_speed_kmh"], doc["linear_critical_speed_kmh"]
    lo, _ = doc["onset_bracket_kmh"]
    if v_nl is None:
        print("non-linear critical speed: none in the speeds run (every run decayed)")
    else:
        above = f" (above {lo:.1f})" if lo is not None else " (the lowest speed run)"
        print(f"non-linear critical speed: {v_nl:.1f} km/h{above}, {doc['bifurcation']}")
        c = doc["cycle"]
        flange = "reaches the flange" if c["reaches_flange"] else "off the flange"
        print(
            f"  its motion: {c['outcome']}, {c['amplitude_mm']:.2f} mm, {c['frequency_hz']:.2f} "
            f"Hz, {flange} (disturbance {c['disturbance_mm']:g} mm)"
        )
    lin = "none in 5-600 km/h" if v_lin is None else f"{v_lin:.1f} km/h"
    print(f"linear critical speed ({doc['runs']['creep_law']}): {lin}")
    if "ramp" in doc:
        r = doc["ramp"]
        est = ", ".join("none" if e is None else f"{e:.1f} km/h" for e in r["estimate_kmh"])
        if any(r["died_early"]):
            est += " (died at the start: the ramp began below the onset)"
        rates = " and ".join(f"{a:g}" for a in r["rates_kmh_s"])
        print(f"speed ramp at {rates} km/h per s: hunting dies at {est}")
    if "en14363" in doc:
        e = doc["en14363"]
        v = e["unstable_from_kmh"]
        where = "at none of the speeds" if v is None else f"from {v:.1f} km/h"
        print(f"EN 14363 on {e['quality']} ({e['n_seeds']} seeds x {e['length_m']:g} m): "
              f"instability rms above {e['instability_limit_kn']:.1f} kN {where}")  # fmt: skip
    if "continuation" in doc:
        c = doc["continuation"]
        v = c["collapse_kmh"]
        if c["diverged"]:
            held = "diverged (a wheel lifted or the car derailed) before it collapsed"
        elif v is None:
            held = "never held"
        else:
            held = f"held down to {v:.1f} km/h" + ("" if c["collapsed"] else ", the last speed")
        print(f"continuation: the orbit {held}")
    counts: dict = {}
    for m in doc["members"]:
        counts[m["outcome"]] = counts.get(m["outcome"], 0) + 1
    print("runs: " + ", ".join(f"{n} {k}" for k, n in counts.items()))


def _write_plots(outdir: Path, params, result, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from railjax.io.stability_plots import plot_bifurcation, plot_hunting
    from railjax.model.options import ModelOptions
    from railjax.studies.stability import hunting_run

    outdir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(11, 5.5), layout="constrained")
    plot_bifurcation(result, ax=ax)
    save_figure(fig, outdir / "bifurcation.png")
    v_nl = result.nonlinear_critical_speed_kmh
    if not math.isfinite(v_nl):
        return
    cycle = result.cycle()
    options = ModelOptions(creep_law=args.creep_law, flange=args.flange)
    runs = []
    lo = result.onset_bracket_kmh[0]
    a = cycle["disturbance_mm"] * 1e-3
    dist, step = result.settings["distance_m"], result.settings["step_m"]

    def replay(v):
        return hunting_run(params, v, a, distance_m=dist, step_m=step, options=options)

    if math.isfinite(lo):
        runs.append((f"{lo:.1f} km/h, disturbance {a * 1e3:g} mm: below the onset", replay(lo)))
    runs.append((f"{v_nl:.1f} km/h, disturbance {a * 1e3:g} mm: {cycle['outcome']}", replay(v_nl)))
    axes = plot_hunting(runs, half_clearance_m=result.settings["half_clearance_m"])
    save_figure(axes[0, 0].figure, outdir / "hunting.png")


def _write_ramp(path: Path, ramp, result) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from railjax.io.stability_plots import plot_ramp

    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    plot_ramp(ramp, ax=ax, nonlinear_critical_kmh=result.nonlinear_critical_speed_kmh)
    save_figure(fig, path)


def _run_vary(args, params, options, amplitudes_m) -> int:
    """``railjax stability --vary ...``: the non-linear and linear critical speed of every set."""
    import numpy as np

    from railjax.common.errors import ConfigError, ParameterError
    from railjax.studies import stability_map as sm

    grid = vary_grid(args)
    if args.ramp or args.continuation or args.en14363:
        raise CliError("--vary maps the brute force only: drop --ramp, --continuation, --en14363")
    if args.plot is not None and len(grid) > 2:
        raise CliError(f"--plot draws one or two --vary parameters, got {len(grid)}")
    try:
        smap = sm.stability_map(
            params, grid, args.speed_kmh, amplitudes_m, duration_s=args.duration_s,
            options=options, refine=not args.no_refine,
            progress=False if args.no_progress else True,
        )  # fmt: skip
    except (ConfigError, ParameterError) as exc:
        raise CliError(str(exc)) from None
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        from railjax.io.stability_plots import plot_stability_map

        args.plot.mkdir(parents=True, exist_ok=True)
        axes = plot_stability_map(smap)
        fig = (axes[0] if hasattr(axes, "__len__") else axes).figure
        save_figure(fig, args.plot / "stability_map.png")
    if args.json:
        from railjax.io.json_units import with_units

        print_json(with_units(smap.to_dict()))
        return 0
    design = smap.design
    print(f"critical speeds of {design.n_sets} parameter set(s) [km/h]: non-linear (brute force, "
          f"ideal track), linear ({options.creep_law}), kind")  # fmt: skip
    for k in range(design.n_sets):
        idx = np.unravel_index(k, design.shape)
        vals = ", ".join(f"{n}={v:g}" for n, v in design.set_values(k).items())
        v_nl = smap.nonlinear_critical_speed_kmh[idx]
        v_lin = sm.linear_at(smap.linear, k).speed_kmh
        nl = "none" if not math.isfinite(v_nl) else f"{v_nl:.1f}"
        ln = "none" if not math.isfinite(v_lin) else f"{v_lin:.1f}"
        print(f"  {vals}: {nl}, {ln}, {smap.bifurcation[idx] or '-'}")
    return 0


def run(args) -> int:
    """Execute ``railjax stability``; returns the exit status."""
    from railjax.common.errors import ConfigError, ParameterError
    from railjax.model.options import ModelOptions

    check_output_dir("--plot", args.plot)
    params = vehicle_params(args)
    from railjax.studies import stability as st

    options = ModelOptions(creep_law=args.creep_law, flange=args.flange)
    amplitudes_m = [a * 1e-3 for a in args.amplitudes_mm]
    top_mm = 0.5 * float(params.track.clearance) * 1e3
    bad = [a for a in args.amplitudes_mm if not 0.0 < a <= top_mm]
    if bad:
        raise CliError(f"--amplitudes-mm {bad[0]:g} is outside (0, {top_mm:g}] mm: a disturbance "
                       "reaches the flange at the half clearance")  # fmt: skip
    if args.vary:
        return _run_vary(args, params, options, amplitudes_m)
    try:
        result = st.stability(
            params, args.speed_kmh, amplitudes_m, duration_s=args.duration_s, options=options,
            refine=not args.no_refine, progress=False if args.no_progress else True,
        )  # fmt: skip
    except (ConfigError, ParameterError) as exc:
        raise CliError(str(exc)) from None
    doc = result.to_dict()
    ramp = None
    try:
        if args.ramp:
            from railjax.studies.stability_paths import speed_ramp

            v = args.speed_kmh
            ramp = speed_ramp(params, float(max(v)), float(min(v)),
                              rate_kmh_s=args.ramp_rate_kmh_s, options=options)  # fmt: skip
            doc["ramp"] = ramp.to_dict()
        if args.en14363:
            from railjax.studies.stability_track import en14363_stability

            doc["en14363"] = en14363_stability(
                params, args.speed_kmh, quality=args.quality, n_seeds=args.seeds,
                length_m=args.length_m, options=options,
                progress=False if args.no_progress else True,
            ).to_dict()  # fmt: skip
        if args.continuation:
            from railjax.common.jsonio import to_jsonable
            from railjax.studies.stability_paths import continuation

            cont = continuation(params, args.speed_kmh, duration_s=args.duration_s,
                                options=options)  # fmt: skip
            doc["continuation"] = {"collapse_kmh": to_jsonable(cont.collapse_kmh[0]),
                                   "collapsed": bool(cont.collapsed[0]),
                                   "diverged": bool(cont.diverged[0]),
                                   **cont.settings}  # fmt: skip
    except (ConfigError, ParameterError) as exc:
        raise CliError(str(exc)) from None
    if args.plot is not None:
        _write_plots(args.plot, params, result, args)
        if ramp is not None:
            _write_ramp(args.plot / "ramp.png", ramp, result)
    if args.json:
        from railjax.io.json_units import with_units

        print_json(with_units(doc))
    else:
        _print_text(doc)
    return 0
