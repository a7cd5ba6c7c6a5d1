"""float64 as a precondition: every driver checks it before it builds arrays."""

from __future__ import annotations

import jax

from railjax.common.errors import ConfigError


def require_float64() -> None:
    """Raise :class:`ConfigError` unless float64 is on (called by every driver)."""
    if not jax.config.jax_enable_x64:
        raise ConfigError(
            "railjax needs float64: call railjax.configure() (or set JAX_ENABLE_X64=1) "
            "before building parameters"
        )
