"""The physics: parameters and presets, conventions, track, contact and creep, suspension, dynamics.

The pure, differentiable vehicle/track model (``params, state, t -> dstate/dt``) and its
linearisation. Imports only :mod:`railjax.common`.
"""
