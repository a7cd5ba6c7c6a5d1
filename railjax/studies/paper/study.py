"""The paper study's computation: reference sweep, modes, sensitivity variants, the report dict.

:func:`run_paper_study` (or :func:`run_study` with a :class:`StudyConfig`) runs four named steps:

1. :func:`reference_sweep`: one :func:`railjax.solve.sweep.sweep` over ``("QN1", "QN2") x (100, 200)
   km/h x seeds`` with time series kept, with the chosen car (the unmodified preset by default);
2. :func:`modal_analysis`: the modes of the linearised car at both speeds and its linear critical
   speed (:mod:`railjax.analysis.modes`), which label the spectral peaks (:func:`label_peaks`);
3. :func:`assess_reference`: the reference sweep assessed by the standards
   (:func:`railjax.studies.sweep_assessment.assess_sweep`: EN 12299 comfort, Sperling, EN 14363
   running behaviour per member), then :func:`assemble_report`: the report dict (Table-2 bands,
   comparison, claim, peaks, modes, comfort and safety bands, settings), see
   :mod:`railjax.studies.paper.report`;
4. with a second preset (by default :data:`~railjax.studies.paper.scenario.IDENTIFIED_PRESET` beside
   the as-read reference), :func:`validation_sweep` and :func:`validation_report`: that preset's car
   and track scenario (:func:`railjax.model.presets.preset_scenario`) over the same qualities,
   speeds and seeds, and its modes, side by side with the reference (``report["validation"]``);
   nothing is refitted;
5. :func:`~railjax.studies.paper.stability.stability_section`: the non-linear critical speed of
   the reference (and identified) car by brute force on ideal track (``report["stability"]``);
6. optionally :func:`sensitivity_study`: QN2, both speeds, the first seeds of the same
   realisations, one :class:`Variant` (one change) at a time, against the reference on those
   seeds;

and :func:`write_outputs` writes ``report.md``, ``report.json`` (strict JSON), ``results.nc`` and
the figures (:mod:`railjax.studies.paper.figures`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from railjax.analysis import spectra
from railjax.analysis.critical_speed import find_critical_speed
from railjax.analysis.modes import modes_vs_speed
from railjax.common import jsonio, safeio
from railjax.common.errors import ConfigError
from railjax.io.results import save_dataset, sweep_to_dataset
from railjax.io.summary import summarise
from railjax.model.params import VehicleParams, to_dict
from railjax.model.presets import load_preset
from railjax.solve import sweep as sweep_mod
from railjax.solve.plan import RunConfig
from railjax.solve.sweep import SweepResult
from railjax.studies.paper.config import CHUNK_SIZE, StudyConfig, check_study
from railjax.studies.paper.figures import write_figures
from railjax.studies.paper.markdown import render_markdown
from railjax.studies.paper.profile import profile_car, profile_report, profile_sweep
from railjax.studies.paper.report import (
    check_claim,
    compare_with_paper,
)
from railjax.studies.paper.scenario import (
    DX_M,
    PAPER_CLAIM,
    PAPER_SOURCE,
    PAPER_TABLE2,
    PRESET,
    QUALITIES,
    SAVE_RATE_HZ,
    SPEEDS_KMH,
    VMAX_KMH,
    speed_key,
)
from railjax.studies.paper.sensitivity import sensitivity_study
from railjax.studies.paper.stability import stability_section
from railjax.studies.paper.validation import by_run, validation_report, validation_sweep
from railjax.studies.sweep_assessment import SweepAssessment, assess_sweep

__all__ = [
    "assemble_report",
    "assess_reference",
    "modal_analysis",
    "reference_sweep",
    "run_paper_study",
    "run_study",
    "write_outputs",
]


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


def reference_sweep(cfg: StudyConfig) -> SweepResult:
    """The reference Monte Carlo: QN1/QN2 x 100/200 km/h x seeds, series kept, one sweep.

    On the study car's track scenario (``cfg.scenario``: sigma factor and band) when it has one;
    the result's settings name it (``"scenario"``, also in ``results.nc``).
    """
    cfg.log(
        f"paper: sweep {len(QUALITIES)} x {len(SPEEDS_KMH)} x {cfg.n_seeds} seeds x "
        f"{cfg.length_m:g} m"
    )
    res = sweep_mod.sweep(
        cfg.params,
        speeds_kmh=SPEEDS_KMH,
        qualities=QUALITIES,
        vmax_kmh=VMAX_KMH,
        alignment_scale=cfg.scenario.alignment_scale,
        n_seeds=cfg.n_seeds,
        config=RunConfig(length_m=cfg.length_m, save_rate_hz=SAVE_RATE_HZ),
        track=cfg.track,
        progress=cfg.progress,
        chunk_size=CHUNK_SIZE,
        **cfg.sweep_checkpoint("reference"),
    )
    return dataclasses.replace(res, settings={**res.settings, "scenario": cfg.scenario.to_dict()})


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
        "scenario": cfg.scenario.to_dict(),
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
    :func:`railjax.io.summary.summarise`, and ``assessment_notes`` are filled in (else ``None``).
    """
    summary = summarise(result, assessment=assessment)
    runs = by_run(summary, modes_by_speed)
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
        "scenario": cfg.scenario.to_dict(),
        "settings": _settings(cfg, result),
    }


