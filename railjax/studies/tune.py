"""Gradient-based tuning of suspension parameters on a Monte Carlo ride objective.

The objective is a pure function ``z -> scalar`` of unconstrained coordinates ``z`` (one per tuned
parameter), evaluated on a fixed set of track seeds (common random numbers: every evaluation sees
the same realisations) through :func:`railjax.solve.simulate.sweep_members`, the compiled core of
:func:`railjax.solve.sweep.sweep`: the tracks are synthesised from the seeds inside the computation,
so a new parameter value never retraces.

**Parametrisation** (:class:`Tunable`): each parameter ``p`` is tuned in log space, which keeps it
positive and makes a step a relative change. Without bounds ``p = p0 exp(z)`` (``z = 0`` is the
starting car); with box bounds ``[lo, hi]`` (SI, ``0 < lo < hi``)
``log p = log lo + (log hi - log lo) sigmoid(z)``, a smooth bijection onto the open box.

**Objective** (:class:`Objective`), a weighted sum of named terms, each a mean over the members
(seeds x speeds), in m/s^2 for the acceleration terms and dimensionless for N_MV (the penalties
and :data:`DIVERGED_PENALTY` are in the units of the terms' values):

* ``"rms_worst"``: the rms floor lateral acceleration at the worst of the three points
  (centre, front, rear: docs/assessment.md §1);
* ``"rms_points"``: the weighted sum of the three points' rms (``point_weights``);
* ``"nmv_worst"``: the EN 12299 simplified mean comfort N_MV, lateral term only
  (as :func:`railjax.analysis.comfort.nmv_lateral`, Harrell-Davis 95th percentile of the 5 s rms
  values of the Wd-weighted acceleration, so that it is smooth), at the worst point, dimensionless.
  It is computed in the time loop at every step (:mod:`railjax.analysis.loop_assessment`,
  ``RunConfig(assess=True)``): no series is kept, so memory does not grow with the length, and new
  speeds keep the program. It needs at least one 5 s block of evaluated stretch at the highest
  speed; the Wd filter runs over the whole run, lead-in included, so that its 0.4 Hz high-pass has
  settled when the evaluated stretch begins;

plus two smooth penalties:

* **stability**: the linear critical speed must not fall below ``min_critical_kmh``. With
  ``g = max Re lam`` of the Jacobian (:func:`railjax.model.linearise.jacobian`, linear Kalker,
  centred equilibrium) at ``min_critical_kmh``, the car is stable there iff ``g < 0``; the penalty
  is ``critical_weight * softplus(g_s / critical_scale)`` with ``g_s`` the soft maximum
  ``critical_scale * logsumexp(Re lam / critical_scale)`` over the non-neutral eigenvalues.
  The soft maximum is what makes it differentiable everywhere: where two branches cross as the
  least-damped one the hard maximum has a kink, the soft one blends them; a complex-conjugate pair
  (equal real parts) only shifts it by ``critical_scale * log 2``, and ``g_s >= g`` always
  (conservative). Eigenvalue derivatives are the diagonal of ``V^-1 dA V`` (JAX's ``eig`` rule),
  exact for the simple eigenvalues this car has (checked against finite differences in the tests);
* **flange** (off unless ``flange_weight > 0``): ``flange_weight * softplus((u - u_ref) / s)``
  with ``u`` the largest wheelset displacement of the member and ``u_ref = flange_fraction``
  times the half clearance;

and one term of the non-linear behaviour (off unless ``stability_kmh`` is given):

* **stability_decay**: ``stability_weight * D`` with ``D`` =
  :func:`railjax.studies.stability_term.decay_measure` at ``stability_kmh`` (e.g. 1.1 x vmax): one
  run on ideal track from the wheelsets and bogies displaced to the flange, ``D`` the rms of ``u``
  over its final quarter divided by the half clearance: about 0.75 on a hunting orbit, 0 once the
  motion dies out (docs/stability.md). It runs with the smooth flange hinge whatever the
  problem's flange option, so that it has a derivative everywhere. Measured (dumitriu2016,
  ``c_xc`` and ``c_yc``): against central differences 5e-9 at 220 km/h, where the motion dies
  out; on a hunting orbit (250 km/h) the hinge curves the objective on the scale of a 1e-4
  relative step, and the differences need 1e-6 (2e-6 there, 8e-3 at 1e-4).

**Failures**: a member that diverged (non-finite, derailed, lifted wheel; see
:mod:`railjax.solve.integrate`) contributes :attr:`Objective.diverged_penalty` (10 m/s^2, about 30
times the reference car's rms) in place of its terms, with zero gradient; its own NaNs never reach
the optimiser (forward mode selects them away; reverse mode drops them per member, see
:func:`railjax.studies.member_objective.drop_nonfinite_cotangent`).

**Gradients** (:mod:`railjax.studies.member_objective`, the mechanism under tuning and
identification): forward mode (one batched ``jax.jvp`` tangent per parameter; memory independent
of the length, cost growing with the number of parameters) or reverse mode (``jax.grad`` through
the checkpointed time loop of :func:`railjax.solve.integrate.integrate`; memory O(sqrt(steps)),
cost independent of the number of parameters). ``"auto"`` picks forward mode up to
:data:`~railjax.studies.member_objective.FORWARD_MAX_PARAMS` parameters, the crossover measured
by ``benchmarks/gradient_memory.py`` (see ``benchmarks/README.md``). The run's step is stable for
every car of the bounds' box (:func:`railjax.studies.member_objective.stable_plans`).

**Flange model for gradients**: the exact dead-band flange spring (paper eq. (3)) is kinked at
the half clearance; the gradient of the Monte Carlo mean is still usable, as measured in
``benchmarks/README.md`` ("Gradients through flange contact"), so tuning runs the same exact model
as ``railjax simulate`` by default. ``ModelOptions(flange="smooth")`` is available through the
run config.
"""

