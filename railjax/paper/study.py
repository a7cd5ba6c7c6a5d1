"""The paper study's computation: reference sweep, modes, sensitivity variants, the report dict.

:func:`run_paper_study` (or :func:`run_study` with a :class:`StudyConfig`) runs four named steps:

1. :func:`reference_sweep`: one :func:`railjax.engine.sweep` over ``("QN1", "QN2") x (100, 200)
   km/h x seeds`` with time series kept, with the chosen car (the unmodified preset by default);
2. :func:`modal_analysis`: the modes of the linearised car at both speeds and its linear critical
   speed (:mod:`railjax.modes`), which label the spectral peaks (:func:`label_peaks`);
3. :func:`assess_reference`: the reference sweep assessed by the standards
   (:func:`railjax.assessment.assess_sweep`: EN 12299 comfort, Sperling, EN 14363 running
   behaviour per member), then :func:`assemble_report`: the report dict (Table-2 bands,
   comparison, claim, peaks, modes, comfort and safety bands, settings), see
   :mod:`railjax.paper.report`;
4. with a second preset (by default :data:`~railjax.paper.IDENTIFIED_PRESET` beside the
   as-read reference), :func:`validation_sweep` and :func:`validation_report`: that preset's car
   and track scenario (:func:`railjax.params.preset_scenario`) over the same qualities, speeds
   and seeds, and its modes, side by side with the reference (``report["validation"]``); nothing
   is refitted;
5. optionally :func:`sensitivity_study`: QN2, both speeds, the first seeds of the same
   realisations, one :class:`Variant` (one change) at a time, against the reference on those
   seeds;

and :func:`write_outputs` writes ``report.md``, ``report.json`` (strict JSON), ``results.nc`` and
the figures (:mod:`railjax.paper.figures`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from railjax import engine, jsonio, resources, safeio, spectra
from railjax.assessment import SweepAssessment, assess_sweep
from railjax.checkpoint import remove_checkpoint
from railjax.errors import PresetError
from railjax.modes import find_critical_speed, modes_vs_speed
from railjax.options import ModelOptions
from railjax.paper.figures import write_figures
from railjax.paper.report import (
    body_modes,
    check_claim,
    compare_with_paper,
    critical_points,
    hunting_line,
    render_markdown,
)
from railjax.paper.scenario import (
    DX_M,
    IDENTIFIED_PRESET,
    MODE_MAX_HZ,
    PAPER_BODY_MODES_HZ,
    PAPER_CLAIM,
    PAPER_CRITICAL_POINTS,
    PAPER_HUNTING_HZ,
    PAPER_SOURCE,
    PAPER_TABLE2,
    PAPER_U_LIMIT_MM,
    POINTS,
    PRESET,
    QUALITIES,
    SAVE_RATE_HZ,
    SENSITIVITY_SEEDS,
    SHORT_RECORD_M,
    SMALL_N_SEEDS,
    SPEEDS_KMH,
    VMAX_KMH,
    is_small,
    speed_key,
    study_size,
)
from railjax.params import VehicleParams, load_preset, preset_scenario, to_dict, with_values
from railjax.plan import check_spectrum_length
from railjax.results import save_dataset, summarise, sweep_to_dataset
from railjax.stats import finite_members, percentile_band
from railjax.track import D1_BAND_M, TrackError, quality_sigma

__all__ = [
    "VARIANTS",
    "StudyConfig",
    "Variant",
    "assemble_report",
    "assess_reference",
    "check_study",
    "label_peaks",
    "modal_analysis",
    "reference_sweep",
    "run_paper_study",
    "run_study",
    "sensitivity_study",
    "validation_report",
    "validation_sweep",
    "write_outputs",
]

SYNTHESIS_BAND_M = (1.0, 120.0)
"""Wavelength band [m] the reference sweep synthesises (the sweep's default)."""

# --- configuration --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """What the study runs; build it with :meth:`make`, which fills in defaults and checks.

    Attributes:
        n_seeds: track realisations of the reference sweep.
        length_m: evaluated length per run [m].
        params: vehicle parameters (the unmodified preset by default).
        preset: name or file the parameters came from (for the report).
        sensitivity: also run the sensitivity variants.
        progress: stage lines and progress bars on stderr.
        small: test size (sets the sensitivity seeds too).
        figures: write the PNG figures.
        checkpoint: directory that keeps the finished chunks of every sweep of the study (one
            :mod:`railjax.checkpoint` per sweep inside it), so that a killed study resumes;
            ``None``: none.
        identified: name or file of a second preset run beside the reference for the
            validation section (its vehicle values and its ``"scenario"``); ``None``: none.
        identified_params: that preset's vehicle parameters.
        identified_scenario: that preset's scenario (:func:`railjax.params.preset_scenario`:
            ``alignment_scale`` [1], ``lambda_min_m``, ``lambda_max_m`` [m]; absent keys keep
            the reference sweep's settings).
    """

    n_seeds: int
    length_m: float
    params: VehicleParams = dataclasses.field(repr=False, compare=False)
    preset: str = PRESET
    sensitivity: bool = True
    progress: bool = False
    small: bool = False
    figures: bool = True
    checkpoint: Path | None = None
    identified: str | None = None
    identified_params: VehicleParams | None = dataclasses.field(
        default=None, repr=False, compare=False
    )
    identified_scenario: dict[str, float] = dataclasses.field(default_factory=dict, compare=False)

    @classmethod
    def make(
        cls,
        n_seeds: int | None = None,
        length_m: float | None = None,
        *,
        params: VehicleParams | None = None,
        preset: str = PRESET,
        sensitivity: bool = True,
        progress: bool = False,
        small: bool = False,
        figures: bool = True,
        checkpoint: str | os.PathLike | None = None,
        identified: str | os.PathLike | bool | None = True,
    ) -> StudyConfig:
        """The configuration with the default or small size (see :func:`run_paper_study`).

        ``identified=True`` runs :data:`~railjax.paper.IDENTIFIED_PRESET` beside the reference
        when the study's car is the as-read preset (``params`` not given), nothing otherwise;
        a name or file runs that preset; ``False`` or ``None``: none.

        Raises:
            railjax.engine.ConfigError: ``n_seeds < 1`` or ``length_m <= 0``.
            railjax.errors.PresetError: the ``identified`` preset or its scenario is unusable.

        Example:
            >>> import railjax; _ = railjax.configure()
            >>> cfg = StudyConfig.make(small=True)
            >>> cfg.n_seeds, cfg.length_m, cfg.sensitivity_seeds, cfg.short_record_m
            (2, 60.0, 2, 30.0)
        """
        small = small or is_small()
        n_seeds, length_m = study_size(n_seeds, length_m, small=small)
        if n_seeds < 1:
            raise engine.ConfigError(f"n_seeds must be at least 1, got {n_seeds}")
        if not (math.isfinite(length_m) and length_m > 0):
            raise engine.ConfigError(f"length_m must be positive, got {length_m:g}")
        if identified is True:
            identified = IDENTIFIED_PRESET if params is None else None
        elif identified is False:
            identified = None
        params = load_preset(PRESET) if params is None else params
        ckpt = None if checkpoint is None else Path(checkpoint)
        id_params, scenario = None, {}
        if identified is not None:
            # Loaded as given (a Path stays a file even if it reads like a shipped name), kept as
            # text for the report.
            id_params, scenario = load_preset(identified), preset_scenario(identified)
            identified = os.fspath(identified)
        return cls(
            n_seeds, length_m, params, str(preset), sensitivity, progress, small, figures, ckpt,
            identified, id_params, scenario,
        )  # fmt: skip

    @property
    def identified_sigmas_m(self) -> tuple[float, ...]:
        """D1-band sigma of each quality of the identified run [m].

        The level's sigma times ``alignment_scale``: the factor was fitted on QN2 and stands for
        how the paper imposed a quality level (spec `reference-results.md`), so QN1 gets it too.
        """
        scale = self.identified_scenario.get("alignment_scale", 1.0)
        return tuple(quality_sigma(q, VMAX_KMH) * scale for q in QUALITIES)

    @property
    def identified_track(self) -> engine.TrackSpec:
        """Track synthesis of the identified run: the reference's, with the scenario's band."""
        sc = self.identified_scenario
        return engine.TrackSpec(
            dx_m=DX_M,
            lambda_min_m=sc.get("lambda_min_m", SYNTHESIS_BAND_M[0]),
            lambda_max_m=sc.get("lambda_max_m", SYNTHESIS_BAND_M[1]),
        )

    @property
    def sensitivity_seeds(self) -> int:
        """Seeds per sensitivity variant: the first of the reference sweep's."""
        return min(SMALL_N_SEEDS if self.small else SENSITIVITY_SEEDS, self.n_seeds)

    @property
    def short_record_m(self) -> float:
        """Evaluated length of the record-length variant [m]."""
        return min(SHORT_RECORD_M, 0.5 * self.length_m)

    def sweep_checkpoint(self, name: str) -> dict[str, Any]:
        """The checkpoint keywords of the study's sweep ``name`` for :func:`engine.sweep`."""
        if self.checkpoint is None:
            return {}
        self.checkpoint.mkdir(parents=True, exist_ok=True)
        return {"checkpoint": self.checkpoint / name, "keep_checkpoint": True}

    def remove_checkpoint(self) -> None:
        """Delete the study's checkpoint (once its files are written)."""
        if self.checkpoint is None or not self.checkpoint.is_dir():
            return
        for sub in self.checkpoint.iterdir():
            remove_checkpoint(sub)
        with contextlib.suppress(OSError):  # not empty: something else is in there, keep it
            self.checkpoint.rmdir()

    def log(self, message: str) -> None:
        """A stage line on stderr (only with ``progress``)."""
        if self.progress:
            print(message, file=sys.stderr, flush=True)


class _Clock:
    """Wall-clock seconds of the named steps, from the clock's creation."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def step(self, name: str):
        t0 = time.perf_counter()
        yield
        self.seconds[name] = time.perf_counter() - t0


# --- steps 1 and 2: the reference sweep and the modes ---------------------------------------


def reference_sweep(cfg: StudyConfig) -> engine.SweepResult:
    """The reference Monte Carlo: QN1/QN2 x 100/200 km/h x seeds, series kept, one sweep."""
    cfg.log(
        f"paper: sweep {len(QUALITIES)} x {len(SPEEDS_KMH)} x {cfg.n_seeds} seeds x "
        f"{cfg.length_m:g} m"
    )
    return engine.sweep(
        cfg.params,
        speeds_kmh=SPEEDS_KMH,
        qualities=QUALITIES,
        vmax_kmh=VMAX_KMH,
        n_seeds=cfg.n_seeds,
        config=engine.RunConfig(length_m=cfg.length_m, save_rate_hz=SAVE_RATE_HZ),
        track=engine.TrackSpec(dx_m=DX_M),
        progress=cfg.progress,
        chunk_size=CHUNK_SIZE,
        **cfg.sweep_checkpoint("reference"),
    )


def validation_sweep(cfg: StudyConfig) -> engine.SweepResult:
    """The identified preset over the reference's qualities, speeds and seeds (metrics only).

    Its scenario is applied: each quality's D1 sigma times ``alignment_scale``
    (:attr:`StudyConfig.identified_sigmas_m`) and the synthesised band
    (:attr:`StudyConfig.identified_track`); the same seeds give the same random phases, so the
    two runs differ by the car, the amplitude and the band only. The result is labelled with the
    quality names (``"QN1"``, ``"QN2"``) whose sigmas it scaled.
    """
    cfg.log(
        f"paper: validation sweep of {cfg.identified}, {len(QUALITIES)} x {len(SPEEDS_KMH)} x "
        f"{cfg.n_seeds} seeds x {cfg.length_m:g} m"
    )
    res = engine.sweep(
        cfg.identified_params,
        speeds_kmh=SPEEDS_KMH,
        sigmas_m=cfg.identified_sigmas_m,
        n_seeds=cfg.n_seeds,
        config=engine.RunConfig(length_m=cfg.length_m),
        track=cfg.identified_track,
        progress=cfg.progress,
        chunk_size=CHUNK_SIZE,
        **cfg.sweep_checkpoint("identified"),
    )
    settings = {**res.settings, "qualities": list(QUALITIES), "vmax_kmh": VMAX_KMH}
    return dataclasses.replace(res, qualities=QUALITIES, settings=settings)


def modal_analysis(params: VehicleParams, speeds_kmh=SPEEDS_KMH) -> tuple[dict, dict]:
    """The oscillatory modes at each speed and the linear critical speed (linear Kalker).

    Returns:
        ``({speed: [{"frequency_hz", "damping_ratio", "dominant", "dominant_dof"}, ...]},
        {"speed_kmh", "found", "mode", "frequency_hz", "creep_law"})``; the critical speed is
        ``None`` when none was found up to the top of the search.
    """
    res = modes_vs_speed(params, speeds_kmh)
    keys = ("frequency_hz", "damping_ratio", "dominant", "dominant_dof")
    by_speed = {
        speed_key(v): [{k: r[k] for k in keys} for r in ms.records()]
        for v, ms in zip(speeds_kmh, res.mode_sets, strict=True)
    }
    cs = find_critical_speed(params)
    crit = {
        "speed_kmh": cs.speed_kmh if cs.found else None,
        "found": bool(cs.found),
        "mode": cs.mode,
        "frequency_hz": cs.frequency_hz,  # NaN (written as null) when not found
        "creep_law": "kalker (linear tangent at the centred point)",
    }
    return by_speed, crit


def label_peaks(peaks_hz, mode_records: list[dict]) -> list[dict]:
    """Label each spectral peak [Hz] by the nearest (in frequency) mode below ``MODE_MAX_HZ``.

    Example:
        >>> modes = [{"frequency_hz": 0.8, "damping_ratio": 0.1, "dominant": "carbody yaw"},
        ...          {"frequency_hz": 40.0, "damping_ratio": 0.4, "dominant": "wheelset yaw"}]
        >>> [p["mode"] for p in label_peaks([0.7, 30.0], modes)]
        ['carbody yaw', 'carbody yaw']
    """
    cand = [m for m in mode_records if m["frequency_hz"] <= MODE_MAX_HZ]
    out = []
    for f in peaks_hz:
        rec: dict[str, Any] = {"frequency_hz": float(f)}
        if cand:
            m = min(cand, key=lambda r: abs(r["frequency_hz"] - f))
            rec.update(
                mode=m["dominant"],
                mode_frequency_hz=m["frequency_hz"],
                mode_damping_ratio=m["damping_ratio"],
            )
        else:
            rec.update(mode=None, mode_frequency_hz=None, mode_damping_ratio=None)
        out.append(rec)
    return out


# --- step 3: the report dict ----------------------------------------------------------------


def _by_run(summary: dict, modes_by_speed: dict) -> dict[str, dict]:
    """The per-run summaries as ``{field: {quality: {speed: value}}}``, peaks labelled."""
    out: dict[str, dict] = {
        k: {}
        for k in (
            "acceleration",
            "spectral_peaks_hz",
            "wheelset_max_u_mm",
            "n_flange_contact",
            "n_failed",
            "comfort",
            "safety",
        )
    }
    for run in summary["runs"]:
        q, v = run["quality"], speed_key(run["speed_kmh"])
        out["acceleration"].setdefault(q, {})[v] = run["points"]
        for key in ("comfort", "safety"):
            if key in run:
                out[key].setdefault(q, {})[v] = run[key]
        peaks = label_peaks(run["spectral_peaks_hz"], modes_by_speed[v])
        out["spectral_peaks_hz"].setdefault(q, {})[v] = peaks
        out["wheelset_max_u_mm"].setdefault(q, {})[v] = run["wheelset_max_u_mm"]
        out["n_flange_contact"].setdefault(q, {})[v] = run["n_flange_contact"]
        out["n_failed"].setdefault(q, {})[v] = run["n_failed"]
    return out


def _changed_from_reference(params: VehicleParams) -> list[str]:
    """Names of the parameters whose values differ from the shipped reference preset."""
    ref = to_dict(load_preset(PRESET))
    return sorted(n for n, v in to_dict(params).items() if v != ref[n])


def _settings(cfg: StudyConfig, result) -> dict:
    """What was run, as recorded in ``report["settings"]``."""
    st = result.settings
    return {
        "preset": cfg.preset,
        "changed_from_reference": _changed_from_reference(cfg.params),
        "n_seeds": cfg.n_seeds,
        "seed0": 0,
        "length_m": cfg.length_m,
        "lead_in_m": st["lead_in_m"],
        "step_m": result.plan.step_m,
        "dx_m": DX_M,
        "save_rate_hz": SAVE_RATE_HZ,
        "speeds_kmh": list(SPEEDS_KMH),
        "qualities": list(QUALITIES),
        "vmax_kmh": VMAX_KMH,
        "sigmas_mm": {q: s * 1e3 for q, s in zip(QUALITIES, result.sigmas_m, strict=True)},
        "lambda_band_m": [st["lambda_min_m"], st["lambda_max_m"]],
        "psd_segment_s": spectra.DEFAULT_SEGMENT_S,
        "options": st["options"],
        "include_gravity": st["include_gravity"],
        "small": bool(cfg.small),
        "preset_values": to_dict(cfg.params),
    }


def assess_reference(cfg: StudyConfig, result) -> SweepAssessment:
    """The reference sweep assessed by the standards, per member over the evaluated stretch."""
    cfg.log("paper: assessment by the standards (EN 12299, Sperling, EN 14363)")
    return assess_sweep(result, cfg.params)


def assemble_report(
    cfg: StudyConfig,
    result,
    modes_by_speed: dict,
    crit: dict,
    assessment: SweepAssessment | None = None,
) -> dict:
    """The report dict of the reference sweep and the modes (``sensitivity`` left ``None``).

    With ``assessment`` (:func:`assess_reference`), ``comfort`` (``{quality: {speed: {point:
    {"nmv_y", "cc_y_max", "wz_y"}}}}``), ``safety`` (``{quality: {speed: {"sum_y_2m_max_kn",
    "prudhomme_limit_kn", "y_over_q_2m_max", "y_over_q_limit", "instability_rms_kn",
    "instability_limit_kn", "hunting_hz"}}}``), bands over the non-diverged seeds as in
    :func:`railjax.results.summarise`, and ``assessment_notes`` are filled in (else ``None``).
    """
    summary = summarise(result, assessment=assessment)
    runs = _by_run(summary, modes_by_speed)
    acceleration = runs["acceleration"]
    return {
        "title": "railjax paper study: Dumitriu 2016 Part II as a Monte Carlo",
        "acceleration": acceleration,
        "comparison": compare_with_paper(acceleration),
        "claim_centre_lower": check_claim(acceleration, result.metrics, QUALITIES.index("QN2")),
        "spectral_peaks_hz": runs["spectral_peaks_hz"],
        "wheelset_max_u_mm": runs["wheelset_max_u_mm"],
        "half_clearance_mm": 0.5 * float(np.asarray(cfg.params.track.clearance)) * 1e3,
        "n_seeds": cfg.n_seeds,
        "n_flange_contact": runs["n_flange_contact"],
        "n_failed": runs["n_failed"],
        "comfort": runs["comfort"] if assessment is not None else None,
        "safety": runs["safety"] if assessment is not None else None,
        "assessment_notes": summary.get("assessment_notes"),
        "modes": modes_by_speed,
        "critical_speed_kmh": crit["speed_kmh"],
        "critical_mode": crit,
        "paper": {
            "source": PAPER_SOURCE,
            "table2": PAPER_TABLE2,
            "units": "m/s^2",
            "claim": PAPER_CLAIM,
            "note": "one track realisation of unstated length",
        },
        "sensitivity": None,
        "validation": None,
        "settings": _settings(cfg, result),
    }


# --- step 4: the identified preset beside the reference -------------------------------------

VALIDATION_NOTE = (
    "Nothing in this section was refitted: both presets are run as they are. The identified "
    "preset's values were fitted once, beforehand (its sources say how: railjax.identify fits "
    "the QN2 Table 2, the 3.6 Hz hunting line and |u| < 6 mm at 200 km/h), so those rows show "
    "the quality of that fit; the QN1 results, the critical points and the carbody mode "
    "frequencies were not fitted (validation)"
)
"""What the validation section is (written into the report)."""


def _preset_block(
    preset: str,
    params: VehicleParams,
    runs: dict,
    modes_by_speed: dict,
    crit: dict,
    sigmas_m,
    band_m,
    scenario: dict,
) -> dict:
    """The side-by-side quantities of one preset from its per-run summaries and its modes."""
    acc = runs["acceleration"]
    comparison = compare_with_paper(acc)
    u = runs["wheelset_max_u_mm"]["QN2"][speed_key(VMAX_KMH)]
    med = u["median"]
    known = None not in med
    ref = to_dict(load_preset(PRESET))
    values = to_dict(params)
    changed = sorted(n for n, v in values.items() if v != ref[n])
    return {
        "preset": preset,
        "changed_from_reference": {n: values[n] for n in changed},
        "scenario": dict(scenario),
        "sigmas_mm": {q: float(s) * 1e3 for q, s in zip(QUALITIES, sigmas_m, strict=True)},
        "lambda_band_m": [float(band_m[0]), float(band_m[1])],
        "acceleration": acc,
        "comparison": comparison,
        "n_inside": int(sum(c["inside"] for c in comparison)),
        "wheelset_max_u_mm_200": u,
        # The paper's Fig. 4/5 statements on the seed medians (wheelsets 1, 2: front bogie;
        # 1 and 3 lead): spec reference-results.md, "The paper's text".
        "u_below_limit": bool(max(med) < PAPER_U_LIMIT_MM) if known else None,
        "u_p95_below_limit": bool(max(u["p95"]) < PAPER_U_LIMIT_MM) if None not in u["p95"]
        else None,
        "leading_above_trailing": [bool(med[0] > med[1]), bool(med[2] > med[3])] if known
        else None,
        "hunting_200": hunting_line(modes_by_speed[speed_key(VMAX_KMH)]),
        "body_modes_200": body_modes(modes_by_speed[speed_key(VMAX_KMH)]),
        "critical_points": critical_points(acc["QN2"]),
        "critical_speed_kmh": crit["speed_kmh"],
        "n_failed": runs["n_failed"],
        "n_flange_contact": runs["n_flange_contact"],
    }  # fmt: skip


def validation_report(
    cfg: StudyConfig, report: dict, result, id_result, id_modes: dict, id_crit: dict
) -> dict:
    """``report["validation"]``: the reference (``report``) and the identified run side by side.

    Args:
        cfg: the study's configuration (``cfg.identified`` names the second preset).
        report: the reference's report dict (:func:`assemble_report`).
        result: the reference sweep.
        id_result: :func:`validation_sweep`'s result.
        id_modes: the identified car's modes by speed (:func:`modal_analysis`).
        id_crit: the identified car's linear critical speed (:func:`modal_analysis`).

    Returns:
        ``{"note", "n_seeds", "seeds", "length_m", "fitted", "paper": {...}, "presets":
        {"as_read": block, "identified": block}}``, each block as documented in
        :mod:`railjax.paper` (Table 2 bands and comparison, |u| per wheelset at 200 km/h QN2,
        hunting line and carbody modes at 200 km/h, critical points, the QN1 bands).
    """
    st = result.settings
    as_read = _preset_block(
        cfg.preset, cfg.params, report, report["modes"], report["critical_mode"],
        result.sigmas_m, (st["lambda_min_m"], st["lambda_max_m"]), {},
    )  # fmt: skip
    runs = _by_run(summarise(id_result), id_modes)
    ist = id_result.settings
    identified = _preset_block(
        cfg.identified, cfg.identified_params, runs, id_modes, id_crit, id_result.sigmas_m,
        (ist["lambda_min_m"], ist["lambda_max_m"]), cfg.identified_scenario,
    )  # fmt: skip
    identified["step_m"] = id_result.plan.step_m
    return {
        "note": VALIDATION_NOTE,
        "n_seeds": cfg.n_seeds,
        "seeds": [int(s) for s in id_result.seeds],
        "length_m": cfg.length_m,
        "fitted": ["QN2 Table 2", "hunting line at 200 km/h", "|u| < 6 mm at 200 km/h"],
        "paper": {
            "table2": PAPER_TABLE2["QN2"],
            "u_limit_mm": PAPER_U_LIMIT_MM,
            "hunting_hz": PAPER_HUNTING_HZ,
            "body_modes_hz": PAPER_BODY_MODES_HZ,
            "critical_points_text": PAPER_CRITICAL_POINTS,
            "critical_points_table": critical_points(PAPER_TABLE2["QN2"], bands=False),
        },
        "presets": {"as_read": as_read, "identified": identified},
    }


# --- step 5: sensitivity --------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Variant:
    """One sensitivity variant: a single change from the reference run.

    Attributes:
        name: identifier (JSON key).
        label: short human label.
        values: parameter overrides by name (SI).
        include_gravity: floor acceleration as an accelerometer reads it.
        creep_law: ``"polach"`` (reference) or ``"kalker"``.
        short_record: evaluate a shorter stretch (:data:`~railjax.paper.SHORT_RECORD_M`).
        d1_band_only: synthesise only the D1 wavelengths (3-25 m) instead of the sweep's band.
        mechanism: why this change moves the accelerations (the physics, not the numbers).
    """

    name: str
    label: str
    values: tuple[tuple[str, float], ...] = ()
    include_gravity: bool = False
    creep_law: str = "polach"
    short_record: bool = False
    d1_band_only: bool = False
    mechanism: str = ""

    def change(self, short_record_m: float) -> dict[str, Any]:
        """What differs from the reference run, as recorded in the report."""
        change: dict[str, Any] = dict(self.values)
        if self.include_gravity:
            change["include_gravity"] = True
        if self.creep_law != "polach":
            change["creep_law"] = self.creep_law
        if self.short_record:
            change["length_m"] = float(short_record_m)
        if self.d1_band_only:
            change["lambda_band_m"] = list(D1_BAND_M)
        return change


VARIANTS = (
    Variant(
        "conicity_0.10", "conicity 0.10", (("conicity", 0.10),),
        mechanism="a lower equivalent conicity lengthens the kinematic wavelength and softens "
        "the bogie's guidance: less bogie-frequency input to the carbody, but larger wheelset "
        "excursions (other contact coefficients held at the preset)",
    ),
    Variant(
        "conicity_0.20", "conicity 0.20", (("conicity", 0.20),),
        mechanism="a higher equivalent conicity stiffens the guidance and brings the bogie "
        "hunting mode closer to instability (lower critical speed, less damping at 200 km/h)",
    ),
    Variant(
        "mu_0.25", "mu 0.25", (("mu", 0.25),),
        mechanism="lower friction saturates the Polach creep forces earlier, so large creepages "
        "(flange approach) transmit less force",
    ),
    Variant(
        "mu_0.45", "mu 0.45", (("mu", 0.45),),
        mechanism="higher friction keeps the creep forces nearer the linear (Kalker) slope",
    ),
    Variant(
        "h_floor_0", "h_floor 0 m", (("h_floor", 0.0),),
        mechanism="reading the acceleration at the centre-of-mass height removes the roll term "
        "h_floor * ddroll_c (the paper does not say at which height it reads)",
    ),
    Variant(
        "gravity", "with g*roll_c", include_gravity=True,
        mechanism="an accelerometer fixed to the floor also reads g * roll_c; with the "
        "carbody's roll in sway this component is of the same order as the kinematic one",
    ),
    Variant(
        "kalker", "linear Kalker", creep_law="kalker",
        mechanism="linear Kalker creep (no saturation, no spin reduction) instead of Polach",
    ),
    Variant(
        "short_record", "short record", short_record=True,
        mechanism="the maximum of a random signal grows with the record length (more cycles, "
        "more chances of a large peak); the mean square does not in expectation, but over a short "
        "record the long-wavelength (carbody) content is sampled by few cycles, so the spread "
        "of the rms grows and its median falls. The paper's record length is unknown",
    ),
    Variant(
        "d1_band", "3-25 m band", d1_band_only=True,
        mechanism="the track is synthesised only in the D1 band 3-25 m (same sigma): the long "
        "wavelengths 25-120 m that excite the carbody sway and yaw modes (0.5-1.2 Hz: 25-120 m "
        "at 100-200 km/h) are removed. The carbody yaw (0.78 Hz: 36-71 m) is read only above "
        "the bogies (x * ddyaw_c), hence the larger effect there than at the centre. The "
        "paper's synthesised band is unknown",
    ),
)  # fmt: skip
"""The sensitivity variants, one change each."""


def _run_variant(
    var: Variant, params, seeds, length_m, short_m, progress, checkpoint=None
) -> engine.Metrics:
    """Metrics shaped (n_speed, n_seed, ...) for QN2 at both speeds."""
    p = with_values(params, **dict(var.values)) if var.values else params
    options = ModelOptions(creep_law=var.creep_law)
    length = short_m if var.short_record else length_m
    band = D1_BAND_M if var.d1_band_only else SYNTHESIS_BAND_M
    res = engine.sweep(
        p,
        speeds_kmh=SPEEDS_KMH,
        qualities=("QN2",),
        vmax_kmh=VMAX_KMH,
        n_seeds=len(seeds),
        seed0=int(seeds[0]),
        config=engine.RunConfig(
            length_m=length, options=options, include_gravity=var.include_gravity
        ),
        track=engine.TrackSpec(dx_m=DX_M, lambda_min_m=band[0], lambda_max_m=band[1]),
        progress=progress,
        **(checkpoint or {}),
    )
    return jax.tree_util.tree_map(lambda a: a[0], res.metrics)


def _cells(acc_max, acc_rms, ok) -> dict[str, dict[str, dict]]:
    """``{point: {stat: band}}`` from (n_seed, 3) arrays over the members ``ok`` (n_seed,)."""
    return {
        p: {
            "max": percentile_band(acc_max[:, i], where=ok),
            "rms": percentile_band(acc_rms[:, i], where=ok),
        }
        for i, p in enumerate(POINTS)
    }


def _metrics_summary(m) -> dict:
    """``{speed: {"cells": {point: {stat: band}}, "n_flange_contact", "n_failed", ...}}``."""
    out = {}
    for iv, v in enumerate(SPEEDS_KMH):
        ok = ~np.asarray(m.diverged[iv], bool)
        out[speed_key(v)] = {
            "cells": _cells(np.asarray(m.acc_max[iv]), np.asarray(m.acc_rms[iv]), ok),
            "n_flange_contact": int(np.sum(m.flange_contact[iv])),
            "n_failed": int(np.sum(m.diverged[iv])),
            "u_max_mm_median": [
                float(np.median(u)) * 1e3 if u.size else None
                for u in (finite_members(u_j, ok) for u_j in np.asarray(m.u_max[iv]).T)
            ],
        }
    return out


def sensitivity_study(cfg: StudyConfig, ref_metrics) -> dict:
    """Every :data:`VARIANTS` member on the first seeds of QN2, beside the same-seed reference.

    Args:
        cfg: the study's configuration (``cfg.sensitivity_seeds`` seeds per variant).
        ref_metrics: the reference sweep's metrics ``(quality, speed, seed, ...)``; the baseline
            is their QN2 slice on the same seeds (common random numbers).
    """
    n_seeds, short_m = cfg.sensitivity_seeds, cfg.short_record_m
    iq = QUALITIES.index("QN2")
    seeds = np.arange(n_seeds)
    base = jax.tree_util.tree_map(lambda a: np.asarray(a)[iq, :, :n_seeds], ref_metrics)
    out = {
        "quality": "QN2",
        "n_seeds": int(n_seeds),
        "seeds": seeds.tolist(),
        "length_m": float(cfg.length_m),
        "short_record_m": float(short_m),
        "note": "one change at a time from the study's car; the baseline is the reference "
        "sweep restricted to the same seeds (common random numbers)",
        "baseline": _metrics_summary(base),
        "variants": [],
    }
    for var in VARIANTS:
        t0 = time.perf_counter()
        cfg.log(f"paper: sensitivity {var.label}")
        ckpt = cfg.sweep_checkpoint(f"sensitivity-{var.name}")
        m = _run_variant(var, cfg.params, seeds, cfg.length_m, short_m, cfg.progress, ckpt)
        out["variants"].append(
            {
                "name": var.name,
                "label": var.label,
                "change": var.change(short_m),
                "mechanism": var.mechanism,
                "results": _metrics_summary(m),
                "elapsed_s": time.perf_counter() - t0,
            }
        )
    return out


# --- files and the whole study --------------------------------------------------------------


def write_outputs(
    cfg: StudyConfig,
    out_dir: Path,
    result,
    report: dict,
    clock: _Clock,
    assessment: SweepAssessment | None = None,
    validation_result=None,
) -> dict:
    """Write ``results.nc``, the figures, ``report.md`` and ``report.json``; return the report.

    The returned report is the strict-JSON form written to ``report.json``, with ``timing_s``
    and ``files`` added; ``results.nc`` holds the per-member ``assessment`` when given, and
    ``results-identified.nc`` the :func:`validation_sweep` when given (metrics only).
    """
    files = {
        "report_md": str(out_dir / "report.md"),
        "report_json": str(out_dir / "report.json"),
        "results_nc": str(out_dir / "results.nc"),
    }
    with clock.step("files_s"):
        save_dataset(
            sweep_to_dataset(result, cfg.params, assessment=assessment), out_dir / "results.nc"
        )
        if validation_result is not None:
            files["results_identified_nc"] = str(out_dir / "results-identified.nc")
            save_dataset(
                sweep_to_dataset(validation_result, cfg.identified_params),
                out_dir / "results-identified.nc",
            )
        if cfg.figures:
            files.update(write_figures(result, report, cfg.params, out_dir))
    clock.seconds["total_s"] = time.perf_counter() - clock.start
    report = jsonio.to_jsonable({**report, "timing_s": clock.seconds, "files": files})
    safeio.write_text(out_dir / "report.md", render_markdown(report))
    safeio.write_text(out_dir / "report.json", jsonio.dumps(report, indent=1) + "\n")
    cfg.log(f"paper: wrote {out_dir} in {clock.seconds['total_s']:.0f} s")
    return report


CHUNK_SIZE = None
"""Members per compiled call of the study's sweeps: the sweep's default
(:func:`railjax.engine.default_chunk_size`)."""


def check_study(cfg: StudyConfig) -> None:
    """Refuse a study that cannot run, before anything is allocated or written.

    The reference sweep's evaluated length must give spectra
    (:func:`railjax.plan.check_spectrum_length`), the identified run's synthesised band must
    suit the track grid and length, and the reference's chunks plus every member's series and
    metrics must fit in the memory limit, the reference, validation and sensitivity runs within
    the work limits (:mod:`railjax.resources`).

    Raises:
        railjax.engine.ConfigError: too short; :class:`railjax.errors.ResourceError` too large.
        railjax.errors.PresetError: the identified preset's band does not suit the synthesis.
    """
    config = engine.RunConfig(length_m=cfg.length_m, save_rate_hz=SAVE_RATE_HZ)
    plan = engine.make_plan(config, cfg.params, SPEEDS_KMH)
    check_spectrum_length(plan, SPEEDS_KMH, name=resources.spell("length_m", "--length-m"))
    n_ref = len(QUALITIES) * len(SPEEDS_KMH) * cfg.n_seeds
    n_sens = len(VARIANTS) * len(SPEEDS_KMH) * cfg.sensitivity_seeds if cfg.sensitivity else 0
    extra = n_sens * plan.n_steps
    if cfg.identified is not None:
        id_plan = engine.make_plan(engine.RunConfig(length_m=cfg.length_m), cfg.identified_params,
                                   SPEEDS_KMH)  # fmt: skip
        extra += len(QUALITIES) * len(SPEEDS_KMH) * cfg.n_seeds * id_plan.n_steps
    n_dev = jax.local_device_count()
    chunk = CHUNK_SIZE or engine.default_chunk_size(plan, n_ref, DX_M)
    resources.check_run(
        plan,
        what="paper study",
        n_members=n_ref,
        chunk=-(-min(chunk, n_ref) // n_dev) * n_dev,
        dx_m=DX_M,
        extra_steps=extra,
        hint=resources.spell(
            "use fewer n_seeds or a shorter length_m", "use fewer --seeds or a shorter --length-m"
        ),
    )
    if cfg.identified is not None:  # its band against the track grid and length
        try:
            cfg.identified_track.validate(plan.track_length_m, config.lead_in_m)
        except TrackError as exc:  # the preset's scenario is at fault: say which preset
            raise PresetError(cfg.identified, f"scenario: {exc}") from None


def run_study(cfg: StudyConfig, out_dir: str | os.PathLike = "report") -> dict:
    """Run the study described by ``cfg`` and write its files into ``out_dir`` (created).

    Everything that can be checked is checked before ``out_dir`` is created
    (:func:`check_study`).

    Returns:
        The report dict (see :func:`run_paper_study`).
    """
    check_study(cfg)
    clock = _Clock()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with clock.step("sweep_s"):
        result = reference_sweep(cfg)
    with clock.step("modes_s"):
        cfg.log("paper: modal analysis")
        modes_by_speed, crit = modal_analysis(cfg.params)
    with clock.step("assessment_s"):
        assessment = assess_reference(cfg, result)
    report = assemble_report(cfg, result, modes_by_speed, crit, assessment)
    id_result = None
    if cfg.identified is not None:
        with clock.step("validation_s"):
            id_result = validation_sweep(cfg)
            cfg.log(f"paper: modal analysis of {cfg.identified}")
            id_modes, id_crit = modal_analysis(cfg.identified_params)
            report["validation"] = validation_report(
                cfg, report, result, id_result, id_modes, id_crit
            )
    if cfg.sensitivity:
        with clock.step("sensitivity_s"):
            report["sensitivity"] = sensitivity_study(cfg, result.metrics)
    report = write_outputs(cfg, out_dir, result, report, clock, assessment, id_result)
    cfg.remove_checkpoint()  # the files are written: the chunks are no longer needed
    return report


def run_paper_study(
    out_dir: str | os.PathLike = "report",
    *,
    n_seeds: int | None = None,
    length_m: float | None = None,
    params: VehicleParams | None = None,
    preset: str = PRESET,
    sensitivity: bool = True,
    progress: bool = False,
    small: bool = False,
    figures: bool = True,
    checkpoint: str | os.PathLike | None = None,
    identified: str | os.PathLike | bool | None = True,
) -> dict:
    """Run the paper's scenario as a Monte Carlo and write the report files.

    Args:
        out_dir: directory for ``report.md``, ``report.json``, ``results.nc`` and the figures
            (created if missing).
        n_seeds: track realisations (default 24; 2 with ``small``).
        length_m: evaluated length per run [m] (default 1000; 60 with ``small``).
        params: vehicle parameters (default: the unmodified ``dumitriu2016`` preset).
        preset: the name or file ``params`` came from, for the report.
        sensitivity: also run the one-change-at-a-time sensitivity variants (QN2, both speeds,
            ``min(8, n_seeds)`` seeds; 2 with ``small``).
        progress: stage lines and progress bars on stderr.
        small: test size (also selected by the environment variable ``RAILJAX_SMALL=1``).
        figures: write the PNG figures.
        checkpoint: a directory keeping the finished chunks of each of the study's sweeps
            (:mod:`railjax.checkpoint`, one inside it per sweep); called again with the same
            arguments after a kill, the study loads them and computes the rest: ``results.nc``
            is bitwise that of an uninterrupted study (``report.json`` differs only in its
            timings). Deleted once the files are written. ``None``: no checkpoint.
        identified: a second preset run beside the reference, its scenario applied
            (:func:`railjax.params.preset_scenario`), over the same qualities, speeds and seeds
            (no sensitivity runs), for the report's section "Identified preset (validation)"
            (``report["validation"]``) and ``results-identified.nc``. ``True`` (default):
            :data:`~railjax.paper.IDENTIFIED_PRESET` when ``params`` is not given (the study
            runs the as-read preset), none when it is; a name or file: that preset; ``False``
            or ``None``: none (the reference alone, as before the identified preset existed).

    Returns:
        The report dict (also written to ``report.json``; see :mod:`railjax.paper`), with
        ``files`` naming the paths written.

    Raises:
        railjax.engine.ConfigError: invalid size (``n_seeds < 1``, ``length_m <= 0``, a length
            too short for the spectra); :class:`railjax.errors.ResourceError` (a ConfigError):
            a study too large for the limits of :mod:`railjax.resources`, refused before
            ``out_dir`` is created.
    """
    cfg = StudyConfig.make(
        n_seeds,
        length_m,
        params=params,
        preset=preset,
        sensitivity=sensitivity,
        progress=progress,
        small=small,
        figures=figures,
        checkpoint=checkpoint,
        identified=identified,
    )
    return run_study(cfg, out_dir)
