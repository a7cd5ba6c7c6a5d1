"""The exponential integrator ``RunConfig(integrator="etdrk4")``: operators, accuracy, stability."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import expm

import railjax
from railjax.common.errors import ConfigError
from railjax.common.units import kmh_to_ms
from railjax.model.dynamics import prepare
from railjax.model.linearise import jacobian_si
from railjax.model.options import ModelOptions
from railjax.model.spectrum import quality_sigma
from railjax.model.track import sample_alignment
from railjax.model.trackspec import TrackSpec
from railjax.solve.integrate import exponential_operators, integrate
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.reference import simulate_adaptive
from railjax.solve.simulate import simulate
from railjax.solve.step import default_step_m, stable_step_m


def _track(seed, length_m, sigma=1.1e-3):
    return sample_alignment(jax.random.key(seed), sigma, length_m=max(length_m, 70.0), dx_m=0.25)


@pytest.mark.parametrize("speed_kmh", [20.0, 100.0, 200.0])
def test_operators_match_scipy_expm_of_the_augmented_matrix(params, speed_kmh):
    # phi_k(hL) from the exponential of [[hL, I, 0, 0], [0, 0, I, 0], ...] (Al-Mohy & Higham).
    speed = kmh_to_ms(speed_kmh)
    lin = np.asarray(jax.jit(jacobian_si, static_argnums=2)(prepare(params), speed, ModelOptions()))
    h, n = 0.25 / speed, lin.shape[0]
    big = np.zeros((4 * n, 4 * n))
    big[:n, :n] = h * lin
    for i in range(3):
        big[i * n : (i + 1) * n, (i + 1) * n : (i + 2) * n] = np.eye(n)
    e = expm(big)
    phi = [e[:n, i * n : (i + 1) * n] for i in range(4)]
    half = expm(np.block([[h * lin / 2, np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]]))
    want = {
        "E": phi[0],
        "E2": half[:n, :n],
        "P1h": half[:n, n:],
        "F1": phi[1] - 3 * phi[2] + 4 * phi[3],
        "F2": phi[2] - 2 * phi[3],
        "F3": 4 * phi[3] - phi[2],
    }
    got = jax.jit(exponential_operators)(jnp.asarray(lin), h)
    for name, ref in want.items():
        err = np.abs(np.asarray(got[name]) - ref).max() / np.abs(ref).max()
        assert err < 1e-12, (name, err)  # measured <= 8e-14


def test_accuracy_against_dopri8_at_a_step_rk4_cannot_take(params):
    # 0.25 m at 100 km/h: four times RK4's default (62.5 mm), three times its stability bound.
    speed, lead, length = 100.0, 100.0, 150.0
    with pytest.raises(ConfigError, match="unstable"):
        make_plan(RunConfig(length_m=length, lead_in_m=lead, step_m=0.25), params, speed)
    track = sample_alignment(
        jax.random.key(1), quality_sigma("QN2", 200.0), length_m=lead + length + 20, dx_m=0.25
    )
    run = simulate(
        params, track, speed, length_m=length, lead_in_m=lead, save_spacing_m=0.25,
        integrator="etdrk4",
    )  # fmt: skip
    assert run.plan.step_m == 0.25
    ref = simulate_adaptive(params, track, speed, run.series.time, rtol=1e-10, atol=1e-13)
    mask = ref.distance >= lead
    a, r = np.asarray(run.series.acc)[mask], np.asarray(ref.acc)[mask]
    e_max = np.abs(np.abs(a).max(0) / np.abs(r).max(0) - 1).max()
    e_rms = np.abs(np.sqrt((a**2).mean(0) / (r**2).mean(0)) - 1).max()
    assert max(e_max, e_rms) < 1e-3, (e_max, e_rms)


def test_vmap_equals_the_loop(params):
    config = RunConfig(length_m=10.0, lead_in_m=25.0, integrator="etdrk4")
    plan = make_plan(config, params, 120.0)
    assert plan.step_m == 0.25 and plan.integrator == "etdrk4"
    tracks = [_track(s, plan.track_length_m) for s in (3, 4)]
    speeds = jnp.array([120.0, 190.0])
    model = prepare(params)
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *tracks)
    batched, _ = jax.jit(jax.vmap(lambda tr, v: integrate(plan, model, tr, v)))(stacked, speeds)
    run = jax.jit(integrate, static_argnames="plan")
    for i, tr in enumerate(tracks):
        single, _ = run(plan, model, tr, speeds[i])
        np.testing.assert_allclose(batched.acc_rms[i], single.acc_rms, rtol=1e-11)
        np.testing.assert_allclose(batched.u_max[i], single.u_max, rtol=1e-11)


def test_members_of_one_speed_share_the_operators_and_get_their_own_results(params):
    """The sweep's chunk makes the operators once for members of one speed (shared_speed): the
    results are each member's own run with operators made per member."""
    from railjax.solve.simulate import sweep_chunk

    config = RunConfig(length_m=30.0, lead_in_m=25.0, integrator="etdrk4")
    plan = make_plan(config, params, 120.0)
    spec, model = TrackSpec(taper_m=5.0), prepare(params)
    seeds, sigmas, speeds = jnp.array([3, 4]), jnp.full(2, 1.5e-3), jnp.full(2, 120.0)
    shared, _ = sweep_chunk(plan, spec, model, seeds, sigmas, speeds, shared_speed=True)
    run = jax.jit(integrate, static_argnames="plan")
    for i in range(2):
        track = spec.sample(jax.random.key(seeds[i]), sigmas[i], plan.track_length_m)
        single, _ = run(plan, model, track, speeds[i])
        np.testing.assert_allclose(shared.acc_rms[i], single.acc_rms, rtol=1e-12)
        np.testing.assert_allclose(shared.u_max[i], single.u_max, rtol=1e-12)


