"""railjax.studies.sweep_assessment on hand-made sweeps (tests/test_results.py): no simulation.

One assessment of the synthetic sweep is shared by the module (one compilation per speed); the
hunting frequency is stubbed so that no modal analysis runs, and counted.
"""

import dataclasses
import json

import jax
import numpy as np
import pytest
from test_results import NS, SPEEDS, _plan, synthetic_sweep

import railjax.analysis.modes
from railjax.analysis import safety as safety_mod
from railjax.analysis import series_assessment
from railjax.common import jsonio
from railjax.io import results as results_mod
from railjax.io import summary as summary_mod
from railjax.model.params import with_values
from railjax.model.presets import load_preset
from railjax.model.vary import parameter_design
from railjax.solve import samples
from railjax.studies import sweep_assessment as assessment

F_HUNT = np.array([5.0, 6.0])  # stub hunting frequency per speed [Hz]


@pytest.fixture(scope="module")
def params():
    return load_preset()


def _stub_hunting(calls):
    def fake(p, speeds_kmh):
        calls.append(np.asarray(speeds_kmh, float).copy())
        return F_HUNT[: len(speeds_kmh)].copy()

    return fake


@pytest.fixture(scope="module")
def assessed(params):
    res = synthetic_sweep()
    calls = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(railjax.analysis.modes, "hunting_frequencies", _stub_hunting(calls))
        a = assessment.assess_sweep(res, params)
    return res, a, calls


def _shortened(res, length_m):
    """The sweep cut to an evaluated stretch of ``length_m`` (same grid and lead-in)."""
    plan = _plan(length_m=length_m)
    series = jax.tree_util.tree_map(lambda x: x[:, :, :, : plan.n_saves], res.series)
    return dataclasses.replace(res, plan=plan, series=series)


def test_member_by_member_equals_assess_series(assessed, params):
    res, a, calls = assessed
    # One modal analysis for all speeds (not one per speed or seed).
    assert len(calls) == 1 and calls[0].tolist() == SPEEDS.tolist()
    np.testing.assert_array_equal(a.hunting_hz, F_HUNT)
    keep = samples.evaluated_samples(res.plan, res.series.acc.shape[3])
    start_m = float(res.series.distance[0, 0, 0][keep][0])
    diverged = res.metrics.diverged
    for name in assessment.MEMBER_VARIABLES:
        assert np.isnan(getattr(a, name)[diverged]).all(), name
    # assess_series on the first two seeds of both qualities, one speed (one save grid) a call.
    for iv in range(NS):
        batch = jax.tree_util.tree_map(lambda x, iv=iv: x[:, iv, :2], res.series)
        ref = series_assessment.assess_series(
            batch, params, SPEEDS[iv], hunting_hz=F_HUNT[iv], start_m=start_m
        )
        sf = ref["safety"]
        for name, want in (
            ("nmv_y", ref["nmv_y"]),
            ("cc_y_max", ref["cc_y_max"]),
            ("wz_y", ref["wz_y"]),
            ("sum_y_2m_max", 1e3 * sf["sum_y_2m_max_kn"]),
            ("y_over_q_2m_max", sf["y_over_q_2m_max"]),
            ("instability_rms", 1e3 * sf["instability_rms_kn"]),
        ):
            np.testing.assert_allclose(getattr(a, name)[:, iv, :2], want, rtol=1e-10, err_msg=name)
    assert np.isfinite(a.nmv_y[~diverged]).all() and np.isfinite(a.instability_rms[~diverged]).all()
    assert float(a.prudhomme_limit) == pytest.approx(float(safety_mod.prudhomme_limit(params)))
    assert a.notes == ()


def _band_of_four(x):
    """Median, p5, p95 of 4 values by hand: linear interpolation at rank (n - 1) q = 3 q."""
    s = sorted(float(v) for v in x)
    assert len(s) == 4
    # Ranks 1.5 (median), 0.15 (p5) and 2.85 (p95) of the sorted values 0..3.
    return {"median": (s[1] + s[2]) / 2, "p5": s[0] + 0.15 * (s[1] - s[0]),
            "p95": s[2] + 0.85 * (s[3] - s[2])}  # fmt: skip


def test_band_of_four_is_numpys_default_percentile():
    # The oracle below, checked once against numpy's linear percentiles and a hand case.
    assert _band_of_four([4.0, 1.0, 3.0, 2.0]) == pytest.approx(
        {"median": 2.5, "p5": 1.15, "p95": 3.85}
    )
    x = np.random.default_rng(3).normal(size=4)
    got = _band_of_four(x)
    want = np.percentile(x, [50.0, 5.0, 95.0])
    assert [got["median"], got["p5"], got["p95"]] == pytest.approx(want.tolist(), rel=1e-12)


