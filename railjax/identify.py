"""Identify the paper's unstated parameters from its published observables (gradient-based).

The paper (spec `reference-results.md`) states the car's parameters (spec `model.md` §4) but not
the wheel/rail geometry beyond ``r0`` and ``e0``, the floor height, nor how its track was
synthesised beyond the quality level. What it does publish is a set of observables of one QN2
realisation: Table 2 (max and rms of the floor lateral acceleration at three points, 100 and
200 km/h), a wheelset hunting line at about 3.6 Hz at 200 km/h, lateral wheelset displacements
below 6 mm at 200 km/h with the leading wheelset of each bogie moving more than the trailing one,
and the carbody centre below the bogie points. :func:`identify` fits chosen unknowns, each inside
a stated plausible range (:data:`UNKNOWNS`), to those observables.

**Residuals** (:data:`OBSERVABLES`, each dimensionless, weighted by its own uncertainty):

* ``table2/<speed>/<point>/<stat>``, 12 cells: ``log(m / paper) / s``, with ``m`` the
  Harrell-Davis median over the seeds (smooth in the parameters; :func:`railjax.assess.percentile`)
  and ``s`` the spread of ``log`` of the cell over the seeds at the starting point (the paper's
  value is *one* realisation: its own scatter about the median is that spread). A max over time
  is differentiable almost everywhere (the derivative of the signal at its peak); the median over
  seeds averages the switches of the peak between places;
* ``hunting_hz``: ``log(f / 3.6 Hz) / s_f`` with ``f`` the damped frequency of the least-damped
  bogie or wheelset mode of the linearised car at 200 km/h (:func:`railjax.modes.modes`, the run's
  creep law) and ``s_f = 0.03`` (the line is read from a spectrum plot, "about 3.6 Hz");
* ``u_below_6mm``: ``softplus((u - 5.75 mm) / 0.1 mm)``, ``u`` the seed median of the largest
  ``|u|`` of the four wheelsets at 200 km/h (about 0 below 5.5 mm, 2.5 at 6 mm, 7.5 at 6.5 mm);
* ``leading_above_trailing/bogie<k>``: ``softplus((u_trail - u_lead) / 0.1 mm)``, medians;
* ``centre_below_bogies/<speed>/<stat>``: ``softplus((a_centre - min(a_front, a_rear)) / 5e-3
  m/s^2)`` on the medians.

**Parametrisation**: each unknown ``p`` in its box ``[lo, hi]`` as ``log p = log lo + (log hi -
log lo) sigmoid(z)`` (:class:`railjax.tune.Tunable`, the tuner's coordinates). Vehicle parameters
go through :func:`railjax.params.with_values`; ``alignment_scale`` multiplies the D1 sigma of the
quality level (the paper may have scaled another band or quantity to QN2: spec
`reference-results.md`). The synthesised wavelength band is static in the track synthesis (FFT
bins), so it is identified on a small grid around the gradient fit (``band_grid``): each band
point is scored with the fitted continuous unknowns, the best one refitted.

**Fit**: Levenberg-Marquardt on the residuals (Gauss-Newton steps ``(J'J + mu diag J'J) dz =
-J'r``, ``mu`` adapted on acceptance), the Jacobian ``J = dr/dz`` by forward mode (one batched
``jax.jvp`` tangent per unknown, memory independent of the length). The loss is ``sum r^2``.

**Identifiability**: at the fit, ``J_theta = dr/d log p`` (relative sensitivities); the
Gauss-Newton (Fisher) information ``F = J_theta' J_theta`` (residuals in units of their
uncertainty, so ``F^-1`` is the covariance of ``log p``): standard errors, the correlation matrix,
``F``'s eigenvalues and directions (a small eigenvalue: a combination the data do not pin down).
A value within 2 % (of the log box) of a bound is reported as ``at_bound``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from railjax import modes as _modes
from railjax import resources
from railjax.assess import _hunting_mode_frequency, percentile
from railjax.dynamics import prepare
from railjax.engine import sweep_members
from railjax.errors import ConfigError
from railjax.integrate import POINTS
from railjax.options import ModelOptions
from railjax.params import (
    UNITS,
    VehicleParams,
    parameter_names,
    save_preset,
    to_dict,
    unknown_parameters_message,
    with_values,
)
from railjax.plan import RunConfig, RunPlan, TrackSpec, default_step_m, make_plan
from railjax.runtime import require_float64
from railjax.track import quality_sigma
from railjax.tune import Tunable, _values
from railjax.validate import check_seeds

__all__ = [
    "OBSERVABLES",
    "PAPER_HUNTING_HZ",
    "UNKNOWNS",
    "DEFAULT_UNKNOWNS",
    "IdentifyProblem",
    "IdentifyResult",
    "Unknown",
    "check_identification",
    "check_unknowns",
    "identification_problem",
    "identify",
    "paper_cells",
]

PAPER_HUNTING_HZ = 3.6
"""Wheelset hunting line in the paper's carbody spectra at 200 km/h, QN2 [Hz] ("about")."""
HUNTING_LOG_SD = 0.03
"""Uncertainty of ``log f`` for the hunting line read from a spectrum plot (about 0.1 Hz)."""
U_LIMIT_M = 6.0e-3
"""The paper: maximum lateral wheelset displacements below 6 mm at 200 km/h (QN2)."""
U_PENALTY_START_M = 5.75e-3
U_PENALTY_SCALE_M = 1.0e-4
A_ORDER_SCALE = 5.0e-3
"""Width [m/s^2] of the softplus of the 'centre below the bogie points' residuals."""
BOUND_FRACTION = 0.02
"""A value within this fraction of its log box from a bound is reported as at the bound."""
SPEEDS_KMH = (100.0, 200.0)
VMAX_KMH = 200.0
_HINT = resources.spell("use fewer seeds or a shorter length_m",
                        "use fewer --seeds or a shorter --length-m")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Unknown:
    """An unknown of the identification: its plausible range and where the range comes from."""

    name: str
    lo: float
    hi: float
    unit: str
    why: str


