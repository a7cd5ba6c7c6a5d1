"""``railjax simulate``: Monte Carlo sweep over track qualities x speeds x seeds.

Runs :func:`railjax.solve.sweep.sweep` and prints, per (quality, speed), the median and 5-95 % band
over seeds of the max and rms floor lateral accelerations [m/s^2] at the three points, the max
wheelset displacement per wheelset [mm], the spectral peaks [Hz], and the counts of runs with
flange contact and of failed (diverged) runs; and the assessment by the standards, computed in
the time loop at every integration step and constant memory
(:mod:`railjax.analysis.loop_assessment`, over the evaluated stretch): EN 12299 comfort per point
(``"comfort"``: simplified lateral N_MV, max of the continuous comfort C_Cy [m/s^2], Sperling
Wz) and EN 14363 running behaviour (``"safety"``: max over the wheelsets of sum Y_2m [kN] beside
the Prud'homme limit, max over the wheels of (Y/Q)_2m beside 0.8, the instability rms [kN]
beside half the Prud'homme limit), each a median and 5-95 % band over the non-diverged seeds.
A run shorter than one 5 s comfort block has ``null`` N_MV and C_Cy; one shorter than the 100 m
instability window a ``null`` instability rms; ``"assessment_notes"`` says why. ``--out`` writes
the whole sweep as netCDF (:func:`railjax.io.results.sweep_to_dataset`, with the per-member
assessment), ``--plot`` the figures (with C_Cy(t) and sum Y_2m(x)). ``--no-series`` keeps no time
series (no spectra, no figures): memory then does not grow with ``--length-m``, for long runs.

``--checkpoint`` (with ``--out r.nc``) keeps each finished chunk of ``--chunk-size`` members in
``r.nc.checkpoint/`` (:mod:`railjax.solve.checkpoint`); after a kill, the same command with
``--resume`` computes only the missing chunks, and ``r.nc`` is bitwise that of an uninterrupted
run. SIGINT/SIGTERM end the command with status 130/143 and no half-written file
(:mod:`railjax.cli.signals`).

``--sigma-mm S ...`` runs explicit D1-band standard deviations [mm] instead of the
``--quality`` levels; the runs are labelled ``sigma=Smm`` (never a level's name).

A preset's track scenario (:mod:`railjax.model.scenario`: ``--preset dumitriu2016-identified``)
is applied: each level's D1 sigma times its ``alignment_scale`` (the runs keep the level's
name), its synthesised band. An explicit ``--sigma-mm`` or ``--band-m`` replaces that part of
it; ``--no-scenario`` runs the vehicle alone on the standard track. ``--json`` says what was
applied in ``"scenario"`` (``{"preset", "alignment_scale", "band_m", "applied", "overridden",
"disabled"}``), and so do the settings of ``--out`` (``settings["scenario"]``).

``--vary NAME=LO:HI:N`` or ``--vary NAME=V1,V2,...`` (repeatable, SI) runs the full grid of the
varied parameters in the same compiled sweep; ``--json`` then gains ``"vary"`` (the design) and
``"grid"``, one nesting level per varied parameter keyed by name and value (shortest decimal)
down to that set's ``"runs"``, and each run names its ``"parameters"``; ``--plot`` draws the
comfort map.

``--distributed`` (with ``--coordinator``, ``--num-processes``, ``--process-id``, or their
environment variables, or a scheduler JAX recognises) runs the one sweep over several processes
or hosts (:mod:`railjax.solve.distributed`): process 0 prints and writes, the others only compute.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from railjax.cli.common import (
    CliError,
    add_distributed_arguments,
    add_memory_argument,
    add_report_arguments,
    add_scenario_arguments,
    add_vary_argument,
    add_vehicle_arguments,
    check_output_dir,
    check_output_file,
    log,
    print_json,
    scenario_note,
    scenario_track,
    track_scenario,
    vary_grid,
    vehicle_params,
)
from railjax.common.checks import check_seeds
from railjax.common.errors import ConfigError
from railjax.common.safeio import critical
from railjax.common.units import SPEED_MAX_KMH, SPEED_MIN_KMH

_QUALITIES = ("QN1", "QN2")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``simulate`` sub-command."""
    p = subparsers.add_parser(
        "simulate",
        help="Monte Carlo ride simulation over random track: accelerations, displacements, PSD",
        description=(
            "Run the car at constant speed over random track realisations (ORE B176 alignment "
            "scaled to a UIC 518 level) and report the distribution over seeds of the floor "
            "lateral accelerations, wheelset displacements and spectral peaks."
        ),
    )
    _add_run_options(p)
    _add_track_options(p)
    vehicle = p.add_argument_group("vehicle")
    add_vehicle_arguments(p, group=vehicle)
    add_vary_argument(vehicle)
    _add_output_options(p)
    add_memory_argument(p)
    add_distributed_arguments(p)
    p.set_defaults(run=run)
    return p


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Speeds, length, time series, integrator and chunks of the runs."""
    g = p.add_argument_group("run")
    g.add_argument(
        "--speed-kmh", type=float, nargs="+", default=[100.0, 200.0], metavar="V",
        help=f"speeds [km/h], {SPEED_MIN_KMH:g}-{SPEED_MAX_KMH:g} (default: 100 200)",
    )  # fmt: skip
    g.add_argument(
        "--length-m", type=float, default=1000.0,
        help="evaluated length [m] (default: %(default)g)",
    )  # fmt: skip
    g.add_argument(
        "--save-rate-hz", type=float, default=100.0,
        help="rate of the kept time series at the lowest speed [Hz] (the save grid is uniform "
        "in distance), for spectra and --out (default: %(default)g)",
    )  # fmt: skip
    g.add_argument(
        "--no-series", action="store_true",
        help="keep no time series: metrics and the assessment only, at constant memory in the "
        "length (no spectral peaks, no --plot)",
    )  # fmt: skip
    g.add_argument(
        "--integrator", choices=("rk4", "etdrk4"), default="rk4",
        help="time integrator: rk4 (default) or etdrk4, exponential in the linearised creep "
        "terms: 0.25 m steps from about 90 km/h, about 2x faster than rk4 at 100 km/h, slower "
        "above about 140 km/h (benchmarks/README.md)",
    )  # fmt: skip
    g.add_argument(
        "--chunk-size", type=int, default=None, metavar="N",
        help="members per compiled call, rounded up to a multiple of the device count: bounds "
        "the memory, and is the unit a --checkpoint keeps (default: up to 128, fewer where "
        "one chunk's series and tracks would take more than 512 MB: about 60 at the default "
        "rate and length)",
    )  # fmt: skip


def _add_track_options(p: argparse.ArgumentParser) -> None:
    """The track levels (a quality or explicit sigmas), the realisations, the scenario."""
    g = p.add_argument_group("track")
    level = g.add_mutually_exclusive_group()
    level.add_argument(
        "--quality", nargs="+", choices=_QUALITIES, default=None,
        help="UIC 518 track quality levels (default: QN2)",
    )  # fmt: skip
    level.add_argument(
        "--sigma-mm", type=float, nargs="+", default=None, metavar="S",
        help="explicit D1-band (3-25 m) standard deviations of the alignment [mm] instead of "
        "--quality, labelled sigma=Smm (default: none, the --quality level)",
    )  # fmt: skip
    g.add_argument(
        "--vmax-kmh", type=float, default=200.0,
        help="vehicle maximum speed [km/h], selects the level's sigma (default: %(default)g)",
    )  # fmt: skip
    g.add_argument(
        "--seeds", type=int, default=16, help="track realisations (default: %(default)s)"
    )
    g.add_argument(
        "--seed0", type=int, default=0,
        help="first seed, 0 to 2^63 - 2; seeds are seed0 .. seed0 + seeds - 1 "
        "(default: %(default)s)",
    )  # fmt: skip
    add_scenario_arguments(g)


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """Results file, figures, checkpoint, and what is printed."""
    g = p.add_argument_group("output")
    g.add_argument(
        "--out", type=Path, default=None, metavar="FILE.nc",
        help="write the whole sweep as a netCDF file (default: not written)",
    )  # fmt: skip
    g.add_argument(
        "--plot", type=Path, default=None, metavar="DIR",
        help="write PNG figures into DIR (default: none)",
    )  # fmt: skip
    g.add_argument(
        "--checkpoint", action="store_true",
        help="keep each finished chunk in FILE.nc.checkpoint/ beside --out, so that a killed "
        "run can --resume; deleted once --out is written (default: no checkpoint)",
    )  # fmt: skip
    g.add_argument(
        "--resume", action="store_true",
        help="continue the run whose --checkpoint is beside --out (same arguments; a "
        "checkpoint of other settings is refused), or start one if there is none; the result "
        "is bitwise that of an uninterrupted run (default: off)",
    )  # fmt: skip
    add_report_arguments(g)


def checkpoint_dir(out: Path) -> Path:
    """The checkpoint directory of ``--out FILE.nc``: ``FILE.nc.checkpoint`` beside it."""
    return out.with_name(out.name + ".checkpoint")


def _check_args(args) -> None:
    """Reject bad input before anything is compiled."""
    try:
        check_seeds(args.seed0, args.seeds, seed_name="--seed0", count_name="--seeds")
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    for sigma in args.sigma_mm or ():
        if not (math.isfinite(sigma) and sigma > 0):
            raise CliError(f"--sigma-mm must be positive numbers of mm, got {sigma:g}")
    for name, v in (("--length-m", args.length_m), ("--save-rate-hz", args.save_rate_hz)):
        if not (math.isfinite(v) and v > 0):
            raise CliError(f"{name} must be a positive number, got {v:g}")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise CliError(f"--chunk-size must be at least 1, got {args.chunk_size}")
    if (args.checkpoint or args.resume) and args.out is None:
        flag = "--resume" if args.resume else "--checkpoint"
        raise CliError(f"{flag} needs --out: the checkpoint is kept beside the results file")
    if args.out is not None and args.out.suffix != ".nc":
        raise CliError(f"--out must end in .nc, got {args.out.name!r}")
    if args.distributed and (args.checkpoint or args.resume):
        raise CliError("--checkpoint and --resume do not combine with --distributed yet")
    if args.out is not None:
        ckpt = checkpoint_dir(args.out)
        if ckpt.exists() and not ckpt.is_dir():
            raise CliError(f"{ckpt} is a file, not a checkpoint directory")
        if ckpt.exists() and not args.resume:
            raise CliError(
                f"{ckpt} holds the checkpoint of an interrupted run: add --resume to continue "
                "it, or delete it"
            )
    if args.plot is not None and args.no_series:
        raise CliError("--plot needs the time series: drop --no-series")
    from railjax.solve.distributed import is_main

    if is_main():  # the one process that writes (other hosts may not see its paths)
        check_output_file("--out", args.out)
        check_output_dir("--plot", args.plot)
        if args.checkpoint or args.resume:
            check_output_dir("--checkpoint", checkpoint_dir(args.out))


def _check_resources(plan, n_members: int, chunk_size: int | None, n_sets: int = 1) -> None:
    """The guard of :func:`~railjax.solve.sweep.sweep` with its defaults, before any log line."""
    import jax

    from railjax.common.resources import check_run
    from railjax.model.trackspec import TrackSpec
    from railjax.solve.chunking import default_chunk_size

    dx_m = TrackSpec().dx_m
    if chunk_size is None:
        chunk_size = default_chunk_size(plan, n_members, dx_m)
    n_dev = jax.local_device_count()
    chunk = -(-min(chunk_size, n_members) // n_dev) * n_dev
    hint = None
    if n_sets > 1:
        hint = (f"use fewer --vary values (the grid has {n_sets} sets) or fewer --seeds, or keep "
                "fewer samples (a lower --save-rate-hz, or --no-series)")  # fmt: skip
    check_run(plan, what="sweep", n_members=n_members, chunk=chunk, dx_m=dx_m, n_sets=n_sets,
              hint=hint)  # fmt: skip


def _processes() -> str:
    from railjax.solve.distributed import process_count

    n = process_count()
    return f", shared by {n} processes" if n > 1 else ""


def _fmt(band: dict, scale: float = 1.0) -> str:
    if band["median"] is None:
        return "  (no value)    "
    return f"{band['median'] * scale:6.3f} [{band['p5'] * scale:5.3f}, {band['p95'] * scale:5.3f}]"


def _print_table(summary: dict) -> None:
    note = scenario_note(summary["scenario"])
    if note:
        print(note[0].upper() + note[1:])
    for r in summary["runs"]:
        if "parameters" in r:
            print(", ".join(f"{k} = {v:g}" for k, v in r["parameters"].items()) + ":")
        print(
            f"{r['quality']} (sigma {r['sigma_mm']:.2f} mm), {r['speed_kmh']:g} km/h, "
            f"{r['n_seeds']} seeds: {r['n_failed']} failed, "
            f"{r['n_flange_contact']} with flange contact"
        )
        print("  floor lateral acceleration [m/s^2], median [p5, p95]:")
        for p, v in r["points"].items():
            print(f"    {p:<6}  max {_fmt(v['max'])}   rms {_fmt(v['rms'])}")
        u = r["wheelset_max_u_mm"]
        med = ", ".join("-" if x is None else f"{x:.2f}" for x in u["median"])
        p95 = ", ".join("-" if x is None else f"{x:.2f}" for x in u["p95"])
        print(f"  max |u| per wheelset [mm]: median {med}; p95 {p95}")
        peaks = ", ".join(f"{f:.2f}" for f in r["spectral_peaks_hz"]) or "-"
        print(f"  spectral peaks [Hz]: {peaks}")
        if "comfort" in r:
            _print_assessment(r)
    for line in summary.get("assessment_notes", []):
        print(f"note: {line}")


def _print_assessment(r: dict) -> None:
    print("  comfort (EN 12299, lateral; Sperling), median [p5, p95]:")
    for p, c in r["comfort"].items():
        print(f"    {p:<6}  N_MV {_fmt(c['nmv_y'])}   Wz {_fmt(c['wz_y'])}")
    sf = r["safety"]
    print("  running behaviour (EN 14363), median [p5, p95]:")
    print(
        f"    sum Y_2m max [kN] {_fmt(sf['sum_y_2m_max_kn'])} "
        f"(limit {sf['prudhomme_limit_kn']:.1f})"
    )
    print(f"    (Y/Q)_2m max      {_fmt(sf['y_over_q_2m_max'])} (limit {sf['y_over_q_limit']:g})")
    print(
        f"    instability [kN]  {_fmt(sf['instability_rms_kn'])} "
        f"(limit {sf['instability_limit_kn']:.1f})"
    )


def run(args) -> int:
    """Execute ``railjax simulate``; returns the exit status."""
    _check_args(args)
    from railjax.solve.distributed import is_main

    ckpt = checkpoint_dir(args.out) if args.checkpoint or args.resume else None
    params = vehicle_params(args)
    scenario = track_scenario(args, sigma_option=None if args.sigma_mm is None else "--sigma-mm")
    track = scenario_track(args, scenario)
    result = _compute(args, params, scenario, track, ckpt)
    if not is_main():  # process 0 of a distributed run reports and writes, once
        return 0
    result, assessment, summary = _assess(result, params, scenario)
    _write_outputs(args, result, params, assessment, ckpt)
    _print_summary(args, summary)
    return 0


def _levels(args) -> tuple[list[float] | None, tuple[str, ...], int]:
    """``(sigmas_m, qualities, n_levels)``: the levels of ``--sigma-mm`` or ``--quality``."""
    # An explicit sigma is run and labelled as such (sigma=2mm), never as a quality level.
    sigmas_m = None if args.sigma_mm is None else [s * 1e-3 for s in args.sigma_mm]
    qualities = tuple(args.quality or ("QN2",))
    n_levels = len(sigmas_m) if sigmas_m is not None else len(qualities)
    return sigmas_m, qualities, n_levels


def _compute(args, params, scenario, track, ckpt):
    """Validate the run, log it and run the sweep (bad input: CliError)."""
    from railjax.common.errors import ParameterError
    from railjax.model.spectrum import TrackError, quality_sigma
    from railjax.solve.plan import RunConfig, check_spectrum_length
    from railjax.solve.sweep import sweep

    sigmas_m, qualities, n_levels = _levels(args)
    try:
        # Validate everything cheap before saying anything, so bad input gives one line only.
        if sigmas_m is None:
            for q in qualities:
                quality_sigma(q, args.vmax_kmh)
        config = RunConfig(
            length_m=args.length_m,
            save_rate_hz=None if args.no_series else args.save_rate_hz,
            assess=True,
            integrator=args.integrator,
        )
        vary = vary_grid(args)
        cars, plan = _cars_and_plan(args, config, params, vary, n_levels)
        # Checked before the log line.
        check_spectrum_length(plan, args.speed_kmh, name="--length-m")
        n_members = len(cars) * n_levels * len(args.speed_kmh) * args.seeds
        _check_resources(plan, n_members, args.chunk_size, len(cars))
        _log_start(args, cars, vary, n_levels, scenario, ckpt)
        return sweep(
            params,
            speeds_kmh=args.speed_kmh,
            qualities=qualities,
            vmax_kmh=args.vmax_kmh,
            sigmas_m=sigmas_m,
            alignment_scale=scenario.alignment_scale,
            track=track,
            n_seeds=args.seeds,
            seed0=args.seed0,
            vary=vary,
            config=config,
            chunk_size=args.chunk_size,
            progress=not args.no_progress,
            checkpoint=ckpt,
            keep_checkpoint=True,
        )
    except (ConfigError, ParameterError, TrackError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:  # the checkpoint directory or a chunk file
        if ckpt is None:
            raise
        raise CliError(f"cannot write the checkpoint {ckpt}: {exc.strerror or exc}") from None


def _cars_and_plan(args, config, params, vary, n_levels):
    """``(cars, plan)``: the parameter sets of ``--vary`` (or the one car) and the sweep's plan."""
    from railjax.solve.plan import make_plan

    cars = [params]
    plan = make_plan(config, params, args.speed_kmh)
    if vary is not None:
        from railjax.model.vary import grid_size, parameter_design, parameter_sets

        # From the grid's size, before any set is built (validating one takes ~1 ms).
        n_sets = grid_size(vary)
        n_members = n_sets * n_levels * len(args.speed_kmh) * args.seeds
        _check_resources(plan, n_members, args.chunk_size, n_sets)
        cars = parameter_sets(params, parameter_design(vary))
        # The sweep's plan: the finest step of the sets.
        plan = min((make_plan(config, p, args.speed_kmh) for p in cars),
                   key=lambda p: p.step_m)  # fmt: skip
    return cars, plan


