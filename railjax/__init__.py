"""railjax: batched, differentiable lateral dynamics of a four-axle railway passenger car.

Importing railjax changes nothing in your process. Call :func:`railjax.configure` once, right
after import, to turn on float64 (required; the drivers refuse to run without it) and, for
sweeps on every core, ``host_devices="all"`` (see :mod:`railjax.runtime`). Jobs too large for
the machine are refused before they allocate (:mod:`railjax.common.resources`; the limit is
``railjax.configure(max_memory_gb=...)``).
"""

import importlib

from railjax.common.errors import ConfigError, ParameterError, ResourceError
from railjax.model.options import ModelOptions

__all__ = [
    "ConfigError",
    "ModelOptions",
    "ParameterError",
    "ResourceError",
    "VehicleParams",
    "configure",
    "load_preset",
    "save_preset",
    "validate_params",
    "with_values",
]
__version__ = "0.1.0"

# Names that need JAX are imported on first use: ``import railjax.cli`` then costs milliseconds,
# so the command line has its signal handlers in place before the 2 s import of JAX.
_LAZY = {
    "VehicleParams": "railjax.model.params",
    "load_preset": "railjax.model.params",
    "save_preset": "railjax.model.params",
    "validate_params": "railjax.model.params",
    "with_values": "railjax.model.params",
    "configure": "railjax.runtime",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name.startswith("_"):
        raise AttributeError(f"module 'railjax' has no attribute {name!r}")
    try:  # submodules as attributes (``railjax.model.params.UNITS``), as when the import was eager
        return importlib.import_module(f"railjax.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"railjax.{name}":
            raise
        raise AttributeError(f"module 'railjax' has no attribute {name!r}") from None


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
