import numpy as np
import pytest

from railjax.analysis import spectra


def _sine_plus_noise(fs=100.0, duration=300.0, f0=1.3, amp=0.2, noise=0.05, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / fs)
    return amp * np.sin(2 * np.pi * f0 * t + 0.3) + noise * rng.standard_normal(t.size)


def test_welch_peak_and_parseval():
    fs, f0, amp, noise = 100.0, 1.3, 0.2, 0.05
    x = _sine_plus_noise(fs=fs, f0=f0, amp=amp, noise=noise)
    f, g = spectra.welch_psd(x, fs)
    df = f[1] - f[0]
    # Measured 0 (800-sample segments at 100 Hz): a few ulp allowed.
    assert df == pytest.approx(1.0 / spectra.DEFAULT_SEGMENT_S, rel=1e-15)
    assert f[-1] == pytest.approx(fs / 2, rel=1e-15)
    pk = spectra.find_peaks(f, g, k=1)
    # The sinusoid's peak lies in the bin nearest f0 (resolution df = 0.125 Hz).
    assert abs(pk.frequency[0] - f0) <= df / 2 + 1e-12
    # One-sided density: the integral over 0..fs/2 is the variance, amp^2/2 + noise^2. The
    # bound is statistical: over 300 noise seeds the estimate scatters with a standard deviation
    # of 0.37 % (largest 1.06 %), so 1.5 % is 4 sigma; this seed is 0.59 % (0.63 % trapezoid) off.
    var = amp**2 / 2 + noise**2
    assert np.sum(g) * df == pytest.approx(var, rel=0.015)
    assert spectra.band_variance(f, g) == pytest.approx(var, rel=0.015)
    # Against the record's own variance only the Welch weighting of the segments scatters:
    # 0.096 % standard deviation over 300 seeds (largest 0.33 %), 0.13 % here; 0.4 % is 4 sigma.
    # A two-sided or power-spectrum scaling would be off by a factor 2 or ~fs*segment.
    assert np.sum(g) * df == pytest.approx(np.var(x), rel=0.004)


def test_welch_batch_axes_equal_loop():
    fs = 50.0
    rng = np.random.default_rng(1)
    x = rng.standard_normal((2, 400, 3))  # (batch, time, point)
    f, g = spectra.welch_psd(x, fs, axis=-2, segment_s=2.0)
    assert g.shape == (2, 3, f.size)
    for b in range(2):
        for p in range(3):
            _, gi = spectra.welch_psd(x[b, :, p], fs, segment_s=2.0)
            np.testing.assert_allclose(g[b, p], gi, rtol=1e-15)  # measured 0: a few ulp


def test_find_peaks_band_order_and_padding():
    fs = 100.0
    t = np.arange(0.0, 200.0, 1.0 / fs)
    x = (
        0.3 * np.sin(2 * np.pi * 1.0 * t)
        + 0.1 * np.sin(2 * np.pi * 7.0 * t)
        + 0.5 * np.sin(2 * np.pi * 30.0 * t)  # strongest, but outside the 0.3-20 Hz band
    )
    x = x + 0.01 * np.random.default_rng(2).standard_normal(t.size)
    f, g = spectra.welch_psd(x, fs)
    pk = spectra.find_peaks(f, g, k=4)
    assert pk.frequency.shape == (4,)
    # Highest first. Both lines lie on bin centres (multiples of df = 0.125 Hz), so the peaks
    # are those bins exactly: measured 0.
    np.testing.assert_allclose(pk.frequency[:2], [1.0, 7.0], atol=1e-12)
    assert pk.level[0] > pk.level[1]
    assert np.all(pk.prominence_db[:2] >= 3.0)
    # A white-ish floor has no 3 dB peaks worth reporting beyond the lines: padding is NaN.
    assert np.isnan(pk.frequency[2:]).all() or np.all(pk.level[2:] < 1e-2 * pk.level[1])
    # Batched input gives per-row peaks.
    pk2 = spectra.find_peaks(f, np.stack([g, g]), k=2)
    np.testing.assert_array_equal(pk2.frequency[1], pk.frequency[:2])


def test_average_psd_excludes_masked_members():
    g = np.array([[1.0, 2.0], [3.0, 4.0], [100.0, 100.0]])  # (seed, f)
    mask = np.array([True, True, False])
    # Means of small integers, exact: measured 0.
    np.testing.assert_allclose(spectra.average_psd(g, axis=0, where=mask), [2.0, 3.0], rtol=1e-15)
    assert np.isnan(spectra.average_psd(g, axis=0, where=np.zeros(3, bool))).all()


def test_common_grid_and_interpolation_nan_above_nyquist():
    f_lo = np.linspace(0.0, 25.0, 201)  # df 0.125
    f_hi = np.linspace(0.0, 50.0, 401)
    grid = spectra.common_grid([f_lo, f_hi])
    assert grid[-1] == pytest.approx(50.0, rel=1e-15)  # 400 * 0.125, exact: measured 0
    g = spectra.interpolate_psd(f_lo, np.ones_like(f_lo), grid)
    assert np.all(g[grid <= 25.0] == 1.0)
    assert np.isnan(g[grid > 25.0 + 1e-9]).all()


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        spectra.welch_psd(np.zeros(10), 0.0)
    with pytest.raises(ValueError):
        spectra.find_peaks(np.arange(3.0), np.ones(4))