def _log_start(args, cars, vary, n_levels, scenario, ckpt) -> None:
    """The log lines before the sweep: its size, the track scenario, the checkpoint."""
    from railjax.solve.distributed import is_main

    if is_main():
        sets = "" if vary is None else f"{len(cars)} parameter sets x "
        log(
            f"simulate: {sets}{n_levels} track level(s) x {len(args.speed_kmh)} speed x "
            f"{args.seeds} seeds, {args.length_m:g} m each{_processes()}"
        )
        note = scenario_note(scenario, "simulate: ")
        if note:
            log(note)
    if ckpt is not None:
        if ckpt.is_dir():
            done = len(list(ckpt.glob("chunk-*.npz")))
            log(f"simulate: resuming from {ckpt} ({done} chunk(s) done)")
        elif args.resume:
            log(f"simulate: no checkpoint {ckpt} yet, starting one")


def _assess(result, params, scenario):
    """The result with the track scenario in its settings, its assessment and its summary."""
    import dataclasses

    from railjax.io.summary import summarise
    from railjax.studies.sweep_assessment import assess_sweep

    # What was applied of the preset's track scenario, in the results file and the JSON.
    result = dataclasses.replace(result, settings={**result.settings,
                                                   "scenario": scenario.to_dict()})  # fmt: skip
    assessment = assess_sweep(result, params)
    summary = {**summarise(result, assessment=assessment), "scenario": scenario.to_dict()}
    return result, assessment, summary


