"""railjax: batched, differentiable lateral dynamics of a four-axle railway passenger car.

The front door. Every name below is loaded on first use, so ``import railjax`` (and the command
line's ``--help``) stays fast and changes nothing in your process until you call
:func:`configure` (float64 on, optionally one XLA device per core and a compilation cache)::

    import railjax

    railjax.configure()
    car = railjax.load_preset("dumitriu2016")
    res = railjax.sweep(car, qualities=("QN2",), speeds_kmh=(200.0,), n_seeds=4, length_m=200.0)

Runs: :func:`simulate` (one track, one speed), :func:`sweep` (qualities x speeds x seeds, and
parameter designs). Linear analysis: :func:`modes`, :func:`critical_speed`. Studies:
:func:`member_objective` (a differentiable objective of named parameters over Monte Carlo
members, the mechanism under the next two), :func:`tuning_problem` and :func:`tune` (gradient
descent on a ride objective), :func:`identify` (fit unknown parameters to published
observables; :func:`identify_geometry` on a car on profiles). The layers underneath
(:mod:`railjax.model`, :mod:`railjax.analysis`, :mod:`railjax.solve`, :mod:`railjax.io`,
:mod:`railjax.studies`) are public too; README's layout section is their map.
"""

import importlib

__version__ = "0.1.0"

# name -> module that defines it; imported on first attribute access (PEP 562).
_LAZY = {
    # set-up
    "configure": "railjax.runtime",
    # parameters and presets
    "VehicleParams": "railjax.model.params",
    "with_values": "railjax.model.params",
    "validate_params": "railjax.model.params",
    "load_preset": "railjax.model.presets",
    "save_preset": "railjax.model.presets",
    "preset_names": "railjax.model.presets",
    "preset_scenario": "railjax.model.presets",
    "track_scenario": "railjax.model.scenario",
    "ModelOptions": "railjax.model.options",
    # track
    "sample_alignment": "railjax.model.track",
    "TrackSpec": "railjax.model.trackspec",
    # runs
    "RunConfig": "railjax.solve.plan",
    "simulate": "railjax.solve.simulate",
    "sweep": "railjax.solve.sweep",
    # linear analysis
    "modes": "railjax.analysis.modes",
    "critical_speed": "railjax.analysis.critical_speed",
    # running stability beyond the linear critical speed
    "stability": "railjax.studies.stability",
    # contact geometry from profiles (built offline, looked up in the run)
    "geometry": "railjax.model.wheelrail.geometry",
    "equivalent_conicity": "railjax.model.wheelrail.conicity",
    "with_table": "railjax.model.wheelrail.runtime",
    "preset_geometry": "railjax.model.presets",
    # studies
    "member_objective": "railjax.studies.member_objective",
    "MemberObjective": "railjax.studies.member_objective",
    "tuning_problem": "railjax.studies.tuning_problem",
    "check_gradient": "railjax.studies.tuning_problem",
    "tune": "railjax.studies.tune",
    "identify": "railjax.studies.identify",
    "identify_geometry": "railjax.studies.identify_geometry",
    "identification_problem": "railjax.studies.identification",
    "IdentifySettings": "railjax.studies.identification",
    # errors
    "ConfigError": "railjax.common.errors",
    "ParameterError": "railjax.common.errors",
    "PresetError": "railjax.common.errors",
    "ResourceError": "railjax.common.errors",
    "TrackError": "railjax.common.errors",
}
_SUBPACKAGES = ("analysis", "cli", "common", "io", "model", "runtime", "solve", "studies")

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:  # ``railjax.model.params`` after a bare ``import railjax``
        return importlib.import_module(f"railjax.{name}")
    raise AttributeError(f"module 'railjax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | set(_SUBPACKAGES))
