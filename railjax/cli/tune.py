"""``railjax tune``: tune suspension parameters by gradient descent on a Monte Carlo ride objective.

Runs :func:`railjax.tune` on :func:`railjax.tuning_problem`: training seeds for the gradient,
separate held-out seeds for early stopping and for the reported improvement, the linear critical
speed kept above ``--min-critical-kmh`` by a smooth penalty. ``--out`` writes the tuned car as a
preset file that ``--preset`` of every command reads; ``--plot`` the objectives and the parameters
against the step. ``--json`` prints ``{"initial", "final", "history", "gradient_check_rel_err",
"settings", ...}`` (:meth:`railjax.studies.tune.TuneResult.to_dict`) and ``"scenario"``.

A preset's track scenario (:mod:`railjax.model.scenario`) is applied to the runs: the quality's
D1 sigma times its ``alignment_scale``, its synthesised band (``--band-m`` replaces the band,
``--no-scenario`` the whole of it); ``"scenario"`` says what applied, and the ``--out`` preset
carries what applied in its own ``"scenario"``, so that the tuned car runs on the same track.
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
from railjax.common.units import SPEED_MAX_KMH, SPEED_MIN_KMH

TUNE_UNITS: dict[str, str] = {
    "critical_weight": "m/s^2",  # the objective's settings (railjax.studies.objective.Objective)
    "flange_weight": "m/s^2",
    "diverged_penalty": "m/s^2",
    "critical_scale": "1/s",
    "flange_fraction": "1",
    "point_weights": "1",
    "n_diverged": "1",
    "stability_weight": "m/s^2",
    "stability_decay": "1",
    "linesearch_evaluations": "1",
    "z": "1",  # log-space coordinates of the tuned parameters
}
"""Units of the ``--json`` keys that name none (:mod:`railjax.io.json_units`), as the
:class:`~railjax.studies.objective.Objective` states them; besides these, the term weights are
``"1"`` and the objective and its gradient in log coordinates are in the objective's unit."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``tune`` sub-command."""
    p = subparsers.add_parser(
        "tune",
        help="tune suspension parameters by gradient descent on a Monte Carlo ride objective",
        description=(
            "Minimise a ride objective (rms floor lateral acceleration or EN 12299 N_MV, mean "
            "over random track realisations) by gradient descent (optax) over the named "
            "parameters in log space, checked on held-out realisations, keeping the linear "
            "critical speed above a limit (and optionally the wheelsets off the flange)."
        ),
    )
    _add_tuned_options(p)
    _add_objective_options(p)
    _add_track_options(p)
    _add_run_options(p)
    _add_optimiser_options(p)
    add_vehicle_arguments(p, group=p.add_argument_group("vehicle"))
    _add_output_options(p)
    add_memory_argument(p)
    p.set_defaults(run=run)
    return p


def _add_tuned_options(p: argparse.ArgumentParser) -> None:
    """The tuned parameters and their bounds."""
    g = p.add_argument_group("tuned parameters")
    g.add_argument(
        "--params", nargs="+", default=["c_yc", "c_xc"], metavar="NAME",
        help="parameters to tune (default: c_yc c_xc)",
    )  # fmt: skip
    g.add_argument(
        "--bounds", action="append", default=[], metavar="NAME=LO:HI",
        help="box bounds of a tuned parameter, SI units (repeatable), e.g. c_yc=5e3:60e3 "
        "(default: unbounded, kept positive)",
    )  # fmt: skip


