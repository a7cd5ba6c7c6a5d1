"""``railjax track``: synthesise (or load) an alignment, report its D1 statistics, save, plot."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from railjax.cli.common import (
    CliError,
    add_memory_argument,
    add_report_arguments,
    check_output_file,
    log,
    print_json,
    save_figure,
)
from railjax.common.checks import check_seeds
from railjax.common.errors import ConfigError

_OUT_SUFFIXES = (".csv", ".npz")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``track`` sub-command."""
    from railjax.model.names import QUALITIES

    p = subparsers.add_parser(
        "track",
        help="synthesise an ORE B176 alignment scaled to a UIC 518 quality level",
        description=(
            "Synthesise a random track alignment (ORE B176 spectrum, 1-120 m) scaled so that its "
            "D1-band (3-25 m) standard deviation is the UIC 518 level, or load a measured one."
        ),
    )
    level = p.add_mutually_exclusive_group()
    level.add_argument(
        "--quality", choices=QUALITIES, default=None,
        help="UIC 518 track quality level (default: QN2)",
    )  # fmt: skip
    level.add_argument(
        "--sigma-mm", type=float, default=None,
        help="explicit D1-band (3-25 m) standard deviation [mm] instead of --quality, labelled "
        "sigma=Smm (default: none, the level's)",
    )  # fmt: skip
    p.add_argument(
        "--vmax-kmh", type=float, default=200.0,
        help="vehicle maximum speed [km/h] in (0, 300], selects the level's sigma "
        "(default: %(default)g)",
    )  # fmt: skip
    p.add_argument(
        "--length-m", type=float, default=2000.0, help="track length [m] (default: %(default)g)"
    )
    p.add_argument(
        "--dx-m", type=float, default=0.25,
        help="grid step [m], at most 1/4 of the shortest wavelength 1 m (default: %(default)g)",
    )  # fmt: skip
    p.add_argument(
        "--taper-m", type=float, default=None,
        help="lead-in taper length [m] (default: 20 for a synthesised track, 0 for a loaded one)",
    )  # fmt: skip
    p.add_argument(
        "--seed", type=int, default=0,
        help="random seed, 0 to 2^63 - 2 (default: %(default)s)",
    )  # fmt: skip
    p.add_argument(
        "--gaussian", action="store_true", help="Gaussian coefficients instead of random phases"
    )
    p.add_argument(
        "--from-csv", type=Path, default=None, metavar="FILE",
        help="load a measured alignment (.csv or .npz: distance_m [m], alignment_m [m]) instead "
        "(default: synthesise)",
    )  # fmt: skip
    p.add_argument(
        "--out", type=Path, default=None, metavar="FILE",
        help="write the track (.csv or .npz) (default: not written)",
    )  # fmt: skip
    p.add_argument(
        "--plot", type=Path, default=None, metavar="FILE.png",
        help="write a two-panel figure (.png) (default: none)",
    )  # fmt: skip
    add_memory_argument(p)
    add_report_arguments(p, progress=False)
    p.set_defaults(run=run)
    return p


def _check_args(args) -> None:
    if args.out is not None and args.out.suffix.lower() not in _OUT_SUFFIXES:
        raise CliError(f"--out must end in .csv or .npz, got {args.out.name!r}")
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise CliError(f"--plot must end in .png, got {args.plot.name!r}")
    try:
        check_seeds(args.seed, 1, seed_name="--seed", count_name="1")
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    if args.sigma_mm is not None and not (math.isfinite(args.sigma_mm) and args.sigma_mm > 0):
        raise CliError(f"--sigma-mm must be a positive number of mm, got {args.sigma_mm:g}")
    check_output_file("--out", args.out)
    check_output_file("--plot", args.plot)


def _sigma_label(sigma_mm: float) -> str:
    """The label of an explicit sigma, as :func:`~railjax.solve.sweep.sweep` writes it."""
    return f"sigma={sigma_mm:g}mm"


