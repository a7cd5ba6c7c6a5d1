"""Wrong kinds of input at the front door, tried as a new user would.

Each public function of ``railjax`` refuses a list where one value goes, a batch where one item
goes, ``"200"`` for 200, ``True`` for 1, NaN, a dict where parameters go... with one line naming
the argument, never an AttributeError from the inside or a silent partial run. Every refusal
happens before any compilation: the ``nothing_runs`` fixture makes every later stage fail the
test. Valid inputs of other numeric kinds (NumPy scalars, 0-d arrays, ints) keep working; one
tiny run (the doctest's, 8 m after a 20 m lead-in) shows they run as floats do. Last, the
``railjax track`` round trip: what the command writes, its loader reads back.
"""

import math
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import railjax
from railjax.cli import main
from railjax.common.checks import check_number
from railjax.common.errors import ConfigError, ParameterError, PresetError, TrackError
from railjax.common.units import check_speed_kmh
from railjax.io import track_files
from railjax.model.track import MAX_PLAUSIBLE_ALIGNMENT_M, Track, track_from_samples

N = 481  # nodes of a 120 m track at 0.25 m
LEN = dict(length_m=40.0, lead_in_m=20.0)  # short runs whose track spec is still valid
ID = dict(n_seeds=3, length_m=80.0, lead_in_m=20.0)  # the same for an identification


@pytest.fixture(scope="module")
def f(params):
    """What the cases pass: the car, a track, batched versions of both, a tuning problem."""
    zeros = np.zeros(N)
    return types.SimpleNamespace(
        p=params,
        track=Track(zeros, zeros, 0.25),
        batched_p=railjax.with_values(params, c_yc=np.array([10e3, 20e3])),
        batched_track=Track(np.zeros((2, N)), np.zeros((2, N)), np.full(2, 0.25)),
        problem=railjax.tuning_problem(params, n_seeds=1, n_validation_seeds=1, **LEN),
    )


@pytest.fixture
def nothing_runs(monkeypatch):
    """Every stage that would synthesise, compile or run fails the test instead."""
    import railjax.analysis.critical_speed
    import railjax.analysis.modes
    import railjax.model.track
    import railjax.solve.simulate
    import railjax.solve.sweep
    import railjax.studies.identification
    import railjax.studies.tune

    def boom(*args, **kwargs):
        raise AssertionError("the argument should have been refused before this stage")

    for module, name in [
        (railjax.model.track, "_grid_sizes"),
        (railjax.solve.simulate, "_integrate_jit"),
        (railjax.solve.sweep, "run_chunks"),
        (railjax.analysis.modes, "_spectra_jit"),
        (railjax.analysis.critical_speed, "_search"),
        (railjax.studies.tune, "minimise"),
        (railjax.studies.tune, "check_gradient"),
        (railjax.studies.identification, "_weighed"),
    ]:
        monkeypatch.setattr(module, name, boom)


def _sim(f, speed=200.0, **kw):
    return railjax.simulate(f.p, f.track, speed, **{**LEN, **kw})


def _sweep(f, **kw):
    return railjax.sweep(f.p, **{"speeds_kmh": [200.0], "n_seeds": 1, **LEN, **kw})


def _tp(f, **kw):
    return railjax.tuning_problem(f.p, **{"n_seeds": 1, "n_validation_seeds": 1, **LEN, **kw})


def _key():
    return jax.random.key(0)


def _sample(sigma=1e-3, key=None, **kw):
    kw = {"length_m": 120.0, "dx_m": 0.25, **kw}
    return railjax.sample_alignment(_key() if key is None else key, sigma, **kw)