def test_summary_and_dataset(assessed, params, tmp_path):
    res, a, _ = assessed
    summary = summary_mod.summarise(res, assessment=a)
    text = jsonio.dumps(summary)  # strict JSON
    run = json.loads(text)["runs"][NS]  # QN2, 100 km/h: holds the diverged member (1, 0, 3)
    ok = ~res.metrics.diverged[1, 0]
    assert ok.tolist() == [True, True, True, False, True]
    assert set(run["comfort"]) == {"centre", "front", "rear"}
    # Every band is over the four members that did not diverge (an independent oracle, not
    # railjax.analysis.stats): the diverged one's values (NaN here) must not enter.
    for ip, p in enumerate(("centre", "front", "rear")):
        for name in ("nmv_y", "cc_y_max", "wz_y"):
            x = getattr(a, name)[1, 0, :, ip]
            assert run["comfort"][p][name] == pytest.approx(_band_of_four(x[ok]), rel=1e-12)
    assert set(run["safety"]) >= {
        "sum_y_2m_max_kn",
        "prudhomme_limit_kn",
        "y_over_q_2m_max",
        "y_over_q_limit",
        "instability_rms_kn",
        "instability_limit_kn",
    }
    sf = run["safety"]
    sy = a.sum_y_2m_max[1, 0].max(axis=-1) / 1e3  # max over the wheelsets [kN]
    assert sf["sum_y_2m_max_kn"] == pytest.approx(_band_of_four(sy[ok]), rel=1e-12)
    yq = a.y_over_q_2m_max[1, 0].max(axis=(-2, -1))  # max over the eight wheels
    assert sf["y_over_q_2m_max"] == pytest.approx(_band_of_four(yq[ok]), rel=1e-12)
    assert sf["y_over_q_2m_max"]["p95"] == pytest.approx(np.percentile(yq[ok], 95.0))
    inst = a.instability_rms[1, 0].max(axis=-1) / 1e3
    assert sf["instability_rms_kn"] == pytest.approx(_band_of_four(inst[ok]), rel=1e-12)
    assert sf["y_over_q_limit"] == 0.8
    assert sf["instability_limit_kn"] == pytest.approx(sf["prudhomme_limit_kn"] / 2)
    ds = results_mod.sweep_to_dataset(res, params, assessment=a)
    assert ds.nmv_y.dims == ("quality", "speed", "seed", "point")
    assert ds.sum_y_2m_max.dims == ("quality", "speed", "seed", "wheelset")
    assert ds.y_over_q_2m_max.dims == ("quality", "speed", "seed", "wheelset", "wheel")
    assert ds.hunting_frequency.dims == ("speed",) and ds.prudhomme_limit.dims == ()
    for name in (*assessment.MEMBER_VARIABLES, "prudhomme_limit", "y_over_q_limit"):
        assert {"units", "long_name"} <= set(ds[name].attrs), name
    assert ds.sum_y_2m_max.attrs["units"] == "N" and ds.nmv_y.attrs["units"] == "1"
    back = results_mod.load_dataset(results_mod.save_dataset(ds, tmp_path / "a.nc"))
    np.testing.assert_array_equal(back.instability_rms.values, a.instability_rms)
    assert back.attrs["assessment_notes"] == []


def test_short_record_gives_null(params, monkeypatch):
    def no_modes(*_):
        raise AssertionError("no modal analysis when no 100 m window fits")

    monkeypatch.setattr(railjax.analysis.modes, "hunting_frequencies", no_modes)
    res = _shortened(synthetic_sweep(), 60.0)  # 2.2 s at 100 km/h, 1.1 s at 200 km/h
    a = assessment.assess_sweep(res, params)
    run = json.loads(jsonio.dumps(summary_mod.summarise(res, assessment=a)))["runs"][0]
    none = {"median": None, "p5": None, "p95": None}
    assert run["comfort"]["centre"]["nmv_y"] == none and run["comfort"]["rear"]["cc_y_max"] == none
    assert run["safety"]["instability_rms_kn"] == none
    assert run["comfort"]["front"]["wz_y"]["median"] > 0
    assert 0 < run["safety"]["sum_y_2m_max_kn"]["median"] < 48.4
    notes = " ".join(a.notes)
    assert "5 s block" in notes and "100 m window" in notes


def test_parameter_sets(params):
    r0, r1 = synthetic_sweep(0), synthetic_sweep(1)
    design = parameter_design({"m_c": [30e3, 40e3]})
    both = dataclasses.replace(
        r0,
        metrics=jax.tree_util.tree_map(lambda x, y: np.stack([x, y]), r0.metrics, r1.metrics),
        series=jax.tree_util.tree_map(lambda x, y: np.stack([x, y]), r0.series, r1.series),
        design=design,
    )
    f_h = np.array([F_HUNT, F_HUNT + 0.5])
    a = assessment.assess_sweep(both, params, hunting_hz=f_h)
    for k, (r, m_c) in enumerate(((r0, 30e3), (r1, 40e3))):
        one = assessment.assess_sweep(r, with_values(params, m_c=m_c), hunting_hz=f_h[k])
        for name in assessment.MEMBER_VARIABLES:
            np.testing.assert_allclose(getattr(a, name)[k], getattr(one, name), equal_nan=True)
        assert a.prudhomme_limit[k] == one.prudhomme_limit
    ds = results_mod.sweep_to_dataset(both, params, assessment=a)
    assert ds.prudhomme_limit.dims == ("m_c",) and ds.hunting_frequency.dims == ("m_c", "speed")
    assert ds.nmv_y.dims == ("m_c", "quality", "speed", "seed", "point")
    assert summary_mod.summarise(both, assessment=a)["runs"][0]["safety"]["prudhomme_limit_kn"] == (
        pytest.approx(a.prudhomme_limit[0] / 1e3)
    )
