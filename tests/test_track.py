"""Tests of railjax.model.track: spectrum, quality table, synthesis, evaluation, I/O
(docs/track.md)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

from railjax.io import track_files as track_io
from railjax.model import spectrum as spectrum_mod
from railjax.model.interp import hermite_uniform
from railjax.model.spectrum import (
    A_HIGH,
    A_LOW,
    QUALITIES,
    band_variance,
    cycles_to_omega,
    isolated_defect_max,
    omega_to_cycles,
    one_sided_to_two_sided,
    ore_b176_psd,
    psd_mm2_per_cycle_to_si,
    psd_per_cycle_to_per_rad,
    psd_per_rad_to_per_cycle,
    psd_si_to_mm2_per_cycle,
    quality_sigma,
    two_sided_to_one_sided,
)
from railjax.model.track import (
    Track,
    band_pass,
    band_sigma,
    evaluate,
    sample_alignment,
    track_from_samples,
    welch_psd,
)

SIGMA = 1.1e-3  # QN2, 200 km/h
L, DX = 400.0, 0.25  # short track for the quick checks


def sample(key, sigma=SIGMA, **kw):
    kw.setdefault("length_m", L)
    kw.setdefault("dx_m", DX)
    return sample_alignment(key, sigma, **kw)


@pytest.fixture(scope="module")
def batch64():
    """64 realisations x 2 km at dx 0.25 m, both variants, one jit each."""
    keys = jax.random.split(jax.random.key(123), 64)
    out = {}
    for g in (False, True):
        f = jax.jit(
            jax.vmap(
                lambda k, g=g: sample_alignment(k, SIGMA, length_m=2000.0, dx_m=DX, gaussian=g)
            )
        )
        out[g] = f(keys)
    return out


# --- §1 spectrum and conventions ----------------------------------------------------------


def test_band_variance_closed_form_matches_quadrature_and_spec():
    for A in (A_LOW, A_HIGH):
        for lo, hi in ((3.0, 25.0), (1.0, 120.0), (25.0, 70.0)):
            num, _ = quad(
                lambda w, A=A: float(ore_b176_psd(w, A)),
                2 * math.pi / hi,
                2 * math.pi / lo,
            )
            # quad is accurate to ~1e-12 relative on this smooth integrand.
            assert float(band_variance(A, lo, hi)) == pytest.approx(num, rel=1e-9)
    # docs/track.md §1 prints 2.4028 A (5 significant digits).
    assert float(band_variance(1.0, 3.0, 25.0)) == pytest.approx(2.4028, abs=5e-5)
    # docs/track.md §1: sigma_D1 about 0.71 mm (low) and 1.21 mm (high), printed to 0.01 mm.
    assert math.sqrt(float(band_variance(A_LOW, 3, 25))) * 1e3 == pytest.approx(0.71, abs=5e-3)
    assert math.sqrt(float(band_variance(A_HIGH, 3, 25))) * 1e3 == pytest.approx(1.21, abs=5e-3)


def test_psd_converters_round_trip_and_factors():
    w = np.linspace(0.01, 6.0, 7)
    s = np.asarray(ore_b176_psd(w, A_HIGH))
    # Round trips are exact up to one rounding per multiply/divide.
    np.testing.assert_allclose(
        psd_per_cycle_to_per_rad(psd_per_rad_to_per_cycle(s)),
        s,
        rtol=1e-15,
    )
    np.testing.assert_allclose(psd_mm2_per_cycle_to_si(psd_si_to_mm2_per_cycle(s)), s, rtol=1e-15)
    np.testing.assert_allclose(two_sided_to_one_sided(one_sided_to_two_sided(s)), s, rtol=1e-15)
    np.testing.assert_allclose(cycles_to_omega(omega_to_cycles(w)), w, rtol=1e-15)
    # docs/track.md §1 factor m^2/(rad/m) -> mm^2/(cycle/m): 2 pi 1e6 (exact constant).
    assert psd_si_to_mm2_per_cycle(1.0) == pytest.approx(2 * math.pi * 1e6, rel=1e-15)
    # Conventions preserve variance: int S_omega d omega == int S_f df == int two-sided over R.
    lo, hi = 2 * math.pi / 25, 2 * math.pi / 3
    v_rad = quad(lambda w: float(ore_b176_psd(w)), lo, hi)[0]
    v_cyc = quad(
        lambda f: psd_per_rad_to_per_cycle(float(ore_b176_psd(cycles_to_omega(f)))),
        omega_to_cycles(lo),
        omega_to_cycles(hi),
    )[0]
    v_two = (
        2
        * quad(
            lambda w: one_sided_to_two_sided(float(ore_b176_psd(w))),
            lo,
            hi,
        )[0]
    )
    # quad accuracy, as above.
    assert v_cyc == pytest.approx(v_rad, rel=1e-9)
    assert v_two == pytest.approx(v_rad, rel=1e-9)


def test_welch_psd_is_one_sided_per_rad():
    # White noise of variance s2 on step dx: one-sided PSD per rad/m is s2 dx / pi.
    rng = np.random.default_rng(0)
    dx, s2 = 0.5, 4e-6
    z = rng.normal(scale=math.sqrt(s2), size=(8, 8192))
    w, p = welch_psd(z, dx, segment_m=128.0)
    mean = p.mean(axis=0)[1:-1].mean()
    # ~8 x 127 segments x 128 bins averaged: statistical error well under 1 %.
    assert mean == pytest.approx(s2 * dx / math.pi, rel=0.01)
    assert w[-1] == pytest.approx(math.pi / dx)  # Nyquist in rad/m


# --- §2 quality table --------------------------------------------------------------------


def test_quality_table_all_classes_and_boundaries():
    speeds = (80.0, 120.0, 160.0, 200.0, 300.0)
    expected = {"QN1": (1.5, 1.2, 1.0, 0.8, 0.7), "QN2": (1.8, 1.5, 1.3, 1.1, 1.0)}
    iso = {"QN1": (12, 8, 6, 5, 4), "QN2": (14, 10, 8, 7, 6)}
    for q, sig in expected.items():
        for i, v in enumerate(speeds):
            assert quality_sigma(q, v) == pytest.approx(sig[i] * 1e-3, rel=1e-15)
            assert isolated_defect_max(q, v) == pytest.approx(iso[q][i] * 1e-3, rel=1e-15)
            # Just above a class's upper bound falls in the next class (80 < V <= 120, ...).
            if i + 1 < len(speeds):
                assert quality_sigma(q, v + 1e-9) == pytest.approx(sig[i + 1] * 1e-3)
    assert quality_sigma("QN1", 1.0) == pytest.approx(1.5e-3)
    assert quality_sigma("qn2", 200) == pytest.approx(1.1e-3)


@pytest.mark.parametrize("v", [0.0, -10.0, 300.0001, 1e4, math.nan, math.inf, "fast"])
def test_quality_speed_out_of_range_raises(v):
    with pytest.raises(spectrum_mod.TrackError, match="km/h"):
        quality_sigma("QN2", v)
    with pytest.raises(ValueError):  # TrackError is a ValueError
        isolated_defect_max("QN2", v)


def test_unknown_quality_raises():
    with pytest.raises(spectrum_mod.TrackError, match="unknown track quality 'QN3'"):
        quality_sigma("QN3", 100.0)


# --- §3 synthesis ---------------------------------------------------------------------------


def test_same_key_identical_different_keys_differ():
    a = sample(jax.random.key(1))
    b = sample(jax.random.key(1))
    c = sample(jax.random.key(2))
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.slopes, b.slopes)
    assert np.max(np.abs(np.asarray(a.values - c.values))) > 1e-4  # ~ sigma, not rounding


def test_grid_shape_start_and_taper():
    tr = sample(jax.random.key(0))
    assert tr.n == int(L / DX) + 1 and float(tr.length_m) == L
    np.testing.assert_allclose(np.asarray(tr.x)[[0, -1]], [0.0, L])
    assert float(tr.values[0]) == 0.0 and float(tr.slopes[0]) == 0.0
    # The stationary part is the untapered realisation times one constant factor.
    untapered = sample(jax.random.key(0), taper_m=0.0)
    i0 = tr.stationary_start
    assert i0 == 80
    ratio = np.asarray(tr.values[i0:]) / np.asarray(untapered.values[i0:])
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)  # rounding only
    # Inside the taper |values| never exceed the untapered ones (0 <= w <= 1).
    assert np.all(np.abs(tr.values[:i0]) <= np.abs(untapered.values[:i0] * ratio[0]) + 1e-15)


def test_mean_near_zero(batch64):
    v = np.asarray(batch64[False].stationary_values())
    # The longest harmonic (120 m) averages over 2 km to a few % of its amplitude at most.
    assert np.all(np.abs(v.mean(axis=-1)) < 0.05 * v.std(axis=-1))
    # Ensemble mean at each point: 64 draws, so ~1/8 of the pointwise std, 4 sigma margin.
    assert np.max(np.abs(v.mean(axis=0))) < 4 * v.std() / 8 * 1.5


@pytest.mark.parametrize("gaussian", [False, True])
def test_d1_sigma_equals_level(gaussian, batch64):
    s = np.asarray(band_sigma(batch64[gaussian].stationary_values(), DX))
    # Exact by construction (scaling uses the same band-pass): only rounding remains, as
    # docs/track.md §5 says.
    np.testing.assert_allclose(s, SIGMA, rtol=1e-9)


def test_vmap_over_sigma_inside_jit():
    levels = jnp.array([quality_sigma(q, 200.0) for q in QUALITIES])
    f = jax.jit(jax.vmap(lambda s: sample(jax.random.key(3), s)))
    tr = f(levels)
    s = band_sigma(tr.stationary_values(), DX)
    np.testing.assert_allclose(s, levels, rtol=1e-9)  # exact up to rounding


def test_unscaled_level_follows_A():
    # Without sigma, the D1 variance of the synthesis is the PSD's band variance on average.
    keys = jax.random.split(jax.random.key(9), 32)
    tr = jax.vmap(lambda k: sample_alignment(k, None, length_m=2000.0, dx_m=DX, A=A_LOW))(keys)
    var = float(np.mean(np.asarray(band_sigma(tr.stationary_values(), DX)) ** 2))
    # 32 x ~80 D1 wavelengths per track: ensemble error of a few %; 10 % margin.
    assert var == pytest.approx(float(band_variance(A_LOW, 3, 25)), rel=0.1)


@pytest.mark.parametrize("gaussian", [False, True])
def test_averaged_welch_matches_target_within_1db(gaussian, batch64):
    w, p = welch_psd(batch64[gaussian].stationary_values(), DX)
    p = p.mean(axis=0)
    level = SIGMA**2 / float(band_variance(1.0, 3.0, 25.0))
    target = np.asarray(ore_b176_psd(w, level))
    band = (w >= 2 * math.pi / 25) & (w <= 2 * math.pi / 3)
    err_db = 10 * np.log10(p[band] / target[band])
    # docs/track.md §5 band: +-1 dB over D1 (measured about +-0.5 dB with 64 x 2 km).
    assert np.all(np.abs(err_db) < 1.0), (err_db.min(), err_db.max())


def test_vmap_equals_loop_and_jit_equals_eager():
    keys = jax.random.split(jax.random.key(5), 3)
    f = lambda k: sample(k, gaussian=True)  # noqa: E731
    batched = jax.vmap(f)(keys)
    jitted = jax.jit(f)
    for i, k in enumerate(keys):
        eager = f(k)
        # Same operations, possibly fused differently: rounding-level differences only.
        np.testing.assert_allclose(batched.values[i], eager.values, rtol=0, atol=1e-15)
        np.testing.assert_allclose(batched.slopes[i], eager.slopes, rtol=0, atol=1e-14)
        np.testing.assert_allclose(jitted(k).values, eager.values, rtol=0, atol=1e-15)


def test_slopes_are_the_derivative_of_values():
    tr = sample_alignment(jax.random.key(4), SIGMA, length_m=200.0, dx_m=0.05, taper_m=10.0)
    v, s = np.asarray(tr.values), np.asarray(tr.slopes)
    fd = (v[2:] - v[:-2]) / (2 * 0.05)
    # Central difference error ~ (omega dx)^2 / 6 on the shortest (1 m) waves: < 1 % rms.
    assert np.sqrt(np.mean((fd - s[1:-1]) ** 2)) < 0.01 * np.sqrt(np.mean(s**2))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(length_m=0.0), "length must be positive"),
        (dict(length_m=-5.0), "length must be positive"),
        (dict(dx_m=0.0), "step must be positive"),
        (dict(dx_m=-0.1), "step must be positive"),
        (dict(dx_m=0.5), "too coarse"),
        (dict(dx_m=0.3, lambda_min_m=1.0), "too coarse"),
        (dict(taper_m=400.0), "shorter than the track"),
        (dict(taper_m=-1.0), "taper length must be >= 0"),
        (dict(length_m=60.0, taper_m=20.0), "too short"),
        (dict(lambda_min_m=30.0, lambda_max_m=10.0), "lambda_min < lambda_max"),
        (dict(lambda_min_m=30.0, lambda_max_m=100.0, dx_m=1.0), "does not overlap"),
        (dict(length_m=math.nan), "finite"),
    ],
)
def test_bad_config_raises(kw, match):
    with pytest.raises(spectrum_mod.TrackError, match=match):
        sample(jax.random.key(0), **kw)


@pytest.mark.parametrize("sigma", [0.0, -1e-3, math.nan])
def test_bad_sigma_raises(sigma):
    with pytest.raises(spectrum_mod.TrackError, match="sigma"):
        sample(jax.random.key(0), sigma)


# --- evaluation -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_track():
    return sample_alignment(jax.random.key(11), SIGMA, length_m=100.0, dx_m=DX, taper_m=10.0)


def test_evaluate_matches_nodes(short_track):
    tr = short_track
    v, s = evaluate(tr, tr.x)
    # Hermite basis at t = 0 is exactly (1, 0, 0, 0); at the last node t = 1 exactly.
    np.testing.assert_allclose(v, tr.values, rtol=0, atol=1e-18)
    np.testing.assert_allclose(s, tr.slopes, rtol=0, atol=1e-15)


def test_evaluate_is_c1_and_slope_is_derivative(short_track):
    tr = short_track
    nodes = tr.x[1:-1:7]
    eps = 1e-9
    vl, sl = evaluate(tr, nodes - eps)
    vr, sr = evaluate(tr, nodes + eps)
    # Jumps must be O(eps * derivative): slope ~1e-3, curvature ~1e-3 1/m.
    np.testing.assert_allclose(vl, vr, rtol=0, atol=1e-11)
    np.testing.assert_allclose(sl, sr, rtol=0, atol=1e-9)
    x = jnp.linspace(-1.0, 101.0, 997)
    h = 1e-5
    fd = (evaluate(tr, x + h)[0] - evaluate(tr, x - h)[0]) / (2 * h)
    _, s = evaluate(tr, x)
    # Central difference of a cubic: error h^2 |f'''| / 6 plus rounding ~1e-18/1e-5.
    np.testing.assert_allclose(fd, s, rtol=0, atol=1e-9)
    # jax.grad of the value is the returned slope (same polynomial).
    g = jax.vmap(jax.grad(lambda xx: evaluate(tr, xx)[0]))(x)
    np.testing.assert_allclose(g, s, rtol=0, atol=1e-14)


def test_evaluate_outside_the_track(short_track):
    tr = short_track
    v, s = evaluate(tr, jnp.array([-50.0, -1e-12, 0.0]))
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(s, 0.0)
    # Beyond the end: held at the last node's value, zero slope.
    v, s = evaluate(tr, jnp.array([100.0 + 1e-9, 150.0, 1e9]))
    np.testing.assert_allclose(v, float(tr.values[-1]), rtol=1e-12)
    np.testing.assert_array_equal(s, 0.0)


def test_hermite_is_exact_for_cubics():
    # Cubic Hermite interpolation through exact values and derivatives reproduces a cubic; the
    # grid (step 1/4 from -1) puts the nodes on exact cell boundaries.
    h, x0, n = 0.25, -1.0, 9
    xs = x0 + h * np.arange(n)
    p = np.polynomial.Polynomial([0.2, -1.0, 0.5, 0.7])
    y, dy = jnp.asarray(p(xs)), jnp.asarray(p.deriv()(xs))
    x = jnp.linspace(x0, xs[-1], 301)
    v, d = hermite_uniform(x, y, dy, h, x0)
    # Rounding only: |p| ~ 1 on [-1, 1].
    np.testing.assert_allclose(v, p(np.asarray(x)), rtol=0, atol=1e-14)
    np.testing.assert_allclose(d, p.deriv()(np.asarray(x)), rtol=0, atol=1e-13)
    # Autodiff of the value is the returned derivative, on the interior nodes too.
    g = jax.vmap(jax.grad(lambda xx: hermite_uniform(xx, y, dy, h, x0)[0]))(jnp.asarray(xs[1:-1]))
    np.testing.assert_allclose(g, p.deriv()(xs[1:-1]), rtol=0, atol=1e-13)
    # Outside the grid the value is held at the end nodes.
    v, _ = hermite_uniform(jnp.array([x0 - 1.0, xs[-1] + 1.0]), y, dy, h, x0)
    np.testing.assert_array_equal(v, [p(xs[0]), p(xs[-1])])


def test_evaluate_gradients_finite_and_jittable(short_track):
    tr = short_track
    x = jnp.array([-5.0, 0.0, 0.1, 5.0, 10.0, 37.3, 100.0, 120.0])
    gx = jax.vmap(jax.grad(lambda xx: evaluate(tr, xx)[1]))(x)
    assert np.all(np.isfinite(gx))
    # Gradient w.r.t. the track itself (the nodes) is finite too.
    gv = jax.grad(lambda t: jnp.sum(evaluate(t, x)[0]))(tr)
    assert np.all(np.isfinite(gv.values)) and np.all(np.isfinite(gv.slopes))
    f = jax.jit(evaluate)
    np.testing.assert_allclose(f(tr, x)[0], evaluate(tr, x)[0], rtol=0, atol=1e-18)
    # dx is a leaf: a different step (same n) does not retrace.
    f(Track(tr.values, tr.slopes, jnp.asarray(0.5, jnp.float64), taper_m=tr.taper_m), x)
    assert f._cache_size() == 1


def test_band_pass_is_linear_and_removes_out_of_band():
    dx, n = 0.25, 4000
    x = np.arange(n) * dx
    # One in-band (10 m, an exact FFT bin) and two out-of-band sinusoids.
    z = np.sin(2 * np.pi * x / 10.0) + np.sin(2 * np.pi * x / 100.0) + np.sin(2 * np.pi * x / 1.0)
    bp = np.asarray(band_pass(z, dx))
    np.testing.assert_allclose(bp, np.sin(2 * np.pi * x / 10.0), atol=1e-12)  # exact bins
    assert float(band_sigma(z, dx)) == pytest.approx(1 / math.sqrt(2), rel=1e-12)


# --- I/O --------------------------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".csv", ".npz"])
def test_save_load_round_trip(tmp_path, short_track, ext):
    tr = short_track
    path = track_io.save_alignment(tmp_path / f"t{ext}", tr)
    back = track_io.load_alignment(path, dx_m=DX)
    assert back.n == tr.n
    # 17 significant digits and a spline through the nodes: values back to rounding.
    np.testing.assert_allclose(back.values, tr.values, rtol=0, atol=1e-17)
    # Spline slopes vs the exact spectral ones: short waves (1 m at 4 steps) dominate the error.
    err = np.sqrt(np.mean(np.asarray(back.slopes - tr.slopes) ** 2))
    assert err < 0.1 * np.sqrt(np.mean(np.asarray(tr.slopes) ** 2))
    if ext == ".csv":
        assert path.read_text().splitlines()[0] == "distance_m,alignment_m"
        back2 = track_io.load_alignment_csv(path, dx_m=DX)
        np.testing.assert_array_equal(back2.values, back.values)


def test_load_resamples_and_shifts_to_zero(tmp_path):
    d = 1000.0 + np.linspace(0.0, 50.0, 101)
    a = 1e-3 * np.sin(2 * np.pi * (d - 1000.0) / 20.0)
    p = tmp_path / "m.csv"
    p.write_text(
        "distance_m,alignment_m\n"
        + "".join(f"{u:.17g},{v:.17g}\n" for u, v in zip(d, a, strict=True))
    )
    tr = track_io.load_alignment_csv(p, dx_m=0.1)
    assert tr.n == 501
    x = np.asarray(tr.x)
    # Spline of a 20 m sine sampled every 0.5 m: interpolation error ~1e-4 relative.
    np.testing.assert_allclose(tr.values, 1e-3 * np.sin(2 * np.pi * x / 20.0), atol=1e-6)
    np.testing.assert_allclose(
        tr.slopes, 1e-3 * 2 * np.pi / 20.0 * np.cos(2 * np.pi * x / 20.0), atol=1e-5
    )
    tt = track_io.load_alignment_csv(p, dx_m=0.1, taper_m=5.0)
    assert float(tt.values[0]) == 0.0 and float(tt.slopes[0]) == 0.0


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty"),
        ("x,y\n0,0\n1,0\n2,0\n3,0\n", "header must be distance_m,alignment_m"),
        ("distance_m,alignment_m\n0,0\n1,abc\n2,0\n3,0\n", "line 3: non-numeric"),
        ("distance_m,alignment_m\n0,0\n1,0,5\n2,0\n3,0\n", "line 3: expected 2 columns"),
        ("distance_m,alignment_m\n0,0\n1,nan\n2,0\n3,0\n", "non-finite"),
        ("distance_m,alignment_m\n0,0\n1,inf\n2,0\n3,0\n", "non-finite"),
        ("distance_m,alignment_m\n0,0\n2,0\n2,0\n3,0\n", "strictly increasing"),
        ("distance_m,alignment_m\n0,0\n2,0\n1,0\n3,0\n", "strictly increasing"),
        ("distance_m,alignment_m\n0,0\n1,0\n2,0\n", "at least 4 points"),
        ("distance_m,alignment_m\n0,0\n1,1.5\n2,-2\n3,0\n", "millimetres"),
        ("distance_m,alignment_m\n0,0\n0.1,0\n0.2,0\n0.3,0\n", "fewer than 4 nodes"),
    ],
)
def test_bad_csv_raises(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(spectrum_mod.TrackError, match=match) as exc:
        track_io.load_alignment(p, dx_m=DX)
    assert "\n" not in str(exc.value)


def test_bad_files_raise(tmp_path, short_track):
    with pytest.raises(spectrum_mod.TrackError, match="cannot read"):
        track_io.load_alignment(tmp_path / "missing.csv", dx_m=DX)
    with pytest.raises(spectrum_mod.TrackError, match=r"\.csv or \.npz"):
        track_io.load_alignment(tmp_path / "a.txt", dx_m=DX)
    with pytest.raises(spectrum_mod.TrackError, match=r"\.csv or \.npz"):
        track_io.save_alignment(tmp_path / "a.txt", short_track)
    np.savez(tmp_path / "w.npz", distance_m=np.arange(5.0))
    with pytest.raises(spectrum_mod.TrackError, match="missing array"):
        track_io.load_alignment(tmp_path / "w.npz", dx_m=DX)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(spectrum_mod.TrackError, match="cannot read"):
        track_io.load_alignment(tmp_path / "junk.npz", dx_m=DX)
    with pytest.raises(spectrum_mod.TrackError, match="step must be positive"):
        track_from_samples(np.arange(10.0), np.zeros(10), dx_m=0.0)
