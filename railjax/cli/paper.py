"""``railjax paper``: the published study (Dumitriu 2016, Part II) as a Monte Carlo.

Runs :func:`railjax.studies.paper.study.run_paper_study`: the reference car on QN1 and QN2 track
(200 km/h class) at 100 and 200 km/h over many track realisations, the modal analysis at both speeds
and (unless ``--no-sensitivity``) the one-change-at-a-time sensitivity runs, and writes
``report.md``, ``report.json``, ``results.nc`` and the figures into ``--out``. By default it
runs two presets: ``dumitriu2016`` as read (the reference of the whole report) and, beside it,
``dumitriu2016-identified`` with its track scenario (same seeds, qualities and speeds, no
sensitivity runs) for the section "Identified preset (validation)" and
``results-identified.nc``, and the reference car on S1002/60E1 profiles
(``dumitriu2016-s1002``, its contact geometry from a table) for the section "Profile car" and
``results-profile.nc``; naming ``--preset`` or any ``--set`` runs that one car alone, as do
``--no-identified`` and ``--no-profile`` for theirs. A car studied alone runs on its preset's
track scenario
(:mod:`railjax.model.scenario`: each quality's sigma times its ``alignment_scale``, its band, in
the reference and sensitivity runs); ``--no-scenario`` runs every car of the study on the
standard track (the validation run too). ``--json`` prints the report dict with the file paths
as one JSON object; its ``"scenario"`` (and ``settings.scenario``) says what applied. With
``RAILJAX_SMALL=1`` in the environment the default size is the test size (2 seeds x 60 m);
``--seeds`` and ``--length-m`` override either default.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from railjax.cli.common import (
    CliError,
    add_memory_argument,
    add_report_arguments,
    add_scenario_arguments,
    add_vehicle_arguments,
    check_output_dir,
    log,
    print_json,
    scenario_note,
    track_scenario,
    vehicle_params,
)

PAPER_UNITS: dict[str, str] = {
    "comparison": "m/s^2",  # floor accelerations against the paper's Table 2
    "median_over_paper": "1",
    "fraction_of_seeds": "1",
    "mode_damping_ratio": "1",
    "body_modes_200": "Hz",  # validation: carbody mode frequencies at 200 km/h
    "n_inside": "1",  # validation: Table 2 cells inside the seeds' band
}
"""Units of the ``--json`` keys that name none, besides the summary's
(:data:`railjax.io.summary.SUMMARY_UNITS`; :mod:`railjax.io.json_units`)."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``paper`` sub-command."""
    p = subparsers.add_parser(
        "paper",
        help="the paper's scenario as a Monte Carlo: Table 2 beside the distribution over seeds",
        description=(
            "Reproduce the published study (reference car, QN1/QN2 track for 200 km/h, 100 and "
            "200 km/h) over many track realisations; report the median and 5-95 % band of each "
            "Table-2 cell beside the paper's value, the modes, the spectra and sensitivity runs. "
            "By default the preset dumitriu2016 as read is the reference, and "
            "dumitriu2016-identified (fitted to the paper's observables) runs beside it with its "
            "track scenario, same seeds, in the section 'Identified preset (validation)' "
            "(nothing refitted); --preset, --set or --no-identified study one car alone."
        ),
    )
    p.add_argument(
        "--out", type=Path, default=Path("report"), metavar="DIR",
        help="output directory (default: %(default)s)",
    )  # fmt: skip
    p.add_argument(
        "--seeds", type=int, default=None,
        help="track realisations (default: 24; 2 with RAILJAX_SMALL=1)",
    )  # fmt: skip
    p.add_argument(
        "--length-m", type=float, default=None,
        help="evaluated length per run [m] (default: 1000; 60 with RAILJAX_SMALL=1)",
    )  # fmt: skip
    add_vehicle_arguments(
        p, preset_default=None,
        preset_help="parameter preset: a shipped name or a JSON file written by --out of "
        "railjax tune or railjax.save_preset; naming one runs that car alone, on its track "
        "scenario if it has one (default: "
        "dumitriu2016 as read, the report's reference, and dumitriu2016-identified beside it "
        "with its track scenario in the section 'Identified preset (validation)')",
    )  # fmt: skip
    add_scenario_arguments(p, band=False, also="; the validation run's too")
    p.add_argument(
        "--no-identified", action="store_true",
        help="run the reference preset alone, without dumitriu2016-identified beside it "
        "(default: both, unless --preset or --set is given)",
    )  # fmt: skip
    p.add_argument(
        "--no-profile", action="store_true",
        help="without dumitriu2016-s1002 (the reference car on S1002/60E1 profiles) beside the "
        "reference (default: with it, unless --preset or --set is given)",
    )  # fmt: skip
    p.add_argument("--no-sensitivity", action="store_true", help="skip the sensitivity runs")
    p.add_argument("--no-figures", action="store_true", help="do not write the PNG figures")
    add_memory_argument(p)
    p.add_argument(
        "--checkpoint", action="store_true",
        help="keep the finished chunks of every sweep in DIR/checkpoint/, so that a killed "
        "study can --resume; deleted once the files are written (default: no checkpoint)",
    )  # fmt: skip
    p.add_argument(
        "--resume", action="store_true",
        help="continue the study whose checkpoint is in DIR/checkpoint/ (same arguments; "
        "other settings are refused), or start one; results.nc is bitwise that of an "
        "uninterrupted study (default: off)",
    )  # fmt: skip
    add_report_arguments(p, progress=False)
    p.add_argument("--small", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(run=run)
    return p


def _check_args(args) -> None:
    """Reject bad input before anything is compiled."""
    if args.seeds is not None and args.seeds < 1:
        raise CliError(f"--seeds must be at least 1, got {args.seeds}")
    if args.length_m is not None and not (math.isfinite(args.length_m) and args.length_m > 0):
        raise CliError(f"--length-m must be a positive number, got {args.length_m:g}")
    check_output_dir("--out", args.out)
    ckpt = checkpoint_dir(args.out)
    if args.checkpoint or args.resume:
        check_output_dir("--checkpoint", ckpt)
    if ckpt.exists() and not args.resume:
        raise CliError(
            f"{ckpt} holds the checkpoint of an interrupted study: add --resume to continue "
            "it, or delete it"
        )


def checkpoint_dir(out: Path) -> Path:
    """The checkpoint directory of ``--out DIR``: ``DIR/checkpoint``."""
    return out / "checkpoint"


def run(args) -> int:
    """Execute ``railjax paper``; returns the exit status."""
    _check_args(args)
    from railjax.common.errors import ConfigError, ParameterError
    from railjax.studies.paper.config import StudyConfig, check_study
    from railjax.studies.paper.scenario import IDENTIFIED_PRESET, PRESET, PROFILE_PRESET
    from railjax.studies.paper.study import run_study

    small = args.small or os.environ.get("RAILJAX_SMALL") == "1"
    # A car the user chose (a preset or a change) is studied alone; the default studies the
    # as-read reference and validates the identified preset beside it.
    default_car = args.preset is None and not args.set
    both = default_car and not args.no_identified
    if args.preset is None:
        args.preset = PRESET
    params = vehicle_params(args)  # before the log line: a bad preset is the only output
    scenario = track_scenario(args)
    try:
        cfg = StudyConfig.make(
            args.seeds,
            args.length_m,
            params=params,
            preset=args.preset,
            sensitivity=not args.no_sensitivity,
            progress=True,  # a bar on a terminal, lines every 30 s in a log
            small=small,
            figures=not args.no_figures,
            checkpoint=checkpoint_dir(args.out) if args.checkpoint or args.resume else None,
            identified=IDENTIFIED_PRESET if both else None,
            scenario=scenario,
            identified_with_scenario=not args.no_scenario,
            profile=PROFILE_PRESET if default_car and not args.no_profile else None,
        )
        check_study(cfg)  # too short or too large: the error is the only output
    except (ConfigError, ParameterError) as exc:
        raise CliError(str(exc)) from None
    log(
        f"paper: {args.preset}"
        f"{f' and {cfg.identified} (validation)' if cfg.identified else ''}"
        f"{f' and {cfg.profile} (profiles)' if cfg.profile else ''}, "
        f"QN1/QN2 x 100/200 km/h x {cfg.n_seeds} seeds x {cfg.length_m:g} m"
        f"{'' if args.no_sensitivity else ', with sensitivity runs'} -> {args.out}"
    )
    notes = [scenario_note(scenario, "paper: ")]
    if cfg.identified is not None:
        notes.append(scenario_note(cfg.identified_track_scenario, "paper: validation run: "))
    for note in filter(None, notes):
        log(note)
    if args.resume and checkpoint_dir(args.out).is_dir():
        log(f"paper: resuming from {checkpoint_dir(args.out)}")
    try:
        report = run_study(cfg, args.out)
    except (ConfigError, ParameterError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write in {args.out}: {exc.strerror or exc}") from None
    log(f"paper: wrote {len(report['files'])} files in {args.out}")
    if args.json:
        from railjax.io.json_units import with_units
        from railjax.io.summary import SUMMARY_UNITS

        print_json(with_units(report, {**SUMMARY_UNITS, **PAPER_UNITS}))
    else:
        print(summary_text(report, cfg))
    return 0


def summary_text(report: dict, cfg) -> str:
    """A few lines for the terminal: the headline numbers and the files (the report is a file)."""
    acc = report["acceleration"]
    lines = [
        f"railjax paper: {cfg.preset}, {cfg.n_seeds} track realisations x {cfg.length_m:g} m per "
        "cell; median over them of the carbody-centre floor acceleration [m/s^2]:",
    ]
    for quality, by_speed in acc.items():
        for speed, points in by_speed.items():
            centre = points["centre"]
            lines.append(f"  {quality} {speed:>3} km/h: max {centre['max']['median']:.3f}, "
                         f"rms {centre['rms']['median']:.3f}")  # fmt: skip
    crit = report.get("critical_mode") or {}
    if crit.get("found"):
        lines.append(f"linear critical speed {crit['speed_kmh']:.1f} km/h ({crit['mode']}, "
                     f"{crit['frequency_hz']:.2f} Hz)")  # fmt: skip
    stab = (report.get("stability") or {}).get("cars", {}).get(cfg.preset)
    if crit.get("found") and stab and stab["nonlinear_critical_speed_kmh"] is not None:
        # On the same line: the summary stays under 20 lines.
        lines[-1] += (f"; non-linear critical speed {stab['nonlinear_critical_speed_kmh']:.1f} "
                      f"km/h ({stab['bifurcation']}, Polach, ideal track)")  # fmt: skip
    lines.append("files:")
    for path in report["files"].values():
        p = Path(path)
        size = p.stat().st_size if p.is_file() else 0
        lines.append(f"  {p} ({size / 1e6:.1f} MB)" if size >= 1e5 else f"  {p}")
    lines.append(f"the full report: {report['files']['report_md']}")
    return "\n".join(lines)