UNKNOWNS: dict[str, Unknown] = {
    u.name: u
    for u in (
        Unknown("conicity", 0.05, 0.40, "1",
                "equivalent conicity of passenger-car wheels in service: 0.05 (new, well-"
                "maintained) to 0.4 (hollow-worn); spec contact.md, EN 14363 reference "
                "conicities"),
        Unknown("eps_gamma", 1.0, 15.0, "1",
                "contact-angle parameter e0/(R_w - R_r) of a circular-arc wheel/rail pair for "
                "worn-wheel hollow radii R_w from 0.35 to 1.0 m on the 0.30 m UIC 60 crown"),
        Unknown("roll_coeff", 0.02, 0.30, "1",
                "wheelset roll coefficient: from below the circular-arc value gamma0 = 0.05 up to "
                "a pure cone's value (= conicity, at most 0.3)"),
        Unknown("wheel_transverse_radius", 0.35, 1.0, "m",
                "worn-wheel hollow (concave) radius, above the 0.30 m rail crown for a conformal "
                "contact, up to a lightly worn tread; sets the Hertz curvature sum"),
        Unknown("h_floor", 0.7, 1.3, "m",
                "floor 0.9 to 1.5 m above the rail with the carbody centre of mass 2.21 m above "
                "it (preset geometry): depth 0.71 to 1.31 m below the centre of mass"),
        Unknown("alignment_scale", 0.3, 1.5, "1",
                "factor on the D1 sigma of QN2: the paper may have scaled another band to it "
                "(spec reference-results.md); for the ORE B176 shape the D1 sigma is 0.30 of the "
                "0.5-200 m band's, 0.38 of 1-120 m's, 0.56 of 1-60 m's; up to 1.5 for a rough "
                "realisation"),
        Unknown("mu", 0.2, 0.45, "1", "wheel/rail friction, wet to dry rail (spec contact.md §4)"),
    )
}  # fmt: skip
"""The unknowns :func:`identify` knows, with their plausible ranges (SI) and reasons."""

DEFAULT_UNKNOWNS = ("conicity", "eps_gamma", "wheel_transverse_radius", "h_floor",
                    "alignment_scale")  # fmt: skip
"""Fitted when none are named: the paper's unstated geometry and the track amplitude."""

TRACK_UNKNOWNS = ("alignment_scale",)
DEFAULT_BAND_GRID = ((1.0, 2.0, 3.0), (25.0, 60.0, 120.0))
"""``(lambda_min_m values, lambda_max_m values)`` tried around the fit [m] (issue: 1-3 m and
25-150 m)."""

PAPER_TABLE2 = {
    "100": {"centre": {"max": 0.29, "rms": 0.08}, "front": {"max": 0.28, "rms": 0.10},
            "rear": {"max": 0.38, "rms": 0.12}},
    "200": {"centre": {"max": 0.32, "rms": 0.09}, "front": {"max": 0.40, "rms": 0.14},
            "rear": {"max": 0.44, "rms": 0.12}},
}  # fmt: skip
"""Spec `reference-results.md`, the paper's Table 2, QN2 [m/s^2]."""

STATS = ("max", "rms")


def _observable_names() -> tuple[str, ...]:
    names = [f"table2/{s:g}/{p}/{q}" for s in SPEEDS_KMH for q in STATS for p in POINTS]
    names += ["hunting_hz", "u_below_6mm", "leading_above_trailing/bogie1",
              "leading_above_trailing/bogie2"]  # fmt: skip
    names += [f"centre_below_bogies/{s:g}/{q}" for s in SPEEDS_KMH for q in STATS]
    return tuple(names)


OBSERVABLES = _observable_names()
"""Names of the residuals, in order (see the module docstring)."""
N_TABLE = 12


