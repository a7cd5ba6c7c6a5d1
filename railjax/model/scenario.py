"""A preset's track scenario as a run applies it: the D1-sigma factor and the synthesised band.

A preset may carry a ``"scenario"`` beside its vehicle values (:func:`railjax.model.presets.
preset_scenario`): ``alignment_scale``, a factor on every quality level's D1-band sigma, and
``lambda_min_m``/``lambda_max_m``, the synthesised wavelength band. :class:`TrackScenario` is the
one place that turns those values into what a run synthesises, for every command and study that
synthesises track (``railjax simulate``, ``tune``, ``identify``, ``paper``):

* :attr:`TrackScenario.alignment_scale`: the factor to apply on each level's sigma (1 where the
  preset has none, the scenario is off, or an explicit sigma replaced it);
* :meth:`TrackScenario.track`: the :class:`~railjax.model.trackspec.TrackSpec` with the
  scenario's band (or an explicit one) in place of the default band;
* :meth:`TrackScenario.to_dict`: what a report says about it (``--json``, results files).

The rule for explicit settings: an explicit sigma (``--sigma-mm``) or band (``--band-m``) wins
over the scenario's, and :meth:`TrackScenario.to_dict` names it under ``"overridden"``.

Example:
    >>> sc = track_scenario("dumitriu2016-identified")
    >>> round(sc.alignment_scale, 3), sc.track().lambda_min_m, sc.applied
    (0.597, 3.0, ('alignment_scale', 'band_m'))
    >>> track_scenario("dumitriu2016-identified", overridden={"alignment_scale": "--sigma-mm"}
    ...                ).alignment_scale
    1.0
    >>> track_scenario("dumitriu2016").to_dict()["applied"]
    False
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from railjax.model.presets import SCENARIO_UNITS, preset_scenario
from railjax.model.trackspec import TrackSpec

__all__ = [
    "SCENARIO_KEYS",
    "TrackScenario",
    "track_scenario",
]

SCENARIO_KEYS = ("alignment_scale", "band_m")
"""What a scenario sets: the factor on the D1 sigma [1] and the synthesised band [m]."""


@dataclasses.dataclass(frozen=True, eq=False)
class TrackScenario:
    """A preset's track scenario and whether a run applies it (build with :func:`track_scenario`).

    Attributes:
        preset: the preset (name or file) it comes from; ``None``: none.
        values: the preset's scenario (:func:`railjax.model.presets.preset_scenario`: any of
            ``alignment_scale`` [1], ``lambda_min_m``, ``lambda_max_m`` [m]).
        disabled: not applied at all (``--no-scenario``): the vehicle on the standard track.
        overridden: ``{key: option}`` for the keys of :data:`SCENARIO_KEYS` the preset sets but
            an explicit setting replaced (``{"alignment_scale": "--sigma-mm"}``).
    """

    preset: str | None = None
    values: Mapping[str, float] = dataclasses.field(default_factory=dict)
    disabled: bool = False
    overridden: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def _applies(self, key: str) -> bool:
        present = "alignment_scale" in self.values if key == "alignment_scale" else (
            "lambda_min_m" in self.values
        )  # fmt: skip
        return present and not self.disabled and key not in self.overridden

    @property
    def applied(self) -> tuple[str, ...]:
        """The keys of :data:`SCENARIO_KEYS` that shape the run's tracks."""
        return tuple(k for k in SCENARIO_KEYS if self._applies(k))

    @property
    def alignment_scale(self) -> float:
        """The factor the run applies on each quality level's D1 sigma (1: none)."""
        return float(self.values["alignment_scale"]) if self._applies("alignment_scale") else 1.0

    @property
    def band_m(self) -> tuple[float, float] | None:
        """The synthesised band [m] the run takes from the scenario (``None``: not its)."""
        if not self._applies("band_m"):
            return None
        return float(self.values["lambda_min_m"]), float(self.values["lambda_max_m"])

    def sigma_m(self, sigma_m: float) -> float:
        """A quality level's D1 sigma [m] as the run synthesises it (times the scale)."""
        return float(sigma_m) * self.alignment_scale

    def track(self, base: TrackSpec = TrackSpec(), band_m=None) -> TrackSpec:
        """``base`` with the run's band: ``band_m`` [m] (explicit), else the scenario's.

        Where neither is given (or the scenario's does not apply), ``base`` as it is.
        """
        band = self.band_m if band_m is None else band_m
        if band is None:
            return base
        return dataclasses.replace(base, lambda_min_m=float(band[0]), lambda_max_m=float(band[1]))

    def applied_values(self) -> dict[str, float]:
        """The preset's scenario values that the run applies (``{}``: none)."""
        keys = (["alignment_scale"] if self._applies("alignment_scale") else []) + (
            ["lambda_min_m", "lambda_max_m"] if self._applies("band_m") else []
        )
        return {k: float(self.values[k]) for k in keys}

    def preset_block(self, source: str) -> dict[str, dict[str, Any]]:
        """The applied values as a preset file's ``"scenario"`` object (``{}``: none applied).

        For a preset written from a run on this scenario (``railjax tune --out``): the same
        track goes with the car; ``source`` is each value's source.
        """
        return {
            k: {"value": v, "unit": SCENARIO_UNITS[k], "source": source}
            for k, v in self.applied_values().items()
        }

    def to_dict(self) -> dict[str, Any]:
        """What a report says about it (``--json``, results files), as plain values.

        ``{"preset", "alignment_scale", "band_m", "applied", "overridden", "disabled"}``:
        ``alignment_scale`` and ``band_m`` are the preset's (``None`` where it has none),
        ``applied`` whether any of them shapes the run's tracks, ``overridden`` which explicit
        option replaced which key, ``disabled`` whether the scenario was switched off.
        """
        v = self.values
        band = [float(v["lambda_min_m"]), float(v["lambda_max_m"])] if "lambda_min_m" in v else None
        scale = v.get("alignment_scale")
        return {
            "preset": self.preset,
            "alignment_scale": None if scale is None else float(scale),
            "band_m": band,
            "applied": bool(self.applied),
            "overridden": dict(self.overridden),
            "disabled": bool(self.disabled),
        }


def track_scenario(
    preset: str | Path | None,
    *,
    apply: bool = True,
    overridden: Mapping[str, str | None] | None = None,
) -> TrackScenario:
    """The track scenario of ``preset`` as a run applies it.

    Args:
        preset: a shipped preset name or a preset file (``None``: no scenario).
        apply: ``False`` switches it off (the vehicle alone on the standard track); it is
            still read and reported.
        overridden: ``{key: option}`` for keys of :data:`SCENARIO_KEYS` that explicit
            settings replace (an option of ``None`` replaces nothing); only keys the preset
            sets are kept.

    Raises:
        railjax.common.errors.PresetError: the preset or its scenario is unusable
            (:func:`railjax.model.presets.preset_scenario`).
    """
    if preset is None:
        return TrackScenario()
    values = preset_scenario(preset)
    sets = {"alignment_scale": "alignment_scale" in values, "band_m": "lambda_min_m" in values}
    kept = {k: str(o) for k, o in (overridden or {}).items() if o is not None and sets.get(k)}
    return TrackScenario(str(preset), dict(values), disabled=not apply, overridden=kept)
