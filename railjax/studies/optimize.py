"""Gradient-descent loop over optax optimisers, with a held-out objective and early stopping.

Generic over the objective: :func:`minimise` takes a compiled ``z -> ((loss, aux), gradient)``
and an optional held-out ``z -> loss``; :mod:`railjax.studies.tune` builds both from the Monte Carlo
ride objective. Every step records the training and the held-out objective at the step's ``z`` (so
over-fitting to the training realisations shows) and the returned point is the step with the
best held-out objective.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from railjax.common.checks import check_count, check_number
from railjax.common.errors import ConfigError
from railjax.common.progress import progress_bar
from railjax.solve.simulate import replicate_like

__all__ = [
    "Minimisation",
    "make_optimizer",
    "minimise",
    "optimizer_names",
]


def optimizer_names() -> list[str]:
    """Optax optimisers usable by name: those whose first argument is ``learning_rate``, + lbfgs."""
    names = {"lbfgs"}
    for name in dir(optax):
        obj = getattr(optax, name)
        if name.startswith("_") or not inspect.isfunction(obj):
            continue
        try:
            first = next(iter(inspect.signature(obj).parameters), None)
        except (TypeError, ValueError):
            continue
        if first == "learning_rate":
            names.add(name)
    return sorted(names)


def make_optimizer(name: str, learning_rate: float) -> optax.GradientTransformation:
    """An optax optimiser by name; ``"lbfgs"`` uses its own zoom line search (no learning rate).

    Raises:
        ConfigError: unknown name, or a learning rate that is not a positive number.
    """
    try:  # one number (NumPy scalars and 0-d arrays too)
        lr = check_number(learning_rate, "learning_rate")
    except ConfigError:
        lr = math.nan
    if not lr > 0:
        raise ConfigError(f"learning rate must be a positive number, got {learning_rate!r}")
    learning_rate = lr
    if name == "lbfgs":
        return optax.lbfgs()
    if name not in optimizer_names():
        raise ConfigError(
            f"unknown optimizer {name!r}; e.g. adam, sgd, adamw, rmsprop, lbfgs "
            "(any optax optimiser taking a learning rate)"
        )
    return getattr(optax, name)(learning_rate=learning_rate)


@dataclasses.dataclass(frozen=True)
class Minimisation:
    """Result of :func:`minimise` (host values).

    Attributes:
        history: per step ``{"step", "objective", "validation_objective", "z", "gradient",
            "aux", "wall_s", "linesearch_evaluations"}``: the objectives at that step's ``z``
            (``validation_objective`` is ``None`` without a held-out objective), the time [s]
            since the start when they were known, and how many evaluations of ``loss_fn`` (and
            its gradient) lbfgs's line search made up to that step (0 for other optimisers).
        best_step: the step with the lowest held-out (else training) objective.
        stopped_early: ``patience`` steps passed without improvement.
    """

    history: list[dict]
    best_step: int
    stopped_early: bool

    @property
    def best_z(self) -> np.ndarray:
        """Coordinates of :attr:`best_step`."""
        return np.asarray(self.history[self.best_step]["z"])


@functools.cache
def _lbfgs_update(loss_fn: Callable):
    """Jitted lbfgs update ``(grad, state, z, loss, args) -> (z', state')``.

    It searches along ``loss_fn(., *args)`` and is compiled once per ``loss_fn`` and shapes.
    """
    opt = optax.lbfgs()

    def update(grad, state, z, loss, args):
        updates, state = opt.update(grad, state, z, value=loss, grad=grad,
                                    value_fn=lambda x: loss_fn(x, *args))  # fmt: skip
        return optax.apply_updates(z, updates), state

    return jax.jit(update)


@functools.cache
def _cached_update(name: str, learning_rate: float):
    """The update of a learning-rate optimiser, compiled once per (name, rate) per process."""
    opt = make_optimizer(name, learning_rate)

    def update(grad, state, z, loss):
        updates, state = opt.update(grad, state, z)
        return optax.apply_updates(z, updates), state

    return jax.jit(update)


def minimise(
    value_and_grad: Callable,
    z0,
    *,
    held_out: Callable | None = None,
    loss_fn: Callable | None = None,
    loss_args: tuple = (),
    steps: int = 30,
    optimizer: str = "adam",
    learning_rate: float = 0.1,
    patience: int | None = 10,
    progress: bool | None = None,
    desc: str = "optimise",
) -> Minimisation:
    """Run ``steps`` optimiser steps from ``z0``; record both objectives at every step.

    Args:
        value_and_grad: ``z -> ((loss, aux), gradient)``, compiled once (e.g. a ``jax.jit``).
        z0: (n,) starting coordinates.
        held_out: ``z -> (loss, ...)`` or ``z -> loss`` on data the gradient never sees; early
            stopping and the returned point follow it.
        loss_fn: traceable scalar ``loss_fn(z, *loss_args)`` for the line search of ``"lbfgs"``
            (required there, unused otherwise).
        loss_args: arrays (pytrees) ``loss_fn`` takes after ``z``, passed into the compiled
            update rather than closed over: one compiled line search per ``loss_fn`` and shapes,
            shared by calls that differ only in these values.
        steps: optimiser steps (the history has ``steps + 1`` entries unless stopped early).
        optimizer: an optax optimiser by name (:func:`optimizer_names`).
        learning_rate: its learning rate.
        patience: stop after this many steps without a better (held-out) objective; ``None``
            never stops early.
        progress: progress over the steps on stderr, as for :func:`railjax.sweep`.
        desc: the progress bar's label.

    Raises:
        ConfigError: bad settings; FloatingPointError: a non-finite loss or gradient.
    """
    steps = check_count("steps", steps)
    patience = check_count("patience", patience, allow_none=True)
    opt = make_optimizer(optimizer, learning_rate)
    if optimizer == "lbfgs" and loss_fn is None:
        raise ConfigError("lbfgs needs loss_fn for its line search")
    if optimizer == "lbfgs":
        search = _lbfgs_update(loss_fn)
        loss_args = tuple(loss_args)

        def update(grad, state, z, loss):
            return search(grad, state, z, loss, loss_args)
    else:
        update = _cached_update(optimizer, float(learning_rate))
    z = jnp.asarray(z0, dtype=jnp.float64)
    # Strong types: lbfgs's initial line-search info is weakly typed and its first update's is
    # not, which traced and compiled the update twice in every run.
    state = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(x)), opt.init(z))
    history: list[dict] = []
    t0, searched = time.perf_counter(), 0
    best = (math.inf, 0)
    stopped = False
    with progress_bar(progress, total=steps, unit="step", desc=desc) as bar:
        for k in range(steps + 1):
            (loss, aux), grad = value_and_grad(z)
            val = None
            if held_out is not None:
                out = held_out(z)
                val = float(out[0] if isinstance(out, tuple) else out)
            entry = {
                "step": k,
                "objective": float(loss),
                "validation_objective": val,
                "z": np.asarray(z).tolist(),
                "gradient": np.asarray(grad).tolist(),
                "aux": jax.tree_util.tree_map(lambda a: np.asarray(a).item(), aux),
                "wall_s": time.perf_counter() - t0,
                "linesearch_evaluations": searched,
            }
            if not (np.isfinite(entry["objective"]) and np.all(np.isfinite(entry["gradient"]))):
                raise FloatingPointError(
                    f"non-finite objective or gradient at step {k}: {entry['objective']}, "
                    f"{entry['gradient']}"
                )
            history.append(entry)
            score = entry["objective"] if val is None else val
            if score < best[0]:
                best = (score, k)
            if k:
                bar.update(1)
                bar.set_postfix(train=f"{entry['objective']:.4g}", held_out=f"{val or 0:.4g}")
            if patience is not None and k - best[1] >= patience:
                stopped = True
                break
            if k == steps:  # the last entry scores the final update
                break
            if k == 0:  # on the gradient's devices, as the update returns them: compiled once
                z, state = replicate_like((z, state), grad)
            z, state = update(grad, state, z, loss)
            if optimizer == "lbfgs":  # what the step cost beyond its own evaluation
                searched += int(optax.tree_utils.tree_get(state, "num_linesearch_steps"))
    return Minimisation(history=history, best_step=best[1], stopped_early=stopped)
