"""``railjax identify``: fit the paper's unstated parameters to its published observables.

Runs :func:`railjax.studies.identify.identify`: the named unknowns (default: conicity, contact-angle
parameter, wheel transverse radius, floor depth, alignment amplitude factor), each in its
plausible range (``--bounds`` replaces one), fitted by Levenberg-Marquardt to the paper's Table 2,
its 3.6 Hz hunting line and its |u| < 6 mm at 200 km/h, over QN2 realisations (``--seeds``); then
the synthesised wavelength band on a small grid (``--band-grid``). ``--out`` writes the identified
car as a preset file (the ``dumitriu2016-identified`` preset is one), ``--plot`` the residual per
observable before and after. ``--json`` prints
:meth:`railjax.studies.identify.IdentifyResult.to_dict`: values, ranges and whether a bound was hit,
residuals, the Table 2 medians, the Fisher information (standard errors, correlations,
eigen-directions) and the iteration history, and ``"scenario"``.

For a car on profiles, ``--geometry NAME=V1,V2,...`` (``rail_inclination`` [rad],
``track_gauge`` [m], repeatable: a grid) searches the physical geometry on that grid, each point
on its own table, with the continuous unknowns fitted at every point
(:func:`railjax.studies.identify_geometry.identify_geometry`); ``--reference PRESET`` (default
``dumitriu2016-identified``, on its own scenario) is set beside the fit observable by observable.
``--json`` then prints :meth:`~railjax.studies.identify_geometry.GeometryFit.to_dict`.

A preset's track scenario (:mod:`railjax.model.scenario`) is the starting track: its
``alignment_scale`` starts the fitted unknown of that name (or is held fixed when it is not
fitted), its band is the starting band that the ``--band-grid`` is scored around (``--band-m``
replaces it, ``--no-scenario`` the whole scenario); ``"scenario"`` says what applied.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from railjax.cli.common import (
    CliError,
    add_memory_argument,
    add_report_arguments,
    add_scenario_arguments,
    add_vehicle_arguments,
    check_output_file,
    log,
    print_json,
    save_figure,
    scenario_note,
    scenario_track,
    track_scenario,
    vehicle_params,
)
from railjax.cli.tune import parse_bounds

IDENTIFY_UNITS: dict[str, str] = {
    "table2": "m/s^2",  # Table 2 cells: the paper's, the target, the medians over seeds
    "log_sd": "1",  # standard deviation of a log (over seeds; of a log parameter at the fit)
    "inside_band": "1",  # counts of Table 2 cells inside the seeds' 5-95 % band
    "inside_band_start": "1",
    "loss": "1",  # sum of squared residuals, each in units of its uncertainty
    "loss_start": "1",
    "loss_trial": "1",
    "residuals": "1",
    "residuals_start": "1",
    "fisher": "1",  # Gauss-Newton information of the log parameters
    "relative_sd": "1",
    "correlation": "1",
    "eigenvalues": "1",
    "eigenvectors": "1",
    "condition": "1",
    "z": "1",  # log coordinates
    "alignment_scale_fixed": "1",
}
"""Units of the ``--json`` keys that name none (:mod:`railjax.io.json_units`)."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``identify`` sub-command."""
    p = subparsers.add_parser(
        "identify",
        help="identify unstated parameters from the paper's Table 2, 3.6 Hz line and |u| < 6 mm",
        description=(
            "Fit unknown parameters, each within a plausible range, to the paper's published "
            "observables (Table 2 medians over QN2 realisations, the 3.6 Hz hunting line at "
            "200 km/h, max |u| below 6 mm, leading wheelsets above trailing, centre below the "
            "bogie points) by Levenberg-Marquardt on forward-mode Jacobians, and report the "
            "Fisher information at the fit."
        ),
    )
    _add_fit_options(p)
    _add_track_options(p)
    _add_run_options(p)
    add_vehicle_arguments(p, group=p.add_argument_group("vehicle"))
    _add_output_options(p)
    add_memory_argument(p)
    p.set_defaults(run=run)
    return p


