"""The tuning objective: named ride terms over Monte Carlo members, stability and flange penalties.

An :class:`Objective` is the reduction of a
:class:`railjax.studies.member_objective.MemberObjective` (hashable: part of the compile key). A
member that diverged contributes :data:`DIVERGED_PENALTY` in place of its terms with zero gradient
(selected away here; reverse mode drops its cotangents,
:func:`railjax.studies.member_objective.drop_nonfinite_cotangent`). See
:mod:`railjax.studies.tune` for the terms and their units.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from railjax.analysis.modes import non_neutral_real_parts
from railjax.common.checks import check_number, check_numbers
from railjax.common.errors import ConfigError
from railjax.common.units import check_speed_kmh
from railjax.model import linearise
from railjax.solve.integrate import POINTS
from railjax.solve.plan import RunPlan
from railjax.studies.stability_term import DECAY_DURATION_S

__all__ = [
    "DIVERGED_PENALTY",
    "OBJECTIVE_TERMS",
    "Objective",
]


OBJECTIVE_TERMS = {
    "rms_worst": "rms floor lateral acceleration at the worst point [m/s^2]",
    "rms_points": "weighted sum of the rms floor lateral accelerations of the 3 points [m/s^2]",
    "nmv_worst": "EN 12299 simplified mean comfort N_MV (lateral term) at the worst point [1]",
}
"""Objective terms by name (each a mean over seeds and speeds)."""

DIVERGED_PENALTY = 10.0
"""Objective value [m/s^2] a diverged member contributes instead of its terms (zero gradient)."""


# --- the objective ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Objective:
    """What is minimised (static; see the module docstring for the formulas).

    Attributes:
        terms: ``{term name: weight}`` over :data:`OBJECTIVE_TERMS` (or a name; kept as a tuple
            of ``(name, weight)`` pairs).
        point_weights: weights of centre, front, rear for ``"rms_points"``.
        min_critical_kmh: the linear critical speed must stay above this [km/h]; ``None``: no
            stability penalty.
        critical_weight: weight of the stability penalty [m/s^2].
        critical_scale: temperature of the soft maximum and of the softplus [1/s].
        flange_weight: weight of the flange penalty [m/s^2] (0: off).
        flange_fraction: the flange penalty starts near this fraction of the half clearance.
        flange_scale_m: width of the flange penalty's softplus [m].
        diverged_penalty: value of a diverged member [m/s^2].
        stability_kmh: speed [km/h] of the non-linear stability term
            (:func:`railjax.studies.stability_term.decay_measure`: how a flange-reaching disturbance
            decays on ideal track, about 0.75 on a hunting orbit, 0 when it dies out); ``None``:
            no such term.
        stability_weight: its weight [m/s^2].
        stability_duration_s: its run [s].
        stability_plan: that run's static layout; :func:`railjax.tuning_problem` sets it (for the
            box of the tuned parameters).
    """

    terms: Mapping[str, float] | tuple = (("rms_worst", 1.0),)
    point_weights: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)
    min_critical_kmh: float | None = None
    critical_weight: float = 1.0
    critical_scale: float = 0.02
    flange_weight: float = 0.0
    flange_fraction: float = 0.9
    flange_scale_m: float = 2.5e-4
    diverged_penalty: float = DIVERGED_PENALTY
    stability_kmh: float | None = None
    stability_weight: float = 1.0
    stability_duration_s: float = DECAY_DURATION_S
    stability_plan: RunPlan | None = None

    def __post_init__(self):
        terms = self.terms
        if isinstance(terms, str):
            terms = {terms: 1.0}
        terms = dict(terms)  # from a mapping or from (name, weight) pairs
        unknown = sorted(set(terms) - set(OBJECTIVE_TERMS))
        if not terms or unknown:
            raise ConfigError(
                f"unknown objective {', '.join(unknown) or '(none)'}; "
                f"objectives: {', '.join(OBJECTIVE_TERMS)}"
            )
        for name, w in terms.items():
            w = check_number(w, f"objective weight of {name}", finite=False)
            if not (math.isfinite(w) and w >= 0):
                raise ConfigError(f"objective weight of {name} must be >= 0, got {w!r}")
            terms[name] = w
        # A tuple of (name, weight) pairs: hashable, so the objective is part of a compile key.
        object.__setattr__(self, "terms", tuple((k, float(v)) for k, v in terms.items()))
        pw = check_numbers(self.point_weights, "point_weights")
        if pw.shape != (len(POINTS),) or not np.all(np.isfinite(pw) & (pw >= 0)):
            raise ConfigError(f"point_weights must be 3 non-negative numbers, got {tuple(pw)}")
        object.__setattr__(self, "point_weights", tuple(float(w) for w in pw))
        if self.min_critical_kmh is not None:
            v = check_speed_kmh(self.min_critical_kmh, name="min_critical_kmh")
            object.__setattr__(self, "min_critical_kmh", v)
        # Each a float (hashable, compared by value), one number each.
        if self.stability_kmh is not None:
            v = check_speed_kmh(self.stability_kmh, name="stability_kmh")
            object.__setattr__(self, "stability_kmh", v)
        if self.stability_plan is not None and not isinstance(self.stability_plan, RunPlan):
            raise ConfigError("stability_plan must be a RunPlan (railjax.tuning_problem sets it)")
        for name in ("critical_weight", "flange_weight", "diverged_penalty", "stability_weight"):
            v = check_number(getattr(self, name), name, finite=False)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be >= 0, got {v!r}")
            object.__setattr__(self, name, v)
        for name in ("critical_scale", "flange_fraction", "flange_scale_m",
                     "stability_duration_s"):  # fmt: skip
            v = check_number(getattr(self, name), name, finite=False)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be > 0, got {v!r}")
            object.__setattr__(self, name, v)

    def settings(self) -> dict:
        """Plain values for reports."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out.pop("stability_plan")  # a static layout, not a setting
        return out | {"terms": dict(self.terms), "point_weights": list(self.point_weights)}

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the terms."""
        return tuple(k for k, _ in self.terms)

    @property
    def unit(self) -> str:
        """The objective's unit: its terms' (``"m/s^2"``, ``"1"``), ``"mixed"`` if they differ."""
        units = {OBJECTIVE_TERMS[k].rsplit("[", 1)[1].rstrip("]") for k in self.names}
        return units.pop() if len(units) == 1 else "mixed"

    def __call__(self, metrics, model, values=None):
        """``(loss, aux)`` of the members' metrics (the reduction; traceable).

        ``aux`` has the mean of each term over the members that ran through (NaN when none
        did), the mean flange penalty, the number of diverged members, the largest ``|u|`` [m]
        and, with a stability penalty, the soft growth rate [1/s] at ``min_critical_kmh`` and
        the penalty.
        """
        diverged = metrics.diverged
        rms = metrics.acc_rms
        parts = {
            "rms_worst": jnp.max(rms, axis=-1),
            "rms_points": rms @ jnp.asarray(self.point_weights),
        }
        if metrics.assessment is not None:  # N_MV from the time loop (smooth percentile)
            parts["nmv_worst"] = jnp.max(metrics.assessment.nmv_y_smooth, axis=-1)
        member = sum(w * parts[k] for k, w in self.terms)
        u = jnp.max(metrics.u_max, axis=-1)
        flange = jnp.zeros_like(u)
        if self.flange_weight > 0:
            u_ref = self.flange_fraction * 0.5 * model.params.track.clearance
            flange = self.flange_weight * jax.nn.softplus((u - u_ref) / self.flange_scale_m)
        member = jnp.where(diverged, self.diverged_penalty, member + flange)
        loss = jnp.mean(member)
        n_ok = jnp.sum(~diverged)
        aux = {
            k: jnp.where(n_ok > 0, jnp.sum(jnp.where(diverged, 0.0, parts[k])), jnp.nan)
            / jnp.maximum(n_ok, 1)
            for k in self.names
        }
        aux["flange_penalty"] = jnp.mean(jnp.where(diverged, 0.0, flange))
        aux["n_diverged"] = jnp.sum(diverged)
        aux["u_max_m"] = jnp.max(jnp.where(diverged, 0.0, u))
        if self.min_critical_kmh is not None:
            g = soft_growth_rate(model, self.min_critical_kmh, self.critical_scale)
            penalty = self.critical_weight * jax.nn.softplus(g / self.critical_scale)
            loss = loss + penalty
            aux["growth_rate_per_s"] = g
            aux["critical_penalty"] = penalty
        if self.stability_kmh is not None:
            if self.stability_plan is None:
                raise ConfigError(
                    "the stability term needs its run: build the objective through "
                    "railjax.tuning_problem (or set stability_plan, "
                    "railjax.studies.stability_term.decay_plan)"
                )
            from railjax.studies.stability_term import decay_measure

            d = decay_measure(model, self.stability_plan, self.stability_kmh)
            loss = loss + self.stability_weight * d
            aux["stability_decay"] = d
        return loss, aux


def soft_growth_rate(model, speed_kmh, scale: float) -> jax.Array:
    """Soft maximum [1/s] of ``Re lam`` over the non-neutral eigenvalues of the Jacobian.

    ``scale * logsumexp(Re lam / scale)``: smooth through crossings of the least-damped branch,
    ``>= max Re lam`` and within ``scale * log 38`` of it (see the module docstring).
    """
    re = non_neutral_real_parts(jnp.linalg.eigvals(linearise.jacobian(model, speed_kmh)))
    return scale * jax.nn.logsumexp(re / scale)
