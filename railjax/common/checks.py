"""Checks of arguments shared by the command line and the Python API.

One rule per kind of argument, so that ``railjax simulate --seed0 ...`` and
``railjax.solve.sweep.sweep(seed0=...)`` refuse the same values with the same reason, and so that
every public function refuses a wrong kind of value (a list where one number goes, ``"200"`` for
200, ``True`` for 1, a batch where one item goes) at its boundary, before anything is compiled,
with one line naming the argument: :func:`check_number`, :func:`check_numbers`,
:func:`check_array`, :func:`check_flag`, :func:`check_pair`, :func:`check_key`; counts
(:func:`check_count`) and seed ranges (:func:`check_seeds`).
"""

from __future__ import annotations

import math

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


# --- one number, several numbers, a flag: the kinds of argument at the public boundary ----------


def describe(value) -> str:
    """A value as an error message shows it: short, with its kind where that is the point.

    Example:
        >>> describe([100.0, 200.0]), describe("200"), describe({"c_yc": 1.0})
        ('[100.0, 200.0] (a list of 2)', "'200' (a string)", 'a dict')
    """
    if value is None or isinstance(value, int | float | np.number) and not _is_flag(value):
        return _short(repr(value))
    if _is_flag(value):
        return f"{value!r} (a bool)"
    if isinstance(value, str | bytes):
        return f"{_short(repr(value))} (a string)"
    if isinstance(value, list | tuple):
        return f"{_short(repr(value))} (a {type(value).__name__} of {len(value)})"
    shape = getattr(value, "shape", None)
    if isinstance(shape, tuple) and hasattr(value, "dtype"):
        if shape == ():
            return f"a 0-d array of dtype {value.dtype}"
        return f"an array of shape {shape}"
    return f"a {type(value).__name__}"


def _short(text: str, limit: int = 60) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_flag(value) -> bool:
    return isinstance(value, bool | np.bool_)


def _has_non_number(value) -> bool:
    """A string, bool or ``None`` anywhere in nested lists and tuples (NumPy would convert it)."""
    if value is None or _is_flag(value) or isinstance(value, str | bytes):
        return True
    if isinstance(value, list | tuple):
        return any(_has_non_number(v) for v in value)
    return False


def check_number(
    value,
    name: str,
    *,
    unit: str = "",
    error: type[Exception] = ConfigError,
    positive: bool = False,
    non_negative: bool = False,
    finite: bool = True,
    allow_none: bool = False,
    hint: str = "",
) -> float | None:
    """One real number as a float: what every scalar argument of the public functions takes.

    Accepted: Python ints and floats, NumPy scalars, 0-d NumPy and (concrete) JAX arrays.
    Refused, with ``error`` naming ``name``: bools, strings, ``None`` (unless ``allow_none``),
    sequences and arrays with any axis (one value is expected, not several), complex numbers,
    other objects and traced values; then (as asked) non-finite, non-positive or negative values.

    Args:
        value: the argument.
        name: its name for the message (``"speed_kmh"``, ``"--length-m"``, ``"TrackSpec.dx_m"``).
        unit: its unit for the message (``"km/h"``).
        error: the exception class to raise.
        positive: refuse values <= 0.
        non_negative: refuse values < 0.
        finite: refuse NaN and infinities.
        allow_none: return ``None`` for ``None``.
        hint: text appended to the message for several values (where they belong instead).

    Example:
        >>> check_number(np.float32(2.5), "length_m")
        2.5
        >>> check_number([1.0, 2.0], "speed_kmh", unit="km/h")
        Traceback (most recent call last):
            ...
        railjax.common.errors.ConfigError: speed_kmh takes one number [km/h], got [1.0, 2.0] (a list of 2)
    """  # noqa: E501
    if value is None and allow_none:
        return None
    u = f" [{unit}]" if unit else ""
    if np.ndim(value) != 0 or isinstance(value, list | tuple | set | frozenset):
        tail = f"; {hint}" if hint else ""
        raise error(f"{name} takes one number{u}, got {describe(value)}{tail}")
    if _has_non_number(value):
        raise error(f"{name} must be a number{u}, got {describe(value)}")
    try:
        if isinstance(value, int | float):
            v = float(value)
        else:
            arr = np.asarray(value)
            if arr.dtype.kind not in "iuf":
                raise TypeError
            v = float(arr)
    except OverflowError:
        raise error(f"{name} = {_short(repr(value))} is too large{u}") from None
    except (TypeError, ValueError):  # a complex number, an object, a tracer
        traced = type(value).__name__.endswith("Tracer")
        kind = "a concrete number (not a value traced by jit or grad)" if traced else "a number"
        raise error(f"{name} must be {kind}{u}, got {describe(value)}") from None
    if finite and not math.isfinite(v):
        raise error(f"{name} must be a finite number{u}, got {v}")
    if positive and not v > 0:
        raise error(f"{name} must be positive{u}, got {v:g}")
    if non_negative and not v >= 0:
        raise error(f"{name} must be non-negative{u}, got {v:g}")
    return v


