"""Engine: fixed-step runs against scipy, sweeps against loops, per-member failure isolation."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import railjax
from railjax.common.errors import ConfigError
from railjax.common.units import kmh_to_ms
from railjax.model import conventions as cv
from railjax.model.dynamics import make_vector_field, prepare
from railjax.model.spectrum import band_variance
from railjax.model.track import Track, band_sigma, sample_alignment
from railjax.model.trackspec import TrackSpec
from railjax.solve.chunking import CHUNK_MEMORY_BYTES, DEFAULT_CHUNK_SIZE, default_chunk_size
from railjax.solve.integrate import STATUS_DIVERGED, STATUS_NAMES, STATUS_OK
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.reference import simulate_adaptive
from railjax.solve.simulate import simulate, simulate_many
from railjax.solve.step import DEFAULT_STEP_M, stable_step_m
from railjax.solve.sweep import speed_groups, sweep

# A small sweep shared by several tests (one compilation).
SMALL_RUN = RunConfig(length_m=40.0, lead_in_m=30.0)
SMALL = dict(config=SMALL_RUN, n_seeds=2, chunk_size=4)


@pytest.fixture(scope="module")
def small_sweep(params):
    return sweep(params, speeds_kmh=[100.0, 200.0], qualities=("QN2",), **SMALL)


def _track(seed, sigma, length_m, dx_m=0.25, taper_m=20.0):
    return sample_alignment(
        jax.random.key(seed), sigma, length_m=length_m, dx_m=dx_m, taper_m=taper_m
    )


def test_short_run_matches_scipy_dop853(params):
    # The same vector field through scipy's DOP853 at tight tolerances vs railjax's RK4 at a fine
    # step. The Hermite track is only C1, so RK4 drops order at grid nodes: at 2.5 mm over 0.6 s
    # the worst state error is 2.6e-8 of its range.
    speed_kmh, t_end = 200.0, 0.6
    track = _track(3, 1.1e-3, 100.0, taper_m=5.0)
    res = simulate(
        params, track, speed_kmh, length_m=t_end * kmh_to_ms(speed_kmh), lead_in_m=0.0,
        step_m=0.0025, save_rate_hz=100.0,
    )  # fmt: skip
    f = jax.jit(make_vector_field())
    args = (prepare(params), track, jnp.asarray(kmh_to_ms(speed_kmh)))
    times = res.series.time
    sol = solve_ivp(
        lambda t, y: np.asarray(f(t, jnp.asarray(y), args)),
        (0.0, float(times[-1])),
        np.zeros(cv.N_STATE),
        method="DOP853",
        rtol=1e-11,
        atol=1e-13,
        t_eval=times,
    )
    assert sol.success
    ref = sol.y.T
    got = res.series.state
    scale = np.abs(ref).max(axis=0) + 1e-30
    assert np.abs(ref).max() > 1e-5  # the track really excited the car
    rel = np.abs(got - ref).max(axis=0) / scale
    assert rel.max() < 3e-7


def test_adaptive_reference_agrees_with_fixed_step(params):
    track = _track(4, 1.1e-3, 80.0, taper_m=5.0)
    res = simulate(params, track, 100.0, length_m=30.0, lead_in_m=0.0, save_rate_hz=50.0)
    ref = simulate_adaptive(params, track, 100.0, res.series.time, rtol=1e-9, atol=1e-12)
    # Default step (62.5 mm) against the adaptive reference: measured 4.1e-7 of the range at
    # 50 mm.
    err = np.abs(res.series.acc - ref.acc).max() / np.abs(ref.acc).max()
    assert err < 5e-6


def test_largest_default_step_keeps_max_and_rms_within_1e3_of_dopri8(params):
    # 0.25 m at 200 km/h (accuracy-bound, 4.5 ms): the paper's quantities against Dopri8.
    track = _track(1, 1.1e-3, 150.0, taper_m=10.0)
    res = simulate(params, track, 200.0, length_m=100.0, lead_in_m=20.0)
    assert res.plan.step_m == DEFAULT_STEP_M
    ref = simulate_adaptive(params, track, 200.0, res.series.time, rtol=1e-10, atol=1e-13)
    keep = res.series.distance >= 20.0
    got, want = res.series.acc[keep], ref.acc[keep]
    for stat in (lambda a: np.abs(a).max(axis=0), lambda a: np.sqrt(np.mean(a * a, axis=0))):
        assert np.all(np.abs(stat(got) / stat(want) - 1.0) < 1e-3)


def test_speed_groups_pay_for_their_compilation():
    class Plan:
        def __init__(self, n_steps):
            self.n_steps = n_steps

        def __eq__(self, other):
            return self.n_steps == other.n_steps

    # Steps per run falling with speed as the stable step grows (v^2), capped above 180 km/h.
    def plan_at(v):
        return Plan(int(1e5 * (100.0 / min(v, 180.0)) ** 2))

    speeds = np.array([200.0, 100.0, 250.0, 120.0])
    assert speed_groups(plan_at, speeds, 2) == [[1, 3, 0, 2]]  # tiny: one program
    assert speed_groups(plan_at, speeds, 2, mode=True) == [[1], [3], [0, 2]]
    assert speed_groups(plan_at, speeds, 10**4, mode=False) == [[1, 3, 0, 2]]
    many = speed_groups(plan_at, speeds, 10**3)
    assert many == [[1], [3], [0, 2]]  # long: each step its program; 200 and 250 share one


def test_grouped_sweep_equals_separate_sweeps(params):
    kw = dict(qualities=("QN2",), n_seeds=2, length_m=30.0, lead_in_m=30.0,
              options=railjax.ModelOptions(creep_law="kalker"), save_spacing_m=0.25)  # fmt: skip
    both = sweep(params, speeds_kmh=[200.0, 100.0], group_speeds=True, **kw)
    assert [p.step_m for p in both.plans] == [0.25, 0.0625]
    assert both.settings["steps_m"] == [0.25, 0.0625] and both.plan.step_m == 0.0625
    for iv, v in enumerate((200.0, 100.0)):
        alone = sweep(params, speeds_kmh=[v], **kw)
        for name in ("acc_max", "acc_rms", "u_max", "status"):
            np.testing.assert_array_equal(
                getattr(both.metrics, name)[:, iv], getattr(alone.metrics, name)[:, 0]
            )
        np.testing.assert_array_equal(both.series.acc[:, iv], alone.series.acc[:, 0])
    one = sweep(params, speeds_kmh=[200.0, 100.0], group_speeds=False, **kw)
    assert {p.step_m for p in one.plans} == {0.0625}
    with pytest.raises(ConfigError, match="group_speeds"):
        sweep(params, speeds_kmh=[100.0], group_speeds="yes", **kw)


def test_zero_track_gives_zero_response(params):
    n = 801
    zero = Track(jnp.zeros(n), jnp.zeros(n), jnp.asarray(0.25))
    res = simulate(params, zero, 160.0, length_m=100.0, lead_in_m=50.0, save_rate_hz=20.0)
    # The centred state is an equilibrium: the only forcing left is the round-off of the two
    # wheels' opposite spin-creep forces (~kN each, cancelling to ~1e-12 N), which must not grow.
    assert np.abs(res.series.state).max() < 1e-15
    assert np.all(res.metrics.acc_max < 1e-12) and res.status == "ok"


def test_sweep_equals_loop_of_simulate(params, small_sweep):
    length = small_sweep.plan.track_length_m
    for iv, v in enumerate(small_sweep.speeds_kmh):
        for i_s, seed in enumerate(small_sweep.seeds):
            tr = _track(int(seed), small_sweep.sigmas_m[0], length)
            # The step the sweep ran this speed with (one program for both speeds: 62.5 mm).
            solo = simulate(params, tr, v, SMALL_RUN, step_m=small_sweep.plans[iv].step_m)
            for name in ("acc_max", "acc_rms", "u_max", "sum_y_max"):
                a = getattr(small_sweep.metrics, name)[0, iv, i_s]
                b = getattr(solo.metrics, name)
                # Separately compiled programs (vmapped vs single) round differently: 2.9e-15.
                np.testing.assert_allclose(a, b, rtol=3e-14, atol=0, err_msg=name)


def test_same_seeds_bitwise_identical(params, small_sweep):
    again = sweep(params, speeds_kmh=[100.0, 200.0], qualities=("QN2",), **SMALL)
    leaves = zip(
        jax.tree_util.tree_leaves(small_sweep.metrics),
        jax.tree_util.tree_leaves(again.metrics),
        strict=True,
    )
    for a, b in leaves:
        assert np.array_equal(a, b)
    other = sweep(params, speeds_kmh=[120.0, 180.0], qualities=("QN2",), seed0=10, **SMALL)
    assert not np.array_equal(other.metrics.acc_max, small_sweep.metrics.acc_max)


def test_default_chunk_size_fills_even_chunks_within_memory(params):
    from railjax.common import resources

    bare = make_plan(RunConfig(length_m=300.0), params, [200.0])
    dx = TrackSpec().dx_m
    assert DEFAULT_CHUNK_SIZE == 128
    # Metrics only: chunks of up to 128, the members spread evenly (the last chunk is padded
    # by less than one member per chunk, not by up to a whole chunk).
    assert [default_chunk_size(bare, n, dx) for n in (1, 64, 128, 129, 300, 512, 1000)] == [
        1, 64, 128, 65, 100, 128, 125,
    ]  # fmt: skip
    # Series at the CLI's default rate and length: the chunk's memory bounds it.
    cli = make_plan(RunConfig(length_m=1000.0, save_rate_hz=100.0), params, [100.0, 200.0])
    chunk = default_chunk_size(cli, 512, dx)
    assert 16 <= chunk < 64
    est = resources.run_estimate(cli, what="sweep", n_members=512, chunk=chunk, dx_m=dx)
    in_chunk = sum(est.parts.get(k, 0.0) for k in ("tracks", "state", "series"))
    assert in_chunk <= CHUNK_MEMORY_BYTES


def test_sweep_default_chunk_equals_explicit_chunk(params, small_sweep):
    # 4 members: the default is one chunk of 4, the program small_sweep compiled.
    res = sweep(params, speeds_kmh=[100.0, 200.0], qualities=("QN2",), config=SMALL_RUN,
                n_seeds=2)  # fmt: skip
    for a, b in zip(jax.tree_util.tree_leaves(small_sweep.metrics),
                    jax.tree_util.tree_leaves(res.metrics), strict=True):  # fmt: skip
        assert np.array_equal(a, b)


def test_metrics_are_physical(small_sweep):
    m = small_sweep.metrics
    assert not np.any(m.diverged) and np.all(m.status <= 1)
    assert np.all(m.acc_rms > 0) and np.all(m.acc_rms <= m.acc_max)
    # QN2 track: the wheelsets may touch the flange (6 mm) but the rail's lateral stiffness
    # (100 MN/m) keeps them within a fraction of a millimetre beyond it.
    assert np.all(m.u_max > 0) and np.all(m.u_max < 7e-3)
    assert np.array_equal(m.status == 1, m.flange_contact)


def test_diverging_member_is_flagged_and_others_untouched(params, small_sweep):
    # Member 1 runs on a track that turns non-finite 40 m in: it must be flagged diverged and
    # frozen with finite metrics, and member 0 must equal its solo run.
    plan = small_sweep.plan
    good = _track(0, small_sweep.sigmas_m[0], plan.track_length_m)
    bad_values = good.values.at[160:].set(jnp.nan)
    # Track() refuses NaN; unflattening (as a computation's output would be) does not check.
    bad = jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(good), [bad_values, good.slopes, good.dx]
    )
    tracks = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), good, bad)
    metrics, _ = simulate_many(params, tracks, [100.0, 100.0], plan)
    assert int(metrics.status[1]) == STATUS_DIVERGED and bool(metrics.diverged[1])
    assert not bool(metrics.diverged[0])
    assert np.all(np.isfinite(np.asarray(metrics.acc_max)))
    solo = small_sweep.metrics.acc_max[0, 0, 0]
    np.testing.assert_allclose(np.asarray(metrics.acc_max[0]), solo, rtol=1e-12)


def test_huge_irregularity_is_flagged_per_member(params, small_sweep):
    # A 0.2 m D1 sigma (180 x QN2) is far beyond what the car can run on: both of its members are
    # 'diverged' (not merely in flange contact) and frozen without NaN, while the QN2 members run
    # in the same chunk are 'ok' and bit for bit the members of a sweep without the huge level.
    res = sweep(params, speeds_kmh=[100.0], sigmas_m=[small_sweep.sigmas_m[0], 0.2], **SMALL)
    m = res.metrics
    assert STATUS_NAMES[STATUS_DIVERGED] == "diverged" and STATUS_NAMES[STATUS_OK] == "ok"
    assert m.status[1, 0].tolist() == [STATUS_DIVERGED] * 2 and m.diverged[1, 0].all()
    assert m.status[0, 0].tolist() == [STATUS_OK] * 2
    assert not m.diverged[0].any() and not m.flange_contact[0].any()
    assert res.n_failed.tolist() == [[0], [2]]
    assert np.all(np.isfinite(m.acc_max)) and np.all(np.isfinite(m.acc_rms))
    for field in dataclasses.fields(m):
        got, want = getattr(m, field.name), getattr(small_sweep.metrics, field.name)
        if want is None:
            assert got is None, field.name
            continue
        assert not np.any(np.isnan(got)), field.name
        np.testing.assert_array_equal(got[0, 0], want[0, 0], err_msg=field.name)


def test_bad_configs_raise(params):
    with pytest.raises(ConfigError, match="km/h"):
        make_plan(RunConfig(length_m=10.0), params, [700.0])
    with pytest.raises(ConfigError, match="length_m"):
        RunConfig(length_m=-1.0)
    with pytest.raises(ConfigError, match="not both"):
        RunConfig(save_spacing_m=0.25, save_rate_hz=100.0)
    with pytest.raises(ConfigError, match="unstable"):
        make_plan(RunConfig(length_m=10.0, step_m=0.5), params, [20.0])
    with pytest.raises(ConfigError, match="n_seeds"):
        sweep(params, speeds_kmh=[100.0], n_seeds=0)
    with pytest.raises(ConfigError, match="n_seeds"):
        sweep(params, speeds_kmh=[100.0], n_seeds=2.5)
    with pytest.raises(ConfigError, match="unknown run setting"):
        sweep(params, speeds_kmh=[100.0], lenght_m=10.0)
    plan = make_plan(SMALL_RUN, params, [200.0])
    one = jax.tree_util.tree_map(lambda a: a[None], _track(0, 1e-3, 100.0))
    with pytest.raises(ConfigError, match="unstable"):
        simulate_many(params, one, [20.0], plan)
    short = _track(0, 1e-3, 100.0)
    with pytest.raises(ConfigError, match="track covers"):
        simulate(params, short, 100.0, length_m=100.0)


def test_default_step_is_the_largest_stable_divisor_of_the_grid(params):
    # The step comes from a ladder DEFAULT_STEP_M / n, so nearby speeds share one program and
    # every step divides the 0.25 m save and track grids.
    fast = make_plan(RunConfig(length_m=10.0), params, [190.0, 300.0])
    assert fast.step_m == DEFAULT_STEP_M
    for v in (30.0, 80.0, 100.0, 130.0):
        step = make_plan(RunConfig(length_m=10.0), params, [v]).step_m
        n = DEFAULT_STEP_M / step
        assert n == round(n) and step <= stable_step_m(params, v)
        assert DEFAULT_STEP_M / (n - 1) > stable_step_m(params, v) if n > 1 else True


def test_sweep_track_band_is_configurable(params, small_sweep):
    band = TrackSpec(lambda_min_m=3.0, lambda_max_m=25.0)  # D1 alone
    d1 = sweep(params, speeds_kmh=[100.0, 200.0], qualities=("QN2",), track=band, **SMALL)
    assert d1.settings["lambda_min_m"] == 3.0 and d1.settings["lambda_max_m"] == 25.0
    # The sweep ran on the band's tracks: its 100 km/h members equal runs on tracks synthesised
    # with that band from the same seeds (simulate_many as compiled by test_diverging_member_...).
    plan, sigma = small_sweep.plan, float(small_sweep.sigmas_m[0])
    tracks = [band.sample(jax.random.key(int(s)), sigma, plan.track_length_m) for s in d1.seeds]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *tracks)
    metrics, _ = simulate_many(params, batch, [100.0] * len(tracks), plan)
    for name in ("acc_max", "acc_rms", "u_max", "sum_y_max"):
        np.testing.assert_allclose(getattr(d1.metrics, name)[0, 0], getattr(metrics, name),
                                   rtol=1e-12, err_msg=name)  # fmt: skip
    # Same sigma in the D1 band, no long wavelengths: a different response.
    assert not np.allclose(d1.metrics.acc_rms, small_sweep.metrics.acc_rms)
    # What the band does to the track: the D1 level is the same for both bands (the scaling), and
    # the default 1-120 m band adds the spectrum's variance outside D1. On 20 km (the 60 m of the
    # sweep's stationary track hold too few long waves to measure it) the 3-25 m track's whole rms
    # is its D1 sigma and the default's is sqrt(var(1-120 m) / var(3-25 m)) = 2.61 times larger
    # (ORE B176, closed form); measured within 3.5 % over 30 seeds, 8 % allowed.
    for tr in (tracks[0], TrackSpec().sample(jax.random.key(0), sigma, plan.track_length_m)):
        assert float(band_sigma(tr.stationary_values(), 0.25)) == pytest.approx(sigma, rel=1e-9)

    def long_rms(spec):  # one compiled synthesis (op by op, 20 km costs seconds of compiling)
        tr = jax.jit(lambda key: spec.sample(key, sigma, 20000.0))(jax.random.key(0))
        return float(np.std(tr.stationary_values()))

    rms_d1, rms_all = long_rms(band), long_rms(TrackSpec())
    assert rms_d1 == pytest.approx(sigma, rel=0.01)
    ratio = math.sqrt(float(band_variance(1.0, 1.0, 120.0) / band_variance(1.0, 3.0, 25.0)))
    assert ratio == pytest.approx(2.61, abs=0.01)
    assert rms_all / rms_d1 == pytest.approx(ratio, rel=0.08)
    with pytest.raises(ConfigError, match="taper_m"):
        sweep(params, speeds_kmh=[100.0], track=TrackSpec(taper_m=40.0), **SMALL)