@dataclasses.dataclass(frozen=True)
class IdentifyProblem:
    """A validated identification problem (build with :func:`identification_problem`).

    Attributes:
        params: the starting car (vehicle parameters not identified keep these values).
        tunable: the vehicle unknowns and ``alignment_scale`` as tuned coordinates.
        seeds: QN2 track seeds (common random numbers at every evaluation).
        plans: one static run layout per speed (100, 200 km/h).
        track: track synthesis settings (the band of the current grid point).
        config: the run asked for (length, lead-in, creep law).
        sigma_m: QN2 D1 sigma before ``alignment_scale`` [m].
        log_sd: (12,) spread over the seeds of log of each Table 2 cell (the weights).
        modes_options: model options of the linearisation (hunting line).
        table2_target: (12,) the Table 2 values fitted [m/s^2], :data:`OBSERVABLES` order
            (default: the paper's).
        hunting_target_hz: the hunting line fitted [Hz] (default: the paper's 3.6 Hz).
    """

    params: VehicleParams
    tunable: Tunable
    seeds: tuple[int, ...]
    plans: tuple[RunPlan, ...]
    track: TrackSpec
    config: RunConfig
    sigma_m: float
    log_sd: tuple[float, ...] | None = None
    modes_options: ModelOptions = ModelOptions()
    table2_target: tuple[float, ...] = ()
    hunting_target_hz: float = PAPER_HUNTING_HZ

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the unknowns, in coordinate order."""
        return self.tunable.names

    @property
    def static(self):
        """What the compiled programs depend on (hashable)."""
        return (self.tunable.names, self.tunable.bounded, self.plans, self.track,
                self.modes_options)  # fmt: skip

    def values(self, z) -> dict[str, float]:
        """``{unknown: value}`` [SI] at coordinates ``z``."""
        return self.tunable.as_dict(z)

    def car(self, z) -> VehicleParams:
        """The vehicle parameters at ``z`` (``alignment_scale`` is not one)."""
        v = self.values(z)
        return with_values(self.params, **{n: x for n, x in v.items() if n not in TRACK_UNKNOWNS})

    def hunting_reference(self, z) -> complex:
        """The hunting eigenvalue at ``z`` (host; its frequency is the ``hunting_hz`` residual)."""
        ms = _modes.modes(self.car(z), SPEEDS_KMH[-1], self.modes_options)
        f = _hunting_mode_frequency(ms)
        if not math.isfinite(f):
            raise ConfigError("no bogie or wheelset mode at 200 km/h: cannot fit the hunting line")
        i = int(np.argmin(np.abs(ms.frequency_hz - f)))
        return complex(ms.eigenvalues[i])

    def evaluate(self, z, *, jacobian: bool = False):
        """``(residuals (n_obs,), aux[, J (n_obs, n)])`` at ``z`` (host wrapper, compiled)."""
        if self.log_sd is None:
            raise ConfigError("the problem has no Table 2 weights yet (identification_problem)")
        lam = self.hunting_reference(z)
        args = (self.params, self.tunable.arrays(), jnp.asarray(z, jnp.float64),
                jnp.asarray(self.seeds), jnp.float64(self.sigma_m), jnp.asarray(self.log_sd),
                jnp.complex128(lam), jnp.asarray(self.table2_target or paper_cells()),
                jnp.float64(self.hunting_target_hz))  # fmt: skip
        if jacobian:
            r, aux, jac = _residuals_and_jacobian_jit(self.static, *args)
            return np.asarray(r), _host(aux), np.asarray(jac)
        r, aux = _residuals_jit(self.static, *args)
        return np.asarray(r), _host(aux)


def _host(aux) -> dict:
    return jax.tree_util.tree_map(lambda a: np.asarray(a), aux)


def _members_metrics(static, params, arrays, z, seeds, sigma):
    """Cells, displacements and the divergence flag of the problem's members at ``z``."""
    names, bounded, plans, track, options = static
    values = _values(bounded, arrays, z)
    car = {n: values[i] for i, n in enumerate(names) if n not in TRACK_UNKNOWNS}
    scale = jnp.float64(1.0)
    for i, n in enumerate(names):
        if n == "alignment_scale":
            scale = values[i]
    model = prepare(with_values(params, **car))
    n = seeds.shape[0]
    acc_max, acc_rms, u_max, diverged = [], [], [], []
    for plan, v in zip(plans, SPEEDS_KMH, strict=True):
        m, _ = sweep_members(plan, track, model, seeds, jnp.full(n, sigma * scale),
                             jnp.full(n, v))  # fmt: skip
        acc_max.append(m.acc_max)
        acc_rms.append(m.acc_rms)
        u_max.append(m.u_max)
        diverged.append(m.diverged)
    return model, jnp.stack(acc_max), jnp.stack(acc_rms), jnp.stack(u_max), jnp.stack(diverged)


def _cells(acc_max, acc_rms):
    """(12, n_seeds) Table 2 cells in :data:`OBSERVABLES` order (speed, stat, point)."""
    return jnp.concatenate([jnp.stack([acc_max[i].T, acc_rms[i].T]).reshape(6, -1)
                            for i in range(len(SPEEDS_KMH))])  # fmt: skip


def paper_cells() -> np.ndarray:
    """(12,) the paper's Table 2 [m/s^2] in :data:`OBSERVABLES` order."""
    return np.array([PAPER_TABLE2[f"{s:g}"][p][q] for s in SPEEDS_KMH for q in STATS
                     for p in POINTS])  # fmt: skip


def _median(x):
    return percentile(x, 50.0, smooth=True)