# --- files and the whole study --------------------------------------------------------------


def write_outputs(
    cfg: StudyConfig,
    out_dir: Path,
    result,
    report: dict,
    clock: _Clock,
    assessment: SweepAssessment | None = None,
    validation_result=None,
    profile_result=None,
) -> dict:
    """Write ``results.nc``, the figures, ``report.md`` and ``report.json``; return the report.

    The returned report is the strict-JSON form written to ``report.json``, with ``timing_s``
    and ``files`` added; ``results.nc`` holds the per-member ``assessment`` when given, and
    ``results-identified.nc`` the :func:`validation_sweep` and ``results-profile.nc`` the
    :func:`~railjax.studies.paper.profile.profile_sweep` when given (metrics only).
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
        if profile_result is not None:
            files["results_profile_nc"] = str(out_dir / "results-profile.nc")
            save_dataset(sweep_to_dataset(profile_result, profile_car(cfg)),
                         out_dir / "results-profile.nc")  # fmt: skip
        if cfg.figures:
            others = [] if validation_result is None else [(cfg.identified, validation_result)]
            if profile_result is not None:
                others.append((cfg.profile, profile_result))
            files.update(write_figures(result, report, cfg.params, out_dir, label=cfg.preset,
                                       others=others))  # fmt: skip
    clock.seconds["total_s"] = time.perf_counter() - clock.start
    report = jsonio.to_jsonable({**report, "timing_s": clock.seconds, "files": files})
    safeio.write_text(out_dir / "report.md", render_markdown(report))
    safeio.write_text(out_dir / "report.json", jsonio.dumps(report, indent=1) + "\n")
    cfg.log(f"paper: wrote {out_dir} in {clock.seconds['total_s']:.0f} s")
    return report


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
    with clock.step("stability_s"):
        report["stability"] = stability_section(cfg)
    prof_result = None
    if cfg.profile is not None:
        with clock.step("profile_s"):
            prof_params = profile_car(cfg)
            prof_result = profile_sweep(cfg, prof_params)
            cfg.log(f"paper: modal analysis of {cfg.profile}")
            prof_modes, prof_crit = modal_analysis(prof_params)
            report["profile"] = profile_report(cfg, prof_params, report, result, prof_result,
                                               prof_modes, prof_crit)  # fmt: skip
    if cfg.sensitivity:
        with clock.step("sensitivity_s"):
            report["sensitivity"] = sensitivity_study(cfg, result.metrics)
    report = write_outputs(cfg, out_dir, result, report, clock, assessment, id_result,
                           prof_result)  # fmt: skip
    cfg.remove_checkpoint()  # the files are written: the chunks are no longer needed
    return report


def run_paper_study(
    out_dir: str | os.PathLike = "report", config: StudyConfig | None = None, **settings
) -> dict:
    """Run the paper's scenario as a Monte Carlo and write the report files.

    Args:
        out_dir: directory for ``report.md``, ``report.json``, ``results.nc`` and the figures
            (created if missing).
        config: what the study runs, a :class:`StudyConfig`; ``None``: built from ``settings``.
        **settings: the keywords of :meth:`StudyConfig.make` (with ``config=None``): ``n_seeds``
            (default 24; 2 with ``small``), ``length_m`` [m] (1000; 60 with ``small``),
            ``params`` and ``preset``, ``sensitivity`` (the one-change-at-a-time variants),
            ``progress``, ``small`` (test size; also ``RAILJAX_SMALL=1``), ``figures``,
            ``checkpoint`` (a directory keeping each sweep's finished chunks: called again
            after a kill, the study resumes and ``results.nc`` is bitwise that of an
            uninterrupted study), ``identified`` (a second preset run beside the reference for
            the section "Identified preset (validation)"), ``scenario`` and
            ``identified_with_scenario`` (the track scenarios applied).

    Returns:
        The report dict (also written to ``report.json``; see :mod:`railjax.studies.paper`), with
        ``files`` naming the paths written.

    Raises:
        railjax.common.errors.ConfigError: invalid size (``n_seeds < 1``, ``length_m <= 0``, a
            length too short for the spectra); :class:`railjax.common.errors.ResourceError` (a
            ConfigError): a study too large for the limits of :mod:`railjax.common.resources`,
            refused before ``out_dir`` is created.
    """
    if config is None:
        config = StudyConfig.make(**settings)
    elif settings:
        raise TypeError(f"give a StudyConfig or its settings, not both ({', '.join(settings)})")
    elif not isinstance(config, StudyConfig):
        raise ConfigError(f"config must be a StudyConfig, got {type(config).__name__}")
    return run_study(config, out_dir)
