"""The vector field: equilibrium, mirror symmetry, force balance, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import railjax
from railjax.common.units import kmh_to_ms
from railjax.model import conventions as cv
from railjax.model.contact import flange_force
from railjax.model.dynamics import (
    evaluate_model,
    floor_acceleration,
    make_vector_field,
    prepare,
    state_derivative,
)
from railjax.model.options import ModelOptions
from railjax.model.params import GRAVITY
from railjax.model.suspension import gravity_stiffness, mass_diagonal, suspension_elements
from railjax.model.track import Track, sample_alignment
from railjax.solve.simulate import simulate

SPEED = jnp.asarray(kmh_to_ms(160.0))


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
        # Opposite spin-creep forces of the two wheels (~kN) cancel: measured 0 (the two
        # wheels' forces are the same numbers with opposite signs); a few ulp allowed.
        assert np.abs(np.asarray(d)).max() < 1e-15


@pytest.mark.parametrize("law", ["polach", "kalker"])
def test_mirrored_state_and_track_give_mirrored_derivative(params, track, law):
    opts = ModelOptions(creep_law=law)
    mirrored = Track(-track.values, -track.slopes, track.dx, track.taper_m)
    for seed in range(3):
        y = _state(seed)
        d = state_derivative(params, y, 2.0, track, SPEED, opts)
        dm = state_derivative(params, _mirror(y), 2.0, mirrored, SPEED, opts)
        scale = np.abs(np.asarray(d)).max()
        # Measured 0: the mirrored evaluation repeats the same operations with flipped signs.
        np.testing.assert_allclose(np.asarray(dm), np.asarray(_mirror(d)), atol=1e-15 * scale)


def _rigid_motion(params, lateral=0.0, yaw=0.0):
    """q of the whole car translated laterally and yawed about its centre as one rigid body."""
    g = params.geometry
    q = np.zeros(cv.N_Q)
    q[cv.I_Y_C], q[cv.I_YAW_C] = lateral, yaw
    for i in range(cv.N_BOGIES):
        x_b = cv.BOGIE_SIGN[i] * float(g.a_c)
        q[cv.I_Y_B[i]], q[cv.I_YAW_B[i]] = lateral + x_b * yaw, yaw
        for j in (2 * i, 2 * i + 1):
            x_w = x_b + cv.WHEELSET_SIGN[j] * float(g.a_b)
            q[cv.I_Y_W[j]], q[cv.I_YAW_W[j]] = lateral + x_w * yaw, yaw
    return q


def test_momentum_balance_of_the_whole_car(params):
    # Newton's third law: the suspension forces are internal, so the car's lateral momentum
    # and its angular momentum about the vertical through its centre change only through the
    # wheel/rail forces. Projected on a rigid translation or yaw r of the whole car,
    # r . M ddq = r . F_contact, whatever the suspension matrices. (Straight track and no
    # wheelset lateral velocity: the gyroscopic moment, which needs the roll rate, vanishes.)
    model = prepare(params)
    zero = Track(jnp.zeros(101), jnp.zeros(101), jnp.asarray(0.25))
    y = np.array(_state(7))
    y[cv.N_Q + np.array(cv.I_Y_W)] = 0.0
    ev = evaluate_model(model, zero, SPEED, 2.0, jnp.asarray(y))
    m = np.asarray(model.matrices.mass)
    external = np.zeros(cv.N_Q)
    external[list(cv.I_Y_W)] = ev.forces.lateral
    external[list(cv.I_YAW_W)] = ev.forces.yaw_moment
    assert np.abs(ev.forces.lateral).max() > 1e3  # the contact forces are not small here
    for r in (_rigid_motion(params, lateral=1.0), _rigid_motion(params, yaw=1.0)):
        inertial = r @ (m * np.asarray(ev.ddq))
        scale = np.abs(r * m * np.asarray(ev.ddq)).max()
        # Measured 9.0e-17 (lateral) and 5.4e-16 (yaw) of the largest term: round-off.
        assert inertial == pytest.approx(r @ external, abs=5e-15 * scale)


def test_equations_of_motion_by_virtual_work_of_the_elements(params):
    # Row by row, M ddq equals the generalised forces of the suspension elements, taken one by
    # one from the element table by virtual work (each element of deflection B q pulls with
    # -(k B q + c B dq) B), plus gravity and the wheel/rail forces: an assembly independent of
    # the matrices the vector field multiplies. The state dissipates too: with q = 0 the
    # suspension's power on the car is negative. (Straight track and no wheelset lateral
    # velocity: no gyroscopic moment.)
    model = prepare(params)
    zero = Track(jnp.zeros(101), jnp.zeros(101), jnp.asarray(0.25))
    y = np.array(_state(7))
    y[cv.N_Q + np.array(cv.I_Y_W)] = 0.0
    q, dq = y[: cv.N_Q], y[cv.N_Q : 2 * cv.N_Q]
    ev = evaluate_model(model, zero, SPEED, 2.0, jnp.asarray(y))
    generalised = np.zeros(cv.N_Q)
    for _, b, k, c in suspension_elements(params):
        b = np.asarray(b)
        generalised -= (float(k) * (b @ q) + float(c) * (b @ dq)) * b
    generalised -= np.asarray(gravity_stiffness(params)) @ q
    generalised[list(cv.I_Y_W)] += ev.forces.lateral
    generalised[list(cv.I_YAW_W)] += ev.forces.yaw_moment
    inertial = np.asarray(mass_diagonal(params)) * np.asarray(ev.ddq)
    # Measured 1.5e-16 of the largest generalised force (1.9e5 N): round-off.
    np.testing.assert_allclose(
        inertial, generalised, rtol=0, atol=1.5e-15 * np.abs(generalised).max()
    )
    y[: cv.N_Q] = 0.0
    ev = evaluate_model(model, zero, SPEED, 2.0, jnp.asarray(y))
    contact = np.zeros(cv.N_Q)
    contact[list(cv.I_Y_W)] = ev.forces.lateral
    contact[list(cv.I_YAW_W)] = ev.forces.yaw_moment
    suspension_power = dq @ (np.asarray(mass_diagonal(params)) * np.asarray(ev.ddq) - contact)
    assert suspension_power < 0  # measured -4.7 W


def test_contact_forces_act_on_the_wheelset_rows_only(params, track):
    # The carbody and bogie accelerations depend on the state only: another creep law or track
    # leaves them bit for bit; on a wheelset row the lateral acceleration changes by the change
    # of the lateral contact force over the wheelset mass.
    model = prepare(params)
    y = _state(7)
    kalker = evaluate_model(model, track, SPEED, 2.0, y, ModelOptions(creep_law="kalker"))
    polach = evaluate_model(model, track, SPEED, 2.0, y, ModelOptions(creep_law="polach"))
    zero = Track(jnp.zeros(101), jnp.zeros(101), jnp.asarray(0.25))
    untracked = evaluate_model(model, zero, SPEED, 2.0, y, ModelOptions(creep_law="kalker"))
    body_rows = np.arange(9)
    np.testing.assert_array_equal(np.asarray(polach.ddq)[body_rows], kalker.ddq[body_rows])
    np.testing.assert_array_equal(np.asarray(untracked.ddq)[body_rows], kalker.ddq[body_rows])
    d_force = np.asarray(polach.forces.lateral - kalker.forces.lateral)
    d_acc = np.asarray(polach.ddq - kalker.ddq)[list(cv.I_Y_W)]
    assert np.abs(d_force).max() > 10.0  # the laws differ here
    # Measured 5.4e-16 of the largest force change: round-off.
    np.testing.assert_allclose(
        d_acc * float(params.bodies.m_w), d_force, rtol=0, atol=5e-15 * np.abs(d_force).max()
    )


def test_floor_acceleration_lever_arms(params):
    # The floor points (x, 0, -h_floor) of the carbody (x = 0, +a_c, -a_c), turned by the
    # right-handed roll and yaw of the convention (R_z(yaw) R_x(roll)), move laterally by
    # J q with J the Jacobian of the rotated position at zero; their acceleration is J ddq.
    a_c, h_f = float(params.geometry.a_c), float(params.geometry.h_floor)

    def floor_y(q_c):
        y_c, roll, yaw = q_c
        c_r, s_r, c_y, s_y = jnp.cos(roll), jnp.sin(roll), jnp.cos(yaw), jnp.sin(yaw)
        r_x = jnp.array([[1.0, 0.0, 0.0], [0.0, c_r, -s_r], [0.0, s_r, c_r]])
        r_z = jnp.array([[c_y, -s_y, 0.0], [s_y, c_y, 0.0], [0.0, 0.0, 1.0]])
        points = jnp.array([[0.0, 0.0, -h_f], [a_c, 0.0, -h_f], [-a_c, 0.0, -h_f]])
        return y_c + (points @ (r_z @ r_x).T)[:, 1]

    jac = np.asarray(jax.jacfwd(floor_y)(jnp.zeros(3)))
    ddq_c = np.array([0.3, 2.0, 1.0])  # (ddy_c, ddroll_c, ddyaw_c)
    ddq = jnp.zeros(cv.N_Q).at[cv.I_Y_C].set(0.3).at[cv.I_ROLL_C].set(2.0).at[cv.I_YAW_C].set(1.0)
    a = np.asarray(floor_acceleration(params, ddq))
    np.testing.assert_allclose(a, jac @ ddq_c, rtol=1e-15)  # measured 0: a few ulp
    # A real floor accelerometer on the rolled carbody senses the gravity component along its
    # own lateral axis R_x(roll) e_y: g sin(roll), linearised.
    q = jnp.zeros(cv.N_Q).at[cv.I_ROLL_C].set(0.01)
    ag = np.asarray(floor_acceleration(params, jnp.zeros(cv.N_Q), q, include_gravity=True))

    def sensed_gravity(roll):
        axis = jnp.array([0.0, jnp.cos(roll), jnp.sin(roll)])
        return -(axis @ jnp.array([0.0, 0.0, -GRAVITY]))

    np.testing.assert_allclose(ag, jax.grad(sensed_gravity)(0.0) * 0.01, rtol=1e-15)  # meas. 0
    assert sensed_gravity(0.01) == pytest.approx(ag[0], rel=2e-5)  # sin(x) = x (1 - x^2/6)


@pytest.mark.parametrize("law", ["kalker", "polach"])
def test_vector_field_gradients_match_finite_differences(params, track, law):
    f = make_vector_field(ModelOptions(creep_law=law, flange="smooth"))
    model = prepare(params)
    y = _state(3)

    def wrt_state(y):
        return f(1.5, y, (model, track, SPEED))

    # Orders 1, both modes; eps 1e-7 on state entries ~1e-3. Measured 1.7e-7 relative (Polach,
    # JVP tangent), 4.5e-4 of what the old tolerance 1e-5 allowed: truncation and round-off of
    # the differences.
    check_grads(
        jax.jit(wrt_state), (y,), order=1, modes=("fwd", "rev"), eps=1e-7, atol=5e-8, rtol=5e-8
    )

    def wrt_dampers(dampers):
        p = railjax.VehicleParams(**{**params.__dict__, "dampers": dampers})
        return f(1.5, y, (prepare(p), track, SPEED))

    # Linear in the dampers but for c_zb's reach into the normal loads, with eps = 1 N s/m on
    # constants ~1e4: measured 2.3e-14 (Kalker, cotangent projection), round-off.
    check_grads(jax.jit(wrt_dampers), (params.dampers,), order=1, modes=("fwd", "rev"), eps=1.0,
                atol=2.5e-13, rtol=2.5e-13)  # fmt: skip


def test_simulation_result_reports_status(params, track):
    # Four runs of one program (the fixture's layout: only the leaves change), each built for one
    # outcome; the status must follow each run's own |u| against the 6 mm half clearance.
    def run(values, slopes):
        tr = jax.tree_util.tree_unflatten(
            jax.tree_util.tree_structure(track), [values, slopes, track.dx]
        )
        return simulate(params, tr, 160.0, length_m=50.0, lead_in_m=50.0, save_rate_hz=None)

    half_clearance = 0.5 * float(params.track.clearance)
    x = np.asarray(track.x)
    # On straight track, a 20 cm lateral bump (Gaussian, 6 m) at 75 m, inside the evaluated
    # 50-100 m: a wheel lifts (measured: from 10 cm; 5 cm only reaches the flange).
    bump = 0.2 * np.exp(-(((x - 75.0) / 6.0) ** 2))
    runs = {
        # A quarter of the QN2 level: the wheelsets stay well inside the clearance.
        "ok": run(0.25 * track.values, 0.25 * track.slopes),
        # QN2 at 160 km/h: the leading wheelsets reach the flange (measured 6.4 mm).
        "flange contact": run(track.values, track.slopes),
        # The track turns non-finite at 60 m, after the flange contact: so does the state.
        "diverged": run(track.values.at[240:].set(jnp.nan), track.slopes),
        "derailed": run(jnp.asarray(bump), jnp.asarray(np.gradient(bump, x))),
    }
    for want, res in runs.items():
        m = res.metrics
        assert res.status == ("diverged" if want == "derailed" else want), want
        assert res.series is None
        assert bool(m.diverged) == (want in ("diverged", "derailed")), want
        assert np.all(np.isfinite(m.acc_max)) and np.all(np.isfinite(m.u_max)), want
        if not m.diverged:
            assert bool(m.flange_contact) == (m.u_max.max() > half_clearance), want
    assert runs["ok"].metrics.u_max.max() < 0.5 * half_clearance
    assert runs["flange contact"].metrics.u_max.max() > half_clearance
    # 'diverged' outranks the flange contact this run had before the track turned non-finite.
    assert runs["diverged"].metrics.flange_contact
    # The bump derails by wheel lift, not by a non-finite state.
    assert runs["derailed"].metrics.q_min.min() < 0.0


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
    # Measured 6.7e-15: round-off.
    np.testing.assert_allclose(s.y.sum(axis=-1), s.sum_y, rtol=7e-14, atol=0)
    # Y/Q counts the flange reaction on the flanging wheel: rebuild the tread-only forces from
    # the flange law and check that the flange raises the quotient, as the metric reports.
    y_flange = np.asarray(flange_force(params, s.u, ModelOptions()))
    tread = s.y.copy()
    tread[..., 0] += np.maximum(y_flange, 0.0)
    tread[..., 1] += np.minimum(y_flange, 0.0)
    with_flange, tread_only = (np.abs(s.y) / s.q).max(), (np.abs(tread) / s.q).max()
    assert with_flange > 1.2 * tread_only
    # The metric sees every step, the series only the save grid.
    # Measured 2.4 % above the series' maximum (steps between the saved ones); 1e-12 allows for
    # a maximum that falls on a saved step.
    assert res.metrics.y_over_q_max.max() >= with_flange * (1 - 1e-12)
    assert np.all(res.metrics.q_min > 0)
