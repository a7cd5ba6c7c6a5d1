"""Strict JSON of railjax's outputs: numpy and JAX values to plain Python, NaN and inf to null.

Reports, the attributes of results files and the command line's ``--json`` all write dicts that
hold numpy scalars and arrays, JAX arrays, paths and the odd NaN (a statistic over no members).
:func:`to_jsonable` turns such an object into plain Python that :func:`json.dumps` accepts with
``allow_nan=False``; :func:`dumps` does both. The one rule for numbers that JSON cannot hold:
NaN and +-inf become ``None`` (``null``), never the non-standard ``NaN``/``Infinity`` tokens.
"""

from __future__ import annotations

import json
import math
from pathlib import PurePath
from typing import Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON types, recursively.

    dict keys become ``str``; lists, tuples and arrays (numpy, JAX or anything with
    ``__array__``) become lists; numpy scalars become ``bool``/``int``/``float``; non-finite
    floats become ``None``; paths become ``str``. ``None``, ``str``, ``bool``, ``int`` and
    finite ``float`` pass through.

    Raises:
        TypeError: a value of any other type.

    Example:
        >>> import numpy as np
        >>> to_jsonable({"x": np.array([1.5, np.nan]), 2: (np.int64(3), np.bool_(True))})
        {'x': [1.5, None], '2': [3, True]}
    """
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, np.ndarray) or hasattr(obj, "__array__"):
        return to_jsonable(np.asarray(obj).tolist())
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def dumps(obj: Any, **kwargs) -> str:
    """Strict JSON text of ``obj`` (see :func:`to_jsonable`); ``kwargs`` go to :func:`json.dumps`.

    Example:
        >>> dumps({"rms": float("nan"), "n": 2})
        '{"rms": null, "n": 2}'
    """
    return json.dumps(to_jsonable(obj), allow_nan=False, **kwargs)
