"""Running stability as the running test sees it: EN 14363's criterion on irregular track.

docs/stability.md §2: over a range of speeds on irregular track (a UIC 518 quality level, several
realisations), the rms of the guiding force sum ``Y_1 + Y_2 - Y_flange`` band-passed at ``f0 +- 2``
Hz over 100 m sliding windows, against half the Prud'homme limit (docs/assessment.md §4). The
time loop computes it (``RunConfig(assess=True)``); a speed is unstable when any window of any
realisation and wheelset exceeds the limit, and :func:`en14363_stability` reports the lowest such
speed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from railjax.common.units import check_speeds_kmh
from railjax.model.options import ModelOptions, check_options
from railjax.model.params import VehicleParams
from railjax.solve.plan import RunConfig
from railjax.solve.sweep import sweep
from railjax.studies.sweep_assessment import assess_sweep

__all__ = ["TrackStability", "en14363_stability"]


@dataclasses.dataclass(frozen=True)
class TrackStability:
    """Result of :func:`en14363_stability`.

    Attributes:
        speeds_kmh: (n_speed,) speeds [km/h].
        instability_rms_n: (n_speed,) the largest instability rms over seeds and wheelsets [N]
            (NaN where every member diverged).
        limit_n: the instability limit, half the Prud'homme limit [N].
        n_diverged: (n_speed,) members that diverged (counted as unstable).
        unstable_from_kmh: the lowest speed at which the limit is exceeded or a member diverged
            [km/h]; NaN when none.
        settings: quality, realisations, length, creep law.
    """

    speeds_kmh: np.ndarray
    instability_rms_n: np.ndarray
    limit_n: float
    n_diverged: np.ndarray
    unstable_from_kmh: float
    settings: dict

    def to_dict(self) -> dict:
        """JSON-ready, in kN."""
        rms = [None if not math.isfinite(x) else float(x) / 1e3 for x in self.instability_rms_n]
        return {
            "speeds_kmh": self.speeds_kmh.tolist(),
            "instability_rms_kn": rms,
            "instability_limit_kn": self.limit_n / 1e3,
            "n_diverged": self.n_diverged.tolist(),
            "unstable_from_kmh": (
                float(self.unstable_from_kmh) if math.isfinite(self.unstable_from_kmh) else None
            ),
            **self.settings,
        }


def en14363_stability(
    params: VehicleParams,
    speeds_kmh,
    *,
    quality: str = "QN2",
    vmax_kmh: float = 200.0,
    n_seeds: int = 4,
    length_m: float = 500.0,
    options: ModelOptions = ModelOptions(),
    progress: bool | None = None,
) -> TrackStability:
    """The lowest speed at which the EN 14363 instability rms exceeds its limit on ``quality``.

    Args:
        params: vehicle parameters.
        speeds_kmh: speeds [km/h].
        quality: UIC 518 level of the track (``"QN1"``, ``"QN2"``) for the class ``vmax_kmh``.
        vmax_kmh: the speed class that sets the level's sigma [km/h].
        n_seeds: track realisations per speed.
        length_m: evaluated length per run [m] (at least the 100 m window).
        options: model choices.
        progress: the sweep's progress bar (``None``: on a terminal).
    """
    check_options(options)
    v = check_speeds_kmh(speeds_kmh)
    res = sweep(params, speeds_kmh=v, qualities=(quality,), vmax_kmh=vmax_kmh, n_seeds=n_seeds,
                config=RunConfig(length_m=length_m, assess=True, options=options),
                progress=progress)  # fmt: skip
    a = assess_sweep(res, params)
    inst = np.asarray(a.instability_rms, float)[0]  # (speed, seed, wheelset)
    # The largest over seeds and wheelsets, NaN where every member diverged.
    filled = np.where(np.isnan(inst), -np.inf, inst).max(axis=(1, 2))
    worst = np.where(np.isfinite(filled), filled, np.nan)
    n_div = np.asarray(res.metrics.diverged, bool)[0].sum(axis=-1)
    limit = float(a.instability_limit)
    unstable = (worst > limit) | (n_div > 0)
    speeds = np.asarray(res.speeds_kmh, float)
    first = float(speeds[unstable].min()) if unstable.any() else math.nan
    settings = {"quality": quality, "vmax_kmh": float(vmax_kmh), "n_seeds": int(n_seeds),
                "length_m": float(length_m), "creep_law": options.creep_law,
                "notes": [n for n in a.notes if "instability" in n]}  # fmt: skip
    return TrackStability(speeds, worst, limit, n_div, first, settings)