def _write_outputs(args, result, params, assessment, ckpt) -> None:
    """``--plot``'s figures, then ``--out``'s results file (then the checkpoint goes)."""
    from railjax.io.results import save_dataset, sweep_to_dataset
    from railjax.solve.checkpoint import remove_checkpoint

    # Figures first: a figure that fails leaves no results file behind.
    if args.plot is not None:
        from railjax.io.plotting import plot_sweep

        try:
            paths = plot_sweep(result, args.plot, params=params)
        except OSError as exc:
            raise CliError(f"cannot write figures in {args.plot}: {exc.strerror or exc}") from None
        log(f"wrote {len(paths)} figures in {args.plot}")
    if args.out is not None:
        try:
            save_dataset(sweep_to_dataset(result, params, assessment=assessment), args.out)
        except OSError as exc:
            raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
        log(f"wrote {args.out}")
        if ckpt is not None:  # the results are safe: the chunks are no longer needed
            remove_checkpoint(ckpt)


def _print_summary(args, summary: dict) -> None:
    """The summary on stdout: one JSON object (``--json``) or the table."""
    if args.json:
        from railjax.io.json_units import with_units

        print_json(with_units(summary))  # adds the varied parameters' units to the summary's
    else:
        with critical():  # a signal ends the process after the whole table, not inside it
            _print_table(summary)
            sys.stdout.flush()
