"""The vector field: equilibrium, mirror symmetry, force balance, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import railjax
from railjax import conventions as cv
from railjax.dynamics import (
    evaluate_model,
    floor_acceleration,
    make_vector_field,
    prepare,
    state_derivative,
)
from railjax.engine import simulate
from railjax.options import ModelOptions
from railjax.track import Track, sample_alignment

SPEED = jnp.asarray(160.0 / 3.6)


@pytest.fixture(scope="module")
def track():
    return sample_alignment(jax.random.key(5), 1.1e-3, length_m=200.0, dx_m=0.25)


def _state(seed, scale=1e-3):
    rng = np.random.default_rng(seed)
    y = rng.normal(size=cv.N_STATE) * scale
    y[2 * cv.N_Q :] *= 0.1  # spin perturbations [rad/s]
    return jnp.asarray(y)


def _mirror(y):
    # y -> -y mirrors every lateral, roll and yaw coordinate; the spin perturbation is unchanged.
    return jnp.concatenate([-y[: 2 * cv.N_Q], y[2 * cv.N_Q :]])


def test_centred_state_at_rest_is_an_equilibrium(params):
    zero = Track(jnp.zeros(101), jnp.zeros(101), jnp.asarray(0.25))
    for law in ("polach", "kalker"):
        d = state_derivative(params, jnp.zeros(cv.N_STATE), 1.0, zero, SPEED, ModelOptions(law))
        # Opposite spin-creep forces of the two wheels (~kN) cancel to round-off.
        assert np.abs(np.asarray(d)).max() < 1e-12


@pytest.mark.parametrize("law", ["polach", "kalker"])
def test_mirrored_state_and_track_give_mirrored_derivative(params, track, law):
    opts = ModelOptions(creep_law=law)
    mirrored = Track(-track.values, -track.slopes, track.dx, track.taper_m)
    for seed in range(3):
        y = _state(seed)
        d = state_derivative(params, y, 2.0, track, SPEED, opts)
        dm = state_derivative(params, _mirror(y), 2.0, mirrored, SPEED, opts)
        scale = np.abs(np.asarray(d)).max()
        np.testing.assert_allclose(np.asarray(dm), np.asarray(_mirror(d)), atol=1e-11 * scale)


def test_equations_of_motion_balance(params, track):
    # M ddq + C_s dq + (K_s + K_g) q equals the generalised contact and gyroscopic forces, which
    # act on the wheelset rows only: the carbody and bogie rows must balance to round-off.
    model = prepare(params)
    y = _state(7)
    ev = evaluate_model(model, track, SPEED, 2.0, y)
    q, dq = y[: cv.N_Q], y[cv.N_Q : 2 * cv.N_Q]
    m = model.matrices
    residual = m.mass * ev.ddq + m.damping @ dq + model.stiffness_total @ q
    body_rows = np.arange(9)
    scale = np.abs(np.asarray(model.stiffness_total @ q)).max()
    assert np.abs(np.asarray(residual)[body_rows]).max() < 1e-9 * scale
    np.testing.assert_allclose(
        np.asarray(residual)[list(cv.I_Y_W)], np.asarray(ev.forces.lateral), rtol=1e-9
    )


def test_floor_acceleration_lever_arms(params):
    ddq = jnp.zeros(cv.N_Q).at[cv.I_YAW_C].set(1.0).at[cv.I_ROLL_C].set(2.0)
    a = np.asarray(floor_acceleration(params, ddq))
    a_c, h_f = float(params.geometry.a_c), float(params.geometry.h_floor)
    np.testing.assert_allclose(a, [2 * h_f, a_c + 2 * h_f, -a_c + 2 * h_f])
    q = jnp.zeros(cv.N_Q).at[cv.I_ROLL_C].set(0.01)
    ag = np.asarray(floor_acceleration(params, jnp.zeros(cv.N_Q), q, include_gravity=True))
    np.testing.assert_allclose(ag, 9.81 * 0.01)


@pytest.mark.parametrize("law", ["kalker", "polach"])
def test_vector_field_gradients_match_finite_differences(params, track, law):
    f = make_vector_field(ModelOptions(creep_law=law, flange="smooth"))
    model = prepare(params)
    y = _state(3)

    def wrt_state(y):
        return f(1.5, y, (model, track, SPEED))

    # Orders 1, both modes; eps and tolerances suit float64 with state entries ~1e-3.
    check_grads(wrt_state, (y,), order=1, modes=("fwd", "rev"), eps=1e-7, atol=1e-6, rtol=1e-5)

    def wrt_dampers(dampers):
        p = railjax.VehicleParams(**{**params.__dict__, "dampers": dampers})
        return f(1.5, y, (prepare(p), track, SPEED))

    check_grads(wrt_dampers, (params.dampers,), order=1, modes=("fwd", "rev"), eps=1.0,
                atol=1e-6, rtol=1e-5)  # fmt: skip


def test_gradient_of_run_metric_matches_central_difference(params):
    # d(rms carbody-centre acceleration)/d(c_yc) through a whole (short) RK4 run.
    tr = sample_alignment(jax.random.key(2), 1.1e-3, length_m=120.0, dx_m=0.25, taper_m=5.0)
    from railjax.integrate import integrate
    from railjax.plan import RunConfig, make_plan

    speed_kmh = 160.0
    plan = make_plan(RunConfig(length_m=30.0, lead_in_m=20.0, step_m=0.05), params, speed_kmh)

    def rms_centre(c_yc):
        p = railjax.with_values(params, c_yc=c_yc)
        metrics, _ = integrate(plan, prepare(p), tr, speed_kmh)
        return metrics.acc_rms[0]

    c0 = float(params.dampers.c_yc)
    g = float(jax.jit(jax.grad(rms_centre))(c0))
    h = 50.0  # N s/m: the response is smooth in c_yc; truncation error ~h^2, far below 1e-4
    fd = (float(rms_centre(c0 + h)) - float(rms_centre(c0 - h))) / (2 * h)
    assert g == pytest.approx(fd, rel=1e-4)
    assert g != 0.0


def test_simulation_result_reports_status(params, track):
    res = simulate(params, track, 160.0, length_m=50.0, lead_in_m=50.0, save_rate_hz=None)
    assert res.status in ("ok", "flange contact")
    assert res.series is None


def test_wheel_forces_include_the_flange_reaction(params):
    # A 14 mm isolated defect (QN2 limit for 200 km/h is 7 mm) drives the wheelsets into the
    # flange: the per-wheel lateral forces must then add up to the guiding force Y1 + Y2 - Y_flange.
    n = 801
    x = np.arange(n) * 0.25
    bump = 0.014 * np.exp(-(((x - 120.0) / 6.0) ** 2))
    slope = np.gradient(bump, 0.25)
    tr = Track(jnp.asarray(bump), jnp.asarray(slope), jnp.asarray(0.25))
    res = simulate(params, tr, 120.0, length_m=60.0, lead_in_m=90.0, save_rate_hz=200.0)
    s = res.series
    assert res.metrics.flange_contact and np.abs(s.u).max() > 0.5 * float(params.track.clearance)
    np.testing.assert_allclose(s.y.sum(axis=-1), s.sum_y, rtol=1e-12, atol=1e-6)
    # Y/Q counts the flange reaction on the flanging wheel: rebuild the tread-only forces from
    # the flange law and check that the flange raises the quotient, as the metric reports.
    half = 0.5 * float(params.track.clearance)
    y_flange = float(params.track.k_yr) * (s.u - np.clip(s.u, -half, half))
    tread = s.y.copy()
    tread[..., 0] += np.maximum(y_flange, 0.0)
    tread[..., 1] += np.minimum(y_flange, 0.0)
    with_flange, tread_only = (np.abs(s.y) / s.q).max(), (np.abs(tread) / s.q).max()
    assert with_flange > 1.2 * tread_only
    # The metric sees every step, the series only the save grid.
    assert res.metrics.y_over_q_max.max() >= with_flange * (1 - 1e-12)
    assert np.all(res.metrics.q_min > 0)
