"""A term of the tuning objective for running stability: how a flange-reaching disturbance decays.

:func:`decay_measure` is one run of the brute force of :mod:`railjax.studies.stability` (ideal
track, the wheelsets and bogies displaced to the flange) reduced to a smooth number, for
:class:`railjax.studies.objective.Objective` ``stability_kmh`` (docs/stability.md §6);
:func:`decay_plan` is its static run, which :func:`railjax.tuning_problem` makes stable for the
box of the tuned parameters.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from railjax.common.units import kmh_to_ms
from railjax.solve.integrate import integrate
from railjax.solve.plan import RunConfig, RunPlan
from railjax.studies.stability import (
    SAVE_SPACING_M,
    WINDOW_FRACTION,
    disturbance_state,
    ideal_track,
)

__all__ = ["DECAY_DURATION_S", "decay_measure", "decay_plan"]

DECAY_DURATION_S = 10.0
"""Default run of :func:`decay_measure` [s]: a flange orbit settles within a few seconds."""


def decay_plan(config: RunConfig, cars, speed_kmh: float, duration_s: float) -> RunPlan:
    """The static run of :func:`decay_measure`: ``duration_s`` [s] at ``speed_kmh`` [km/h].

    Stable for every car of ``cars``, saved every :data:`SAVE_SPACING_M`, with ``config``'s
    model choices and integrator.
    """
    from railjax.solve.plan import plan_for_sets

    distance = duration_s * kmh_to_ms(speed_kmh)
    options = dataclasses.replace(config.options, flange="smooth")
    run = dataclasses.replace(config, length_m=distance, lead_in_m=0.0, options=options,
                              save_spacing_m=SAVE_SPACING_M, save_rate_hz=None,
                              assess=False)  # fmt: skip
    return plan_for_sets(run, cars, [speed_kmh])


def decay_measure(model, plan: RunPlan, speed_kmh) -> jax.Array:
    """How a flange-reaching disturbance decays at ``speed_kmh``: a smooth number, >= 0.

    One run on ideal track from :func:`disturbance_state` at the half clearance; the rms of ``u``
    over the four wheelsets and the final window (a quarter of ``plan``) divided by the half
    clearance [1]. About 0.75 on a flange hunting orbit, 0 when the motion has died out (a run
    that derails is frozen there, where it is larger still: about 6); unlike
    the window's maximum it has a derivative everywhere, so ``jax.grad`` and central
    differences agree (a term of the tuning objective: :class:`railjax.studies.objective.
    Objective` ``stability_kmh``).
    """
    half = 0.5 * model.params.track.clearance
    track = ideal_track(plan.track_length_m)
    _, series = integrate(plan, model, track, speed_kmh, disturbance_state(half))
    n_window = max(1, int(WINDOW_FRACTION * plan.n_saves))
    return jnp.sqrt(jnp.mean(series.u[-n_window:] ** 2)) / half
