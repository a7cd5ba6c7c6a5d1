"""How a run synthesises its track: the settings of the alignment synthesis, as a static value."""

from __future__ import annotations

import dataclasses

from railjax.common.checks import check_flag, check_number
from railjax.common.errors import ConfigError, TrackError


@dataclasses.dataclass(frozen=True)
class TrackSpec:
    """How the tracks of a sweep are synthesised from seeds (static; see ``sample_alignment``).

    The length is not part of a TrackSpec: it follows from the run (:attr:`RunPlan.track_length_m`).
    Each length is one number (stored as a float) and ``gaussian`` a bool, refused otherwise
    with a :class:`TrackError`; the values are checked against the run by :meth:`validate`.

    Attributes:
        dx_m: grid step [m].
        taper_m: raised-cosine lead-in taper [m] (must lie inside the run's lead-in).
        lambda_min_m: shortest synthesised wavelength [m].
        lambda_max_m: longest synthesised wavelength [m] (the D1 scaling holds for any band
            that covers part of 3-25 m).
        gaussian: Gaussian coefficients instead of deterministic amplitudes with random phases.
    """

    dx_m: float = 0.25
    taper_m: float = 20.0
    lambda_min_m: float = 1.0
    lambda_max_m: float = 120.0
    gaussian: bool = False

    def __post_init__(self):
        # The kind of each field, here: a TrackSpec is a static (hashed) argument of compiled
        # programs, so a list or an array in it would fail inside jit. The values' rules depend
        # on the run's length and lead-in: :meth:`validate`.
        for name in ("dx_m", "taper_m", "lambda_min_m", "lambda_max_m"):
            v = check_number(getattr(self, name), f"TrackSpec.{name}", unit="m", error=TrackError,
                             finite=False)  # fmt: skip
            object.__setattr__(self, name, v)
        check_flag(self.gaussian, "TrackSpec.gaussian", error=TrackError)

    def validate(self, length_m: float, lead_in_m: float) -> None:
        """Raise :class:`railjax.model.spectrum.TrackError`/:class:`ConfigError` for a bad spec."""
        from railjax.model.track import validate_track_config

        if self.taper_m > lead_in_m:
            raise ConfigError(
                f"taper_m = {self.taper_m:g} m must lie inside lead_in_m = {lead_in_m:g} m"
            )
        validate_track_config(
            length_m=length_m,
            dx_m=self.dx_m,
            taper_m=self.taper_m,
            lambda_min_m=self.lambda_min_m,
            lambda_max_m=self.lambda_max_m,
        )

    def validate_band(self) -> None:
        """Check the band and the grid alone, for any run length (:class:`TrackError`).

        The band must overlap D1 (3-25 m) and hold four grid steps in its shortest wavelength
        (:func:`railjax.model.track.validate_track_config`); :meth:`validate` checks the rest
        once the run's length is known.
        """
        from railjax.model.track import validate_track_config

        validate_track_config(
            length_m=self.taper_m + 1e3,  # long enough that only the band and grid can fail
            dx_m=self.dx_m,
            taper_m=self.taper_m,
            lambda_min_m=self.lambda_min_m,
            lambda_max_m=self.lambda_max_m,
        )

    def sample(self, key, sigma_m, length_m: float):
        """One realisation ``length_m`` [m] long (static), D1-band sigma ``sigma_m`` [m]."""
        from railjax.model.track import sample_alignment

        return sample_alignment(
            key,
            sigma_m,
            length_m=length_m,
            dx_m=self.dx_m,
            taper_m=self.taper_m,
            lambda_min_m=self.lambda_min_m,
            lambda_max_m=self.lambda_max_m,
            gaussian=self.gaussian,
        )
