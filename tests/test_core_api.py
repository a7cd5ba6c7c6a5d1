"""The public differentiable core: no hidden retraces, vmap = loop, RK4's order, bounded memory.

Every claim docs/api.md makes about the core goes through public functions here: ``integrate``,
``simulate``, ``sweep``, ``simulate_adaptive``, ``modes`` and ``rk4_step``. The gradient of a
Monte Carlo objective against finite differences is docs/api.md's own snippet (``test_readme.py``).
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import expm
from tracing import traces

import railjax
from railjax.common.units import kmh_to_ms
from railjax.model.dynamics import prepare
from railjax.model.options import ModelOptions
from railjax.model.track import Track, sample_alignment
from railjax.model.trackspec import TrackSpec
from railjax.solve.integrate import integrate, rk4_step
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.reference import simulate_adaptive
from railjax.solve.simulate import simulate
from railjax.solve.sweep import sweep


def _track(seed, length_m, sigma=1.1e-3):
    # At least 70 m: the synthesis measures the level on 50 m after its 20 m taper.
    length_m = max(length_m, 70.0)
    return sample_alignment(jax.random.key(seed), sigma, length_m=length_m, dx_m=0.25)


# --- gradients ----------------------------------------------------------------------------------


def test_vmap_of_integrate_equals_the_loop(params):
    plan = make_plan(RunConfig(length_m=10.0, lead_in_m=25.0), params, 120.0)
    tracks = [_track(s, plan.track_length_m) for s in (3, 4)]
    speeds = jnp.array([120.0, 190.0])
    model = prepare(params)
    run = jax.jit(integrate, static_argnames="plan")
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *tracks)
    batched, _ = jax.jit(jax.vmap(lambda tr, v: integrate(plan, model, tr, v)))(stacked, speeds)
    for i, tr in enumerate(tracks):
        single, _ = run(plan, model, tr, speeds[i])
        # Separately compiled programs (vmapped vs single) round differently: ~1e-14 measured.
        np.testing.assert_allclose(batched.acc_rms[i], single.acc_rms, rtol=1e-11)
        np.testing.assert_allclose(batched.u_max[i], single.u_max, rtol=1e-11)


# --- no hidden recompiles ------------------------------------------------------------------------


def test_simulate_never_retraces_for_new_speed_track_or_parameters(params):
    cfg = RunConfig(length_m=7.0, lead_in_m=25.0, save_spacing_m=0.5)
    track = _track(5, 60.0)
    with traces() as first:
        simulate(params, track, 150.0, cfg)
    assert first.count("integrate") == 1  # the probe sees a trace when there is one
    with traces() as later:
        # Speeds with the same default step (0.125 m from 124 to 175 km/h) share the program.
        simulate(params, track, 135.0, cfg)
        simulate(params, _track(6, 60.0), 170.0, cfg)
        simulate(railjax.with_values(params, c_yc=9e3, conicity=0.2), track, 150.0, cfg)
        simulate(params, track, 150.0, cfg, initial_state=jnp.full(38, 1e-6))
    assert "integrate" not in later


def test_sweep_never_retraces_for_new_speeds_seeds_or_parameters(params):
    kw = dict(config=RunConfig(length_m=22.0, lead_in_m=25.0), track=TrackSpec(taper_m=5.0))
    with traces() as first:
        sweep(params, speeds_kmh=[100.0, 200.0], n_seeds=2, **kw)
    assert first.count("sweep_members") == 1
    with traces() as later:
        # Lowest speeds with the same default step as 100 km/h (62.5 mm from 88 to 101 km/h).
        sweep(params, speeds_kmh=[98.0, 180.0], n_seeds=2, seed0=7, **kw)
        sweep(railjax.with_values(params, k_yc=2e5), speeds_kmh=[90.0, 250.0], n_seeds=2, **kw)
        sweep(params, speeds_kmh=[95.0], sigmas_m=[1e-3, 2e-3], n_seeds=2, **kw)
    assert "sweep_members" not in later


def test_simulate_adaptive_never_retraces(params):
    track = _track(7, 60.0)
    times = np.linspace(0.0, 0.2, 5)
    with traces() as first:
        simulate_adaptive(params, track, 150.0, times, rtol=1e-6, atol=1e-9)
    assert first.count("_adaptive_states") == 1
    with traces() as later:
        simulate_adaptive(params, _track(8, 60.0), 110.0, times, rtol=1e-6, atol=1e-9)
        p2 = railjax.with_values(params, c_yc=9e3)
        simulate_adaptive(p2, track, 150.0, times * 1.1, rtol=1e-6, atol=1e-9)
    assert "_adaptive_states" not in later and "_outputs" not in later


def test_modes_never_retrace_for_new_speed_or_parameters(params):
    from railjax.analysis.modes import modes

    # Options no other test uses, so that the first call must compile (the probe works).
    options = ModelOptions(creep_law="kalker", normal_load_passes=1)
    with traces() as first:
        modes(params, 100.0, options)
    assert first.count("_spectra_jit") == 1
    with traces() as later:
        modes(params, 177.0, options)
        modes(railjax.with_values(params, conicity=0.25, c_xc=40e3), 230.0, options)
    assert "_spectra_jit" not in later


# --- one owner per quantity ----------------------------------------------------------------------


def test_adaptive_wheel_forces_add_up_to_the_guiding_force_in_flange_contact(params):
    # A 14 mm isolated defect drives the leading wheelset into the flange; the per-wheel lateral
    # forces of the reference solver (tread plus flange) must then add up to Y1 + Y2 - Y_flange.
    x = np.arange(401) * 0.25
    bump = 0.014 * np.exp(-(((x - 40.0) / 6.0) ** 2))
    track = Track(jnp.asarray(bump), jnp.asarray(np.gradient(bump, 0.25)), jnp.asarray(0.25))
    times = np.linspace(0.0, 55.0 / kmh_to_ms(120.0), 300)
    s = simulate_adaptive(params, track, 120.0, times, rtol=1e-7, atol=1e-10)
    contact = np.abs(s.u) > 0.5 * float(params.track.clearance)
    assert contact.any()
    np.testing.assert_allclose(s.y.sum(-1)[contact], s.sum_y[contact], rtol=1e-12, atol=1e-6)
    # Non-trivial: the flange carries tens of kN there (k_yr 100 MN/m beyond the clearance).
    overlap = np.abs(s.u) - 0.5 * float(params.track.clearance)
    assert float(params.track.k_yr) * overlap.max() > 1e4


# --- numerics ------------------------------------------------------------------------------------


def test_rk4_has_fourth_order_on_a_linear_oscillator():
    a = jnp.array([[0.0, 1.0], [-((2 * np.pi * 1.3) ** 2), -0.8]])  # 1.3 Hz, lightly damped
    y0 = jnp.array([1.0, 0.0])
    t_end = 2.0
    exact = expm(np.asarray(a) * t_end) @ np.asarray(y0)

    def solve(n):
        dt = t_end / n

        def body(y, k):
            return rk4_step(lambda t, y: a @ y, k * dt, y, dt)[0], None

        return jax.lax.scan(body, y0, jnp.arange(n))[0]

    errors = [np.abs(np.asarray(solve(n)) - exact).max() for n in (200, 400, 800, 1600)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Asymptotic order 4, approached from above: measured 4.053, 4.028, 4.014.
    assert np.all(np.abs(orders - 4.0) < 0.06) and orders[-1] < orders[0], orders


def test_reverse_mode_memory_grows_as_sqrt_of_the_steps(params):
    # Checkpointed segments of ~sqrt(N) steps: 4x the steps must cost ~2x the temporary memory of
    # a reverse-mode gradient (XLA's own accounting of the compiled program), not 4x.
    track = _track(9, 420.0)

    def grad_temp_bytes(length_m):
        # The lightest model (linear Kalker, one load pass): the memory layout is the
        # integrator's, whatever the creep law, and it compiles in a fraction of the time.
        cheap = ModelOptions(creep_law="kalker", normal_load_passes=0)
        config = RunConfig(length_m=length_m, lead_in_m=10.0, options=cheap)
        plan = make_plan(config, params, 200.0)

        def f(c_yc):
            model = prepare(railjax.with_values(params, c_yc=c_yc))
            return integrate(plan, model, track, 200.0)[0].acc_rms[0]

        compiled = jax.jit(jax.grad(f)).lower(15.2e3).compile()
        return plan.n_steps, compiled.memory_analysis().temp_size_in_bytes

    n1, m1 = grad_temp_bytes(90.0)
    n2, m2 = grad_temp_bytes(390.0)
    assert n2 == 4 * n1
    # Measured 1.91x (447 kB -> 853 kB); memory linear in the steps would give 4x.
    assert m2 / m1 < 2.6, (m1, m2)


# --- import and float64 --------------------------------------------------------------------------


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )


def test_import_changes_nothing_and_drivers_ask_for_float64():
    code = (
        "import os, jax; flags = os.environ.get('XLA_FLAGS'); import railjax\n"
        "assert os.environ.get('XLA_FLAGS') == flags and not jax.config.jax_enable_x64\n"
        "try:\n    railjax.load_preset()\nexcept railjax.ConfigError as e:\n    print(e)\n"
    )
    out = _python(code)
    assert out.returncode == 0, out.stderr
    assert "railjax.configure()" in out.stdout


def test_importing_every_module_leaves_the_device_count_to_configure():
    # No module may create a JAX array at import: that would start JAX's backends, and the
    # host-device count could no longer be set (sweeps would silently stay on one core).
    code = (
        "import pkgutil, importlib, warnings, railjax\n"
        "for m in pkgutil.walk_packages(railjax.__path__, 'railjax.'):\n"
        "    importlib.import_module(m.name)\n"
        "with warnings.catch_warnings():\n"
        "    warnings.simplefilter('error')\n"
        "    print(railjax.configure(host_devices=2).devices)\n"
    )
    out = _python(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2"]


def test_configure_after_jax_started_warns_and_keeps_one_device():
    code = (
        "import warnings, jax, jax.numpy as jnp; jnp.ones(1).block_until_ready()\n"
        "import railjax\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always'); info = railjax.configure(host_devices=2)\n"
        "print(len(w), info.devices, info.float64, str(w[0].message))\n"
    )
    out = _python(code)
    assert out.returncode == 0, out.stderr
    n_warnings, devices, float64, *message = out.stdout.split()
    assert (n_warnings, devices, float64) == ("1", "1", "True")
    assert "before any JAX computation" in " ".join(message)


def test_sweep_on_one_device_of_several_cores_warns():
    # No configure(host_devices=...): a sweep on one device of a host with several cores must say
    # so, once, pointing at the caller; on a one-core host there is nothing to say. The core
    # count is the child's os.cpu_count, set here, so both cases run on any machine.
    code = (
        "import json, os, warnings, jax, railjax\n"
        "os.environ.pop('RAILJAX_HOST_DEVICES', None); railjax.configure()\n"
        "from railjax import RunConfig, TrackSpec, sweep\n"
        "from railjax.solve import simulate\n"
        "def run(cores):\n"
        "    os.cpu_count = lambda: cores\n"
        "    with warnings.catch_warnings(record=True) as w:\n"
        "        warnings.simplefilter('always')\n"
        "        sweep(railjax.load_preset(), speeds_kmh=[150.0], n_seeds=1,\n"
        "              track=TrackSpec(taper_m=5.0), config=RunConfig(length_m=40.0,\n"
        "              lead_in_m=10.0, options=railjax.ModelOptions(creep_law='kalker',\n"
        "              normal_load_passes=0)))\n"
        "    return [[x.category.__name__, str(x.message), x.filename] for x in w]\n"
        "out = {'devices': jax.local_device_count(), 'eight': run(8), 'again': run(8)}\n"
        "simulate.warn_single_device.cache_clear()\n"
        "out['one'] = run(1)\n"
        "print(json.dumps(out))\n"
    )
    out = _python(code)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["devices"] == 1
    [(category, message, filename)] = res["eight"]
    assert category == "RuntimeWarning" and filename == "<string>"  # the sweep's caller
    assert message.startswith("railjax sweeps run on 1 of 8 cores")
    assert "railjax.configure(host_devices='all')" in message
    assert res["again"] == [] and res["one"] == []  # once per process; one core: silent


def _run_configured(code: str, base: dict, runs: dict) -> dict:
    """``{name: JSON printed}`` of ``code`` run in a new process per ``name: (env, kwargs)``."""
    seen = {}
    for name, (extra, kwargs) in runs.items():
        out = subprocess.run([sys.executable, "-c", code, repr(kwargs)], env={**base, **extra},
                             capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
        assert out.returncode == 0, out.stderr
        seen[name] = json.loads(out.stdout)
    return seen


def test_configure_takes_the_cache_directory_from_the_environment(tmp_path):
    # RAILJAX_CACHE_DIR gives a script or notebook (configure() without cache_dir) the cache the
    # command lines use; RAILJAX_NO_CACHE or cache_dir=False wins; neither set: no cache.
    # Programs compiled then land in that directory.
    code = (
        "import json, jax, jax.numpy as jnp, railjax\n"
        "import sys; info = railjax.configure(**eval(sys.argv[1]))\n"
        "jax.jit(lambda x: jnp.sin(x) * 2.0)(jnp.ones(3)).block_until_ready()\n"
        "print(json.dumps(info.cache_dir))\n"
    )
    cache = tmp_path / "xla"
    ours = ("RAILJAX_CACHE_DIR", "RAILJAX_NO_CACHE", "JAX_COMPILATION_CACHE_DIR")
    base = {k: v for k, v in os.environ.items() if k not in ours}
    off = {"RAILJAX_CACHE_DIR": str(tmp_path / "off")}
    runs = {"given": ({"RAILJAX_CACHE_DIR": str(cache)}, {}),
            "off": ({**off, "RAILJAX_NO_CACHE": "1"}, {}),
            "refused": (off, {"cache_dir": False}),  # what --no-cache passes
            "unset": ({}, {})}  # fmt: skip
    seen = _run_configured(code, base, runs)
    assert seen == {"given": str(cache), "off": None, "refused": None, "unset": None}
    assert any(cache.iterdir()) and not (tmp_path / "off").exists()
    for bad in (True, 5, ["dir"]):
        with pytest.raises(railjax.ConfigError, match="cache_dir must be a directory, None or"):
            railjax.configure(cache_dir=bad)


def test_compile_mode_sets_the_xla_flags_before_start_up_and_keeps_the_arithmetic(tmp_path):
    # "fast" adds FAST_COMPILE_FLAGS to XLA_FLAGS (the user's own flags kept), from the argument
    # or RAILJAX_COMPILE_MODE, before JAX starts; XLA then emits other code (its optimised HLO
    # differs) computing the same vector field to rounding. After start-up: a warning, no change.
    # The runs share one compilation cache: the optimized run does not load the fast program,
    # the env run (the same flags as the fast run, the mode from the environment) does.
    code = (
        "import json, os, sys, warnings, jax, jax.numpy as jnp, numpy as np, railjax\n"
        "from railjax.model.dynamics import state_derivative\n"
        "from railjax.model.track import track_from_samples\n"
        "info = railjax.configure(**eval(sys.argv[1]))\n"
        "p, x = railjax.load_preset(), np.arange(0.0, 20.0, 0.25)\n"
        "tr = track_from_samples(x, 2e-3 * np.sin(x), dx_m=0.25)\n"
        "y = jnp.asarray(np.random.default_rng(0).normal(size=38) * 1e-3)\n"
        "f = jax.jit(lambda y: state_derivative(p, y, 0.1, tr, 55.0))\n"
        "dy = f(y)\n"
        "with warnings.catch_warnings(record=True) as late:\n"
        "    warnings.simplefilter('always')\n"
        "    again = railjax.configure(compile_mode='optimized' if info.compile_mode == 'fast'"
        " else 'fast')\n"
        "print(json.dumps({'mode': info.compile_mode, 'flags': os.environ['XLA_FLAGS'],"
        " 'dy': np.asarray(dy).tolist(), 'hlo': f.lower(y).compile().as_text().count('fusion'),"
        " 'late': [str(w.message) for w in late], 'after': again.compile_mode}))\n"
    )
    ours = ("RAILJAX_COMPILE_MODE", "XLA_FLAGS")
    base = {k: v for k, v in os.environ.items() if k not in ours}
    base["RAILJAX_CACHE_DIR"] = str(tmp_path / "xla")
    user = "--xla_cpu_enable_fast_min_max=false"
    runs = {"fast": ({"XLA_FLAGS": user}, {"compile_mode": "fast"}),
            "env": ({"XLA_FLAGS": user, "RAILJAX_COMPILE_MODE": "fast"}, {}),
            "optimized": ({"XLA_FLAGS": user, "RAILJAX_COMPILE_MODE": "fast"},
                          {"compile_mode": "optimized"})}  # fmt: skip
    seen = _run_configured(code, base, runs)
    fast, optimized = seen["fast"], seen["optimized"]
    assert fast["mode"] == seen["env"]["mode"] == "fast" and optimized["mode"] == "optimized"
    assert fast["flags"].split() == [user, *railjax.runtime.FAST_COMPILE_FLAGS]
    assert seen["env"]["flags"] == fast["flags"] and seen["env"]["hlo"] == fast["hlo"]
    assert optimized["flags"] == user
    assert fast["hlo"] != optimized["hlo"]  # the flags reached XLA, and key the cache
    np.testing.assert_allclose(fast["dy"], optimized["dy"], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(optimized["dy"])) > 1e-3  # a state that exercises the model
    for res in seen.values():
        [message] = res["late"]
        assert "came after JAX started its backends" in message and res["after"] == res["mode"]
    with pytest.raises(railjax.ConfigError, match="compile_mode must be 'optimized' or 'fast'"):
        railjax.configure(compile_mode="quick")
