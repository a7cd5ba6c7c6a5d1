"""Tests of railjax.analysis.series_assessment: EN 12299 weightings and comfort, Sperling, EN 14363
quantities."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

from railjax.analysis import safety as safety_mod
from railjax.analysis import series_assessment
from railjax.analysis.comfort import (
    analog_response,
    apply_weighting,
    bilinear_section,
    continuous_comfort,
    nmv_lateral,
    sperling_weighting,
    sperling_wz_periodogram,
    sperling_wz_welch,
    wb_sections,
    wd_sections,
    weighting_filter,
    weighting_sections,
)
from railjax.analysis.safety import (
    instability_filter,
    instability_rms,
    prudhomme_limit,
    sliding_mean_distance,
    sum_y_2m_max,
)

# Frequencies of the weighting checks [Hz]: 0.1-40 Hz, across both corners of Wd and Wb.
CHECK_HZ = np.array([0.1, 0.3, 0.8, 2.0, 3.0, 5.0, 10.0, 16.0, 25.0, 40.0])


# --- weightings ----------------------------------------------------------------------------------


@pytest.mark.parametrize("fs", [100.0, 200.0])
@pytest.mark.parametrize("kind", ["wd", "wb"])
def test_weighting_matches_analog(kind, fs):
    sos = weighting_filter(kind, fs)
    _, h = signal.sosfreqz(sos, worN=CHECK_HZ, fs=fs)
    ha = analog_response(weighting_sections(kind), CHECK_HZ)
    # The accuracy of docs/assessment.md §2: magnitude within 1 % from 0.1 to 40 Hz (save rates).
    np.testing.assert_allclose(np.abs(h), np.abs(ha), rtol=0.01)


def test_weighting_accuracy_up_to_0p4_fs():
    # The documented band of the default design: 0.1 Hz to 0.4 fs, any rate from 100 Hz.
    for kind in ("wd", "wb"):
        for fs in (100.0, 137.0, 222.2, 500.0):
            f = np.geomspace(0.1, 0.4 * fs, 300)
            _, h = signal.sosfreqz(weighting_filter(kind, fs), worN=f, fs=fs)
            ha = analog_response(weighting_sections(kind), f)
            np.testing.assert_allclose(np.abs(h), np.abs(ha), rtol=0.01)


@pytest.mark.parametrize("fs", [100.0, 200.0])
def test_matched_design_is_stable_and_minimum_phase(fs):
    for kind in ("wd", "wb"):
        sos = weighting_filter(kind, fs)
        z, p, _ = signal.sos2zpk(sos)
        assert np.all(np.abs(p) < 1.0)
        # Zeros inside or on the circle (the high-pass's double zero at z = 1 sits on it).
        assert np.all(np.abs(z) <= 1.0 + 1e-9)


def test_analog_weightings_limits():
    wd = np.abs(analog_response(wd_sections(), [1e-3, 1.0, 2e3]))
    wb = np.abs(analog_response(wb_sections(), [1e-3, 1.0]))
    # Band-limited: zero at DC and far above 100 Hz; Wd flat (~1) in the pass band below 2 Hz.
    assert wd[0] < 1e-4 and wd[2] < 1e-3
    assert abs(wd[1] - 1.0) < 0.12
    # Wb's upward step: gain K = 0.4 below 2.5 Hz (ISO 8041: 1.024 (2.5/4)^2 = 0.4).
    assert abs(wb[1] - 0.4) < 0.02
    step = [s for s in wb_sections() if s.name == "upward_step"][0]
    hi = np.abs(analog_response([step], [1e4]))[0]
    assert abs(hi - 1.024) < 1e-6


@pytest.mark.parametrize("fs", [100.0, 200.0])
def test_bilinear_sections_match_scipy(fs):
    for sec in wd_sections() + wb_sections():
        if sec.f_hz >= fs / 2:
            continue
        row = bilinear_section(sec, fs)
        # scipy's bilinear_zpk with the pre-warped rate 'fs' = pi f / tan(pi f / fs).
        z, p, k = signal.tf2zpk(np.trim_zeros(np.asarray(sec.b), "f"), sec.a)
        fs_w = np.pi * sec.f_hz / np.tan(np.pi * sec.f_hz / fs)
        ref = signal.zpk2sos(*signal.bilinear_zpk(z, p, k, fs=fs_w))
        f = np.array([0.2, 1.0, sec.f_hz, 0.3 * fs])
        _, h = signal.sosfreqz(row[None], worN=f, fs=fs)
        _, h_ref = signal.sosfreqz(ref, worN=f, fs=fs)
        np.testing.assert_allclose(h, h_ref, rtol=1e-9)
        # Pre-warping: the characteristic frequency maps exactly.
        np.testing.assert_allclose(abs(h[2]), abs(analog_response([sec], sec.f_hz)), rtol=1e-9)


def test_plain_bilinear_wd_loses_the_high_band():
    # Why 'matched' is the default: the plain bilinear Wd is good at low f, far off at 40 Hz.
    fs = 100.0
    sos = weighting_filter("wd", fs, method="bilinear")
    f = np.array([0.5, 2.0, 5.0, 40.0])
    _, h = signal.sosfreqz(sos, worN=f, fs=fs)
    err = np.abs(h) / np.abs(analog_response(wd_sections(), f)) - 1.0
    assert np.all(np.abs(err[:3]) < 0.01)
    assert err[3] < -0.5


@pytest.mark.parametrize("fs", [100.0, 200.0])
def test_weighted_sinusoid_rms(fs):
    a0, t_settle, t_end = 0.5, 10.0, 40.0
    t = np.arange(0.0, t_end, 1.0 / fs)
    sos = weighting_filter("wd", fs)
    for f0 in (0.8, 3.0, 12.0, 30.0):
        y = np.asarray(apply_weighting(sos, a0 * np.sin(2 * np.pi * f0 * t)))
        rms = np.sqrt(np.mean(y[int(t_settle * fs) :] ** 2))  # 30 s: whole periods of each f0
        expect = np.abs(analog_response(wd_sections(), f0)) * a0 / np.sqrt(2)
        # 1 %: the filter's magnitude accuracy; the transient has decayed after 10 s.
        np.testing.assert_allclose(rms, expect, rtol=0.01)


def test_apply_weighting_equals_scipy_sosfilt():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 500))
    sos = weighting_filter("wb", 150.0)
    # Same recursion, two implementations: equal to rounding.
    np.testing.assert_allclose(
        apply_weighting(sos, x), signal.sosfilt(sos, x, axis=-1), rtol=1e-10, atol=1e-12
    )


def test_apply_weighting_jit_vmap_axis():
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.standard_normal((3, 400)))
    sos = weighting_filter("wd", 100.0)
    loop = jnp.stack([apply_weighting(sos, xi) for xi in x])
    jitted = jax.jit(apply_weighting)(sos, x)
    vmapped = jax.vmap(apply_weighting, in_axes=(None, 0))(sos, x)
    # Same recursion; XLA may fuse the multiply-adds differently: equal to ~1e-13 of the signal.
    np.testing.assert_allclose(jitted, loop, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(vmapped, loop, rtol=1e-10, atol=1e-12)
    # Time on axis 0 of an (n, 3) array (the Series layout) gives the same numbers.
    np.testing.assert_allclose(apply_weighting(sos, x.T, axis=0), loop.T, rtol=1e-10, atol=1e-12)


def test_unknown_choices_raise():
    with pytest.raises(ValueError, match="unknown weighting"):
        weighting_filter("wx", 100.0)
    with pytest.raises(ValueError, match="unknown discretisation"):
        weighting_filter("wd", 100.0, method="euler")
    with pytest.raises(ValueError, match="no block"):
        nmv_lateral(jnp.zeros(100), 100.0)
    with pytest.raises(ValueError, match="instability band"):
        instability_filter(20.0, 9.0)


# --- comfort -------------------------------------------------------------------------------------


def _blocks_of_known_rms(rms, fs, block_s):
    # Each block a +-r square wave: its rms is exactly r.
    nb = int(round(block_s * fs))
    sign = np.where(np.arange(nb) % 2 == 0, 1.0, -1.0)
    return np.concatenate([r * sign for r in rms])


def test_nmv_from_blocks_of_known_rms():
    fs, block_s = 50.0, 5.0
    rms = np.random.default_rng(2).permutation(np.arange(1, 21) * 0.01)  # 0.01 ... 0.20 m/s^2
    x = _blocks_of_known_rms(rms, fs, block_s)
    # A trailing incomplete block (here 2 s of a large signal) is not a block: ignored.
    x_tail = np.concatenate([x, np.full(int(2 * fs), 5.0)])
    # Linear-interpolation percentile of 20 values: rank 0.95 * 19 = 18.05 -> 0.19 + 0.05 * 0.01.
    expect = 6.0 * (0.19 + 0.05 * 0.01)
    np.testing.assert_allclose(nmv_lateral(x_tail, fs), expect, rtol=1e-12)
    # Harrell-Davis estimates the same quantile with an O(1/n) offset: 2 % above it for n = 20.
    np.testing.assert_allclose(nmv_lateral(x, fs, smooth=True), expect, rtol=0.03)
    # Equal blocks: both estimators return that rms exactly (the weights sum to 1).
    same = _blocks_of_known_rms(np.full(7, 0.3), fs, block_s)
    np.testing.assert_allclose(nmv_lateral(same, fs, smooth=True), 1.8, rtol=1e-12)
    np.testing.assert_allclose(nmv_lateral(same, fs), 1.8, rtol=1e-12)


def test_continuous_comfort_trailing_window():
    fs, block_s = 50.0, 5.0
    rms = np.array([0.1, 0.4, 0.2])
    cc = np.asarray(continuous_comfort(_blocks_of_known_rms(rms, fs, block_s), fs))
    nb = int(block_s * fs)
    # A window ending at a block's last sample covers exactly that block.
    np.testing.assert_allclose(cc[nb - 1 :: nb], rms, rtol=1e-10)
    # Straddling two blocks: the mean square is the sample-weighted mix.
    k = nb + nb // 2 - 1
    np.testing.assert_allclose(cc[k], np.sqrt((0.1**2 + 0.4**2) / 2), rtol=1e-10)


# --- Sperling ------------------------------------------------------------------------------------


def test_sperling_weighting_limits():
    # B(f) -> 0.588 sqrt(1.911) f at low f and -> 0.588 * 0.25 / 0.0368 / f at high f.
    np.testing.assert_allclose(
        sperling_weighting(1e-3, lateral=False),
        0.588 * np.sqrt(1.911) * 1e-3,
        rtol=1e-4,
    )
    np.testing.assert_allclose(
        sperling_weighting(1e4, lateral=False), 0.588 * 0.25 / 0.0368 / 1e4, rtol=1e-3
    )
    np.testing.assert_allclose(
        sperling_weighting(3.0) / sperling_weighting(3.0, lateral=False),
        1.25,
    )


@pytest.mark.parametrize("f0", [1.5, 5.0])
def test_sperling_single_harmonic(f0):
    # a = A sin(2 pi f0 t): one-sided PSD integrates to A^2/2 at f0, so
    # Wz = ((100 B(f0))^2 A^2 / 2)^0.15 = (100 A B(f0) / sqrt 2)^0.3.
    fs, a0 = 200.0, 0.3
    t = np.arange(0.0, 64.0, 1.0 / fs)
    a = a0 * np.sin(2 * np.pi * f0 * t)
    expect = (100.0 * a0 * sperling_weighting(f0) / np.sqrt(2.0)) ** 0.3
    # Periodogram: f0 on a bin, no leakage: exact to rounding.
    np.testing.assert_allclose(sperling_wz_periodogram(jnp.asarray(a), fs), expect, rtol=1e-9)
    # Welch (Hann, 8 s): leakage into the two neighbouring 0.125 Hz bins, where B differs a little.
    np.testing.assert_allclose(sperling_wz_welch(a, fs), expect, rtol=1e-3)


# --- EN 14363 ------------------------------------------------------------------------------------


def _sampled(speed_kmh, fs, length_m, force_of_distance):
    v = speed_kmh / 3.6
    d = v * np.arange(0.0, length_m / v, 1.0 / fs)
    return d, force_of_distance(d), v / fs


@pytest.mark.parametrize("speed_kmh", [100.0, 200.0])
def test_sliding_mean_ramp_and_step(speed_kmh):
    # Same force-vs-distance, two speeds at one save rate: spacings 0.139 and 0.278 m, windows of
    # 14.4 and 7.2 spacings (the fractional part of the kernel is exercised too).
    fs, w = 200.0, 2.0
    d, ramp, s = _sampled(speed_kmh, fs, 40.0, lambda d: 1e3 * d)
    m = np.asarray(sliding_mean_distance(ramp, s, w))
    end = d[len(d) - len(m) :]  # output i belongs to the window ending at sample i + L - 1
    # The mean of a ramp over the trailing 2 m is its value 1 m back: exact for linear data.
    np.testing.assert_allclose(m, 1e3 * (end - 1.0), rtol=1e-10)

    f0, d_step = 30e3, 20.0
    _, step, _ = _sampled(speed_kmh, fs, 40.0, lambda d: np.where(d >= d_step, f0, 0.0))
    m = np.asarray(sliding_mean_distance(step, s, w))
    # The sampled step is the interpolant's ramp over one spacing, centred at d_mid; the mean ramps
    # linearly from 0 to f0 over the 2 m after it, within f0 s / (8 w) where a window end cuts it.
    d_mid = d[np.argmax(d >= d_step)] - s / 2
    ideal = f0 * np.clip((end - d_mid) / w, 0.0, 1.0)
    assert np.max(np.abs(m - ideal)) <= f0 * s / (8 * w) * (1 + 1e-9)
    assert np.all(m[end < d_step - 1e-9] == 0.0)
    np.testing.assert_allclose(m[end > d_step + w + s], f0, rtol=1e-12)  # cumulative-sum rounding


def test_sum_y_and_y_over_q_2m():
    s, n = 0.25, 200
    sum_y = np.zeros((n, 4))
    sum_y[:, 1] = -20e3  # steady: its 2 m mean is itself
    sum_y[100, 2] = 80e3  # a one-sample spike: 2 m of mean spread it to 80e3 * s / 2 m
    out = np.asarray(sum_y_2m_max(jnp.asarray(sum_y), s))
    np.testing.assert_allclose(out, [0.0, 20e3, 80e3 * s / 2.0, 0.0], rtol=1e-12, atol=1e-9)
    q = np.full((n, 4, 2), 60e3)
    y = 0.5 * q * np.array([1.0, -1.0])  # Y/Q = +-0.5 on the two wheels
    yq = np.asarray(safety_mod.y_over_q_2m_max(jnp.asarray(y), jnp.asarray(q), s))
    assert yq.shape == (4, 2)
    np.testing.assert_allclose(yq, 0.5, rtol=1e-12)


def test_instability_rms_with_and_without_hunting():
    fs, speed_kmh, f_h, amp = 200.0, 200.0, 5.0, 10e3
    v = speed_kmh / 3.6
    t = np.arange(0.0, 12.0, 1.0 / fs)  # 667 m
    out_of_band = amp * (np.sin(2 * np.pi * 0.7 * t) + np.sin(2 * np.pi * 20.0 * t))
    sum_y = np.zeros((len(t), 4))
    sum_y[:, 0] = amp * np.sin(2 * np.pi * f_h * t) + out_of_band
    sum_y[:, 1] = out_of_band
    start = int(2.0 * fs)  # 2 s for the band-pass transient to settle
    r = np.asarray(instability_rms(jnp.asarray(sum_y), fs, f_h, v / fs, start=start))
    # A harmonic at f_h: rms A / sqrt 2; 1 %: 100 m windows hold a non-integer number of periods.
    np.testing.assert_allclose(r[0], amp / np.sqrt(2.0), rtol=0.01)
    # Out-of-band content alone (0.7 and 20 Hz, 3-7 Hz pass band): < 1 % of it.
    assert r[1] < 0.01 * amp / np.sqrt(2.0)
    assert r[2] == 0.0 and r[3] == 0.0


def test_prudhomme_limit_of_the_preset(params):
    # docs/assessment.md §4: 48.4 kN for the reference car (10 + 2 Q0 / 3, 2 Q0 the axle load, kN).
    assert abs(float(prudhomme_limit(params)) / 1e3 - 48.4) <= 0.05


# --- one run -------------------------------------------------------------------------------------


@dataclasses.dataclass
class _FakeSeries:
    time: np.ndarray
    distance: np.ndarray
    acc: np.ndarray
    sum_y: np.ndarray
    y: np.ndarray
    q: np.ndarray


def test_assess_series_keys_and_values(params):
    fs, v, f_h = 200.0, 200.0 / 3.6, 6.0
    t = np.arange(0.0, 9.0, 1.0 / fs)
    n = len(t)
    acc = 0.2 * np.sin(2 * np.pi * 1.0 * t)[:, None] * np.array([1.0, 0.5, 0.0])
    sum_y = np.zeros((n, 4))
    sum_y[:, 0] = 8e3 * np.sin(2 * np.pi * f_h * t)
    q = np.full((n, 4, 2), 57e3)
    ser = _FakeSeries(t, v * t, acc, sum_y, 0.1 * q, q)
    out = series_assessment.assess_series(ser, params, 200.0, hunting_hz=f_h, start_m=v * 2.0)
    for key in ("nmv_y", "cc_y_max", "wz_y"):
        assert out[key].shape == (3,)
    safety = out["safety"]
    for key in (
        "sum_y_2m_max_kn",
        "prudhomme_limit_kn",
        "y_over_q_2m_max",
        "instability_rms_kn",
        "instability_limit_kn",
    ):
        assert key in safety
    assert out["fs_hz"] == pytest.approx(fs)
    w1 = np.abs(analog_response(wd_sections(), 1.0))
    # 1 Hz harmonic: N_MV = 6 |Wd| A / sqrt 2 (1 %: filter accuracy); no signal at the rear.
    np.testing.assert_allclose(
        out["nmv_y"][:2], 6 * w1 * 0.2 / np.sqrt(2) * np.array([1, 0.5]), rtol=0.01
    )
    assert out["nmv_y"][2] == 0.0
    np.testing.assert_allclose(safety["y_over_q_2m_max"], 0.1, rtol=1e-12)
    np.testing.assert_allclose(safety["instability_rms_kn"][0], 8.0 / np.sqrt(2.0), rtol=0.01)
    assert safety["instability_limit_kn"] == pytest.approx(safety["prudhomme_limit_kn"] / 2)
    np.testing.assert_allclose(
        safety["sum_y_2m_margin_kn"], safety["prudhomme_limit_kn"] - safety["sum_y_2m_max_kn"]
    )


# --- gradients ---------------------------------------------------------------------------------


def test_smooth_nmv_gradient_matches_central_differences():
    # N_MV of a synthetic weighted signal of 12 blocks whose amplitudes depend on one scale:
    # the smooth (Harrell-Davis) percentile spreads the gradient over the ranks, and it agrees
    # with central differences. (The gradient through a simulation is tested with the tuner's
    # nmv_worst objective, tests/test_tune.py.)
    fs = 100.0
    t = np.arange(0.0, 60.0, 1.0 / fs)
    envelope = 1.0 + 0.5 * np.sin(2 * np.pi * t / 60.0) ** 2

    def nmv(scale):
        a = scale * envelope * jnp.sin(2 * np.pi * 1.3 * t) + 0.02 * scale**2 * jnp.cos(7 * t)
        return nmv_lateral(a, fs, smooth=True)

    vg = jax.jit(jax.value_and_grad(nmv))
    s0, h = 0.3, 1e-5
    value, grad = vg(s0)
    fd = (vg(s0 + h)[0] - vg(s0 - h)[0]) / (2 * h)
    assert float(value) > 0.0
    np.testing.assert_allclose(grad, fd, rtol=1e-7)
