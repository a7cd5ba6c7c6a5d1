"""Which functions JAX traces (compiles) inside a block, through public ``jax.monitoring`` events.

A retrace shows as the jitted function's name; the retrace tests of the drivers assert it does
not appear for new values of the same shapes (and does appear on a first call, so the probe works).
"""

import contextlib

import jax.monitoring

TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"


@contextlib.contextmanager
def traces():
    """Yield the list of function names JAX traces inside the ``with`` block."""
    names: list[str] = []

    def listener(event, duration, **kwargs):
        if event == TRACE_EVENT:
            names.append(kwargs.get("fun_name", ""))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield names
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
