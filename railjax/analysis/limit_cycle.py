"""What a run on ideal track ended in: the amplitude, growth and frequency of its final motion.

The measures of docs/stability.md §2, pure JAX over one member's saved wheelset displacements
``u (n, 4)`` (vmap for a batch), and the outcome they decide (NumPy, on the host):

* **Amplitude**: the largest ``|u|`` over the four wheelsets in the *final window* (the last
  ``n_window`` samples), and in the window before it. On ideal track ``u`` is the wheelset's
  lateral displacement ``y_w`` (docs/stability.md §1 takes the larger of ``|y_w|`` and ``|u|``:
  they are the same there).
* **Growth rate** [1/s]: ``ln(A_last / A_prev) / T_window``. For a run dominated by one linear
  mode it is the mode's ``Re lam``; on a limit cycle it is zero.
* **Frequency** [Hz]: from the upward zero crossings (linearly interpolated) of the wheelset with
  the largest final amplitude, about the window's mean: ``(n - 1) / (t_last - t_first)`` over
  ``n`` crossings; NaN with fewer than two.

The decay test (:func:`classify`): a run has **decayed** when its final amplitude is below
``floor_m``, and is **decaying** when it is at most ``1 - settle_tol`` times the window before's
(it is still shrinking at the end of the run). Otherwise its motion is sustained: **flange
hunting** when the final amplitude reaches the half clearance, **growing** when it still rose by
more than ``settle_tol``, else a **limit cycle**. A member that diverged
(:mod:`railjax.solve.integrate`: derailed or a wheel lifted) is **diverged**.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

OUTCOMES = ("decayed", "decaying", "limit cycle", "growing", "flange hunting", "diverged")
"""Outcomes of a run, in order of severity; all but the first two are sustained motion."""
DECAYED, DECAYING, LIMIT_CYCLE, GROWING, FLANGE_HUNTING, DIVERGED = range(len(OUTCOMES))


def window_amplitudes(
    u: jnp.ndarray, n_window: int
) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """``(A_last, A_prev, wheelset)``: max ``|u|`` [m] over the final window and the one before.

    Args:
        u: (n, 4) wheelset displacements [m] on a uniform time grid, ``n >= 2 n_window``.
        n_window: samples per window (static).

    Returns:
        Scalars ``A_last`` and ``A_prev`` [m], and the index of the wheelset whose final
        amplitude is the largest.
    """
    last = jnp.max(jnp.abs(u[-n_window:]), axis=0)
    prev = jnp.max(jnp.abs(u[-2 * n_window : -n_window]), axis=0)
    return jnp.max(last), jnp.max(prev), jnp.argmax(last)


def crossing_frequency(x: jnp.ndarray, dt) -> jnp.ndarray:
    """Frequency [Hz] of ``x`` (samples ``dt`` [s] apart) from its upward mean crossings.

    ``(n - 1) / (t_last - t_first)`` over the ``n`` upward crossings of the mean, each placed by
    linear interpolation between its two samples; NaN with fewer than two crossings.
    """
    x = x - jnp.mean(x)
    a, b = x[:-1], x[1:]
    up = (a < 0.0) & (b >= 0.0)
    frac = jnp.where(up, a / jnp.where(up, a - b, 1.0), 0.0)
    t = (jnp.arange(a.shape[0]) + frac) * dt
    n = jnp.sum(up)
    t_first = jnp.min(jnp.where(up, t, jnp.inf))
    t_last = jnp.max(jnp.where(up, t, -jnp.inf))
    return jnp.where(n >= 2, (n - 1) / jnp.where(n >= 2, t_last - t_first, 1.0), jnp.nan)


def final_motion(u: jnp.ndarray, n_window: int, dt) -> dict:
    """The final window's measures of one run (module docstring), as a dict of scalars.

    Args:
        u: (n, 4) wheelset displacements [m], samples ``dt`` [s] apart.
        n_window: samples per window (static).
        dt: sample spacing [s] (may be traced: it depends on the speed).

    Returns:
        ``amplitude_m`` (final window), ``previous_m`` (the window before), ``growth_per_s``
        [1/s] and ``frequency_hz`` [Hz] of the wheelset with the largest final amplitude.
    """
    a_last, a_prev, j = window_amplitudes(u, n_window)
    tiny = jnp.finfo(u.dtype).tiny
    growth = jnp.log(jnp.maximum(a_last, tiny) / jnp.maximum(a_prev, tiny)) / (n_window * dt)
    x = jnp.take(u[-n_window:], j, axis=1)
    return {
        "amplitude_m": a_last,
        "previous_m": a_prev,
        "growth_per_s": growth,
        "frequency_hz": crossing_frequency(x, dt),
    }


def classify(
    amplitude_m, previous_m, diverged, half_clearance_m: float, *, floor_m: float, settle_tol: float
) -> np.ndarray:
    """Outcome index per run (into :data:`OUTCOMES`) by the decay test of the module docstring.

    Args:
        amplitude_m: (...) final-window amplitudes [m].
        previous_m: (...) amplitudes over the window before [m].
        diverged: (...) bool, the run was stopped as diverged.
        half_clearance_m: flange contact starts at this ``|u|`` [m].
        floor_m: below this final amplitude a run has decayed [m].
        settle_tol: relative change between the two windows that counts as settled [1].
    """
    a = np.asarray(amplitude_m, dtype=float)
    p = np.asarray(previous_m, dtype=float)
    out = np.full(a.shape, LIMIT_CYCLE, dtype=np.int8)
    out[a > (1.0 + settle_tol) * p] = GROWING
    out[a >= half_clearance_m] = FLANGE_HUNTING
    out[a <= (1.0 - settle_tol) * p] = DECAYING
    out[a < floor_m] = DECAYED
    out[np.asarray(diverged, dtype=bool) | ~np.isfinite(a)] = DIVERGED
    return out