from __future__ import annotations

import dataclasses
import time

from railjax.analysis import critical_speed as _modes
from railjax.common.checks import check_count, check_flag
from railjax.common.errors import ConfigError
from railjax.common.precision import require_float64
from railjax.common.progress import check_progress
from railjax.model.params import (
    UNITS,
    VehicleParams,
    with_values,
)
from railjax.studies.optimize import make_optimizer, minimise
from railjax.studies.tuning_problem import TuningProblem, check_gradient, check_tune

__all__ = [
    "TuneResult",
    "tune",
]


# --- optimisation ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """Result of :func:`tune` (host values, SI).

    Attributes:
        problem: the problem solved.
        initial: ``{"params", "objective", "validation_objective", "critical_speed_kmh"}`` of
            the starting car.
        final: the same for the returned car: the step with the best held-out objective.
        history: per step ``{"step", "objective", "validation_objective", "params",
            "n_diverged", "gradient", "z", "wall_s", "linesearch_evaluations"}`` (objectives at
            that step's parameters; the gradient in, and ``z``, the coordinates of
            :attr:`TuningProblem.tunable`; seconds since the optimisation started; lbfgs's
            line-search evaluations so far, each a forward run and its gradient).
        best_step: the step of ``final``.
        stopped_early: early stopping ended the run.
        gradient_check: :func:`check_gradient` at the start, or ``None``.
        settings: optimiser and problem settings.
        wall_s: wall time of the optimisation [s] (compilation included).
    """

    problem: TuningProblem
    initial: dict
    final: dict
    history: list[dict]
    best_step: int
    stopped_early: bool
    gradient_check: dict | None
    settings: dict
    wall_s: float

    @property
    def params(self) -> VehicleParams:
        """The tuned car."""
        return with_values(self.problem.params, **self.final["params"])

    def to_dict(self) -> dict:
        """The JSON report of ``railjax tune --json``."""
        return {
            "initial": self.initial,
            "final": self.final,
            "history": self.history,
            "best_step": self.best_step,
            "stopped_early": self.stopped_early,
            "gradient_check_rel_err": (
                None if self.gradient_check is None else self.gradient_check["rel_err"]
            ),
            "gradient_check": self.gradient_check,
            "settings": self.settings,
            "wall_s": self.wall_s,
        }

    def save_preset(self, path, *, name: str = "tuned", scenario=None):
        """Write the tuned car as a preset file (:func:`railjax.model.presets.save_preset`).

        ``scenario``: the :class:`railjax.model.scenario.TrackScenario` the car was tuned on;
        what of it applied goes into the preset's ``"scenario"``, so that the preset runs on
        the same track.
        """
        from railjax.model.presets import save_preset

        p = self.problem
        on = (
            f"{len(p.seeds)} training seeds from {p.seeds[0]} ({len(p.validation_seeds)} "
            f"held out), {p.quality} track, {'/'.join(f'{v:g}' for v in p.speeds_kmh)} km/h, "
            f"{p.config.length_m:g} m, objective {'+'.join(p.objective.names)}"
        )
        sources = {
            n: f"tuned by railjax tune from {self.initial['params'][n]:g} {UNITS[n]} ({on})"
            for n in p.tunable.names
        }
        return save_preset(
            self.params,
            path,
            name=name,
            sources=sources,
            description=f"Tuned by railjax tune: {', '.join(p.tunable.names)} on {on}.",
            scenario=None if scenario is None else scenario.preset_block(
                f"the track scenario of preset {scenario.preset}, on which railjax tune tuned "
                "the car"
            ),
        )  # fmt: skip


def _critical_speed_kmh(params: VehicleParams) -> float:
    return float(_modes.critical_speed(params))


def _point(problem, z, objective, validation) -> dict:
    params = problem.tunable.as_dict(z)
    return {
        "params": params,
        "objective": float(objective),
        "validation_objective": float(validation),
        "critical_speed_kmh": _critical_speed_kmh(with_values(problem.params, **params)),
    }


def _history(problem, run) -> list[dict]:
    """The optimiser's steps as :attr:`TuneResult.history` records, the parameters by name."""
    return [
        {
            "step": h["step"],
            "objective": h["objective"],
            "validation_objective": h["validation_objective"],
            "params": problem.tunable.as_dict(h["z"]),
            "n_diverged": int(h["aux"]["n_diverged"]),
            "gradient": h["gradient"],
            "z": h["z"],
            "wall_s": h["wall_s"],
            "linesearch_evaluations": h["linesearch_evaluations"],
            **(
                {"stability_decay": float(h["aux"]["stability_decay"])}
                if "stability_decay" in h["aux"]
                else {}
            ),  # fmt: skip
        }
        for h in run.history
    ]