def _add_fit_options(p: argparse.ArgumentParser) -> None:
    """The unknowns, their ranges, the iterations and the band grid."""
    g = p.add_argument_group("fit")
    g.add_argument(
        "--params", nargs="+", default=None, metavar="NAME",
        help="unknowns to fit (default: conicity eps_gamma wheel_transverse_radius h_floor "
        "alignment_scale; also roll_coeff, mu, or any parameter with --bounds)",
    )  # fmt: skip
    g.add_argument(
        "--bounds", action="append", default=[], metavar="NAME=LO:HI",
        help="range of an unknown, SI units (repeatable), replacing its default range",
    )  # fmt: skip
    g.add_argument(
        "--iterations", type=int, default=15,
        help="Levenberg-Marquardt iterations per fit, at most (default: %(default)s)",
    )  # fmt: skip
    g.add_argument(
        "--geometry", action="append", default=[], metavar="NAME=V1,V2,...",
        help="for a car on profiles: a grid of rail_inclination [rad] or track_gauge [m] "
        "(repeatable), each point on its own table with the unknowns fitted at each; implies "
        "--band-grid none (default: none)",
    )  # fmt: skip
    g.add_argument(
        "--reference", default="dumitriu2016-identified", metavar="PRESET",
        help="with --geometry: the preset, on its own scenario, whose residuals are set "
        "beside the fit's (default: %(default)s)",
    )  # fmt: skip
    g.add_argument(
        "--band-grid", default="1,2,3:25,60,120", metavar="LMIN,...:LMAX,...",
        help="synthesised wavelength bands [m] scored after the fit, the best refitted; "
        "'none' for the starting band only (--band-m, else the preset scenario's, else "
        "1-120 m) (default: %(default)s)",
    )  # fmt: skip


