"""The save grid of a run: which samples lie in the evaluated stretch, and their rate."""

from __future__ import annotations

import numpy as np

from railjax.common.units import kmh_to_ms

# --- spectra of a sweep ------------------------------------------------------------------------


def evaluated_samples(plan, n_samples: int) -> np.ndarray:
    """(n_samples,) bool: save samples inside the evaluated stretch ``[i_start, i_end)`` of steps.

    Sample ``s`` is taken at step ``s * n_sub`` (see :class:`railjax.solve.plan.RunPlan`).
    """
    k = np.arange(n_samples) * plan.n_sub
    return (k >= plan.i_start) & (k < plan.i_end)


def sampling_rates_hz(plan, speeds_kmh) -> np.ndarray:
    """Sampling rate [Hz] of the save grid at each speed: ``speed / (n_sub * step_m)``."""
    return kmh_to_ms(np.asarray(speeds_kmh, dtype=float)) / (plan.n_sub * plan.step_m)