def _residuals(static, params, arrays, z, seeds, sigma, log_sd, lam_ref, target, f_target):
    """The residual vector of the module docstring, and what it is made of."""
    options = static[4]
    model, acc_max, acc_rms, u_max, diverged = _members_metrics(static, params, arrays, z,
                                                                seeds, sigma)  # fmt: skip
    cells = _cells(acc_max, acc_rms)  # (12, S)
    med = _median(cells)
    r_table = jnp.log(med / target) / log_sd
    # Hunting line: the eigenvalue nearest the host's pick (the same mode), its damped frequency.
    lam = jnp.linalg.eigvals(_modes.jacobian(model, SPEEDS_KMH[-1], options))
    k = jnp.argmin(jnp.abs(lam - lam_ref))
    f_h = jnp.abs(lam[k].imag) / (2.0 * jnp.pi)
    r_hunt = jnp.log(f_h / f_target) / HUNTING_LOG_SD
    u = _median(u_max[-1].T)  # (4,) per wheelset at 200 km/h
    r_u = jax.nn.softplus((jnp.max(u) - U_PENALTY_START_M) / U_PENALTY_SCALE_M)
    # Wheelsets 1, 2 in the front bogie, 3, 4 in the rear; 1 and 3 lead.
    r_lead = jax.nn.softplus((u[jnp.array([1, 3])] - u[jnp.array([0, 2])]) / U_PENALTY_SCALE_M)
    m = med.reshape(len(SPEEDS_KMH) * len(STATS), len(POINTS))
    r_order = jax.nn.softplus((m[:, 0] - jnp.minimum(m[:, 1], m[:, 2])) / A_ORDER_SCALE)
    r = jnp.concatenate([r_table, r_hunt[None], r_u[None], r_lead, r_order])
    bad = jnp.any(diverged)
    r = jnp.where(bad, jnp.nan, r)
    aux = {"median": med, "log_spread": jnp.std(jnp.log(cells), axis=-1, ddof=1),
           "hunting_hz": f_h, "u_median_200_m": u, "n_diverged": jnp.sum(diverged)}  # fmt: skip
    return r, aux


@functools.partial(jax.jit, static_argnums=0)
def _residuals_jit(static, *args):
    return _residuals(static, *args)


@functools.partial(jax.jit, static_argnums=0)
def _residuals_and_jacobian_jit(static, params, arrays, z, *rest):
    def push(t):
        return jax.jvp(lambda x: _residuals(static, params, arrays, x, *rest), (z,), (t,),
                       has_aux=True)  # fmt: skip

    eye = jnp.eye(z.shape[0], dtype=z.dtype)
    r, tangents, aux = jax.vmap(push, out_axes=(None, 0, None))(eye)
    return r, aux, tangents.T


# --- building the problem ----------------------------------------------------------------------


def check_unknowns(names, bounds=None) -> tuple[tuple[str, ...], dict[str, tuple[float, float]]]:
    """Validated ``(names, {name: (lo, hi)})``: known names, no repeats, valid ranges [SI]."""
    names = tuple([names] if isinstance(names, str) else (names or DEFAULT_UNKNOWNS))
    known = set(parameter_names()) | set(TRACK_UNKNOWNS)
    bad = [n for n in names if n not in known]
    if bad:
        raise ConfigError(unknown_parameters_message(bad, " to identify"))
    if len(set(names)) != len(names):
        raise ConfigError(f"unknown named twice in {', '.join(names)}")
    bounds = dict(bounds or {})
    stray = sorted(set(bounds) - set(names))
    if stray:
        raise ConfigError(f"bounds given for parameter(s) not identified: {', '.join(stray)}")
    box = {}
    for n in names:
        if n in bounds:
            lo, hi = (float(x) for x in bounds[n])
        elif n in UNKNOWNS:
            lo, hi = UNKNOWNS[n].lo, UNKNOWNS[n].hi
        else:
            raise ConfigError(f"{n} has no default range: give its bounds ({UNITS[n]})")
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise ConfigError(f"bounds of {n} must satisfy 0 < lo < hi, got {lo:g}:{hi:g}")
        box[n] = (lo, hi)
    return names, box


def _start(params: VehicleParams, names, box, start) -> list[float]:
    """Starting values: the given ones, else the car's (1 for the scale), moved inside the box."""
    current = to_dict(params) | {"alignment_scale": 1.0}
    start = dict(start or {})
    out = []
    for n in names:
        lo, hi = box[n]
        v = float(start.get(n, current[n]))
        margin = (hi / lo) ** 0.05
        out.append(min(max(v, lo * margin), hi / margin))  # inside: sigmoid(z) finite
    return out


def _plans(params, config, box, names) -> tuple[RunPlan, ...]:
    """One plan per speed, its step stable for every value of the unknowns' box (corners)."""
    plans = []
    for v in SPEEDS_KMH:
        step = default_step_m(params, v)
        for n in names:
            if n in TRACK_UNKNOWNS:
                continue
            for x in box[n]:
                step = min(step, default_step_m(with_values(params, **{n: x}), v))
        cfg = config if config.step_m is not None else dataclasses.replace(config, step_m=step)
        plans.append(make_plan(cfg, params, [v]))
    return tuple(plans)