def test_gradient_matches_central_differences(params):
    # d(rms floor acceleration)/d(lateral secondary damping), through the Jacobian, the
    # phi-functions and the time loop; smoothed flange so that the function is smooth.
    options = ModelOptions(flange="smooth")
    config = RunConfig(length_m=20.0, lead_in_m=30.0, integrator="etdrk4", options=options)
    plan = make_plan(config, params, 110.0)
    track = _track(7, plan.track_length_m, sigma=2e-3)

    def f(c_yc):
        model = prepare(railjax.with_values(params, c_yc=c_yc))
        return integrate(plan, model, track, 110.0)[0].acc_rms[0]

    c0, dc = 15.2e3, 15.0
    grad = float(jax.jit(jax.grad(f))(c0))
    fd = (float(jax.jit(f)(c0 + dc)) - float(jax.jit(f)(c0 - dc))) / (2 * dc)
    assert grad != 0.0 and np.isfinite(grad)
    assert abs(grad - fd) <= 1e-5 * abs(fd), (grad, fd)


def test_unstable_step_is_refused_with_the_bound(params):
    limit = stable_step_m(params, 60.0, "etdrk4")
    assert 0.1 < limit < 0.25  # flange spring: 2.5 speed / sqrt(k_yr / m_w)
    with pytest.raises(ConfigError, match=r"unstable at 60 km/h for integrator 'etdrk4'"):
        make_plan(RunConfig(step_m=0.25, integrator="etdrk4"), params, 60.0)
    # The default halves the step instead; the bound grows as the speed (RK4's as its square).
    assert default_step_m(params, 60.0, "etdrk4") == 0.125
    assert default_step_m(params, 100.0, "etdrk4") == 0.25
    assert default_step_m(params, 100.0) == 0.0625
    with pytest.raises(ConfigError, match="integrator must be one of rk4, etdrk4"):
        RunConfig(integrator="lawson4")


def test_cli_simulate_runs_with_the_exponential_integrator(capsys, tmp_path):
    import xarray as xr

    from railjax.cli import main

    nc = tmp_path / "etdrk4.nc"
    argv = ["simulate", "--integrator", "etdrk4", "--speed-kmh", "100", "--seeds", "1",
            "--length-m", "10", "--no-series", "--json", "--out", str(nc)]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"][0]["n_seeds"] == 1
    with xr.open_dataset(nc) as ds:  # the file's settings name the integrator that ran
        assert "etdrk4" in json.dumps({k: str(v) for k, v in ds.attrs.items()})
    with pytest.raises(SystemExit) as exc:  # argparse's own refusal of a bad choice
        main(["simulate", "--integrator", "rk5"])
    assert exc.value.code == 2