def _make_track(args):
    """``(track, sigma_m, quality, seed)``: the loaded or synthesised alignment.

    ``sigma_m``, ``quality`` and ``seed`` are ``None`` for a loaded track.
    """
    import jax

    from railjax.common import resources
    from railjax.io import track_files as track_io
    from railjax.model import spectrum as spectrum_mod
    from railjax.model import track as track_mod

    try:
        if args.from_csv is not None:
            taper = 0.0 if args.taper_m is None else args.taper_m
            tr = track_io.load_alignment(args.from_csv, dx_m=args.dx_m, taper_m=taper)
            sigma, quality, seed = None, None, None
        else:
            if args.sigma_mm is not None:
                sigma, quality = args.sigma_mm * 1e-3, _sigma_label(args.sigma_mm)
            else:
                quality = args.quality or "QN2"
                sigma = spectrum_mod.quality_sigma(quality, args.vmax_kmh)
            taper = 20.0 if args.taper_m is None else args.taper_m
            track_mod.validate_track_config(length_m=args.length_m, dx_m=args.dx_m, taper_m=taper)
            # The synthesis and this command's band-pass and figure, before any array.
            resources.check(
                resources.track_estimate(args.length_m, args.dx_m, what="track", analysis=True),
                "use a shorter --length-m or a coarser --dx-m",
            )
            tr = track_mod.sample_alignment(
                jax.random.key(args.seed),
                sigma,
                length_m=args.length_m,
                dx_m=args.dx_m,
                taper_m=taper,
                gaussian=args.gaussian,
            )
            seed = args.seed
    except (spectrum_mod.TrackError, ConfigError) as exc:
        raise CliError(str(exc)) from None
    return tr, sigma, quality, seed


def _check_saveable(tr, synthesised: bool) -> None:
    """Refuse, before anything is written, a track that the loader would refuse to read."""
    from railjax.io.track_files import check_saveable
    from railjax.model.spectrum import TrackError

    try:
        check_saveable(tr)
    except TrackError as exc:
        hint = " (ask for a lower --sigma-mm)" if synthesised else ""
        raise CliError(f"--out: {exc}{hint}") from None


def _write_track(path: Path, tr) -> None:
    from railjax.io.track_files import save_alignment
    from railjax.model.spectrum import TrackError

    try:
        save_alignment(path, tr)
    except TrackError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None
    log(f"wrote {path}")


def _write_plot(path: Path, tr, sigma_m: float, title: str) -> None:
    """The two-panel figure of the alignment (see :func:`railjax.io.plotting.plot_alignment`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from railjax.io.plotting import plot_alignment

    fig, axes = plt.subplots(2, 1, figsize=(8, 7), layout="constrained")
    plot_alignment(tr, sigma_m=sigma_m, axes=axes, title=title)
    save_figure(fig, path)


def plot_title(args, quality: str | None, length_m: float) -> str:
    """What the figure shows: the level and its speed class, or the file; the seed; the length."""
    if args.from_csv is not None:
        return f"measured alignment {args.from_csv.name}, {length_m:g} m"
    if args.sigma_mm is not None:
        level = f"D1 std {args.sigma_mm:g} mm"
    else:
        level = f"{quality} (UIC 518) for a maximum speed of {args.vmax_kmh:g} km/h"
    return f"{level}, seed {args.seed}, {length_m:g} m"


def run(args) -> int:
    """Execute ``railjax track``; returns the exit status."""
    _check_args(args)
    import numpy as np

    from railjax.model import track as track_mod

    tr, sigma, quality, seed = _make_track(args)
    if args.out is not None:  # before any file: only a track that --from-csv reads back
        _check_saveable(tr, synthesised=args.from_csv is None)
    dx = float(np.asarray(tr.dx))
    d1 = np.asarray(track_mod.band_pass(tr.stationary_values(), dx))
    sigma_d1_mm = float(np.std(d1)) * 1e3
    max_abs_d1_mm = float(np.max(np.abs(d1))) * 1e3
    length_m = float(np.asarray(tr.length_m))

    # The figure first: one that fails leaves no track file behind.
    if args.plot is not None:
        _write_plot(args.plot, tr, sigma if sigma is not None else sigma_d1_mm * 1e-3,
                    plot_title(args, quality, length_m))  # fmt: skip
    if args.out is not None:
        _write_track(args.out, tr)

    # The level's speed class only where a level chose the sigma.
    at = f" at {args.vmax_kmh:g} km/h" if args.sigma_mm is None else ""
    if args.json:
        from railjax.io.json_units import with_units

        print_json(
            with_units(
                {
                    "quality": quality,
                    "vmax_kmh": args.vmax_kmh,
                    "seed": seed,
                    "length_m": length_m,
                    "dx_m": dx,
                    "sigma_d1_mm": sigma_d1_mm,
                    "max_abs_d1_mm": max_abs_d1_mm,
                }
            )
        )
    else:
        source = (
            f"measured {args.from_csv}"
            if args.from_csv is not None
            else f"{quality}{at}, seed {args.seed}"
        )
        print(f"track: {source}, {length_m:g} m at dx {dx:g} m")
        print(f"D1 (3-25 m) std {sigma_d1_mm:.3f} mm, max |D1| {max_abs_d1_mm:.3f} mm")
    return 0