def check_identification(params, names, box, config: RunConfig, track: TrackSpec, n_seeds: int):
    """The per-speed plans of an identification, refused beyond the resource limits first.

    What :func:`identification_problem` checks before any run (the command line calls it before
    its log line): the track settings, a stable step over the unknowns' box, and the memory of
    ``n_seeds`` members with one forward-mode tangent per unknown (:mod:`railjax.resources`).
    """
    track.validate(config.length_m + config.lead_in_m, config.lead_in_m)
    plans = _plans(params, config, box, names)
    for plan in plans:
        resources.check_run(plan, what="identification", n_members=n_seeds, chunk=n_seeds,
                            dx_m=track.dx_m, tangents=len(names), keep_series=False,
                            hint=_HINT)  # fmt: skip
    return plans


def identification_problem(
    params: VehicleParams,
    unknowns: Sequence[str] | None = None,
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    n_seeds: int = 8,
    seed0: int = 0,
    length_m: float = 1000.0,
    lead_in_m: float = 100.0,
    options: ModelOptions = ModelOptions(),
    modes_options: ModelOptions | None = None,
    track: TrackSpec = TrackSpec(),
) -> IdentifyProblem:
    """Validate an identification and weigh its Table 2 residuals (one forward run).

    Args:
        params: the starting car (e.g. ``load_preset("dumitriu2016")``).
        unknowns: names to fit (:data:`UNKNOWNS`, or any vehicle parameter with ``bounds``);
            default :data:`DEFAULT_UNKNOWNS`.
        bounds: ``{name: (lo, hi)}`` [SI] replacing the default ranges.
        start: starting values [SI] (default: the car's; 1 for ``alignment_scale``).
        n_seeds: QN2 realisations per speed (the median is over them).
        seed0: first seed.
        length_m: evaluated length per run [m] (the paper study's is 1000 m).
        lead_in_m: lead-in before it [m].
        options: model options (the paper's scenario: Polach creep, exact flange).
        modes_options: options of the linearisation for the hunting line (default ``options``).
        track: synthesis settings (the band: ``lambda_min_m``, ``lambda_max_m``).
    """
    require_float64()
    from railjax.optimize import check_count

    n_seeds = check_count("n_seeds", n_seeds)
    if n_seeds < 3:
        raise ConfigError(f"n_seeds must be at least 3 (a median and its spread), got {n_seeds}")
    seed0, _ = check_seeds(seed0, n_seeds)
    names, box = check_unknowns(unknowns, bounds)
    config = RunConfig(length_m=length_m, lead_in_m=lead_in_m, options=options)
    plans = check_identification(params, names, box, config, track, n_seeds)
    tunable = Tunable(names, tuple(_start(params, names, box, start)),
                      tuple(box[n] for n in names))  # fmt: skip
    seeds = tuple(range(seed0, seed0 + n_seeds))
    lin = options if modes_options is None else modes_options
    problem = IdentifyProblem(params, tunable, seeds, plans, track, config,
                              quality_sigma("QN2", VMAX_KMH), modes_options=lin)  # fmt: skip
    return _weighed(problem)


def _weighed(problem: IdentifyProblem) -> IdentifyProblem:
    """The problem with the Table 2 weights from the seed spread at its starting point."""
    weighed = dataclasses.replace(problem, log_sd=(1.0,) * N_TABLE)
    _, aux = weighed.evaluate(problem.tunable.z0())
    sd = np.asarray(aux["log_spread"], dtype=float)
    if not np.all(np.isfinite(sd) & (sd > 0)):
        raise FloatingPointError(f"no usable seed spread at the start (diverged runs?): {sd}")
    return dataclasses.replace(problem, log_sd=tuple(float(s) for s in sd))


