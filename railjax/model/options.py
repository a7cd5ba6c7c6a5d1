"""Static choices of model: part of the compile key, never traced.

Numbers belong in :class:`railjax.model.params.VehicleParams`; *which* formula is used belongs here.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from railjax.common.errors import ConfigError

CreepLawName = Literal["polach", "kalker"]
FlangeName = Literal["exact", "smooth"]
ElementaryName = Literal["arithmetic", "library"]


@dataclasses.dataclass(frozen=True)
class ModelOptions:
    """Choices of model (hashable, static under ``jit``).

    Attributes:
        creep_law: ``"polach"`` (Polach 1999 with spin; 2005 factors via parameters) or
            ``"kalker"`` (linear Kalker, the small-creepage limit).
        flange: ``"exact"`` dead-band spring of paper eq. (3), or ``"smooth"`` softplus hinge of
            width ``params.track.flange_smoothing`` (for gradient work).
        flange_roll_sign: ``"consistent"`` (flange moment -r0*Y_sigma in the wheelset roll
            balance, loads the flanging wheel; docs/contact.md §3) or ``"printed"`` (+r0*Y_sigma
            as printed in the paper's eq. (14)).
        normal_load_passes: fixed-point passes of the coupled creep-force/normal-load solve.
        lateral_creep_over_cos: divide the lateral creepage by cos(gamma) (docs/contact.md §2).
        elementary: how the contact stage evaluates sine, cosine, arctangent and cube root:
            ``"arithmetic"`` (:mod:`railjax.model.elementary`: polynomials and Halley steps in
            the vector units, within 3 ulp) or ``"library"`` (XLA's element-by-element calls;
            the same values to rounding, the baseline of ``benchmarks/throughput.py``).

    Example:
        >>> opts = ModelOptions(creep_law="kalker", flange="smooth")
        >>> opts == ModelOptions(creep_law="kalker", flange="smooth")  # hashable, a jit key
        True
        >>> ModelOptions(creep_law="fastsim")
        Traceback (most recent call last):
            ...
        ValueError: creep_law must be 'polach' or 'kalker', got 'fastsim'
    """

    creep_law: CreepLawName = "polach"
    flange: FlangeName = "exact"
    flange_roll_sign: Literal["consistent", "printed"] = "consistent"
    normal_load_passes: int = 2
    lateral_creep_over_cos: bool = False
    elementary: ElementaryName = "arithmetic"

    def __post_init__(self):
        if self.creep_law not in ("polach", "kalker"):
            raise ValueError(f"creep_law must be 'polach' or 'kalker', got {self.creep_law!r}")
        if self.flange not in ("exact", "smooth"):
            raise ValueError(f"flange must be 'exact' or 'smooth', got {self.flange!r}")
        if self.flange_roll_sign not in ("consistent", "printed"):
            raise ValueError("flange_roll_sign must be 'consistent' or 'printed'")
        if self.elementary not in ("arithmetic", "library"):
            raise ValueError(
                f"elementary must be 'arithmetic' or 'library', got {self.elementary!r}"
            )
        if not (isinstance(self.normal_load_passes, int) and self.normal_load_passes >= 0):
            raise ValueError("normal_load_passes must be a non-negative integer")


def check_options(options, name: str = "options") -> ModelOptions:
    """Refuse anything but a :class:`ModelOptions` (a string such as ``"polach"`` included).

    Raises:
        railjax.ConfigError: naming ``name``.
    """
    if not isinstance(options, ModelOptions):
        raise ConfigError(
            f"{name} must be a ModelOptions (e.g. railjax.ModelOptions(creep_law='kalker')), "
            f"got {type(options).__name__}"
        )
    return options
