"""The refactored core reproduces the metrics of the paper-study configuration as they were.

``tests/data/paper_study_metrics_v0.npz`` holds the metrics (and the centre/front/rear series)
of the paper study's sweep settings, computed by the engine before it was split into plan /
integrate / drivers (same seeds, tracks, step and save grid; the 50 mm step of then is given
explicitly): QN1 and QN2 at 100 and 200 km/h, 3 seeds x 150 m, Polach; and QN2 with linear
Kalker, the 3-25 m band and the accelerometer's gravity term, 2 seeds. Any change of physics or
numerics beyond round-off shows here.
"""

from pathlib import Path

import numpy as np
import pytest

from railjax.model.options import ModelOptions
from railjax.model.trackspec import TrackSpec
from railjax.solve.plan import RunConfig
from railjax.solve.sweep import sweep

REFERENCE = np.load(Path(__file__).parent / "data" / "paper_study_metrics_v0.npz")
FIELDS = ("acc_max", "acc_rms", "u_max", "sum_y_max", "y_over_q_max", "q_min")
# Measured agreement after the split: bitwise (0.0) on the machine that wrote the data. XLA
# compiles for the CPU it runs on: on an AVX2 machine the same program rounds otherwise, up to
# 3.0e-12 (sum Y and Y/Q maxima of the flange-contact runs, the others <= 2e-13; round-off of a
# few ulp amplified by the lightly damped modes over 250 m). 1e-11 allows that and no more.
RTOL = 1e-11


def _compare(metrics, prefix):
    for name in FIELDS:
        np.testing.assert_allclose(
            getattr(metrics, name), REFERENCE[f"{prefix}_{name}"], rtol=RTOL, atol=0, err_msg=name
        )
    for name in ("flange_contact", "diverged", "status"):
        assert np.array_equal(getattr(metrics, name), REFERENCE[f"{prefix}_{name}"]), name


@pytest.mark.slow
def test_paper_study_metrics_unchanged(params):
    res = sweep(
        params, speeds_kmh=[100.0, 200.0], qualities=("QN1", "QN2"), vmax_kmh=200.0, n_seeds=3,
        config=RunConfig(length_m=150.0, save_rate_hz=100.0, step_m=0.05),
    )  # fmt: skip
    _compare(res.metrics, "study")
    np.testing.assert_allclose(res.series.acc, REFERENCE["study_series_acc"], rtol=0, atol=1e-13)


@pytest.mark.slow
def test_kalker_d1_band_gravity_metrics_unchanged(params):
    res = sweep(
        params, speeds_kmh=[100.0, 200.0], qualities=("QN2",), vmax_kmh=200.0, n_seeds=2,
        config=RunConfig(
            length_m=150.0, options=ModelOptions(creep_law="kalker"), include_gravity=True,
            step_m=0.05,
        ),
        track=TrackSpec(lambda_min_m=3.0, lambda_max_m=25.0),
    )  # fmt: skip
    _compare(res.metrics, "kalker_d1")
