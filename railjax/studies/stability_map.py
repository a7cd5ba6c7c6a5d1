"""Non-linear critical-speed maps: the brute force of every parameter set of a ``vary`` grid.

:func:`stability_map` runs :func:`railjax.studies.stability.stability` for every set in one
compiled program (members ``set x speed x disturbance``; each set's refinement in the second
batch of the same size) and the linear critical-speed map of the same sets beside it
(docs/stability.md §5).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from railjax.analysis.critical_speed import CriticalSpeed
from railjax.common import resources
from railjax.common.checks import check_number
from railjax.common.jsonio import to_jsonable
from railjax.common.precision import require_float64
from railjax.common.progress import check_progress, progress_bar
from railjax.common.units import check_speeds_kmh, kmh_to_ms
from railjax.model.options import ModelOptions, check_options
from railjax.model.params import VehicleParams, validate_params
from railjax.solve.plan import RunConfig
from railjax.studies.stability import (
    DEFAULT_AMPLITUDES_M,
    DEFAULT_DURATION_S,
    FLOOR_M,
    MAX_CHUNK,
    SAVE_SPACING_M,
    SETTLE_TOL,
    WINDOW_FRACTION,
    MemberRunner,
    bifurcation_kind,
    check_amplitudes,
    check_decay_test,
    decay_test_text,
    inner_speeds,
    onset,
    study_plan,
    to_mm,
)

__all__ = ["StabilityMap", "linear_at", "stability_map"]


@dataclasses.dataclass(frozen=True)
class StabilityMap:
    """Result of :func:`stability_map`: the non-linear critical speed of every parameter set.

    Attributes:
        linear: the linear critical speeds of the same sets, same creep law
            (:class:`railjax.analysis.critical_speed.CriticalSpeedMap`; its ``design``).
        nonlinear_critical_speed_kmh: ``design.shape`` lowest speed with sustained motion [km/h]
            (NaN: every run decayed).
        onset_low_kmh: ``design.shape`` highest all-decayed speed below it [km/h] (NaN: none).
        bifurcation: ``design.shape`` ``"subcritical"``, ``"supercritical"`` or ``None``.
        settings: the runs (durations, windows, decay test, speeds, disturbances).
    """

    linear: object
    nonlinear_critical_speed_kmh: np.ndarray
    onset_low_kmh: np.ndarray
    bifurcation: np.ndarray
    settings: dict

    @property
    def design(self):
        """The parameter design (:class:`railjax.model.vary.ParameterDesign`)."""
        return self.linear.design

    def to_dict(self) -> dict:
        """JSON-ready: the linear map's sets, each with its non-linear record."""
        extra = []
        for i in range(self.design.n_sets):
            idx = np.unravel_index(i, self.design.shape)
            extra.append({
                "nonlinear_critical_speed_kmh": to_jsonable(self.nonlinear_critical_speed_kmh[idx]),
                "onset_bracket_kmh": [to_jsonable(self.onset_low_kmh[idx]),
                                      to_jsonable(self.nonlinear_critical_speed_kmh[idx])],
                "bifurcation": self.bifurcation[idx],
            })  # fmt: skip
        doc = self.linear.to_dict(extra)
        doc["runs"] = {k: v for k, v in self.settings.items() if k != "settle_tol"}
        doc["units"] = {"settle_tol": "1"}
        doc["runs"]["settle_tol"] = self.settings["settle_tol"]
        return doc