# (id, call, error, what the message must name)
CASES = [
    # simulate: one speed, one car, one track
    ("sim-speed-list", lambda f: _sim(f, [100.0, 200.0]), ConfigError, "speed_kmh takes one"),
    ("sim-speed-tuple1", lambda f: _sim(f, (200.0,)), ConfigError, "speed_kmh takes one"),
    ("sim-speed-array1", lambda f: _sim(f, np.array([200.0])), ConfigError, "speed_kmh takes one"),
    ("sim-speed-str", lambda f: _sim(f, "200"), ConfigError, "speed_kmh must be a number"),
    ("sim-speed-bool", lambda f: _sim(f, True), ConfigError, "speed_kmh must be a number"),
    ("sim-speed-none", lambda f: _sim(f, None), ConfigError, "speed_kmh must be a number"),
    ("sim-speed-nan", lambda f: _sim(f, math.nan), ConfigError, "speed_kmh = nan"),
    ("sim-speed-neg", lambda f: _sim(f, -200.0), ConfigError, "speed_kmh = -200"),
    ("sim-params-dict", lambda f: railjax.simulate({"c_yc": 1e4}, f.track, 200.0, **LEN),
     ParameterError, "params must be a VehicleParams"),
    ("sim-params-name", lambda f: railjax.simulate("dumitriu2016", f.track, 200.0, **LEN),
     ParameterError, "railjax.load_preset"),
    ("sim-swapped", lambda f: railjax.simulate(f.track, f.p, 200.0, **LEN), ParameterError,
     "params must be a VehicleParams (railjax.load_preset()), got a Track"),
    ("sim-params-batch", lambda f: railjax.simulate(f.batched_p, f.track, 200.0, **LEN),
     ParameterError, "params must be one car, but parameter c_yc"),
    ("sim-track-array", lambda f: railjax.simulate(f.p, np.zeros(N), 200.0, **LEN), ConfigError,
     "track must be a Track"),
    ("sim-track-list", lambda f: railjax.simulate(f.p, [0.0] * N, 200.0, **LEN), ConfigError,
     "track must be a Track"),
    ("sim-track-spec", lambda f: railjax.simulate(f.p, railjax.TrackSpec(), 200.0, **LEN),
     ConfigError, "track must be a Track"),
    ("sim-track-batch", lambda f: railjax.simulate(f.p, f.batched_track, 200.0, **LEN),
     ConfigError, "track must be one track"),
    ("sim-y0-nan", lambda f: _sim(f, initial_state=np.full(38, np.nan)), ConfigError,
     "initial_state must be finite"),
    ("sim-y0-str", lambda f: _sim(f, initial_state=["0"] * 38), ConfigError,
     "initial_state must be numbers"),
    ("sim-y0-shape", lambda f: _sim(f, initial_state=np.zeros((2, 38))), ConfigError,
     "initial_state must have shape (38,)"),
    ("sim-length-list", lambda f: _sim(f, length_m=[8.0]), ConfigError, "length_m takes one"),
    ("sim-length-str", lambda f: _sim(f, length_m="8"), ConfigError, "length_m must be a number"),
    ("sim-assess-str", lambda f: _sim(f, assess="yes"), ConfigError, "assess must be True"),
    # RunConfig and TrackSpec: one number per field
    ("cfg-length-array", lambda f: railjax.RunConfig(length_m=np.array([8.0, 9.0])), ConfigError,
     "length_m takes one"),
    ("cfg-rate-str", lambda f: railjax.RunConfig(save_rate_hz="100"), ConfigError,
     "save_rate_hz must be a number"),
    ("cfg-options-str", lambda f: railjax.RunConfig(options="polach"), ConfigError,
     "options must be a ModelOptions"),
    ("spec-dx-str", lambda f: railjax.TrackSpec(dx_m="0.25"), TrackError,
     "TrackSpec.dx_m must be a number"),
    ("spec-dx-list", lambda f: railjax.TrackSpec(dx_m=[0.25]), TrackError,
     "TrackSpec.dx_m takes one"),
    ("spec-gaussian-str", lambda f: railjax.TrackSpec(gaussian="no"), TrackError,
     "TrackSpec.gaussian must be True"),
    # sweep: sequences of numbers, one car
    ("sweep-speeds-str", lambda f: _sweep(f, speeds_kmh="200"), ConfigError,
     "speeds_kmh must be numbers"),
    ("sweep-speeds-strs", lambda f: _sweep(f, speeds_kmh=["200"]), ConfigError,
     "speeds_kmh must be numbers"),
    ("sweep-speeds-bool", lambda f: _sweep(f, speeds_kmh=[True, 200.0]), ConfigError,
     "speeds_kmh must be numbers"),
    ("sweep-speeds-2d", lambda f: _sweep(f, speeds_kmh=[[150.0, 200.0]]), ConfigError,
     "speeds_kmh must be a scalar or a 1-D"),
    ("sweep-sigmas-str", lambda f: _sweep(f, sigmas_m="0.001"), ConfigError,
     "sigmas_m must be numbers"),
    ("sweep-sigmas-bool", lambda f: _sweep(f, sigmas_m=[True]), ConfigError,
     "sigmas_m must be numbers"),
    ("sweep-vmax-str", lambda f: _sweep(f, vmax_kmh="200"), ConfigError,
     "vmax_kmh must be a number"),
    ("sweep-seeds-list", lambda f: _sweep(f, n_seeds=[4]), ConfigError, "n_seeds"),
    ("sweep-params-batch", lambda f: railjax.sweep(f.batched_p, speeds_kmh=[200.0], **LEN),
     ParameterError, "params must be one car"),
    ("sweep-params-dict", lambda f: railjax.sweep({}, speeds_kmh=[200.0], **LEN), ParameterError,
     "params must be a VehicleParams"),
    ("sweep-vary-strs", lambda f: _sweep(f, vary={"c_yc": ["1e4"]}), ConfigError,
     "vary c_yc: values must be numbers"),
    ("sweep-progress-str", lambda f: _sweep(f, progress="no"), ConfigError,
     "progress must be True"),
    ("sweep-spec-nan", lambda f: _sweep(f, track=railjax.TrackSpec(taper_m=math.nan)), TrackError,
     "taper_m must be a finite number"),
    # modes and critical_speed: one speed, one car, options
    ("modes-speed-list", lambda f: railjax.modes(f.p, [100.0, 200.0]), ConfigError,
     "speed_kmh takes one"),
    ("modes-speed-str", lambda f: railjax.modes(f.p, "200"), ConfigError,
     "speed_kmh must be a number"),
    ("modes-params-batch", lambda f: railjax.modes(f.batched_p, 200.0), ParameterError,
     "params must be one car"),
    ("modes-params-dict", lambda f: railjax.modes({"c_yc": 1.0}, 200.0), ParameterError,
     "params must be a VehicleParams"),
    ("modes-options-str", lambda f: railjax.modes(f.p, 200.0, "kalker"), ConfigError,
     "options must be a ModelOptions"),
    ("crit-vmin-list", lambda f: railjax.critical_speed(f.p, [100.0], 300.0), ConfigError,
     "v_min_kmh takes one"),
    ("crit-vmax-str", lambda f: railjax.critical_speed(f.p, 100.0, "300"), ConfigError,
     "v_max_kmh must be a number"),
    ("crit-vmin-bool", lambda f: railjax.critical_speed(f.p, True, 300.0), ConfigError,
     "v_min_kmh must be a number"),
    ("crit-params-batch", lambda f: railjax.critical_speed(f.batched_p, 100.0, 300.0),
     ParameterError, "params must be one car"),
    # tuning_problem and tune
    ("tp-sigma-list", lambda f: _tp(f, sigma_m=[1e-3]), ConfigError, "sigma_m takes one"),
    ("tp-sigma-str", lambda f: _tp(f, sigma_m="0.001"), ConfigError, "sigma_m must be a number"),
    ("tp-vmax-str", lambda f: _tp(f, vmax_kmh="200"), ConfigError, "vmax_kmh must be a number"),
    ("tp-margin-str", lambda f: _tp(f, critical_margin="1.1"), ConfigError,
     "critical_margin must be a number"),
    ("tp-vcrit-str", lambda f: _tp(f, min_critical_kmh="250"), ConfigError,
     "min_critical_kmh must be a number"),
    ("tp-flange-list", lambda f: _tp(f, flange_weight=[0.0]), ConfigError,
     "flange_weight takes one"),
    ("tp-speeds-strs", lambda f: _tp(f, speeds_kmh=["200"]), ConfigError,
     "speeds_kmh must be numbers"),
    ("tp-bounds-scalar", lambda f: _tp(f, names=("c_yc",), bounds={"c_yc": 5e4}), ConfigError,
     "bounds of c_yc must be a (lo, hi) pair"),
    ("tp-bounds-three", lambda f: _tp(f, names=("c_yc",), bounds={"c_yc": (1e3, 1e5, 1e6)}),
     ConfigError, "bounds of c_yc must be a (lo, hi) pair"),
    ("tp-params-batch", lambda f: railjax.tuning_problem(f.batched_p, **LEN), ParameterError,
     "params must be one car"),
    ("tune-problem-params", lambda f: railjax.tune(f.p), ConfigError,
     "problem must be a TuningProblem"),
    ("tune-check-str", lambda f: railjax.tune(f.problem, check="yes"), ConfigError,
     "check must be True"),
    ("tune-lr-list", lambda f: railjax.tune(f.problem, learning_rate=[0.1]), ConfigError,
     "learning rate"),
    # identify
    ("id-params-batch", lambda f: railjax.identify(f.batched_p, **ID), ParameterError,
     "params must be one car"),
    ("id-params-dict", lambda f: railjax.identify({"c_yc": 1.0}, **ID), ParameterError,
     "params must be a VehicleParams"),
    ("id-start-str", lambda f: railjax.identify(f.p, ["conicity"], start={"conicity": "0.2"},
                                                **ID), ConfigError, "start of conicity"),
    ("id-start-nan", lambda f: railjax.identify(f.p, ["conicity"], start={"conicity": math.nan},
                                                **ID), ConfigError, "start of conicity"),
    ("id-start-stray", lambda f: railjax.identify(f.p, ["conicity"], start={"mu": 0.3}, **ID),
     ConfigError, "start given for parameter(s) not identified: mu"),
    ("id-grid-flat", lambda f: railjax.identify(f.p, band_grid=[1.0, 2.0, 3.0], **ID),
     ConfigError, "band_grid must be"),
    ("id-grid-str", lambda f: railjax.identify(f.p, band_grid=([1.0], ["x"]), **ID), ConfigError,
     "band_grid lambda_max values must be numbers"),
    ("id-grid-band", lambda f: railjax.identify(f.p, band_grid=([30.0], [10.0]), **ID),
     TrackError, "lambda_min < lambda_max"),
    ("id-track", lambda f: railjax.identify(f.p, track=f.track, **ID), ConfigError,
     "track must be a TrackSpec"),
    # load_preset and with_values
    ("preset-list", lambda f: railjax.load_preset(["dumitriu2016"]), PresetError, "name_or_path"),
    ("preset-none", lambda f: railjax.load_preset(None), PresetError, "name_or_path"),
    ("preset-str-value", lambda f: railjax.load_preset(c_yc="2e4"), ParameterError,
     "parameter c_yc: '2e4' is not a number"),
    ("preset-bool-value", lambda f: railjax.load_preset(c_yc=True), ParameterError,
     "parameter c_yc: True is not a number"),
    ("preset-array-value", lambda f: railjax.load_preset(c_yc=np.array([2e4, 3e4])),
     ParameterError, "parameter c_yc takes one value"),
    ("with-negative-entry", lambda f: railjax.with_values(f.p, c_yc=np.array([1e4, -1.0])),
     ParameterError, "parameter c_yc [N s/m] = -1 must be positive"),
    ("with-nan-entry", lambda f: railjax.with_values(f.p, c_yc=[1e4, math.nan]), ParameterError,
     "parameter c_yc [N s/m] must be finite"),
    ("with-zero-entry-jax", lambda f: railjax.with_values(f.p, c_yc=jnp.array([1e4, 0.0])),
     ParameterError, "entry 1"),
    ("with-str-entry", lambda f: railjax.with_values(f.p, c_yc=["1e4"]), ParameterError,
     "parameter c_yc: ['1e4'] is not a number"),
    ("with-bool-entry", lambda f: railjax.with_values(f.p, c_yc=[True, 1e4]), ParameterError,
     "parameter c_yc"),
    ("with-empty", lambda f: railjax.with_values(f.p, c_yc=[]), ParameterError, "parameter c_yc"),
    ("with-batch-invalid", lambda f: railjax.with_values(f.batched_p, k_yc=-1.0), ParameterError,
     "parameter k_yc [N/m] = -1"),
    ("with-dict", lambda f: railjax.with_values({"c_yc": 1.0}, c_yc=1e4), ParameterError,
     "params must be a VehicleParams"),
    ("with-track", lambda f: railjax.with_values(f.track, c_yc=1e4), ParameterError,
     "params must be a VehicleParams (railjax.load_preset()), got a Track"),
    # sample_alignment
    ("sample-int-key", lambda f: _sample(key=0), TrackError, "key must be a JAX random key"),
    ("sample-keys", lambda f: _sample(key=jax.random.split(_key(), 3)), TrackError,
     "key must be one random key"),
    ("sample-sigma-list", lambda f: _sample([1e-3, 2e-3]), TrackError, "sigma_m takes one"),
    ("sample-sigma-str", lambda f: _sample("0.001"), TrackError, "sigma_m must be a number"),
    ("sample-sigma-bool", lambda f: _sample(True), TrackError, "sigma_m must be a number"),
    ("sample-length-str", lambda f: _sample(length_m="120"), TrackError,
     "length_m must be a number"),
    ("sample-length-array", lambda f: _sample(length_m=np.array([120.0])), TrackError,
     "length_m takes one"),
    ("sample-dx-bool", lambda f: _sample(dx_m=True), TrackError, "dx_m must be a number"),
    ("sample-gaussian-str", lambda f: _sample(gaussian="no"), TrackError,
     "gaussian must be True"),
    ("sample-A-negative", lambda f: _sample(None, A=-1.0), TrackError, "A must be positive"),
]  # fmt: skip


