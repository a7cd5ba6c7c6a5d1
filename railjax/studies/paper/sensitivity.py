"""The paper's sensitivity variants (softer/stiffer suspension, other conicity) as one design."""

from __future__ import annotations

import time

import jax
import numpy as np

from railjax.analysis.stats import finite_members, percentile_band
from railjax.common.progress import progress_bar
from railjax.model import trackspec
from railjax.model.options import ModelOptions
from railjax.model.params import with_values
from railjax.model.spectrum import D1_BAND_M
from railjax.solve import integrate
from railjax.solve import sweep as sweep_mod
from railjax.solve.integrate import POINTS
from railjax.solve.plan import RunConfig
from railjax.studies.paper.config import VARIANTS, StudyConfig, Variant
from railjax.studies.paper.scenario import (
    DX_M,
    QUALITIES,
    SPEEDS_KMH,
    VMAX_KMH,
    speed_key,
)

__all__ = [
    "sensitivity_study",
]


def _run_variant(
    var: Variant, cfg: StudyConfig, seeds, short_m, checkpoint=None
) -> integrate.Metrics:
    """Metrics shaped (n_speed, n_seed, ...) for QN2 at both speeds, on the study's track.

    The study car's scenario (``cfg.scenario``: sigma factor, band) holds for every variant; the
    D1-band variant replaces the band.
    """
    params, length_m, progress = cfg.params, cfg.length_m, cfg.progress
    p = with_values(params, **dict(var.values)) if var.values else params
    options = ModelOptions(creep_law=var.creep_law)
    length = short_m if var.short_record else length_m
    band = D1_BAND_M if var.d1_band_only else (cfg.track.lambda_min_m, cfg.track.lambda_max_m)
    res = sweep_mod.sweep(
        p,
        speeds_kmh=SPEEDS_KMH,
        qualities=("QN2",),
        vmax_kmh=VMAX_KMH,
        alignment_scale=cfg.scenario.alignment_scale,
        n_seeds=len(seeds),
        seed0=int(seeds[0]),
        config=RunConfig(length_m=length, options=options, include_gravity=var.include_gravity),
        track=trackspec.TrackSpec(dx_m=DX_M, lambda_min_m=band[0], lambda_max_m=band[1]),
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
            "u_max_median_mm": [  # the median over seeds, per wheelset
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
    with progress_bar(cfg.progress, total=len(VARIANTS), unit="variant", desc="sensitivity") as bar:
        for var in VARIANTS:
            t0 = time.perf_counter()
            bar.write(f"paper: sensitivity {var.label}")  # the stage line, above the bar
            ckpt = cfg.sweep_checkpoint(f"sensitivity-{var.name}")
            m = _run_variant(var, cfg, seeds, short_m, ckpt)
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
            bar.update(1)
    return out