def stability_map(
    params: VehicleParams,
    vary,
    speeds_kmh,
    amplitudes_m=DEFAULT_AMPLITUDES_M,
    *,
    duration_s: float = DEFAULT_DURATION_S,
    options: ModelOptions = ModelOptions(),
    refine: bool = True,
    floor_m: float = FLOOR_M,
    settle_tol: float = SETTLE_TOL,
    progress: bool | None = None,
) -> StabilityMap:
    """:func:`stability` for every parameter set of ``vary``, all sets in one compiled program.

    Members are ``set x speed x disturbance``; the refinement batch (of the same size, hence the
    same program) splits each set's own interval below its first sustained motion. Beside it, the
    linear critical speed of every set (:func:`railjax.analysis.critical_speed.critical_speed_map`,
    same creep law).

    Args:
        params: the car whose values ``vary`` replaces.
        vary: a grid ``{name: values}`` or a list of ``{name: value}`` sets, SI
            (:func:`railjax.model.vary.parameter_design`).
        speeds_kmh: speeds of the grid [km/h], the same for every set.
        amplitudes_m: lateral disturbances [m] (:func:`stability`).
        duration_s: run length at the highest speed [s].
        options: model choices; the linear map uses the same.
        refine: run the refinement batch.
        floor_m: final amplitude under which a run has decayed [m].
        settle_tol: relative change between the two final windows that counts as settled [1].
        progress: a bar over the compiled calls (``None``: on a terminal).
    """
    from railjax.analysis.critical_speed import check_modes_grid, critical_speed_map
    from railjax.model.vary import parameter_design, parameter_sets
    from railjax.solve.plan import plan_for_sets

    require_float64()
    validate_params(params)
    check_options(options)
    progress = check_progress(progress)
    check_modes_grid(vary)
    sets = parameter_sets(params, parameter_design(vary))
    v = np.unique(check_speeds_kmh(speeds_kmh))
    half = min(0.5 * float(p.track.clearance) for p in sets)
    a = check_amplitudes(amplitudes_m, half)
    duration_s = check_number(duration_s, "duration_s", unit="s", positive=True)
    floor_m, settle_tol = check_decay_test(floor_m, settle_tol)
    refine = bool(refine) and v.size >= 2
    study_plan(params, v, duration_s, options, "rk4")  # the same checks as stability()
    config = RunConfig(length_m=duration_s * kmh_to_ms(float(v.max())), lead_in_m=0.0,
                       save_spacing_m=SAVE_SPACING_M, options=options)  # fmt: skip
    plan = plan_for_sets(config, sets, v)  # stable for every set
    n_window = int(WINDOW_FRACTION * plan.n_saves)
    n_members = len(sets) * v.size * a.size
    resources.check_run(plan, what="stability map", n_members=n_members * (1 + refine),
                        chunk=min(n_members, MAX_CHUNK), given_track_nodes=2, keep_series=False,
                        n_sets=len(sets))  # fmt: skip
    calls = -(-n_members // min(n_members, MAX_CHUNK)) * (1 + refine)
    desc = f"stability map, {len(sets)} sets x {v.size * a.size} runs"
    with progress_bar(progress, total=calls, unit="call", desc=desc) as bar:
        runner = MemberRunner(sets, plan, n_window, n_members, bar, floor_m, settle_tol)
        grids = runner.run(v, a)
        onsets = [onset([g]) for g in grids]
        refined = [None] * len(sets)
        if refine and any(math.isfinite(lo) for lo, _ in onsets):
            # A set without a bracket re-runs its grid's speeds; those runs are not used.
            inner = np.stack([inner_speeds(lo, hi, v.size) if math.isfinite(lo) else v
                              for lo, hi in onsets])  # fmt: skip
            refined = runner.run(inner, a)
    linear = critical_speed_map(params, vary, options=options)
    shape = linear.design.shape
    v_nl, lo_nl, kinds = np.full(len(sets), np.nan), np.full(len(sets), np.nan), []
    for k, (g, r) in enumerate(zip(grids, refined, strict=True)):
        batches = [g] + ([r] if r is not None and math.isfinite(onsets[k][0]) else [])
        lo, hi = onset(batches)
        lin = linear_at(linear, k)
        v_nl[k], lo_nl[k] = hi, lo
        kinds.append(bifurcation_kind(batches, a, hi, lo, lin))
    settings = {"duration_s": duration_s, "distance_m": plan.distance_m,
                "window_m": n_window * plan.save_spacing_m, "step_m": plan.step_m,
                "speeds_kmh": v.tolist(), "disturbances_mm": [to_mm(x) for x in a],
                "creep_law": options.creep_law, "flange": options.flange,
                "settle_tol": settle_tol, "floor_mm": floor_m * 1e3,
                "decay_test": decay_test_text(floor_m, settle_tol)}  # fmt: skip
    return StabilityMap(linear, v_nl.reshape(shape), lo_nl.reshape(shape),
                        np.array(kinds, dtype=object).reshape(shape), settings)  # fmt: skip


def linear_at(linear, k: int) -> CriticalSpeed:
    """Set ``k`` (row-major) of a critical-speed map as a :class:`CriticalSpeed`."""
    idx = np.unravel_index(k, linear.design.shape)
    return CriticalSpeed(float(linear.speed_kmh[idx]), bool(linear.found[idx]),
                         bool(linear.unstable_at_v_min[idx]), linear.v_min_kmh, linear.v_max_kmh,
                         str(linear.mode[idx]), float(linear.frequency_hz[idx]),
                         float(linear.margin[idx]))  # fmt: skip