# --- the fit -----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class IdentifyResult:
    """What :func:`identify` found (host values; ``to_dict`` for JSON).

    Attributes:
        problem: the problem at the chosen band.
        z: fitted coordinates.
        values: ``{unknown: value}`` [SI]; ``start``: the starting values.
        band: ``(lambda_min_m, lambda_max_m)`` chosen [m]; ``band_scores``: loss per grid point.
        residuals_start, residuals: per observable before and after.
        median_start, median: the 12 Table 2 medians [m/s^2] before and after.
        hunting_hz_start, hunting_hz: the hunting line [Hz].
        u_start_m, u_m: (4,) seed medians of max |u| at 200 km/h [m].
        jacobian: (n_obs, n) ``dr / dz`` at the fit (the fit's own coordinates).
        history: one entry per Levenberg-Marquardt iteration.
    """

    problem: IdentifyProblem
    z: np.ndarray
    values: dict[str, float]
    start: dict[str, float]
    band: tuple[float, float]
    band_scores: list[dict]
    residuals_start: np.ndarray
    residuals: np.ndarray
    median_start: np.ndarray
    median: np.ndarray
    hunting_hz_start: float
    hunting_hz: float
    u_start_m: np.ndarray
    u_m: np.ndarray
    jacobian: np.ndarray
    history: list[dict]

    @property
    def loss(self) -> float:
        """Sum of squared residuals at the fit."""
        return float(np.sum(self.residuals**2))

    @property
    def loss_start(self) -> float:
        """Sum of squared residuals at the start."""
        return float(np.sum(self.residuals_start**2))

    @property
    def params(self) -> VehicleParams:
        """The identified car."""
        return self.problem.car(self.z)

    def information(self) -> dict:
        """Fisher/Gauss-Newton information at the fit (module docstring): what is pinned down.

        Over the unknowns *not* at a bound (:meth:`at_bound`): at a bound the sigmoid's slope
        vanishes, so ``d log p / dz`` cannot be undone there, and such a value is not determined
        by the data but by its range. For each of those, ``at_bound`` gives the side and whether
        the loss still falls beyond it (``pushes_beyond``: the data ask for a value outside the
        stated range).
        """
        names = self.problem.names
        bound = self.at_bound()
        free = [i for i, n in enumerate(names) if n not in bound]
        j_log = _jacobian_log(self.problem, self.z, self.jacobian)
        info = identifiability(j_log[:, free], [names[i] for i in free]) if free else {}
        slope = 2.0 * self.jacobian.T @ self.residuals  # d loss / dz
        info["at_bound"] = {
            n: {
                "bound": bound[n],
                "loss_slope_z": float(slope[i]),
                "pushes_beyond": bool(slope[i] > 0 if bound[n] == "lower" else slope[i] < 0),
            }
            for i, n in enumerate(names)
            if n in bound
        }
        return info

    def at_bound(self) -> dict[str, str]:
        """``{unknown: "lower" | "upper"}`` for values within :data:`BOUND_FRACTION` of a bound."""
        out = {}
        for n, b in zip(self.problem.names, self.problem.tunable.bounds, strict=True):
            s = (math.log(self.values[n]) - math.log(b[0])) / (math.log(b[1]) - math.log(b[0]))
            if s < BOUND_FRACTION:
                out[n] = "lower"
            elif s > 1 - BOUND_FRACTION:
                out[n] = "upper"
        return out

    def table2_inside(self, which: str = "fit") -> int:
        """Table 2 cells whose paper value lies within the 5-95 % band implied by the seeds."""
        r = self.residuals if which == "fit" else self.residuals_start
        return int(np.sum(np.abs(r[:N_TABLE]) <= 1.645))

    def to_dict(self) -> dict:
        """Plain values for JSON (``railjax identify --json``)."""
        names = self.problem.names
        return {
            "unknowns": list(names),
            "values": self.values,
            "start": self.start,
            "bounds": {
                n: list(b) for n, b in zip(names, self.problem.tunable.bounds, strict=True)
            },  # fmt: skip
            "ranges_why": {n: UNKNOWNS[n].why for n in names if n in UNKNOWNS},
            "at_bound": self.at_bound(),
            "band_m": list(self.band),
            "band_scores": self.band_scores,
            "loss_start": self.loss_start,
            "loss": self.loss,
            "observables": list(OBSERVABLES),
            "residuals_start": self.residuals_start.tolist(),
            "residuals": self.residuals.tolist(),
            "table2": {
                "paper": paper_cells().tolist(),
                "target": list(self.problem.table2_target or paper_cells()),
                "median_start": self.median_start.tolist(),
                "median": self.median.tolist(),
                "log_sd": list(self.problem.log_sd),
                "inside_band_start": self.table2_inside("start"),
                "inside_band": self.table2_inside(),
            },
            "hunting_hz": {
                "paper": PAPER_HUNTING_HZ,
                "target": self.problem.hunting_target_hz,
                "start": self.hunting_hz_start,
                "fit": self.hunting_hz,
            },  # fmt: skip
            "u_max_200_m": {
                "limit": U_LIMIT_M,
                "start": self.u_start_m.tolist(),
                "fit": self.u_m.tolist(),
            },  # fmt: skip
            "information": self.information(),
            "seeds": list(self.problem.seeds),
            "length_m": self.problem.config.length_m,
            "lead_in_m": self.problem.config.lead_in_m,
            "steps_m": [p.step_m for p in self.problem.plans],
            "creep_law": self.problem.config.options.creep_law,
            "history": self.history,
        }

    def save_preset(self, path, *, name: str = "dumitriu2016-identified"):
        """Write the identified car as a preset (fitted values sourced, the rest unchanged).

        The track settings identified (``alignment_scale``, the band) go to the preset's
        ``"scenario"`` object, which ``railjax paper`` applies to the synthesised tracks.
        """
        return write_identified_preset(self, path, name=name)


def identifiability(jacobian, names) -> dict:
    """Standard errors, correlations and eigen-directions of ``F = J'J`` (``J = dr/d log p``)."""
    j = np.asarray(jacobian, dtype=float)
    fisher = j.T @ j
    w, v = np.linalg.eigh(fisher)
    cov = np.linalg.pinv(fisher, rcond=1e-12)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return {
        "names": list(names),
        "fisher": fisher.tolist(),
        "log_sd": sd.tolist(),
        "relative_sd": np.expm1(sd).tolist(),
        "correlation": np.nan_to_num(corr).tolist(),
        "eigenvalues": w.tolist(),
        "eigenvectors": v.T.tolist(),
        "condition": float(w[-1] / w[0]) if w[0] > 0 else math.inf,
    }


