"""Identify the paper's unstated parameters: the fit and its identifiability.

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
import math
from collections.abc import Sequence

import numpy as np

from railjax.common.checks import check_count, check_numbers, describe
from railjax.common.errors import ConfigError
from railjax.common.progress import check_progress, progress_bar
from railjax.model.params import (
    UNITS,
    VehicleParams,
)
from railjax.model.presets import save_preset
from railjax.model.trackspec import TrackSpec
from railjax.solve.plan import RunConfig
from railjax.studies.identification import (
    BOUND_FRACTION,
    N_TABLE,
    OBSERVABLES,
    PAPER_HUNTING_HZ,
    TRACK_UNKNOWNS,
    U_LIMIT_M,
    UNKNOWNS,
    IdentifyProblem,
    IdentifySettings,
    identification_problem,
    paper_cells,
)

__all__ = [
    "IdentifyResult",
    "identify",
]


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
            # A fixed factor on the QN2 sigma (a preset's scenario) when it was not fitted.
            "alignment_scale_fixed": self.problem.alignment_scale,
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
    problem: IdentifyProblem,
    z0,
    *,
    iterations: int,
    progress: bool | None,
    tol: float = 1e-4,
    say=None,
):
    """Levenberg-Marquardt from ``z0``; returns ``(z, r, aux, J_z, history)``."""
    z = np.asarray(z0, dtype=float)
    r, aux, jac = problem.evaluate(z, jacobian=True)
    if not np.all(np.isfinite(r)):
        n = int(aux["n_diverged"])
        raise FloatingPointError(f"non-finite residuals at the start ({n} members diverged)")
    mu, history = 1e-2, []
    with progress_bar(progress, total=iterations, unit="it", desc="identify") as bar:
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
    history.append({"iteration": len(history), "loss": float(r @ r), "z": z.tolist(),
                    "values": problem.values(z)})  # fmt: skip
    return z, r, aux, jac, history


def _jacobian_log(problem: IdentifyProblem, z, jac_z) -> np.ndarray:
    """``dr / d log p`` from ``dr / dz`` (``d log p / dz = (log hi - log lo) s (1 - s)``)."""
    s = 1.0 / (1.0 + np.exp(-np.asarray(z, dtype=float)))
    span = np.array([math.log(b[1] / b[0]) for b in problem.tunable.bounds])
    return np.asarray(jac_z) / (span * s * (1.0 - s))


def check_band_grid(band_grid, track: TrackSpec, length_m, lead_in_m):
    """``band_grid`` as ``(lambda_min values, lambda_max values)`` of floats, each band valid.

    Every band of the grid must be a valid synthesis for runs of ``length_m`` after
    ``lead_in_m``; ``None`` (no grid) passes. :func:`identify` checks it before its first run,
    so that a bad band does not end the study after the first fit.

    Raises:
        ConfigError: not a pair of non-empty sequences of numbers.
        railjax.common.errors.TrackError: a band of the grid the synthesis refuses.
    """
    if band_grid is None:
        return None
    form = "band_grid must be (lambda_min values, lambda_max values) [m]"
    if not isinstance(band_grid, list | tuple) or len(band_grid) != 2:
        raise ConfigError(f"{form}, got {describe(band_grid)}")
    grid = []
    for part, label in zip(band_grid, ("lambda_min", "lambda_max"), strict=True):
        values = np.atleast_1d(check_numbers(part, f"band_grid {label} values", unit="m"))
        if values.ndim != 1 or values.size == 0:
            raise ConfigError(f"{form}: give a non-empty sequence of {label} values")
        grid.append(tuple(float(v) for v in values))
    for lmin in grid[0]:
        for lmax in grid[1]:
            spec = dataclasses.replace(track, lambda_min_m=lmin, lambda_max_m=lmax)
            spec.validate(float(length_m) + float(lead_in_m), float(lead_in_m))
    return tuple(grid)


def identify(
    params: VehicleParams,
    unknowns: Sequence[str] | None = None,
    *,
    settings: IdentifySettings | None = None,
    band_grid: tuple[Sequence[float], Sequence[float]] | None = None,
    iterations: int = 15,
    progress: bool | None = None,
    log=None,
    **changes,
) -> IdentifyResult:
    """Fit ``unknowns`` to the paper's observables (module docstring), then score the band grid.

    Args:
        params: the starting car.
        unknowns: names to fit (shorthand for the setting of that name; default
            :data:`DEFAULT_UNKNOWNS`).
        settings: what is fitted on which runs,
            :class:`railjax.studies.identification.IdentifySettings` (default: its defaults).
        band_grid: ``(lambda_min values, lambda_max values)`` [m] scored with the fitted
            unknowns after the first fit; the best point is refitted. ``None``: the band of
            the settings' ``track`` only (no grid).
        iterations: Levenberg-Marquardt iterations per fit (at most).
        progress: progress over the iterations on stderr, as for :func:`railjax.sweep`.
        log: ``callable(str)`` for progress lines (e.g. ``print`` to stderr), or ``None``.
        **changes: fields of the settings to change, e.g. ``n_seeds=4, length_m=300.0``.

    Returns:
        :class:`IdentifyResult`.
    """
    iterations = check_count("iterations", iterations)
    if unknowns is not None:
        changes["unknowns"] = unknowns
    settings = IdentifySettings.of(settings, **changes)
    track = settings.track
    if not isinstance(track, TrackSpec):
        raise ConfigError(f"track must be a TrackSpec, got {type(track).__name__}")
    config = RunConfig(length_m=settings.length_m, lead_in_m=settings.lead_in_m,
                       options=settings.options)  # fmt: skip
    band_grid = check_band_grid(band_grid, track, config.length_m, config.lead_in_m)
    progress = check_progress(progress)
    say = log or (lambda _m: None)
    problem = identification_problem(params, settings=settings)
    z0 = problem.tunable.z0()
    r0, aux0 = problem.evaluate(z0)
    say(f"identify: start loss {float(r0 @ r0):.4g} with {', '.join(problem.names)}")
    z, r, aux, jac, history = _lm(problem, z0, iterations=iterations, progress=progress, say=log)
    say(f"identify: fit loss {float(r @ r):.4g} at band {track.lambda_min_m:g}-"
        f"{track.lambda_max_m:g} m")  # fmt: skip
    scores = [{"lambda_min_m": track.lambda_min_m, "lambda_max_m": track.lambda_max_m,
               "loss": float(r @ r), "refit": True}]  # fmt: skip
    if band_grid is not None:
        trials, best = _score_band_grid(problem, z, float(r @ r), band_grid, track, say)
        scores += trials
        if best is not problem:
            problem = best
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


def _score_band_grid(problem, z, loss0, band_grid, track, say):
    """The loss at ``z`` on every other band of the grid: ``(scores, best problem)``.

    ``loss0``: the loss at ``track``'s band, which a band must beat to be the best (else the
    best is ``problem`` itself).
    """
    scores, best = [], (loss0, problem)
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
    return scores, best[1]


# --- the identified preset ---------------------------------------------------------------------


def unit_suffix(name: str) -> str:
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
        f"range {lo:g}-{hi:g}{unit_suffix(name)} ({why}); fitted together with "
        f"{', '.join(n for n in p.names if n != name)}; {len(p.seeds)} QN2 seeds x "
        f"{p.config.length_m:g} m, {p.config.options.creep_law} creep"
        + (f"; AT THE {flag.upper()} BOUND of its range" if flag else "")
    )


def write_identified_preset(result: IdentifyResult, path, *, name: str):
    """Write :meth:`IdentifyResult.save_preset`'s file (vehicle values + ``"scenario"``)."""
    import json
    from pathlib import Path

    from railjax.common.safeio import write_text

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
    elif result.problem.alignment_scale != 1.0:  # fixed, not fitted: the track it was fitted on
        scenario["alignment_scale"] = {
            "value": result.problem.alignment_scale,
            "unit": "1",
            "source": "the starting preset's scenario, held fixed by railjax identify",
        }
    doc["scenario"] = scenario
    return write_text(path, json.dumps(doc, indent=2) + "\n")
