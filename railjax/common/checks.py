"""Checks of run arguments shared by the command line and the Python API.

One rule per kind of argument, so that ``railjax simulate --seed0 ...`` and
``railjax.solve.sweep.sweep(seed0=...)`` refuse the same values with the same reason: counts
(:func:`check_count`) and seed ranges (:func:`check_seeds`).
"""

from __future__ import annotations

import numpy as np

from railjax.common.errors import ConfigError

SEED_LIMIT = 2**63 - 1
"""Seeds lie in ``[0, SEED_LIMIT)``: ``jax.random.key(seed)`` (float64 mode) takes a signed
64-bit seed and gives each one its own key, and the exclusive end ``seed0 + n_seeds`` of a run's
seed range must be an int64 too (NumPy turns a larger ``arange`` into float64, whose seeds near
2^63 collapse into one)."""


def check_count(name: str, value, *, minimum: int = 1, allow_none: bool = False) -> int | None:
    """``value`` as an ``int >= minimum`` (``None`` passes where ``allow_none``).

    The one rule for counts (seeds, steps, iterations, chunk sizes, ...): a whole number (bools,
    floats and strings refused, NumPy integers accepted) of at least ``minimum``.

    Args:
        name: the argument's name for messages (``"n_seeds"``, or ``"--seeds"`` on the CLI).
        value: the count.
        minimum: the smallest count accepted.
        allow_none: accept ``None`` (an optional count, e.g. no patience), returned as is.

    Raises:
        ConfigError: ``"{name} must be a whole number, got ..."`` or ``"{name} must be at least
            {minimum}, got ..."``.

    Example:
        >>> check_count("n_seeds", 4), check_count("patience", None, allow_none=True)
        (4, None)
    """
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(f"{name} must be a whole number, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{name} must be at least {minimum}, got {int(value)}")
    return int(value)


def check_seeds(
    seed0, n_seeds, *, seed_name: str = "seed0", count_name: str = "n_seeds"
) -> tuple[int, int]:
    """Validate the seed range ``seed0 .. seed0 + n_seeds - 1``; return ``(seed0, n_seeds)``.

    Args:
        seed0: first seed, a whole number >= 0.
        n_seeds: how many consecutive seeds, a whole number >= 1.
        seed_name: the first seed's argument name for messages (``"--seed0"`` on the CLI).
        count_name: the count's argument name for messages (``"--seeds"``).

    Raises:
        ConfigError: not whole numbers (bools and floats refused), a negative first seed, no
            seeds, or a range reaching :data:`SEED_LIMIT`. Negative seeds would give keys of
            their own too, but the commands number realisations from 0, so one range serves
            everywhere.

    Example:
        >>> check_seeds(5, 3)
        (5, 3)
    """
    if isinstance(seed0, bool) or not isinstance(seed0, int | np.integer):
        raise ConfigError(f"{seed_name} must be a whole number, got {seed0!r}")
    seed0, n_seeds = int(seed0), check_count(count_name, n_seeds)
    if seed0 < 0:
        raise ConfigError(f"{seed_name} must be >= 0, got {seed0}")
    if seed0 + n_seeds > SEED_LIMIT:
        raise ConfigError(
            f"{seed_name} + {count_name} = {seed0 + n_seeds} exceeds 2^63 - 1 = {SEED_LIMIT}: "
            "seeds run from 0 to 2^63 - 2 (jax.random.key takes a signed 64-bit seed)"
        )
    return seed0, n_seeds