@pytest.mark.parametrize("call, error, names", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_wrong_kinds_are_refused_naming_the_argument(f, nothing_runs, call, error, names):
    with pytest.raises(error) as info:
        call(f)
    msg = str(info.value)
    assert names in msg, msg
    assert "\n" not in msg


def test_simulate_refuses_several_speeds_and_says_where_they_go(f, nothing_runs):
    # Before, [100.0, 200.0] silently ran 100 km/h alone.
    with pytest.raises(ConfigError, match=r"railjax\.sweep\(params, speeds_kmh="):
        railjax.simulate(f.p, f.track, [100.0, 200.0])


@pytest.mark.parametrize(
    "value", [200, np.int64(200), np.float32(200.0), np.array(200.0), jnp.asarray(200.0)],
    ids=["int", "np.int64", "np.float32", "0-d np", "0-d jax"],
)  # fmt: skip
def test_other_kinds_of_one_number_are_accepted(value):
    assert check_speed_kmh(value) == 200.0
    assert check_number(value, "x") == 200.0


def test_configs_store_numbers_of_any_kind_as_floats(params):
    plain = railjax.RunConfig(length_m=8.0, lead_in_m=20.0, save_rate_hz=100.0)
    for length, lead in [
        (8, 20),
        (np.float32(8.0), np.int64(20)),
        (np.array(8.0), jnp.asarray(20)),
    ]:
        cfg = railjax.RunConfig(length_m=length, lead_in_m=lead, save_rate_hz=np.float64(100.0))
        assert cfg == plain and hash(cfg) == hash(plain)
        assert type(cfg.length_m) is float and type(cfg.lead_in_m) is float
    spec = railjax.TrackSpec(dx_m=np.float32(0.25), lambda_max_m=np.array(120.0), taper_m=20)
    assert spec == railjax.TrackSpec() and hash(spec) == hash(railjax.TrackSpec())
    assert railjax.TrackSpec(gaussian=np.bool_(True)).gaussian
    # Parameter values of other numeric kinds, and a batch of valid values, still go in.
    assert float(railjax.load_preset(c_yc=np.float32(2e4)).dampers.c_yc) == 2e4
    assert float(railjax.load_preset(c_yc=jnp.asarray(2e4)).dampers.c_yc) == 2e4
    batch = railjax.with_values(params, c_yc=[1e4, 2e4], k_yc=np.array([1e5, 2e5]))
    assert batch.dampers.c_yc.shape == (2,) and batch.dampers.c_yc.dtype == jnp.float64
    assert railjax.with_values(params, c_yc=np.float32(1e4)).dampers.c_yc.shape == ()
    # A scalar where a sequence goes is one element of it.
    np.testing.assert_array_equal(railjax.common.units.check_speeds_kmh(200), [200.0])


def test_sample_alignment_takes_other_kinds_of_numbers():
    plain = _sample(1.1e-3, length_m=100.0)
    other = _sample(np.float64(1.1e-3), key=jax.random.PRNGKey(0), length_m=np.array(100.0),
                    dx_m=jnp.asarray(0.25), taper_m=20)  # fmt: skip
    np.testing.assert_array_equal(np.asarray(plain.values), np.asarray(other.values))


def test_simulate_runs_numpy_scalars_as_floats(params):
    tr = railjax.sample_alignment(_key(), 1.1e-3, length_m=120.0, dx_m=0.25)
    want = railjax.simulate(params, tr, 200.0, length_m=8.0, lead_in_m=20.0)
    got = railjax.simulate(params, tr, np.float32(200.0), length_m=np.array(8.0),
                           lead_in_m=np.int64(20), initial_state=[0.0] * 38)  # fmt: skip
    assert got.speed_kmh == 200.0 and got.plan == want.plan
    for a, b in zip(jax.tree_util.tree_leaves(want.metrics), jax.tree_util.tree_leaves(got.metrics),
                    strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b)


# --- railjax track: what it writes, its loader reads -------------------------------------------


def _run(capsys, argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def test_track_writes_only_what_its_loader_reads(tmp_path, capsys):
    out, png = tmp_path / "big.csv", tmp_path / "big.png"
    # A 20 mm D1 level reaches 0.15 m over the whole band: beyond the loader's 0.1 m.
    rc, stdout, err = _run(capsys, ["track", "--sigma-mm", "20", "--length-m", "300", "--out", out,
                                    "--plot", png])  # fmt: skip
    assert rc == 2 and stdout == "" and not out.exists() and not png.exists()
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("railjax: error: --out: implausible alignment")
    assert "--sigma-mm" in lines[0]
    # Without --out the same track is only reported.
    rc, stdout, err = _run(capsys, ["track", "--sigma-mm", "20", "--length-m", "300", "--json"])
    assert rc == 0, err
    # What it does write, --from-csv reads back.
    ok = tmp_path / "ok.csv"
    rc, _, err = _run(capsys, ["track", "--sigma-mm", "10", "--length-m", "300", "--out", ok])
    assert rc == 0 and ok.exists(), err
    rc, _, err = _run(capsys, ["track", "--from-csv", ok, "--json"])
    assert rc == 0, err


def test_one_magnitude_rule_for_the_reader_and_the_writers(tmp_path):
    x = np.arange(8) * 0.25
    for peak, refused in [(0.9 * MAX_PLAUSIBLE_ALIGNMENT_M, False),
                          (1.5 * MAX_PLAUSIBLE_ALIGNMENT_M, True)]:  # fmt: skip
        values = peak * np.sin(np.pi * x / x[-1])
        values[3] = peak
        track = Track(values, np.zeros_like(values), 0.25)
        steps = [
            (track_from_samples, (x, values), {"dx_m": 0.25}),
            (track_files.check_saveable, (track,), {}),
            (track_files.save_alignment, (tmp_path / "t.csv", track), {}),
        ]
        for step, args, kwargs in steps:
            if refused:
                with pytest.raises(TrackError, match="implausible alignment magnitude"):
                    step(*args, **kwargs)
            else:
                step(*args, **kwargs)