def check_numbers(
    values, name: str, *, unit: str = "", error: type[Exception] = ConfigError
) -> np.ndarray:
    """Numbers as a float array (a scalar, nested lists/tuples, NumPy or concrete JAX arrays).

    Refused, with ``error`` naming ``name``: strings, bools and ``None`` anywhere (NumPy turns
    ``"200"`` into 200.0 and ``True`` into 1.0), ragged nesting, complex or object arrays. The
    shape, size and values are the caller's to check.
    """
    u = f" [{unit}]" if unit else ""
    if _has_non_number(values):
        raise error(f"{name} must be numbers{u}, got {describe(values)}")
    try:
        arr = np.asarray(values)
        if arr.dtype.kind not in "iuf":
            raise TypeError
    except (TypeError, ValueError):
        raise error(f"{name} must be numbers{u}, got {describe(values)}") from None
    return arr.astype(float)


def check_array(
    values, name: str, *, shape: tuple[int, ...], unit: str = "",
    error: type[Exception] = ConfigError,
) -> np.ndarray:  # fmt: skip
    """A finite float array of ``shape`` (lists, NumPy and JAX arrays accepted).

    As :func:`check_numbers`; a wrong shape or a NaN/infinite entry is refused, naming the entry.
    """
    arr = check_numbers(values, name, unit=unit, error=error)
    if arr.shape != shape:
        raise error(f"{name} must have shape {shape}, got {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = np.unravel_index(int(bad[0]), shape)
        raise error(f"{name} must be finite, got {arr[i]} at index {i[0] if len(i) == 1 else i}")
    return arr


def check_flag(value, name: str, *, error: type[Exception] = ConfigError) -> bool:
    """``True`` or ``False`` (NumPy bools too); anything else, ``"no"`` included, is refused."""
    if not _is_flag(value):
        raise error(f"{name} must be True or False, got {describe(value)}")
    return bool(value)


def check_pair(
    value, name: str, *, unit: str = "", error: type[Exception] = ConfigError
) -> tuple[float, float]:
    """A ``(lo, hi)`` pair of numbers (a tuple, list or array of two) as floats.

    Their order and range (finite, positive...) are the caller's to check.
    """
    if isinstance(value, str | bytes | dict) or np.ndim(value) != 1 or len(value) != 2:
        u = f" [{unit}]" if unit else ""
        raise error(f"{name} must be a (lo, hi) pair of numbers{u}, got {describe(value)}")
    lo, hi = (check_number(v, name, unit=unit, error=error, finite=False) for v in value)
    return lo, hi


def check_key(key, name: str = "key", *, error: type[Exception] = ConfigError) -> None:
    """One JAX random key (``jax.random.key(seed)`` or the legacy ``PRNGKey``); tracers pass.

    An integer seed, a batch of keys (``vmap`` over them instead) or any other value is refused.
    """
    import jax

    if isinstance(key, jax.core.Tracer):
        return
    dtype, shape = getattr(key, "dtype", None), getattr(key, "shape", None)
    typed = dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)
    legacy = not typed and dtype == np.uint32 and isinstance(shape, tuple) and shape[-1:] == (2,)
    if not (typed or legacy):
        raise error(
            f"{name} must be a JAX random key such as jax.random.key(0), got {describe(key)}"
        )
    if shape != ((2,) if legacy else ()):
        batch = shape[:-1] if legacy else shape
        raise error(f"{name} must be one random key, got a batch of {batch}: jax.vmap over keys")