def _add_objective_options(p: argparse.ArgumentParser) -> None:
    """The objective's speeds, terms and penalties."""
    g = p.add_argument_group("objective")
    g.add_argument(
        "--speed-kmh", type=float, nargs="+", default=[200.0], metavar="V",
        help=f"speeds of the objective [km/h], {SPEED_MIN_KMH:g}-{SPEED_MAX_KMH:g} "
        "(default: 200)",
    )  # fmt: skip
    g.add_argument(
        "--objective", action="append", default=None, metavar="NAME[=WEIGHT]",
        help="objective term, repeatable to combine with weights: rms_worst (default), "
        "rms_points, nmv_worst (EN 12299 N_MV, lateral; needs >= 5 s of evaluated run)",
    )  # fmt: skip
    g.add_argument(
        "--min-critical-kmh", type=float, default=None, metavar="V",
        help="keep the linear critical speed above V [km/h] (default: 1.1 x --vmax-kmh)",
    )  # fmt: skip
    g.add_argument(
        "--flange-weight", type=float, default=0.0, metavar="W",
        help="weight [m/s^2] of a smooth penalty on max |u| beyond 0.9 x the half flange "
        "clearance (default: 0, off)",
    )  # fmt: skip
    g.add_argument(
        "--stability-kmh", type=float, default=None, metavar="V",
        help="add the non-linear stability term at V [km/h] (e.g. 1.1 x --vmax-kmh): how a "
        "flange-reaching disturbance decays on ideal track, 0.75 when hunting, 0 when it dies "
        "out (docs/stability.md; default: off)",
    )  # fmt: skip
    g.add_argument(
        "--stability-weight", type=float, default=1.0, metavar="W",
        help="weight [m/s^2] of --stability-kmh's term (default: %(default)g)",
    )  # fmt: skip


