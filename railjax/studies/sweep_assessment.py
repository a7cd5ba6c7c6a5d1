"""A whole sweep assessed by the standards: EN 12299 comfort and EN 14363 running behaviour.

:func:`assess_sweep` takes a :class:`railjax.solve.sweep.SweepResult` that kept its series and
gives, for every member (``[design...,] quality, speed, seed``), the quantities of
:func:`railjax.analysis.series_assessment.assess_series` (docs/assessment.md §2-§4) over the
**evaluated stretch** (the samples marked ``evaluated`` in
:func:`railjax.io.results.sweep_to_dataset`; the filters run from the start of the series, so their
transients settle over the lead-in):

* comfort per floor point (centre, front, rear): ``nmv_y`` the simplified lateral mean comfort
  N_MV = 6 a_YP95 [1], ``cc_y_max`` the max of the 5 s continuous comfort C_Cy [m/s^2], ``wz_y``
  Sperling's lateral ride index [1] (Welch PSD of the unweighted acceleration);
* running behaviour: ``sum_y_2m_max`` per wheelset [N] against the Prud'homme limit,
  ``y_over_q_2m_max`` per wheel [1] against 0.8, ``instability_rms`` per wheelset [N] (band
  ``f_h +- 2`` Hz around the hunting frequency ``f_h`` of :mod:`railjax.analysis.modes` at each
  speed, one modal analysis per parameter set for all speeds) against half the Prud'homme limit.

Members that diverged are NaN. A quantity whose window does not fit in the evaluated stretch is
NaN for the whole speed, with a line in :attr:`SweepAssessment.notes`: comfort (``nmv_y``,
``cc_y_max``) when the stretch is shorter than one 5 s block, the instability rms when it is
shorter than the 100 m window or when the band ``f_h +- 2`` Hz does not fit in ``(0, fs/2)``, the
2 m means when it is shorter than 2 m. Summaries write NaN as ``null``.

Computation: per speed, one ``jax.jit`` of a ``jax.vmap`` over the members (in chunks of
:data:`CHUNK` members, the last one padded: one compilation per speed, since the sampling rate
fixes the comfort windows); the filter coefficients are arguments, not constants. Sperling's index
is a host Welch estimate over the whole batch. Results are numpy.

Example (a sweep with series; a few seconds, so not run as a doctest)::

    res = railjax.sweep(params, speeds_kmh=[200.0], n_seeds=2, length_m=300.0,
                        save_spacing_m=0.25)
    a = assess_sweep(res, params)
    a.nmv_y.shape, a.prudhomme_limit  # (1, 1, 2, 3), 48.4e3 N for the reference car
    results.summarise(res, assessment=a)["runs"][0]["safety"]
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis import modes as modal  # by module: tests stub its modal analysis
from railjax.analysis import safety as safety_mod
from railjax.analysis.comfort import (
    COMFORT_WINDOW_S,
    apply_weighting,
    continuous_comfort,
    nmv_lateral,
    sperling_wz_welch,
    weighting_filter,
)
from railjax.analysis.safety import (
    INSTABILITY_FILTER_ORDER,
    INSTABILITY_HALF_BAND_HZ,
    INSTABILITY_WINDOW_M,
    SLIDING_WINDOW_M,
    YQ_LIMIT,
    instability_filter,
    sliding_mean_distance,
    window_samples,
)
from railjax.analysis.stats import percentile_band
from railjax.model.params import VehicleParams
from railjax.solve.integrate import POINTS
from railjax.solve.samples import evaluated_samples, sampling_rates_hz

CHUNK = 64
"""Members per compiled call of the per-member assessment (bounded memory)."""

# name: (field, trailing dims, units, long_name) of the per-member variables in a dataset.
MEMBER_VARIABLES = {
    "nmv_y": (
        "nmv_y",
        ("point",),
        "1",
        "EN 12299 simplified mean comfort N_MV = 6 a_YP95, lateral term only (a lower bound)",
    ),
    "cc_y_max": (
        "cc_y_max",
        ("point",),
        "m/s^2",
        "maximum of the EN 12299 continuous comfort C_Cy (5 s rms of Wd-weighted acceleration)",
    ),
    "wz_y": ("wz_y", ("point",), "1", "Sperling ride index Wz, lateral (Welch PSD)"),
    "sum_y_2m_max": (
        "sum_y_2m_max",
        ("wheelset",),
        "N",
        "maximum |2 m sliding mean of the guiding force sum Y| (EN 14363)",
    ),
    "y_over_q_2m_max": (
        "y_over_q_2m_max",
        ("wheelset", "wheel"),
        "1",
        "maximum |2 m sliding mean of Y/Q| (EN 14363)",
    ),
    "instability_rms": (
        "instability_rms",
        ("wheelset",),
        "N",
        "maximum 100 m sliding rms of sum Y band-passed at f_hunting +- 2 Hz (EN 14363)",
    ),
}


@dataclasses.dataclass(frozen=True)
class SweepAssessment:
    """Comfort and running-behaviour quantities of every member of a sweep (numpy).

    ``lead`` is the sweep's ``(*design.shape, n_quality, n_speed, n_seed)``; ``design`` its
    ``design.shape`` (``()`` without varied parameters). NaN: diverged member, or a window that
    does not fit (see :attr:`notes`).

    Attributes:
        nmv_y: (*lead, 3) N_MV, lateral term only [1], per point centre/front/rear.
        cc_y_max: (*lead, 3) max of the continuous comfort C_Cy [m/s^2].
        wz_y: (*lead, 3) Sperling Wz, lateral [1].
        sum_y_2m_max: (*lead, 4) max |sum Y_2m| per wheelset [N].
        y_over_q_2m_max: (*lead, 4, 2) max |(Y/Q)_2m| per wheel [1].
        instability_rms: (*lead, 4) instability rms per wheelset [N].
        hunting_hz: (*design, n_speed) centre of the instability band [Hz].
        prudhomme_limit: (*design) Prud'homme limit [N].
        instability_limit: (*design) instability limit, half the Prud'homme limit [N].
        y_over_q_limit: the (Y/Q)_2m limit [1].
        fs_hz: (n_speed,) sampling rate of the save grid [Hz].
        spacing_m: save grid spacing [m].
        evaluated_m: length of the evaluated stretch on the save grid [m].
        notes: why quantities are NaN (one line per speed and quantity).
        method: ``"time loop"`` (computed in the integrator at every step, constant memory:
            :mod:`railjax.analysis.loop_assessment`) or ``"stored series"`` (from the saved series).
    """

    nmv_y: np.ndarray
    cc_y_max: np.ndarray
    wz_y: np.ndarray
    sum_y_2m_max: np.ndarray
    y_over_q_2m_max: np.ndarray
    instability_rms: np.ndarray
    hunting_hz: np.ndarray
    prudhomme_limit: np.ndarray
    instability_limit: np.ndarray
    y_over_q_limit: float
    fs_hz: np.ndarray
    spacing_m: float
    evaluated_m: float
    notes: tuple[str, ...] = ()
    method: str = "stored series"

    @property
    def design_ndim(self) -> int:
        """Number of leading design axes."""
        return np.ndim(self.prudhomme_limit)

    def cell(self, cell: tuple[int, ...], where=None) -> dict[str, Any]:
        """``{"comfort", "safety"}`` of one ``(*design, quality, speed)`` cell, bands over seeds.

        Bands are :func:`railjax.analysis.stats.percentile_band` over the seeds selected by
        ``where`` (e.g. ``~diverged``) with a finite value. ``sum_y_2m_max_kn`` and
        ``instability_rms_kn`` are the max over the wheelsets of each member [kN],
        ``y_over_q_2m_max`` the max over its eight wheels [1]; the limits are plain numbers.
        """
        d = cell[: self.design_ndim]
        iv = cell[-1]
        comfort = {
            p: {
                name: percentile_band(getattr(self, name)[cell][:, ip], where)
                for name in ("nmv_y", "cc_y_max", "wz_y")
            }
            for ip, p in enumerate(POINTS)
        }
        sy = _max_trailing(self.sum_y_2m_max[cell], 1) / 1e3
        yq = _max_trailing(self.y_over_q_2m_max[cell], 2)
        inst = _max_trailing(self.instability_rms[cell], 1) / 1e3
        safety = {
            "sum_y_2m_max_kn": percentile_band(sy, where),
            "prudhomme_limit_kn": float(self.prudhomme_limit[d]) / 1e3,
            "y_over_q_2m_max": percentile_band(yq, where),
            "y_over_q_limit": float(self.y_over_q_limit),
            "instability_rms_kn": percentile_band(inst, where),
            "instability_limit_kn": float(self.instability_limit[d]) / 1e3,
            "hunting_hz": float(self.hunting_hz[d + (iv,)]),
        }
        return {"comfort": comfort, "safety": safety}

    def dataset_variables(self, lead_dims: tuple[str, ...]) -> dict[str, Any]:
        """The per-member quantities, limits and hunting frequencies as ``xarray`` variables.

        Args:
            lead_dims: the dataset's ``(*design dims, "quality", "speed", "seed")``.
        """
        import xarray as xr

        design_dims = tuple(lead_dims[: self.design_ndim])
        out = {}
        for name, (field, trail, units, long_name) in MEMBER_VARIABLES.items():
            attrs = {
                "units": units,
                "long_name": long_name,
                "computed_over": "evaluated stretch",
                "computed_from": self.method,
            }
            out[name] = xr.Variable(lead_dims + trail, getattr(self, field), attrs)
        out["prudhomme_limit"] = xr.Variable(
            design_dims,
            np.asarray(self.prudhomme_limit, float),
            {"units": "N", "long_name": "Prud'homme limit (sum Y_2m)_lim = 10 kN + 2 Q0 / 3"},
        )
        out["instability_limit"] = xr.Variable(
            design_dims,
            np.asarray(self.instability_limit, float),
            {"units": "N", "long_name": "instability limit: half the Prud'homme limit"},
        )
        out["y_over_q_limit"] = xr.Variable(
            (), float(self.y_over_q_limit), {"units": "1", "long_name": "(Y/Q)_2m limit"}
        )
        out["hunting_frequency"] = xr.Variable(
            design_dims + ("speed",),
            np.asarray(self.hunting_hz, float),
            {
                "units": "Hz",
                "long_name": "centre of the instability band: least-damped bogie/wheelset mode "
                "of the linearised car (linear Kalker)",
            },
        )
        return out


def _max_trailing(x: np.ndarray, n_axes: int) -> np.ndarray:
    """Max over the last ``n_axes`` axes (NaN propagates)."""
    return np.max(np.asarray(x, float), axis=tuple(range(-n_axes, 0)))


@functools.partial(
    jax.jit, static_argnames=("fs", "spacing_m", "start", "comfort", "two_m", "instability")
)
def _members(acc, sum_y, y, q, wd_sos, inst_sos, *, fs, spacing_m, start, comfort, two_m,
             instability):  # fmt: skip
    """The jitted per-member quantities of a batch ``(B, n, ...)`` (vmapped over ``B``)."""
    n_win = int(round(COMFORT_WINDOW_S * fs))

    def one(acc, sum_y, y, q):
        out = {}
        if comfort:
            aw = apply_weighting(wd_sos, acc, axis=0)[start:]
            out["nmv_y"] = nmv_lateral(aw, fs, axis=0)
            cc = continuous_comfort(aw, fs, axis=0)
            out["cc_y_max"] = jnp.max(cc[n_win - 1 :], axis=0)
        if two_m:
            out["sum_y_2m_max"] = safety_mod.sum_y_2m_max(sum_y[start:], spacing_m, axis=0)
            out["y_over_q_2m_max"] = safety_mod.y_over_q_2m_max(
                y[start:], q[start:], spacing_m, axis=0
            )
        if instability:
            yb = apply_weighting(inst_sos, sum_y, axis=0)[start:]
            ms = sliding_mean_distance(yb * yb, spacing_m, INSTABILITY_WINDOW_M, 0)
            out["instability_rms"] = jnp.sqrt(jnp.max(ms, axis=0))
        return out

    return jax.vmap(one)(acc, sum_y, y, q)


def _chunked(fn, arrays: list[np.ndarray], chunk: int) -> dict[str, np.ndarray]:
    """``fn`` over the leading axis of ``arrays`` in chunks of ``chunk`` (last one padded)."""
    total = arrays[0].shape[0]
    chunk = min(chunk, total)
    outs = []
    for lo in range(0, total, chunk):
        idx = np.minimum(np.arange(lo, lo + chunk), total - 1)
        res = jax.tree_util.tree_map(np.asarray, fn(*(jnp.asarray(a[idx]) for a in arrays)))
        outs.append({k: v[: min(chunk, total - lo)] for k, v in res.items()})
    return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


def _design_params(result, params: VehicleParams) -> list[VehicleParams]:
    design = getattr(result, "design", None)
    if design is None:
        return [params]
    from railjax.model.vary import parameter_sets

    return parameter_sets(params, design)


_SHAPES = {
    "nmv_y": (3,),
    "cc_y_max": (3,),
    "wz_y": (3,),
    "sum_y_2m_max": (4,),
    "y_over_q_2m_max": (4, 2),
    "instability_rms": (4,),
}


@dataclasses.dataclass(frozen=True)
class _Grid:
    """The save grid of a sweep as the assessment needs it."""

    start: int  # first evaluated sample
    n_eval: int  # evaluated samples
    spacing_m: float
    n_2m: int  # samples of the 2 m window
    n_100m: int  # samples of the 100 m window

    @classmethod
    def of(cls, plan, n: int) -> _Grid:
        keep = evaluated_samples(plan, n)
        spacing = float(plan.save_spacing_m)
        return cls(
            start=int(np.argmax(keep)),
            n_eval=int(keep.sum()),
            spacing_m=spacing,
            n_2m=window_samples(spacing, SLIDING_WINDOW_M),
            n_100m=window_samples(spacing, INSTABILITY_WINDOW_M),
        )


def _instability_band(grid: _Grid, fs: float, f_h: float):
    """``(sos, None)`` of the instability band-pass, or ``(None, why it cannot be applied)``."""
    if grid.n_eval < grid.n_100m:
        return None, (
            f"evaluated stretch {grid.n_eval * grid.spacing_m:.0f} m holds no "
            f"{INSTABILITY_WINDOW_M:g} m window"
        )
    if not math.isfinite(f_h):
        return None, "no bogie or wheelset mode to centre the band on"
    try:
        return instability_filter(fs, f_h), None
    except ValueError as exc:
        return None, str(exc)


def _one_speed(arrays, grid: _Grid, fs: float, f_sets: np.ndarray, v: float, notes: list):
    """The quantities of the ``(B, n, ...)`` members of one speed, ``B = n_sets x members``.

    Returns ``{name: (B, ...)}`` (NaN where not computed); appends to ``notes`` why.
    """
    n_b = arrays[0].shape[0]
    n_sets = f_sets.size
    per_set = n_b // n_sets
    comfort = grid.n_eval >= int(round(COMFORT_WINDOW_S * fs))
    if not comfort:
        notes.append(
            f"{v:g} km/h: N_MV and C_Cy not computed, evaluated stretch {grid.n_eval / fs:.2f} s "
            f"shorter than one {COMFORT_WINDOW_S:g} s block"
        )
    two_m = grid.n_eval >= grid.n_2m
    if not two_m:
        notes.append(
            f"{v:g} km/h: 2 m sliding means not computed, evaluated stretch "
            f"{grid.n_eval * grid.spacing_m:g} m on a {grid.spacing_m:g} m grid holds no "
            f"{SLIDING_WINDOW_M:g} m window"
        )
    out = {name: np.full((n_b,) + shape, np.nan) for name, shape in _SHAPES.items()}
    wd = jnp.asarray(weighting_filter("wd", fs))
    for k, f_h in enumerate(f_sets):
        sos, why = _instability_band(grid, fs, float(f_h))
        if why is not None:
            line = f"{v:g} km/h: instability rms not computed, {why}"
            if line not in notes:
                notes.append(line)
        if not (comfort or two_m or sos is not None):
            continue
        fn = functools.partial(
            _members, fs=fs, spacing_m=grid.spacing_m, start=grid.start, comfort=comfort,
            two_m=two_m, instability=sos is not None,
        )  # fmt: skip
        sos = jnp.zeros((INSTABILITY_FILTER_ORDER, 6)) if sos is None else jnp.asarray(sos)
        sl = slice(k * per_set, (k + 1) * per_set)
        res = _chunked(lambda *a, fn=fn, sos=sos: fn(*a, wd, sos), [a[sl] for a in arrays], CHUNK)
        for name, val in res.items():
            out[name][sl] = val
    if grid.n_eval >= 2:
        out["wz_y"] = np.asarray(sperling_wz_welch(arrays[0][:, grid.start :], fs, axis=-2), float)
    return out


def assess_sweep(result, params: VehicleParams, *, hunting_hz=None) -> SweepAssessment:
    """Assess every member of a sweep with series (see the module docstring).

    Args:
        result: :class:`railjax.solve.sweep.SweepResult` with ``series``.
        params: the parameters the sweep ran with (varied sets are rebuilt from its design).
        hunting_hz: ``(*design, n_speed)`` (or broadcastable) centre of the instability band
            [Hz]; default :func:`railjax.analysis.modes.hunting_frequencies` per parameter set (one
            modal analysis over all speeds; skipped, NaN, when no 100 m window fits).

    Returns:
        :class:`SweepAssessment`.

    With ``RunConfig(assess=True)`` the sweep computed the quantities in its time loop
    (:mod:`railjax.analysis.loop_assessment`, at every integration step, no series needed); they are
    taken from there (``method = "time loop"``) and ``hunting_hz`` is ignored. Otherwise they are
    computed from the stored series.

    Raises:
        ValueError: the sweep neither assessed in its time loop nor kept series.
    """
    if getattr(result.metrics, "assessment", None) is not None:
        return _from_time_loop(result, params)
    if result.series is None:
        raise ValueError(
            "the sweep kept no time series and did not assess in its time loop "
            "(run it with assess=True, or with a save rate or spacing)"
        )
    s, plan = result.series, result.plan
    design = getattr(result, "design", None)
    design_shape = tuple(design.shape) if design is not None else ()
    nd = len(design_shape)
    speeds = np.asarray(result.speeds_kmh, float)
    sets = _design_params(result, params)
    lim = np.array([float(safety_mod.prudhomme_limit(p)) for p in sets]).reshape(design_shape)
    inst_lim = np.array([float(safety_mod.instability_limit(p)) for p in sets]).reshape(
        design_shape
    )
    acc = np.asarray(s.acc, float)
    lead = acc.shape[: nd + 3]  # (*design, quality, speed, seed)
    grid = _Grid.of(plan, acc.shape[nd + 3])
    f_shape = design_shape + (len(speeds),)
    if hunting_hz is not None:
        f_h = np.broadcast_to(np.asarray(hunting_hz, float), f_shape)
    elif grid.n_eval < grid.n_100m:  # no instability window fits: no modal analysis needed
        f_h = np.full(f_shape, np.nan)
    else:
        f_h = np.stack([modal.hunting_frequencies(p, speeds) for p in sets]).reshape(f_shape)
    rates = sampling_rates_hz(plan, speeds)
    cell_shape = lead[:nd] + (lead[nd], lead[nd + 2])  # one speed's members

    def at_speed(a, iv):  # (*design, nq, ns, nn, n, ...) -> (B, n, ...), set-major
        a = np.take(np.asarray(a, float), iv, axis=nd + 1)
        return a.reshape((-1,) + a.shape[nd + 2 :])

    out = {name: np.full(lead + shape, np.nan) for name, shape in _SHAPES.items()}
    notes: list[str] = []
    for iv, (v, fs) in enumerate(zip(speeds, rates, strict=True)):
        arrays = [at_speed(x, iv) for x in (s.acc, s.sum_y, s.y, s.q)]
        res = _one_speed(arrays, grid, float(fs), f_h[..., iv].reshape(-1), float(v), notes)
        idx = (slice(None),) * (nd + 1) + (iv,)
        for name, val in res.items():
            out[name][idx] = val.reshape(cell_shape + _SHAPES[name])
    diverged = np.asarray(result.metrics.diverged, bool)
    for a in out.values():
        a[diverged] = np.nan
    return SweepAssessment(
        **out,
        hunting_hz=np.asarray(f_h, float),
        prudhomme_limit=lim,
        instability_limit=inst_lim,
        y_over_q_limit=YQ_LIMIT,
        fs_hz=np.asarray(rates, float),
        spacing_m=grid.spacing_m,
        evaluated_m=grid.n_eval * grid.spacing_m,
        notes=tuple(notes),
    )


def _time_loop_notes(ra, speeds: np.ndarray, plan) -> list[str]:
    """Why the time-loop quantities are NaN, one line per speed and quantity."""
    notes = []
    evaluated_m = (plan.i_end - plan.i_start) * plan.step_m
    for iv, v in enumerate(speeds):
        blocks = np.asarray(ra.n_comfort_blocks)[..., iv, :]
        if np.all(blocks == 0):
            notes.append(
                f"{v:g} km/h: N_MV and C_Cy not computed, evaluated stretch "
                f"{evaluated_m / (v / 3.6):.2f} s shorter than one "
                f"{COMFORT_WINDOW_S:g} s block"
            )
        if evaluated_m < SLIDING_WINDOW_M:
            notes.append(
                f"{v:g} km/h: 2 m sliding means not computed, evaluated stretch "
                f"{evaluated_m:g} m holds no {SLIDING_WINDOW_M:g} m window"
            )
        if evaluated_m < INSTABILITY_WINDOW_M:
            notes.append(
                f"{v:g} km/h: instability rms not computed, evaluated stretch "
                f"{evaluated_m:.0f} m holds no {INSTABILITY_WINDOW_M:g} m window"
            )
        elif np.all(~np.isfinite(np.asarray(ra.hunting_hz)[..., iv, :])):
            notes.append(
                f"{v:g} km/h: instability rms not computed, no bogie or wheelset mode whose "
                f"band f_h +- {INSTABILITY_HALF_BAND_HZ:g} Hz lies above 0 Hz"
            )
    return notes


def _from_time_loop(result, params: VehicleParams) -> SweepAssessment:
    """The :class:`SweepAssessment` of a sweep that assessed in its time loop."""
    ra = jax.tree_util.tree_map(lambda a: np.asarray(a, float), result.metrics.assessment)
    plan = result.plan
    design = getattr(result, "design", None)
    design_shape = tuple(design.shape) if design is not None else ()
    sets = _design_params(result, params)
    lim = np.array([float(safety_mod.prudhomme_limit(p)) for p in sets]).reshape(design_shape)
    inst_lim = np.array([float(safety_mod.instability_limit(p)) for p in sets]).reshape(
        design_shape
    )
    speeds = np.asarray(result.speeds_kmh, float)
    out = {name: np.array(getattr(ra, name), float) for name in _SHAPES}
    diverged = np.asarray(result.metrics.diverged, bool)
    for a in out.values():
        a[diverged] = np.nan
    # The band centre is one per (set, speed): that of the first quality and seed.
    nd = len(design_shape)
    f_h = ra.hunting_hz[(slice(None),) * nd + (0, slice(None), 0)]
    return SweepAssessment(
        **out,
        hunting_hz=np.asarray(f_h, float),
        prudhomme_limit=lim,
        instability_limit=inst_lim,
        y_over_q_limit=YQ_LIMIT,
        fs_hz=speeds / 3.6 / np.array([p.step_m for p in (result.plans or [plan] * len(speeds))]),
        spacing_m=float(plan.step_m),
        evaluated_m=(plan.i_end - plan.i_start) * plan.step_m,
        notes=tuple(_time_loop_notes(ra, speeds, plan)),
        method="time loop",
    )