def _lm(
    problem: IdentifyProblem, z0, *, iterations: int, progress: bool, tol: float = 1e-4, say=None
):
    """Levenberg-Marquardt from ``z0``; returns ``(z, r, aux, J_z, history)``."""
    z = np.asarray(z0, dtype=float)
    r, aux, jac = problem.evaluate(z, jacobian=True)
    if not np.all(np.isfinite(r)):
        n = int(aux["n_diverged"])
        raise FloatingPointError(f"non-finite residuals at the start ({n} members diverged)")
    mu, history = 1e-2, []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=iterations, unit="it", desc="identify", file=sys.stderr, leave=False)
    try:
        for it in range(iterations):
            loss = float(r @ r)
            jtj, g = jac.T @ jac, jac.T @ r
            accepted = False
            for _ in range(6):  # raise mu until a step lowers the loss
                a = jtj + mu * np.diag(np.maximum(np.diag(jtj), 1e-9 * np.trace(jtj) + 1e-12))
                dz = np.linalg.solve(a, -g)
                dz = np.clip(dz, -2.0, 2.0)  # a sigmoid coordinate beyond +-2 is a big move
                r_new, aux_new = problem.evaluate(z + dz)
                loss_new = float(r_new @ r_new) if np.all(np.isfinite(r_new)) else math.inf
                if loss_new < loss:
                    accepted = True
                    break
                mu *= 10.0
            history.append({"iteration": it, "loss": loss, "mu": mu, "accepted": accepted,
                            "loss_trial": loss_new, "z": z.tolist(),
                            "values": problem.values(z)})  # fmt: skip
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.4g}")
            if say is not None:
                values = ", ".join(f"{k} {v:.4g}" for k, v in problem.values(z + dz).items())
                say(
                    f"identify: iteration {it}: loss {loss:.4g} -> {loss_new:.4g} "
                    f"({'accepted' if accepted else 'rejected'}; {values})"
                )
            if not accepted:
                break
            z = z + dz
            mu = max(mu / 3.0, 1e-6)
            done = (loss - loss_new) <= tol * loss
            r, aux, jac = problem.evaluate(z, jacobian=True)
            if done:
                break
    finally:
        if bar is not None:
            bar.close()
    history.append({"iteration": len(history), "loss": float(r @ r), "z": z.tolist(),
                    "values": problem.values(z)})  # fmt: skip
    return z, r, aux, jac, history


def _jacobian_log(problem: IdentifyProblem, z, jac_z) -> np.ndarray:
    """``dr / d log p`` from ``dr / dz`` (``d log p / dz = (log hi - log lo) s (1 - s)``)."""
    s = 1.0 / (1.0 + np.exp(-np.asarray(z, dtype=float)))
    span = np.array([math.log(b[1] / b[0]) for b in problem.tunable.bounds])
    return np.asarray(jac_z) / (span * s * (1.0 - s))


