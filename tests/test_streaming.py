"""The assessment in the time loop (railjax.analysis.loop_assessment) against the stored-series
functions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

import railjax
from railjax.analysis import loop_assessment as st
from railjax.analysis import modes, series_assessment
from railjax.analysis import safety as safety_mod
from railjax.analysis.comfort import (
    analog_response,
    apply_weighting,
    continuous_comfort,
    nmv_lateral,
    sperling_weighting,
    sperling_wz_welch,
    wd_sections,
    weighting_filter,
)
from railjax.analysis.safety import instability_rms, sum_y_2m_max
from railjax.common.errors import ConfigError
from railjax.model.dynamics import prepare
from railjax.model.options import ModelOptions
from railjax.model.spectrum import quality_sigma
from railjax.model.track import sample_alignment
from railjax.solve.integrate import integrate
from railjax.solve.plan import RunConfig, check_stable, make_plan

FS = 400.0  # synthetic rate [Hz]: 0.25 s and 5 s are whole numbers of samples
STEP = 0.05  # synthetic step [m]: speed 20 m/s at FS


def _stream(acc, sum_y=None, y=None, q=None, *, i_start=0, f_h=np.nan, step_m=STEP, fs=FS):
    """Run the Assessor over synthetic series (n, ...) as the integrator does, step by step."""
    n = acc.shape[0]
    sum_y = np.zeros((n, 4)) if sum_y is None else sum_y
    y = np.zeros((n, 4, 2)) if y is None else y
    q = np.full((n, 4, 2), 5e4) if q is None else q
    layout = st.Layout(step_m, i_start, n, 64)

    @jax.jit
    def run(acc, sum_y, y, q, dt, f_h):
        asr = st.Assessor(layout, dt, f_h)

        def body(s, xs):
            return asr.update(s, *xs), None

        s, _ = jax.lax.scan(body, asr.init(), (jnp.arange(n), acc, sum_y, y, q))
        return asr.finish(s, jnp.zeros((), bool))

    out = run(acc, sum_y, y, q, 1.0 / fs, f_h)
    return jax.tree_util.tree_map(np.asarray, out)


# --- filter design in the computation ---------------------------------------------------------


@pytest.mark.parametrize("fs", [300.0, 555.6, 1111.1])
def test_wd_sections_equal_the_host_bilinear_design(fs):
    got = np.asarray(jax.jit(st.wd_sos)(fs))
    ref = weighting_filter("wd", fs, method="bilinear")
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_wd_drops_the_low_pass_where_it_cannot_be_placed():
    sos = np.asarray(st.wd_sos(150.0))  # 100 Hz >= 0.45 * 150 Hz
    np.testing.assert_array_equal(sos[1], [1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    assert np.all(np.isfinite(sos))


@pytest.mark.parametrize(("f_h", "fs"), [(2.5, 444.0), (4.4, 1111.1), (9.3, 555.6)])
def test_bandpass_matches_scipy_butter(f_h, fs):
    got = np.asarray(jax.jit(st.butterworth_bandpass_sos)(f_h - 2.0, f_h + 2.0, fs))
    ref = signal.butter(4, [f_h - 2.0, f_h + 2.0], "bandpass", fs=fs, output="sos")
    f = np.geomspace(0.1, 60.0, 300)
    h_got = np.abs(signal.sosfreqz(got, worN=f, fs=fs)[1])
    h_ref = np.abs(signal.sosfreqz(ref, worN=f, fs=fs)[1])
    np.testing.assert_allclose(h_got, h_ref, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("fs", [444.0, 1111.1])
def test_sperling_filter_magnitude_is_the_weighting(fs):
    f = np.array([0.1, 0.3, 1.0, 2.0, 4.0, 6.0, 10.0, 20.0, 30.0])
    h = np.abs(signal.sosfreqz(np.asarray(st.sperling_sos(fs)), worN=f, fs=fs)[1])
    # Bilinear warping: < 1 % to 20 Hz, < 2 % at 30 Hz at the lowest step rate.
    rel = h / sperling_weighting(f, lateral=True) - 1.0
    assert np.all(np.abs(rel) < np.where(f <= 20.0, 0.01, 0.02)), rel
    stable = np.abs(np.roots([1.0, *np.asarray(st.sperling_sos(fs))[1, 4:]]))
    assert np.all(stable < 1.0)


# --- running quantities on synthetic series ---------------------------------------------------


@pytest.fixture(scope="module")
def random_series():
    rng = np.random.default_rng(7)
    n = int(60 * FS)
    # Band-limited noise: smooth enough to look like a response, rough enough to test windows.
    acc = signal.lfilter(*signal.butter(2, 8.0, fs=FS), rng.normal(0.0, 0.5, (n, 3)), axis=0)
    sum_y = 2e4 * signal.lfilter(*signal.butter(2, 6.0, fs=FS), rng.normal(size=(n, 4)), axis=0)
    y = 1e4 * signal.lfilter(*signal.butter(2, 6.0, fs=FS), rng.normal(size=(n, 4, 2)), axis=0)
    q = 5e4 + 5e3 * rng.normal(size=(n, 4, 2))
    return acc, sum_y, y, q


def test_nmv_and_continuous_comfort_equal_the_stored_series_forms(random_series):
    acc = random_series[0]
    start = int(4 * FS)  # the filters settle over a 'lead-in'
    got = _stream(acc, i_start=start)
    aw = np.asarray(apply_weighting(weighting_filter("wd", FS, "bilinear"), acc, 0))
    aw = aw[start:]
    nmv = np.asarray(nmv_lateral(aw, FS, axis=0))
    nmv_s = np.asarray(nmv_lateral(aw, FS, smooth=True, axis=0))
    np.testing.assert_allclose(got.nmv_y, nmv, rtol=1e-9)
    np.testing.assert_allclose(got.nmv_y_smooth, nmv_s, rtol=1e-9)
    assert int(got.n_comfort_blocks) == aw.shape[0] // int(5 * FS)
    # C_Cy sampled at each 0.25 s boundary: the continuous value there, and at most its max.
    cc = np.asarray(continuous_comfort(aw, FS, axis=0))
    hops = np.arange(int(5 * FS) - 1, aw.shape[0], int(0.25 * FS))
    np.testing.assert_allclose(got.cc_y_max, cc[hops].max(axis=0), rtol=1e-9)
    assert np.all(got.cc_y_max <= cc[int(5 * FS) - 1 :].max(axis=0) * (1 + 1e-12))
    assert np.all(got.cc_y_max >= 0.98 * cc[int(5 * FS) - 1 :].max(axis=0))


def test_nmv_of_blocks_of_known_rms():
    # 5 s blocks of sinusoids at 1 Hz (|Wd| = 1 within 0.3 %) with rms 0.1 ... 0.4 m/s^2.
    t = np.arange(int(5 * FS)) / FS
    rms = np.array([0.1, 0.3, 0.2, 0.4, 0.25, 0.15])
    a = np.concatenate([r * np.sqrt(2) * np.sin(2 * np.pi * t) for r in rms])
    acc = np.stack([a, a, a], axis=1)
    lead = np.zeros((int(5 * FS), 3))
    got = _stream(np.concatenate([lead, acc]), i_start=lead.shape[0])
    wd1 = abs(analog_response(wd_sections(), 1.0))
    expect = 6.0 * np.percentile(rms, 95) * wd1
    # The 0.4 Hz high-pass rings at each amplitude change: a few % in the block rms.
    np.testing.assert_allclose(got.nmv_y, expect, rtol=0.05)


def test_two_metre_means_equal_the_stored_series_forms(random_series):
    _, sum_y, y, q = random_series
    acc = np.zeros((sum_y.shape[0], 3))
    start = 300
    for step in (STEP, 0.03):  # 40 intervals, and 66.7 (a partial interval in the kernel)
        got = _stream(acc, sum_y, y, q, i_start=start, step_m=step)
        np.testing.assert_allclose(
            got.sum_y_2m_max, sum_y_2m_max(sum_y[start:], step, axis=0), rtol=1e-10
        )
        np.testing.assert_allclose(
            got.y_over_q_2m_max,
            safety_mod.y_over_q_2m_max(y[start:], q[start:], step, axis=0),
            rtol=1e-10,
        )


def test_sperling_in_time_domain_equals_the_welch_index(random_series):
    acc = random_series[0]
    got = _stream(acc, i_start=int(4 * FS))
    welch = sperling_wz_welch(acc[int(4 * FS) :], FS, axis=0)
    np.testing.assert_allclose(got.wz_y, welch, rtol=0.01)


@pytest.mark.parametrize("f", [1.0, 5.0, 12.0])
def test_sperling_of_one_harmonic_is_the_closed_form(f):
    amp = 0.3
    t = np.arange(int(40 * FS)) / FS
    a = amp * np.sin(2 * np.pi * f * t)
    got = _stream(np.stack([a, a, a], 1), i_start=int(10 * FS))
    b = sperling_weighting(f, lateral=True)
    expect = (1e4 * b**2 * amp**2 / 2) ** 0.15
    np.testing.assert_allclose(got.wz_y, expect, rtol=2e-3)


def test_instability_rms_with_and_without_a_hunting_component():
    f_h, amp = 4.4, 8e3
    n = int(30 * FS)  # 600 m at 20 m/s
    t = np.arange(n) / FS
    drift = 5e3 * np.sin(2 * np.pi * 0.3 * t)  # quasi-static guiding force, outside the band
    hunting = np.stack([amp * np.sin(2 * np.pi * f_h * t)] * 4, 1)
    acc = np.zeros((n, 3))
    start = int(3 * FS)
    with_h = _stream(acc, drift[:, None] + hunting, i_start=start, f_h=f_h)
    without = _stream(acc, np.repeat(drift[:, None], 4, 1), i_start=start, f_h=f_h)
    np.testing.assert_allclose(with_h.instability_rms, amp / np.sqrt(2), rtol=0.01)
    assert np.all(without.instability_rms < 0.01 * amp)
    ref = instability_rms(drift[:, None] + hunting, FS, f_h, STEP, start=start)
    np.testing.assert_allclose(with_h.instability_rms, ref, rtol=0.01)


def test_quantities_whose_window_does_not_fit_are_nan():
    acc = np.ones((int(4 * FS), 3))  # 4 s, 80 m
    got = _stream(acc, f_h=4.0)
    assert np.all(np.isnan(got.nmv_y)) and np.all(np.isnan(got.cc_y_max))
    assert np.all(np.isnan(got.instability_rms))  # no 100 m window
    assert np.all(np.isfinite(got.sum_y_2m_max)) and np.all(np.isfinite(got.wz_y))
    long = np.ones((int(30 * FS), 3))
    low = _stream(long, f_h=1.5)  # band 1.5 +- 2 Hz reaches below 0 Hz
    assert np.all(np.isnan(low.instability_rms)) and np.isnan(low.hunting_hz)


# --- through the model -----------------------------------------------------------------------


KALKER = ModelOptions(creep_law="kalker")


@pytest.fixture(scope="module")
def short_run():
    railjax.configure()
    p = railjax.load_preset()
    v = 200.0
    cfg = RunConfig(
        length_m=300.0, lead_in_m=60.0, save_spacing_m=0.05, assess=True, options=KALKER
    )
    plan = make_plan(cfg, p, v)
    tr = sample_alignment(
        jax.random.key(3), quality_sigma("QN2", 200.0), length_m=plan.track_length_m, dx_m=0.25
    )
    f_h = modes.hunting_frequency(p, v)
    run = jax.jit(integrate, static_argnames="plan")
    metrics, series = run(plan, prepare(p), tr, v, None, f_h)
    plain = make_plan(RunConfig(length_m=300.0, lead_in_m=60.0, options=KALKER), p, v)
    base, _ = run(plain, prepare(p), tr, v)
    return p, v, f_h, metrics, series, base


def test_time_loop_assessment_equals_the_stored_series_assessment(short_run):
    p, v, f_h, metrics, series, _ = short_run
    ra = jax.tree_util.tree_map(np.asarray, metrics.assessment)
    ref = series_assessment.assess_series(series, p, v, hunting_hz=f_h, start_m=60.0)
    sf = ref["safety"]
    np.testing.assert_allclose(ra.sum_y_2m_max / 1e3, sf["sum_y_2m_max_kn"], rtol=1e-10)
    np.testing.assert_allclose(ra.y_over_q_2m_max, sf["y_over_q_2m_max"], rtol=1e-10)
    # Matched (stored) vs bilinear (time loop) Wd: 1e-3; 0.25 s sampling of C_Cy: 2 %.
    np.testing.assert_allclose(ra.nmv_y, ref["nmv_y"], rtol=2e-3)
    np.testing.assert_allclose(ra.cc_y_max, ref["cc_y_max"], rtol=2e-2)
    # Per-sample (stored) vs every-metre (time loop) 100 m windows.
    np.testing.assert_allclose(ra.instability_rms / 1e3, sf["instability_rms_kn"], rtol=1e-2)
    assert np.all(np.isfinite(ra.wz_y)) and float(ra.hunting_hz) == pytest.approx(f_h)


def test_assessing_does_not_change_the_run(short_run):
    *_, metrics, _, base = short_run
    for name in ("acc_max", "acc_rms", "u_max", "sum_y_max", "y_over_q_max", "q_min"):
        np.testing.assert_array_equal(getattr(metrics, name), getattr(base, name))
    assert base.assessment is None


def test_memory_does_not_grow_with_the_length():
    """A run that assesses in its time loop and keeps no series: temporaries independent of T."""
    p = railjax.load_preset()
    temp = {}
    for length in (200.0, 1600.0):
        plan = make_plan(RunConfig(length_m=length, assess=True, options=KALKER), p, 200.0)
        tr = sample_alignment(jax.random.key(0), 1e-3, length_m=plan.track_length_m, dx_m=0.25)
        run = jax.jit(integrate, static_argnames="plan")
        compiled = run.lower(plan, prepare(p), tr, 200.0, None, 4.4).compile()
        temp[length] = compiled.memory_analysis().temp_size_in_bytes
    # 8x the steps: only the N_MV block list grows (one number per 5 s and point). A series
    # on the default 0.25 m grid would add 536 B per sample, 3 MB here.
    series_bytes = (1600.0 - 200.0) / 0.25 * 536
    assert temp[1600.0] - temp[200.0] < 0.01 * series_bytes, temp


def test_a_plan_too_small_for_a_slower_speed_is_refused():
    p = railjax.load_preset()
    cfg = RunConfig(length_m=2000.0, assess=True, options=KALKER, step_m=0.05)
    plan = make_plan(cfg, p, 200.0)
    check_stable(plan, p, [200.0])
    with pytest.raises(ConfigError, match="comfort blocks"):
        check_stable(plan, p, [90.0])
