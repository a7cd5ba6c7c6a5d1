"""Helpers that steer XLA's compilation without changing values."""

from __future__ import annotations

import jax.numpy as jnp


def materialise(*arrays):
    """The arrays, unchanged, computed once where XLA would otherwise recompute them.

    XLA's fusion counts elementwise sine, cosine, add and multiply as cheap and duplicates them
    into every fusion that consumes them: on CPU the compiled vector field evaluated the contact
    angles' sine and cosine seven times each, and the track interpolation and kinematics as
    often. A reduction is never duplicated, so the arrays (all of one shape) go through one: the
    sum over a new axis of ``(x, 0)``, which is ``x`` exactly (``-0.0`` reads ``+0.0``) and has
    the exact derivative. (``jax.lax.optimization_barrier`` does not do this: XLA's CPU pipeline
    removes it before fusion.)

    Returns:
        a tuple of the arrays, or the array itself when one is given.
    """
    stacked = jnp.stack([jnp.asarray(a) for a in arrays], axis=-1)
    total = jnp.sum(jnp.stack([stacked, jnp.zeros_like(stacked)], axis=-1), axis=-1)
    out = tuple(total[..., i] for i in range(len(arrays)))
    return out[0] if len(out) == 1 else out