def _add_track_options(p: argparse.ArgumentParser) -> None:
    """The track level, the training and held-out realisations, the scenario."""
    g = p.add_argument_group("track")
    g.add_argument(
        "--quality", choices=("QN1", "QN2"), default="QN2",
        help="UIC 518 track quality level (default: QN2)",
    )  # fmt: skip
    g.add_argument(
        "--vmax-kmh", type=float, default=200.0,
        help="vehicle maximum speed [km/h], selects the level's sigma (default: 200)",
    )  # fmt: skip
    g.add_argument(
        "--seeds", type=int, default=16, help="training realisations (default: %(default)s)"
    )
    g.add_argument(
        "--validation-seeds", type=int, default=16,
        help="held-out realisations, the seeds after the training ones (default: 16)",
    )  # fmt: skip
    g.add_argument(
        "--seed0", type=int, default=0,
        help="first training seed, 0 to 2^63 - 2 with all seeds after it (default: %(default)s)",
    )  # fmt: skip
    add_scenario_arguments(g)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Length and model of the runs."""
    g = p.add_argument_group("run")
    g.add_argument(
        "--length-m", type=float, default=500.0, help="evaluated length [m] (default: 500)"
    )
    g.add_argument(
        "--lead-in-m", type=float, default=100.0,
        help="run-in before the evaluated stretch [m] (default: 100)",
    )  # fmt: skip
    g.add_argument(
        "--creep-law", choices=("polach", "kalker"), default="polach",
        help="creep law of the runs: polach (default) or linear kalker (quick studies)",
    )  # fmt: skip
    g.add_argument(
        "--flange", choices=("exact", "smooth"), default="exact",
        help="flange model: exact dead-band spring (default) or smooth softplus hinge",
    )  # fmt: skip


def _add_optimiser_options(p: argparse.ArgumentParser) -> None:
    """The optimiser, its steps and its gradient."""
    g = p.add_argument_group("optimiser")
    g.add_argument("--steps", type=int, default=30, help="optimiser steps (default: 30)")
    g.add_argument(
        "--optimizer", default="adam",
        help="optax optimiser by name: adam (default), sgd, adamw, lbfgs (line search), ...",
    )  # fmt: skip
    g.add_argument(
        "--lr", type=float, default=0.1,
        help="learning rate in log space: 0.1 is about 10 %% per step at first (default: 0.1)",
    )  # fmt: skip
    g.add_argument(
        "--patience", type=int, default=10,
        help="stop after this many steps without a better held-out objective (default: 10)",
    )  # fmt: skip
    g.add_argument(
        "--gradient-mode", choices=("auto", "forward", "reverse"), default="auto",
        help="forward (jvp) or reverse (checkpointed) mode; auto picks by parameter count "
        "(default: %(default)s)",
    )  # fmt: skip
    g.add_argument(
        "--check-gradient", action="store_true",
        help="check the gradient against central finite differences at the start",
    )  # fmt: skip


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """The preset file, the figure, and what is printed."""
    g = p.add_argument_group("output")
    g.add_argument(
        "--out", type=Path, default=None, metavar="FILE.json",
        help="write the tuned car as a preset file for --preset (default: not written)",
    )  # fmt: skip
    g.add_argument(
        "--plot", type=Path, default=None, metavar="FILE.png",
        help="write the objectives and parameters against the step (default: none)",
    )  # fmt: skip
    add_report_arguments(g)


def parse_bounds(items: list[str]) -> dict[str, tuple[float, float]]:
    """``--bounds NAME=LO:HI`` items as ``{name: (lo, hi)}`` [SI]; a name given twice is refused."""
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not (sep and sep2):
                raise ValueError
            b = (float(lo), float(hi))
        except ValueError:
            raise CliError(f"--bounds expects NAME=LO:HI, got {item!r}") from None
        name = name.strip()
        if name in out:
            raise CliError(f"--bounds {name} given twice")
        out[name] = b
    return out


def _objective(items: list[str] | None) -> dict[str, float]:
    terms: dict[str, float] = {}
    for item in items or ["rms_worst"]:
        name, sep, w = item.partition("=")
        try:
            terms[name.strip()] = float(w) if sep else 1.0
        except ValueError:
            raise CliError(f"--objective expects NAME or NAME=WEIGHT, got {item!r}") from None
    return terms


def _check_paths(args) -> None:
    check_output_file("--out", args.out, ".json")
    check_output_file("--plot", args.plot, ".png")


def _check_args(args) -> None:
    """Reject bad paths, counts and lengths before any work."""
    _check_paths(args)
    for name, n in (("--steps", args.steps), ("--patience", args.patience)):
        if n < 1:
            raise CliError(f"{name} must be at least 1, got {n}")
    for name, v in (
        ("--length-m", args.length_m),
        ("--lead-in-m", args.lead_in_m),
        ("--vmax-kmh", args.vmax_kmh),
    ):
        if not (math.isfinite(v) and v > 0):
            raise CliError(f"{name} must be a positive number, got {v:g}")


def run(args) -> int:
    """Execute ``railjax tune``; returns the exit status."""
    from railjax.common.errors import ConfigError, ParameterError
    from railjax.model.spectrum import TrackError
    from railjax.studies.tune import tune
    from railjax.studies.tuning_problem import check_tune

    _check_args(args)
    try:
        problem, scenario = _tuning_problem(args)
        check_tune(problem, steps=args.steps, gradient_mode=args.gradient_mode)
        _log_start(args, problem, scenario)
        result = tune(
            problem,
            steps=args.steps,
            optimizer=args.optimizer,
            learning_rate=args.lr,
            patience=args.patience,
            gradient_mode=args.gradient_mode,
            check=args.check_gradient,
            progress=not args.no_progress,
        )
    except (ConfigError, ParameterError, TrackError) as exc:
        raise CliError(str(exc)) from None
    except FloatingPointError as exc:  # a non-finite loss or gradient stops the optimiser
        raise CliError(f"tuning stopped: {exc}") from None
    if result.gradient_check is not None:
        log(f"gradient check: max relative error {result.gradient_check['rel_err']:.2e}")
    _write_outputs(args, result, scenario)
    _print_result(args, result, scenario)
    return 0


def _tuning_problem(args):
    """``(problem, scenario)``: the tuning problem of the arguments and the track scenario."""
    from railjax.common.checks import check_seeds
    from railjax.model.options import ModelOptions
    from railjax.studies.optimize import make_optimizer
    from railjax.studies.tuning_problem import tuning_problem

    if args.seeds >= 1 and args.validation_seeds >= 1:  # else tuning_problem says which
        check_seeds(
            args.seed0,
            args.seeds + args.validation_seeds,
            seed_name="--seed0",
            count_name="--seeds + --validation-seeds",
        )
    params = vehicle_params(args)
    scenario = track_scenario(args)
    track = scenario_track(args, scenario)
    make_optimizer(args.optimizer, args.lr)
    problem = tuning_problem(
        params,
        args.params,
        bounds=parse_bounds(args.bounds),
        speeds_kmh=args.speed_kmh,
        quality=args.quality,
        vmax_kmh=args.vmax_kmh,
        n_seeds=args.seeds,
        n_validation_seeds=args.validation_seeds,
        seed0=args.seed0,
        objective=_objective(args.objective),
        min_critical_kmh=args.min_critical_kmh,
        flange_weight=args.flange_weight,
        stability_kmh=args.stability_kmh,
        stability_weight=args.stability_weight,
        length_m=args.length_m,
        lead_in_m=args.lead_in_m,
        options=ModelOptions(creep_law=args.creep_law, flange=args.flange),
        alignment_scale=scenario.alignment_scale,
        track=track,
    )
    return problem, scenario


def _log_start(args, problem, scenario) -> None:
    """The log lines before the first step: what is tuned on what, the track scenario."""
    log(
        f"tune: {', '.join(problem.tunable.names)} on {len(problem.seeds)} training + "
        f"{len(problem.validation_seeds)} held-out seeds, {problem.quality}, "
        f"{'/'.join(f'{v:g}' for v in problem.speeds_kmh)} km/h, {args.length_m:g} m, "
        f"{args.steps} steps of {args.optimizer}"
    )
    note = scenario_note(scenario, "tune: ")
    if note:
        log(note)


def _write_outputs(args, result, scenario) -> None:
    """``--plot``'s figure, then ``--out``'s preset file."""
    # The figure first: one that fails leaves no preset file behind.
    if args.plot is not None:
        from railjax.io.study_plots import plot_tuning

        save_figure(plot_tuning(result.to_dict()), args.plot)
    if args.out is not None:
        try:
            result.save_preset(args.out, scenario=scenario)
        except OSError as exc:
            raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
        log(f"wrote {args.out}")


def _print_result(args, result, scenario) -> None:
    """The result on stdout: one JSON object (``--json``) or the report."""
    if args.json:
        from railjax.io.json_units import with_units
        from railjax.studies.objective import OBJECTIVE_TERMS

        unit = result.problem.objective.unit
        own = {"objective": unit, "validation_objective": unit, "gradient": unit,
               "finite_difference": unit, **dict.fromkeys(OBJECTIVE_TERMS, "1")}  # fmt: skip
        doc = {**result.to_dict(), "scenario": scenario.to_dict()}
        print_json(with_units(doc, {**TUNE_UNITS, **own}))
    else:
        note = scenario_note(scenario)
        if note:
            print(note[0].upper() + note[1:])
        _print_report(result)


def _print_report(result) -> None:
    from railjax.model.params import UNITS

    for key in ("initial", "final"):
        r = result.to_dict()[key]
        values = ", ".join(f"{n} = {v:.4g} {UNITS[n]}" for n, v in r["params"].items())
        print(
            f"{key:<7} {values}: objective {r['objective']:.4f}, held out "
            f"{r['validation_objective']:.4f}, critical speed {r['critical_speed_kmh']:.1f} km/h"
        )
    i, f = result.initial["validation_objective"], result.final["validation_objective"]
    print(
        f"held-out objective {100 * (f - i) / i:+.1f} % after step {result.best_step} "
        f"of {len(result.history) - 1}{' (stopped early)' if result.stopped_early else ''}"
    )