def tune(
    problem: TuningProblem,
    *,
    steps: int = 30,
    optimizer: str = "adam",
    learning_rate: float = 0.1,
    patience: int | None = 10,
    gradient_mode: str = "auto",
    check: bool = False,
    progress: bool | None = None,
) -> TuneResult:
    """Minimise the training objective; return the step with the best held-out objective.

    Per step: the training loss and gradient at ``z`` (one compiled program, the one
    :func:`check_gradient` uses), the held-out loss at ``z`` (one compiled forward program) and
    the optimiser update (compiled); nothing retraces between steps. The run stops early after
    ``patience`` steps without a better held-out objective
    (:func:`railjax.studies.optimize.minimise`).

    Args:
        problem: from :func:`tuning_problem`.
        steps: optimiser steps (>= 1).
        optimizer: optax optimiser by name (:func:`railjax.studies.optimize.optimizer_names`;
            ``"lbfgs"`` with its zoom line search).
        learning_rate: step size in log space (0.1: about 10 % per step at first with adam).
        patience: early-stopping patience in steps (``None``: never).
        gradient_mode: ``"auto"``, ``"forward"`` or ``"reverse"`` (see the module docstring).
        check: run :func:`check_gradient` at the start.
        progress: progress over the steps on stderr, as for :func:`railjax.sweep`.
    """
    require_float64()
    if not isinstance(problem, TuningProblem):
        raise ConfigError(
            f"problem must be a TuningProblem (railjax.tuning_problem(params, ...)), got "
            f"{type(problem).__name__}"
        )
    check, progress = check_flag(check, "check"), check_progress(progress)
    mode = problem._mode(gradient_mode)
    # Bad settings fail before any compilation.
    make_optimizer(optimizer, learning_rate)
    learning_rate = float(learning_rate)  # a NumPy scalar too: the optimiser is cached by it
    check_count("steps", steps)
    check_count("patience", patience, allow_none=True)
    check_tune(problem, steps=steps, gradient_mode=mode)
    t_start = time.perf_counter()
    gcheck = check_gradient(problem, mode=mode) if check else None
    train = problem.members(problem.seeds)
    held = problem.members(problem.validation_seeds)
    vg, loss = problem.compiled("value_and_grad", mode), problem.compiled("loss")
    searched, search_args = problem.searched_loss(mode)
    run = minimise(
        lambda z: vg(z, train),
        problem.tunable.z0(),
        held_out=lambda z: loss(z, held),
        loss_fn=searched if optimizer == "lbfgs" else None,
        loss_args=(*search_args, train, None),
        steps=steps,
        optimizer=optimizer,
        learning_rate=learning_rate,
        patience=patience,
        progress=progress,
        desc="tune",
    )
    history = _history(problem, run)
    h0, hb = history[0], history[run.best_step]
    initial = _point(problem, problem.tunable.z0(), h0["objective"], h0["validation_objective"])
    final = _point(problem, run.best_z, hb["objective"], hb["validation_objective"])
    settings = {
        "optimizer": optimizer,
        "learning_rate": None if optimizer == "lbfgs" else float(learning_rate),
        "steps": int(steps),
        "patience": patience,
        "gradient_mode": mode,
        **problem.settings(),
    }
    return TuneResult(
        problem=problem,
        initial=initial,
        final=final,
        history=history,
        best_step=run.best_step,
        stopped_early=run.stopped_early,
        gradient_check=gcheck,
        settings=settings,
        wall_s=time.perf_counter() - t_start,
    )