def _add_track_options(p: argparse.ArgumentParser) -> None:
    """The QN2 realisations and the track scenario."""
    g = p.add_argument_group("track")
    g.add_argument(
        "--seeds", type=int, default=8, help="QN2 realisations per speed (default: %(default)s)"
    )
    g.add_argument("--seed0", type=int, default=0, help="first seed (default: %(default)s)")
    add_scenario_arguments(g)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Length and creep law of the runs."""
    g = p.add_argument_group("run")
    g.add_argument(
        "--length-m", type=float, default=1000.0,
        help="evaluated length per run [m] (default: 1000, as railjax paper)",
    )  # fmt: skip
    g.add_argument(
        "--lead-in-m", type=float, default=100.0,
        help="run-in before the evaluated stretch [m] (default: 100)",
    )  # fmt: skip
    g.add_argument(
        "--creep-law", choices=("polach", "kalker"), default="polach",
        help="creep law of the runs and of the linearisation (default: polach)",
    )  # fmt: skip


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """The preset file, the figure, and what is printed."""
    g = p.add_argument_group("output")
    g.add_argument(
        "--out", type=Path, default=None, metavar="FILE.json",
        help="write the identified car as a preset file for --preset (default: not written)",
    )  # fmt: skip
    g.add_argument(
        "--plot", type=Path, default=None, metavar="FILE.png",
        help="write the residual per observable before/after the fit (default: none)",
    )  # fmt: skip
    add_report_arguments(g)


def _band_grid(text: str):
    if text.strip().lower() == "none":
        return None
    lmin, sep, lmax = text.partition(":")
    try:
        if not sep:
            raise ValueError
        grid = tuple(tuple(float(x) for x in part.split(",") if x.strip()) for part in (lmin, lmax))
    except ValueError:
        raise CliError(f"--band-grid expects LMIN,...:LMAX,... or none, got {text!r}") from None
    if not all(grid) or not all(math.isfinite(x) and x > 0 for part in grid for x in part):
        raise CliError(f"--band-grid values must be positive wavelengths [m], got {text!r}")
    return grid


def _check_args(args) -> None:
    check_output_file("--out", args.out, ".json")
    check_output_file("--plot", args.plot, ".png")
    if args.iterations < 1:
        raise CliError(f"--iterations must be at least 1, got {args.iterations}")
    for name, v in (("--length-m", args.length_m), ("--lead-in-m", args.lead_in_m)):
        if not (math.isfinite(v) and v > 0):
            raise CliError(f"{name} must be a positive number, got {v:g}")


def run(args) -> int:
    """Execute ``railjax identify``; returns the exit status."""
    from railjax.common.checks import check_seeds
    from railjax.common.errors import ConfigError, ParameterError
    from railjax.model.options import ModelOptions
    from railjax.model.spectrum import TrackError
    from railjax.solve.plan import RunConfig
    from railjax.studies.identification import check_identification, check_unknowns
    from railjax.studies.identify import check_band_grid, identify

    _check_args(args)
    geometry = _geometry_grid(args.geometry)
    grid = None if geometry else _band_grid(args.band_grid)
    options = ModelOptions(creep_law=args.creep_law)
    params = vehicle_params(args)
    scenario = track_scenario(args)
    track = scenario_track(args, scenario)
    try:
        # Before the log line.
        names, box = check_unknowns(args.params, parse_bounds(args.bounds), params)
        if args.seeds >= 1:
            check_seeds(args.seed0, args.seeds, seed_name="--seed0", count_name="--seeds")
            config = RunConfig(length_m=args.length_m, lead_in_m=args.lead_in_m, options=options)
            check_identification(params, names, box, config, track, args.seeds)
        settings = dict(bounds=parse_bounds(args.bounds), n_seeds=args.seeds, seed0=args.seed0,
                        length_m=args.length_m, lead_in_m=args.lead_in_m, options=options,
                        track=track, alignment_scale=scenario.alignment_scale)  # fmt: skip
        # Every band of the grid must be a valid synthesis before any run (as identify checks).
        check_band_grid(grid, track, args.length_m, args.lead_in_m)
        log(
            f"identify: {', '.join(names)} on {args.seeds} QN2 "
            f"seeds x 100/200 km/h x {args.length_m:g} m, {args.creep_law} creep"
        )
        note = scenario_note(scenario, "identify: ")
        if note:
            log(note)
        if geometry:
            return _run_geometry(args, params, geometry, settings)
        result = identify(params, args.params, band_grid=grid, iterations=args.iterations,
                          progress=not args.no_progress, log=log,
                          **settings)  # fmt: skip
    except (ConfigError, ParameterError, TrackError) as exc:
        raise CliError(str(exc)) from None
    except FloatingPointError as exc:
        raise CliError(f"identification stopped: {exc}") from None
    report = {**result.to_dict(), "scenario": scenario.to_dict()}
    _write_outputs(args, result, report)
    if args.json:
        from railjax.io.json_units import with_units

        print_json(with_units(report, IDENTIFY_UNITS))
    else:
        note = scenario_note(scenario)
        if note:
            print(note[0].upper() + note[1:])
        _print_report(report)
    return 0


def _geometry_grid(items):
    """``{name: values}`` of the ``--geometry`` options (a repeated name refused)."""
    from railjax.common.errors import ConfigError
    from railjax.model.vary import parse_vary
    from railjax.studies.identify_geometry import check_geometry_grid

    grid = {}
    try:
        for text in items:
            name, values = parse_vary(text)
            if name in grid:
                raise ConfigError(f"--geometry {name} given twice")
            grid[name] = values.tolist()
        return check_geometry_grid(grid) if grid else {}
    except ConfigError as exc:
        raise CliError(str(exc).replace("--vary", "--geometry")) from None


def _run_geometry(args, params, geometry, settings) -> int:
    """``railjax identify --geometry ...``: the grid search (module docstring)."""
    from railjax.model.presets import load_preset
    from railjax.model.scenario import track_scenario as scenario_of
    from railjax.studies.identification import IdentifySettings
    from railjax.studies.identify_geometry import identify_geometry

    ref = scenario_of(args.reference)
    ref_settings = IdentifySettings.of(
        None, **{**settings, "unknowns": ("h_floor",), "track": ref.track(settings["track"]),
                 "alignment_scale": ref.alignment_scale},
    )  # fmt: skip
    fit = identify_geometry(
        params, geometry, args.params, iterations=args.iterations,
        reference=(args.reference, load_preset(args.reference), ref_settings),
        progress=not args.no_progress, log=log, **settings,
    )  # fmt: skip
    report = {**fit.to_dict(), "scenario": track_scenario(args).to_dict()}
    _write_outputs(args, fit.result, report, geometry=True)
    if args.json:
        from railjax.io.json_units import with_units

        print_json(with_units(report, IDENTIFY_UNITS))
        return 0
    for point in report["points"]:
        where = ", ".join(f"{n} {point[n]:g}" for n in geometry)
        print(f"{where}: loss {point['loss']:.4g}, hunting {point['hunting_hz']:.3f} Hz, "
              f"Table 2 inside {point['table2_inside']} of 12")  # fmt: skip
    best = ", ".join(f"{n} {report['best'][n]:g}" for n in geometry)
    print(f"best: {best} (loss {report['best']['loss']:.4g}; {args.reference}: "
          f"{report['reference']['loss']:.4g})")  # fmt: skip
    for name, why in report["at_bound"].items():
        print(f"  ON A BOUND: {name} ({why})")
    _print_report(report["fit"])
    return 0


def _write_outputs(args, result, report, *, geometry: bool = False) -> None:
    """The figure, then the preset (a figure that fails leaves no preset behind)."""
    if args.plot is not None:
        from railjax.io import study_plots

        plot = study_plots.plot_geometry_identification if geometry else (
            study_plots.plot_identification
        )  # fmt: skip
        save_figure(plot(report), args.plot)
    if args.out is not None:
        try:
            result.save_preset(args.out)
        except OSError as exc:
            raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
        log(f"wrote {args.out}")


def _print_report(report: dict) -> None:
    from railjax.studies.identify import unit_suffix

    bound = report["at_bound"]
    info = report["information"]
    print(f"loss {report['loss_start']:.4g} -> {report['loss']:.4g}; band "
          f"{report['band_m'][0]:g}-{report['band_m'][1]:g} m")  # fmt: skip
    sd = dict(zip(info.get("names", []), info.get("relative_sd", []), strict=True))
    for n in report["unknowns"]:
        lo, hi = report["bounds"][n]
        if n in bound:
            beyond = info["at_bound"][n]["pushes_beyond"]
            note = f"AT THE {bound[n].upper()} BOUND" + (
                " (the data ask beyond it)" if beyond else ""
            )
        else:
            note = f"+-{100 * sd[n]:.1f} %"
        print(f"  {n:<24} {report['start'][n]:.4g} -> {report['values'][n]:.4g}"
              f"{unit_suffix(n)} (range {lo:g}-{hi:g}; {note})")  # fmt: skip
    t = report["table2"]
    print(f"Table 2 values inside the seeds' 5-95 % band: {t['inside_band_start']} -> "
          f"{t['inside_band']} of 12")  # fmt: skip
    h = report["hunting_hz"]
    print(f"hunting line {h['start']:.3f} -> {h['fit']:.3f} Hz (paper {h['paper']:g})")
    u = report["u_max_200_m"]
    start, fit = (" ".join(f"{1e3 * x:.2f}" for x in u[k]) for k in ("start", "fit"))
    print(f"max |u| at 200 km/h [mm]: {start} -> {fit} (paper: below 6)")
