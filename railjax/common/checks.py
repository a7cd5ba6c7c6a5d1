"""Checks of run arguments shared by the command line and the Python API.

One rule per kind of argument, so that ``railjax simulate --seed0 ...`` and
``railjax.solve.sweep.sweep(seed0=...)`` refuse the same values with the same reason.
"""

from __future__ import annotations

import numpy as np

from railjax.common.errors import ConfigError

SEED_LIMIT = 2**63 - 1
"""Seeds lie in ``[0, SEED_LIMIT)``: ``jax.random.key(seed)`` (float64 mode) takes a signed
64-bit seed and gives each one its own key, and the exclusive end ``seed0 + n_seeds`` of a run's
seed range must be an int64 too (NumPy turns a larger ``arange`` into float64, whose seeds near
2^63 collapse into one)."""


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
    for name, v in ((seed_name, seed0), (count_name, n_seeds)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise ConfigError(f"{name} must be a whole number, got {v!r}")
    seed0, n_seeds = int(seed0), int(n_seeds)
    if n_seeds < 1:
        raise ConfigError(f"{count_name} must be at least 1, got {n_seeds}")
    if seed0 < 0:
        raise ConfigError(f"{seed_name} must be >= 0, got {seed0}")
    if seed0 + n_seeds > SEED_LIMIT:
        raise ConfigError(
            f"{seed_name} + {count_name} = {seed0 + n_seeds} exceeds 2^63 - 1 = {SEED_LIMIT}: "
            "seeds run from 0 to 2^63 - 2 (jax.random.key takes a signed 64-bit seed)"
        )
    return seed0, n_seeds