def identify(
    params: VehicleParams,
    unknowns: Sequence[str] | None = None,
    *,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    start: Mapping[str, float] | None = None,
    n_seeds: int = 8,
    seed0: int = 0,
    length_m: float = 1000.0,
    lead_in_m: float = 100.0,
    options: ModelOptions = ModelOptions(),
    modes_options: ModelOptions | None = None,
    track: TrackSpec = TrackSpec(),
    band_grid: tuple[Sequence[float], Sequence[float]] | None = None,
    iterations: int = 15,
    progress: bool = False,
    log=None,
) -> IdentifyResult:
    """Fit ``unknowns`` to the paper's observables (module docstring), then score the band grid.

    Args:
        params: the starting car.
        unknowns: names to fit (default :data:`DEFAULT_UNKNOWNS`).
        bounds: ``{name: (lo, hi)}`` [SI] replacing the default ranges.
        start: starting values [SI].
        n_seeds: QN2 realisations per speed.
        seed0: first seed.
        length_m: evaluated length per run [m].
        lead_in_m: lead-in [m].
        options: model options of the runs.
        modes_options: options of the linearisation for the hunting line (default ``options``).
        track: synthesis settings (the starting band).
        band_grid: ``(lambda_min values, lambda_max values)`` [m] scored with the fitted
            unknowns after the first fit; the best point is refitted. ``None``: the band of
            ``track`` only (no grid).
        iterations: Levenberg-Marquardt iterations per fit (at most).
        progress: progress bars on stderr.
        log: ``callable(str)`` for progress lines (e.g. ``print`` to stderr), or ``None``.

    Returns:
        :class:`IdentifyResult`.
    """
    from railjax.optimize import check_count

    iterations = check_count("iterations", iterations)
    say = log or (lambda _m: None)
    problem = identification_problem(params, unknowns, bounds=bounds, start=start,
                                     n_seeds=n_seeds, seed0=seed0, length_m=length_m,
                                     lead_in_m=lead_in_m, options=options,
                                     modes_options=modes_options, track=track)  # fmt: skip
    z0 = problem.tunable.z0()
    r0, aux0 = problem.evaluate(z0)
    say(f"identify: start loss {float(r0 @ r0):.4g} with {', '.join(problem.names)}")
    z, r, aux, jac, history = _lm(problem, z0, iterations=iterations, progress=progress, say=log)
    say(f"identify: fit loss {float(r @ r):.4g} at band {track.lambda_min_m:g}-"
        f"{track.lambda_max_m:g} m")  # fmt: skip
    scores = [{"lambda_min_m": track.lambda_min_m, "lambda_max_m": track.lambda_max_m,
               "loss": float(r @ r), "refit": True}]  # fmt: skip
    if band_grid is not None:
        best = (float(r @ r), problem)
        for lmin in band_grid[0]:
            for lmax in band_grid[1]:
                if (lmin, lmax) == (track.lambda_min_m, track.lambda_max_m):
                    continue
                spec = dataclasses.replace(track, lambda_min_m=float(lmin),
                                           lambda_max_m=float(lmax))  # fmt: skip
                trial = dataclasses.replace(problem, track=spec)
                rt, _ = trial.evaluate(z)
                loss = float(rt @ rt) if np.all(np.isfinite(rt)) else math.inf
                scores.append({"lambda_min_m": float(lmin), "lambda_max_m": float(lmax),
                               "loss": loss, "refit": False})  # fmt: skip
                say(f"identify: band {lmin:g}-{lmax:g} m: loss {loss:.4g}")
                if loss < best[0]:
                    best = (loss, trial)
        if best[1] is not problem:
            problem = best[1]
            spec = problem.track
            say(f"identify: refit at band {spec.lambda_min_m:g}-{spec.lambda_max_m:g} m")
            z, r, aux, jac, more = _lm(
                problem, z, iterations=iterations, progress=progress, say=log
            )
            history += [{**h, "band_m": [spec.lambda_min_m, spec.lambda_max_m]} for h in more]
            scores.append({"lambda_min_m": spec.lambda_min_m, "lambda_max_m": spec.lambda_max_m,
                           "loss": float(r @ r), "refit": True})  # fmt: skip
    return IdentifyResult(
        problem=problem,
        z=np.asarray(z),
        values=problem.values(z),
        start=problem.values(z0),
        band=(problem.track.lambda_min_m, problem.track.lambda_max_m),
        band_scores=scores,
        residuals_start=np.asarray(r0),
        residuals=np.asarray(r),
        median_start=np.asarray(aux0["median"]),
        median=np.asarray(aux["median"]),
        hunting_hz_start=float(aux0["hunting_hz"]),
        hunting_hz=float(aux["hunting_hz"]),
        u_start_m=np.asarray(aux0["u_median_200_m"]),
        u_m=np.asarray(aux["u_median_200_m"]),
        jacobian=np.asarray(jac),
        history=history,
    )


# --- the identified preset ---------------------------------------------------------------------


def _unit_suffix(name: str) -> str:
    unit = UNITS.get(name, "1")
    return "" if unit == "1" else f" {unit}"


def identified_source(result: IdentifyResult, name: str) -> str:
    """The source line of an identified value (its range and the fit's settings)."""
    lo, hi = dict(zip(result.problem.names, result.problem.tunable.bounds, strict=True))[name]
    why = UNKNOWNS[name].why if name in UNKNOWNS else "range given by the user"
    flag = result.at_bound().get(name)
    p = result.problem
    return (
        "identified from the paper's Table 2 and text (3.6 Hz, |u| < 6 mm) by railjax identify, "
        f"range {lo:g}-{hi:g}{_unit_suffix(name)} ({why}); fitted together with "
        f"{', '.join(n for n in p.names if n != name)}; {len(p.seeds)} QN2 seeds x "
        f"{p.config.length_m:g} m, {p.config.options.creep_law} creep"
        + (f"; AT THE {flag.upper()} BOUND of its range" if flag else "")
    )


def write_identified_preset(result: IdentifyResult, path, *, name: str):
    """Write :meth:`IdentifyResult.save_preset`'s file (vehicle values + ``"scenario"``)."""
    import json
    from pathlib import Path

    from railjax.safeio import write_text

    vehicle = [n for n in result.problem.names if n not in TRACK_UNKNOWNS]
    path = Path(path)
    save_preset(result.params, path, name=name,
                description=(f"The dumitriu2016 car with {', '.join(result.problem.names)} "
                             "identified from the paper's published observables by railjax "
                             "identify; every other value as dumitriu2016."),
                sources={n: identified_source(result, n) for n in vehicle})  # fmt: skip
    doc = json.loads(path.read_text())
    scenario = {
        "lambda_min_m": {"value": result.band[0], "unit": "m",
                         "source": "synthesised band chosen on a grid by railjax identify"},
        "lambda_max_m": {"value": result.band[1], "unit": "m",
                         "source": "synthesised band chosen on a grid by railjax identify"},
    }  # fmt: skip
    if "alignment_scale" in result.values:
        scenario["alignment_scale"] = {
            "value": result.values["alignment_scale"],
            "unit": "1",
            "source": identified_source(result, "alignment_scale"),
        }
    doc["scenario"] = scenario
    return write_text(path, json.dumps(doc, indent=2) + "\n")
