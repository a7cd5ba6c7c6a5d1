"""Identification on a car on profiles: the physical geometry on a grid, the rest by the fit.

A car on a geometry table (docs/geometry.md) has no conicity to fit: its contact geometry
follows from the profiles and how they are laid, the rail inclination and the track gauge. Those
are physical quantities with ranges of their own, but the table is built offline (numpy, not
traced), so they cannot take a gradient step. They are searched on a grid
(:data:`GEOMETRY_RANGES` bounds it); at every grid point :func:`railjax.identify` fits the
continuous unknowns the table does not set (by default the floor depth and ``alignment_scale``)
by Levenberg-Marquardt, on the same observables and runs as any identification
(:mod:`railjax.studies.identification`). The grid point of least loss is the fit.

Reported: the loss at every point, which values sit on a bound (a continuous unknown within
2 % of its range, a grid quantity at the end of a grid that reaches its range's end, or the end
of a grid that does not: then the data ask beyond the grid, not beyond the range), and, given a
reference car, every observable's residual beside the reference's (its own values, not refitted).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence

import numpy as np

from railjax.common.checks import check_numbers
from railjax.common.errors import ConfigError
from railjax.model.names import GEOMETRY_DESIGN_UNITS
from railjax.model.params import VehicleParams
from railjax.studies.identification import (
    OBSERVABLES,
    IdentifySettings,
    Unknown,
    identification_problem,
)
from railjax.studies.identify import IdentifyResult, identify

__all__ = ["GEOMETRY_RANGES", "GeometryFit", "identify_geometry"]

GEOMETRY_RANGES: dict[str, Unknown] = {
    "rail_inclination": Unknown(
        "rail_inclination", 0.0125, 0.05, "rad",
        "1:80 to 1:20 [rad]: the rail seats in service, from 1:20 (Germany, Austria) through "
        "1:30 to 1:40 (most of Europe, the UK) and flatter seats; beyond 1:20 is no standard "
        "seat",
    ),
    "track_gauge": Unknown(
        "track_gauge", 1.432, 1.440, "m",
        "1432-1440 mm: nominal 1435 mm, from a tight gauge of 3 mm to a widening of 5 mm, "
        "within what maintained track in service shows",
    ),
}  # fmt: skip
"""Ranges of the geometry quantities searched on a grid, each with its reason [SI]."""


@dataclasses.dataclass(frozen=True)
class GeometryFit:
    """What :func:`identify_geometry` found (host values; ``to_dict`` for JSON).

    Attributes:
        grid: ``{name: values}`` the geometry grid [SI], in order.
        points: one ``{name: value}`` per grid point (the product, last name fastest).
        results: the fit at every point (:class:`railjax.studies.identify.IdentifyResult`).
        reference: ``{"name", "residuals", "loss"}`` of the reference car, or ``None``.
    """

    grid: dict[str, tuple[float, ...]]
    points: list[dict[str, float]]
    results: list[IdentifyResult]
    reference: dict | None = None

    @property
    def best(self) -> int:
        """Index of the grid point of least loss."""
        return int(np.argmin([r.loss for r in self.results]))

    @property
    def result(self) -> IdentifyResult:
        """The fit at the best grid point."""
        return self.results[self.best]

    @property
    def params(self) -> VehicleParams:
        """The identified car (its table and fitted values)."""
        return self.result.params

    def at_bound(self) -> dict[str, str]:
        """``{name: why}`` for every value of the best fit on a bound (module docstring)."""
        out = {n: f"{side} bound of its range" for n, side in self.result.at_bound().items()}
        point = self.points[self.best]
        for name, values in self.grid.items():
            lo, hi = GEOMETRY_RANGES[name].lo, GEOMETRY_RANGES[name].hi
            v = point[name]
            if len(values) > 1 and v == min(values):
                out[name] = "lower bound of its range" if math.isclose(v, lo) else (
                    "lowest point of the grid (not the range's end)"
                )  # fmt: skip
            elif len(values) > 1 and v == max(values):
                out[name] = "upper bound of its range" if math.isclose(v, hi) else (
                    "highest point of the grid (not the range's end)"
                )  # fmt: skip
        return out

    def comparison(self) -> list[dict]:
        """Per observable: the best fit's residual and the reference's (``None`` without one)."""
        ref = None if self.reference is None else self.reference["residuals"]
        return [
            {"observable": name, "fit": float(r), "reference": None if ref is None else ref[i]}
            for i, (name, r) in enumerate(zip(OBSERVABLES, self.result.residuals, strict=True))
        ]

    def to_dict(self) -> dict:
        """Plain values for JSON (``railjax identify --geometry ... --json``)."""
        return {
            "grid": {n: list(v) for n, v in self.grid.items()},
            "ranges": {n: [GEOMETRY_RANGES[n].lo, GEOMETRY_RANGES[n].hi] for n in self.grid},
            "ranges_why": {n: GEOMETRY_RANGES[n].why for n in self.grid},
            "points": [
                {
                    **p,
                    "loss": r.loss,
                    "values": r.values,
                    "at_bound": r.at_bound(),
                    "hunting_hz": r.hunting_hz,
                    "table2_inside": r.table2_inside(),
                }
                for p, r in zip(self.points, self.results, strict=True)
            ],  # fmt: skip
            "best": {**self.points[self.best], "loss": self.result.loss},
            "at_bound": self.at_bound(),
            "reference": self.reference,
            "comparison": self.comparison(),
            "fit": self.result.to_dict(),
        }


def check_geometry_grid(grid) -> dict[str, tuple[float, ...]]:
    """``grid`` as ``{name: sorted values}``, every name a geometry quantity in its range."""
    if not isinstance(grid, Mapping) or not grid:
        raise ConfigError(
            f"geometry grid must be a {{name: values}} mapping of {sorted(GEOMETRY_RANGES)}"
        )
    out = {}
    for name, values in grid.items():
        if name not in GEOMETRY_RANGES:
            raise ConfigError(f"geometry grid: {name!r} is not one of {sorted(GEOMETRY_RANGES)}")
        unit = GEOMETRY_DESIGN_UNITS[name]
        v = np.atleast_1d(check_numbers(values, f"geometry grid {name}", unit=unit))
        rng = GEOMETRY_RANGES[name]
        bad = v[(v < rng.lo) | (v > rng.hi)]
        if v.ndim != 1 or v.size == 0 or bad.size:
            raise ConfigError(
                f"geometry grid {name}: give values in [{rng.lo:g}, {rng.hi:g}] {unit} "
                f"({rng.why}); got {v.tolist()}"
            )
        out[name] = tuple(sorted(float(x) for x in set(v.tolist())))
    return out


def identify_geometry(
    params: VehicleParams,
    grid: Mapping[str, Sequence[float]],
    unknowns: Sequence[str] | None = None,
    *,
    settings: IdentifySettings | None = None,
    reference: tuple[str, VehicleParams, IdentifySettings] | None = None,
    iterations: int = 15,
    progress: bool | None = None,
    log=None,
    **changes,
) -> GeometryFit:
    """Fit a car on profiles: ``grid`` over its geometry, ``unknowns`` by the fit at each point.

    Args:
        params: a car on a geometry table of named profiles (a preset such as
            ``dumitriu2016-s1002``), whose ``"geometry"`` block is rebuilt at each point.
        grid: ``{"rail_inclination": [rad...], "track_gauge": [m...]}`` (either or both),
            values inside :data:`GEOMETRY_RANGES`.
        unknowns: the continuous unknowns of :func:`railjax.identify` (default: those of
            :data:`railjax.studies.identification.DEFAULT_UNKNOWNS` the table does not set).
        settings: as :func:`railjax.identify` (the same at every point).
        reference: ``(name, car, settings)`` whose residuals are set beside the fit's, e.g.
            the linear ``dumitriu2016-identified`` on its own scenario.
        iterations: Levenberg-Marquardt iterations per point (at most).
        progress: progress over each fit's iterations on stderr.
        log: ``callable(str)`` for progress lines, or ``None``.
        **changes: fields of the settings to change (``n_seeds=4``).

    Returns:
        :class:`GeometryFit`.
    """
    from railjax.model.vary import parameter_design, parameter_sets

    grid = check_geometry_grid(grid)
    names = list(grid)
    points = [dict(zip(names, p, strict=True)) for p in itertools.product(*grid.values())]
    cars = parameter_sets(params, parameter_design(grid))  # each on its own table, offline
    say = log or (lambda _m: None)
    results = []
    for i, (point, car) in enumerate(zip(points, cars, strict=True)):
        where = ", ".join(f"{n} {v:g}" for n, v in point.items())
        say(f"identify: geometry point {i + 1}/{len(points)}: {where}")
        res = identify(car, unknowns, settings=settings, band_grid=None, iterations=iterations,
                       progress=progress, log=log, **changes)  # fmt: skip
        say(f"identify: geometry point {i + 1}/{len(points)}: loss {res.loss:.4g}")
        results.append(res)
    ref = None
    if reference is not None:
        name, ref_car, ref_settings = reference
        problem = identification_problem(ref_car, settings=ref_settings)
        r, _ = problem.evaluate(problem.tunable.z0())
        r = np.asarray(r, dtype=float)
        ref = {"name": str(name), "residuals": r.tolist(), "loss": float(r @ r)}
    return GeometryFit(grid=grid, points=points, results=results, reference=ref)
