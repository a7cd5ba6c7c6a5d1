"""Contact geometry, creepages, flange, normal loads and wheelset forces (docs/contact.md)."""

import dataclasses
import functools
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import railjax
from railjax.model.contact import (
    contact_geometry,
    creepages,
    flange_force,
    in_flange_contact,
    wheelset_forces,
)
from railjax.model.creep import LinearKalker, Polach, creep_coefficients
from railjax.model.params import static_wheel_load

SPEED = 40.0
LAWS = [Polach(), LinearKalker()]
LAW_IDS = ["polach", "kalker"]
# Fixed point of the load/creep-force iteration reached to rounding (T = law(N) exactly).
CONVERGED = railjax.ModelOptions(normal_load_passes=12)


def _state(u=0.0, du=0.0, dy=0.0, yaw=0.0, dyaw=0.0, spin=0.0, moment=0.0):
    z = jnp.zeros(4)
    return dict(
        u=z + u,
        du=z + du,
        dy_w=z + dy,
        yaw_w=z + yaw,
        dyaw_w=z + dyaw,
        spin_w=z + spin,
        suspension_roll_moment=z + moment,
    )


@functools.cache
def _compiled(options, law):
    """One jitted function per (options, law), compiled once and reused by the tests below.

    Not one jitted function with ``options`` static and ``law`` a (leafless) pytree argument:
    with jax/jaxlib 0.10.2 such a function, called with a few dozen variants in one process,
    now and then ran the program of another variant (a Polach call returning Kalker forces,
    for instance; seen in about one process in ten under load, never with a fresh jit).
    """

    def run(params, patch, s, speed):
        return wheelset_forces(
            params,
            options,
            patch,
            law,
            s["u"],
            s["du"],
            s["dy_w"],
            s["yaw_w"],
            s["dyaw_w"],
            s["spin_w"],
            speed,
            s["suspension_roll_moment"],
        )

    return jax.jit(run)


def _run(params, patch, law, s, speed, options):
    return _compiled(options, law)(params, patch, s, speed)


def _forces(params, patch, law, options=None, speed=SPEED, **state):
    options = options or railjax.ModelOptions()
    return _run(params, patch, law, _state(**state), jnp.asarray(speed), options)


# ---------------------------------------------------------------------------------------------
# Geometry and creepages
# ---------------------------------------------------------------------------------------------
def test_linear_geometry(params):
    # docs/contact.md §1: the radii, contact angles and roll are linear in u with slopes +-conicity,
    # +-eps_gamma/e0 and roll_coeff/e0, and centred values r0, gamma0, 0. Checked through
    # jacfwd (slopes at a displaced point), the second derivative (linearity) and the mirror
    # u -> -u (wheels swap), rather than by re-typing the expressions.
    c = params.contact
    u = jnp.array([0.0, 2e-3, -3e-3])
    g = contact_geometry(params, u)
    assert g.r.shape == (3, 2) and g.roll_w.shape == (3,)

    def geo(u):
        g = contact_geometry(params, u)
        return jnp.concatenate([g.r, g.gamma, g.roll_w[None]])

    slopes = jax.jacfwd(geo)(2e-3)
    curvature = jax.jacfwd(jax.jacfwd(geo))(2e-3)
    side = np.array([1.0, -1.0])
    expected = np.concatenate([side * c.conicity, side * c.eps_gamma / c.e0, [c.roll_coeff / c.e0]])
    np.testing.assert_allclose(slopes, expected, rtol=1e-15)  # measured 0: a few ulp
    assert np.all(np.asarray(curvature) == 0.0)
    centred = contact_geometry(params, 0.0)
    np.testing.assert_array_equal(centred.r, [c.r0, c.r0])
    np.testing.assert_array_equal(centred.gamma, [c.gamma0, c.gamma0])
    assert float(centred.roll_w) == 0.0
    mirrored = contact_geometry(params, -u)
    np.testing.assert_array_equal(mirrored.r, g.r[:, ::-1])  # measured 0: exact
    np.testing.assert_array_equal(mirrored.gamma, g.gamma[:, ::-1])
    np.testing.assert_array_equal(mirrored.roll_w, -g.roll_w)
    assert float(g.r[1, 0]) > float(g.r[1, 1])  # displaced towards wheel 1: wheel 1 rolls larger


def _rigid_body_creepages(params, x, speed):
    """Creepages of both wheels from rigid-body kinematics, independent of `creepages`.

    The wheelset (yawed by yaw, rolling at Omega = speed/r0 + spin_w about its axle, rolling
    and yawing at droll, dyaw) carries the material point p = (0, side e0, -r) of each contact,
    r and the roll rate taken from the contact geometry. Its velocity v_c + omega x p in the
    wheelset frame and the angular velocity along the contact normal (0, -side sin g, cos g),
    over the wheel's rolling speed Omega r, are the creepages, exact in the angles.
    """
    c = params.contact
    u, du, dy, yaw, dyaw, spin_w = x
    geo = contact_geometry(params, u)
    droll = jax.jvp(lambda u: contact_geometry(params, u).roll_w, (u,), (du,))[1]
    side = jnp.array([1.0, -1.0])
    omega = speed / c.r0 + spin_w
    p_y, p_z = side * c.e0, -geo.r
    v_x = speed * jnp.cos(yaw) + dy * jnp.sin(yaw) + omega * p_z - dyaw * p_y
    v_y = -speed * jnp.sin(yaw) + dy * jnp.cos(yaw) - droll * p_z
    w_n = -side * omega * jnp.sin(geo.gamma) + dyaw * jnp.cos(geo.gamma)
    rolling_speed = omega * geo.r
    return jnp.concatenate([v_x / rolling_speed, v_y / rolling_speed, w_n / rolling_speed])


def test_creepages_linearise_rigid_body_kinematics(params):
    # The linear creepages of docs/contact.md §2 are the first-order expansion of the rigid-body
    # slip of the contact points about steady rolling: their Jacobian must equal that of the exact
    # kinematics, and xi_x, xi_y must be exactly linear.
    o = railjax.ModelOptions()
    c = params.contact

    def linear(x):
        return jnp.concatenate(creepages(params, *x, SPEED, o))

    x0 = jnp.zeros(6)
    j_code = np.asarray(jax.jit(jax.jacfwd(linear))(x0))
    j_body = np.asarray(jax.jacfwd(lambda x: _rigid_body_creepages(params, x, SPEED))(x0))
    scale = np.abs(j_body).max(axis=1, keepdims=True)
    # xi_x, xi_y and the spin's u-slope: measured 0, a few ulp of the row's largest entry.
    np.testing.assert_allclose(j_code[:4] / scale[:4], j_body[:4] / scale[:4], rtol=0, atol=1e-15)
    np.testing.assert_allclose(j_code[4:, 0], j_body[4:, 0], rtol=1e-15)
    # The spin's yaw-rate slope is 1/V where the kinematics give cos(gamma0)/V: the linear
    # kinematics take cos(gamma0) = 1 (a 1.2e-3 approximation, docs/contact.md §2).
    np.testing.assert_allclose(j_code[4:, 4] * np.cos(float(c.gamma0)), j_body[4:, 4], rtol=1e-15)
    np.testing.assert_allclose(j_code[4:, [1, 2, 3, 5]], 0.0, atol=0)
    # Measured 1.1e-19 (the kinematics' spin_w slope cancels to round-off of ~0.1 1/m terms).
    np.testing.assert_allclose(j_body[4:, [1, 2, 3, 5]], 0.0, atol=1e-18)
    # Centred and at rest: no slip, cone spin -/+ sin(gamma0)/r0 (~0.11 1/m).
    np.testing.assert_allclose(linear(x0), _rigid_body_creepages(params, x0, SPEED), atol=0)
    assert np.all(0.1 < np.abs(linear(x0)[4:])) and np.all(np.abs(linear(x0)[4:]) < 0.12)
    assert float(linear(x0)[4]) < 0  # wheel 1: -sin(gamma)/r
    # xi_x and xi_y are linear in the state: measured 1.5e-16.
    x = jnp.array([1e-3, 0.02, 0.03, 2e-3, 0.05, 0.4])
    np.testing.assert_allclose(linear(x)[:4], j_code[:4] @ x, rtol=2e-15)
    # The spin away from the centre: the kinematic -/+ sin(gamma)/r of the displaced wheels
    # plus the yaw-rate term dyaw/V of the linearisation. Measured 1.1e-16.
    without_yaw_rate = _rigid_body_creepages(params, x.at[4].set(0.0), SPEED)[4:]
    np.testing.assert_allclose(linear(x)[4:], without_yaw_rate + x[4] * j_code[4:, 4], rtol=1e-15)
    # Kinematic (Klingel) rolling: heading along the velocity, dy = V yaw, and yawing at
    # dyaw = -conicity u V / (e0 r0), the wheelset rolls without longitudinal or lateral slip.
    u, yaw = 3e-3, 1e-3
    dyaw = -float(c.conicity) * u * SPEED / (float(c.e0) * float(c.r0))
    xi_x, xi_y, _ = creepages(params, u, 0.0, SPEED * yaw, yaw, dyaw, 0.0, SPEED, o)
    # Measured 0; 1e-18 is 1e-15 of the two cancelling terms (~1e-3).
    np.testing.assert_allclose(xi_x, 0.0, atol=1e-18)
    np.testing.assert_allclose(xi_y, 0.0, atol=1e-18)
    # Optional division of xi_y by cos(gamma) (docs/contact.md §2): larger on the wheel with the
    # steeper contact angle, by 1/cos(gamma).
    g = contact_geometry(params, 1e-3)
    _, xi_y, _ = creepages(params, 1e-3, 0.02, 0.03, 2e-3, 0.05, 0.4, SPEED, o)
    over_cos = railjax.ModelOptions(lateral_creep_over_cos=True)
    _, xi_y_cos, _ = creepages(params, 1e-3, 0.02, 0.03, 2e-3, 0.05, 0.4, SPEED, over_cos)
    np.testing.assert_allclose(xi_y_cos * np.cos(g.gamma), xi_y, rtol=1e-15)  # measured 0
    assert abs(float(xi_y_cos[0])) > abs(float(xi_y_cos[1])) > abs(float(xi_y[0]))


def test_displaced_wheelset_steers_back(params, patch):
    # u > 0: wheel 1 rolls on a larger radius -> its contact point slips backwards
    # (xi_x1 = -conicity u / r0 < 0) -> X1 > 0, X2 < 0 -> yaw moment -e0 (X1 - X2) < 0, which
    # turns the front towards -y: back to the centre.
    c = params.contact
    law = LinearKalker()
    f = _forces(params, patch, law, options=CONVERGED, u=2e-3)
    assert np.all(f.xi_x[:, 0] < 0) and np.all(f.X[:, 0] > 0) and np.all(f.X[:, 1] < 0)
    assert np.all(f.yaw_moment < 0)
    # Linear wheelset theory (Wickens): the longitudinal creep forces give a yaw stiffness in u
    # of 2 f11 e0 conicity / r0 at the centred load; the load transfer enters only at second
    # order (X vanishes at u = 0 and N1 = N2 there).
    n0 = _forces(params, patch, law, options=CONVERGED).N[0, 0]
    f11, _, _ = creep_coefficients(patch, n0)

    def yaw_moment(u):
        return _run(params, patch, law, _state(u=u), jnp.asarray(SPEED), CONVERGED).yaw_moment

    stiffness = -jax.jacfwd(yaw_moment)(0.0)
    expected = 2 * float(f11) * float(c.e0) * float(c.conicity) / float(c.r0)
    np.testing.assert_allclose(stiffness, expected, rtol=1e-15)  # measured 0: a few ulp


@pytest.mark.parametrize("law", LAWS, ids=LAW_IDS)
def test_moments_are_the_virtual_power_of_the_creep_forces(params, patch, law):
    # Jourdain: the generalised force of the creep forces on a velocity coordinate is the
    # derivative of their slip power V (Tx xi_x + Ty xi_y) with respect to it. For the yaw rate
    # and the spin perturbation only xi_x depends on them, so yaw_moment = V sum X dxi_x/d(dyaw)
    # and spin_moment = V sum X dxi_x/d(spin_w): the lever arms e0, r0 follow from the
    # kinematics instead of being typed.
    state = dict(
        u=jnp.array([2e-3, -4e-3, 5.5e-3, -1e-3]),
        du=0.02,
        dy=0.03,
        yaw=jnp.array([1e-3, -2e-3, 5e-4, 3e-3]),
        dyaw=0.02,
        spin=0.1,
        moment=jnp.array([1e3, -2e3, 0.0, 5e2]),
    )
    s = _state(**state)
    f = _forces(params, patch, law, **state)
    o = railjax.ModelOptions()

    def xi_x(dyaw, spin_w):
        return creepages(params, s["u"], s["du"], s["dy_w"], s["yaw_w"], dyaw, spin_w, SPEED, o)[0]

    # creepages are per wheelset: the Jacobians are diagonal over wheelsets, (4, 2, 4).
    d_dyaw = jnp.einsum("jij->ji", jax.jacfwd(xi_x, argnums=0)(s["dyaw_w"], s["spin_w"]))
    d_spin = jnp.einsum("jij->ji", jax.jacfwd(xi_x, argnums=1)(s["dyaw_w"], s["spin_w"]))
    # Measured 4.9e-16 and 1.4e-16: round-off.
    np.testing.assert_allclose(f.yaw_moment, SPEED * (f.X * d_dyaw).sum(-1), rtol=5e-15)
    np.testing.assert_allclose(f.spin_moment, SPEED * (f.X * d_spin).sum(-1), rtol=2e-15)


def test_yawed_wheelset_is_pushed_where_it_points(params, patch):
    # yaw > 0 turns the front towards +y; running straight, the contact material slips towards
    # -y (xi_y = -yaw), so the creep force on the wheels is +y: the wheelset is driven towards
    # where it points (the kinematic coupling dy/dt = V yaw of Klingel's motion).
    c = params.contact
    yaw = 1e-3
    law = LinearKalker()
    f = _forces(params, patch, law, options=CONVERGED, yaw=yaw)
    assert np.all(f.xi_y == -yaw)
    sum_ty = f.Ty[:, 0] + f.Ty[:, 1]
    assert np.all(sum_ty > 0) and np.all(f.lateral > 0)
    # The slip depends on yaw and dy only through dy / V - yaw: a yawed wheelset running
    # straight is loaded exactly as an unyawed one moving sideways at -V yaw.
    g = _forces(params, patch, law, options=CONVERGED, dy=-SPEED * yaw)
    for name in ("lateral", "yaw_moment", "Q", "Ty"):
        np.testing.assert_allclose(getattr(g, name), getattr(f, name), rtol=1e-15)  # measured 0
    # Load transfer: the lateral creep forces shift load between the wheels through the roll
    # balance, N1 - N2 = -beta sum Ty, beta = (r0 cos g0 + e0 sin g0) / (e0 cos g0 - r0 sin g0),
    # and the cone spin forces (-/+ f23 sin(g0)/r0, f23 ~ N) no longer cancel:
    # sum Ty = yaw sum f22(N_i) / (1 + beta f23(N0) sin(g0) / (r0 N0)).
    g0, r0, e0 = float(c.gamma0), float(c.r0), float(c.e0)
    beta = (r0 * np.cos(g0) + e0 * np.sin(g0)) / (e0 * np.cos(g0) - r0 * np.sin(g0))
    n0 = _forces(params, patch, law, options=CONVERGED).N[0, 0]
    _, _, f23_0 = creep_coefficients(patch, n0)
    _, f22, _ = creep_coefficients(patch, f.N)
    transfer = beta * float(f23_0) * np.sin(g0) / (r0 * float(n0))
    # Exact at the fixed point for the linear law (f23 ~ N): measured 1.9e-16.
    np.testing.assert_allclose(sum_ty, yaw * f22.sum(-1) / (1 + transfer), rtol=2e-15)
    # That is 2.6 % here: the load transfer matters (docs/contact.md §3) but stays small.
    assert 0.02 < transfer < 0.03  # measured 0.0256


def test_lateral_velocity_is_damped(params, patch):
    for law in LAWS:
        f = _forces(params, patch, law, dy=0.05, du=0.05)
        assert np.all(f.lateral < 0)  # creep force opposes the lateral velocity


def test_gravitational_stiffness(params, patch):
    # With eps_gamma > 0 the normal-force components restore: -N1 sin g1 + N2 sin g2 < 0.
    f = _forces(params, patch, LinearKalker(), u=3e-3)
    g = contact_geometry(params, 3e-3).gamma
    grav = -f.N[:, 0] * np.sin(g[0]) + f.N[:, 1] * np.sin(g[1])
    assert np.all(grav < 0)
    # The forces are the contact-frame (Ty, N) turned by the contact angle: same magnitude.
    # Measured 1.3e-16: round-off.
    np.testing.assert_allclose(np.hypot(f.Y, f.Q), np.hypot(f.Ty, f.N), rtol=2e-15)
    # Without creep forces (shear modulus 0: every creep coefficient vanishes) only the normal
    # forces act. Then Y/Q = -/+ tan(gamma) on each wheel (a frictionless inclined contact), and
    # the restoring stiffness follows from the first-order solution of the vertical and roll
    # balances about the centred load N0 = Q0 / cos(g0):
    #   N_i = N0 +/- n1 u,  n1 = N0 eps (e0 sin g0 + r0 cos g0) / (e0 (e0 cos g0 - r0 sin g0)),
    #   k_grav = -d(Y1 + Y2)/du = 2 N0 cos(g0) eps / e0 + 2 n1 sin(g0).
    c = params.contact
    frictionless = dataclasses.replace(patch, shear_modulus=jnp.zeros(()))
    law = LinearKalker()
    f = _forces(params, frictionless, law, options=CONVERGED, u=3e-3)
    assert np.all(f.Ty == 0.0) and np.all(f.X == 0.0)
    side = np.array([1.0, -1.0])
    tan_g = np.broadcast_to(-side * np.tan(g), f.Y.shape)
    np.testing.assert_allclose(f.Y / f.Q, tan_g, rtol=2e-15)  # measured 2.0e-16: round-off

    def lateral(u):
        return _run(params, frictionless, law, _state(u=u), jnp.asarray(SPEED), CONVERGED).lateral

    g0, r0, e0, eps = (float(v) for v in (c.gamma0, c.r0, c.e0, c.eps_gamma))
    n0 = float(static_wheel_load(params)) / np.cos(g0)
    n1 = n0 * eps * (e0 * np.sin(g0) + r0 * np.cos(g0)) / (e0 * (e0 * np.cos(g0) - r0 * np.sin(g0)))
    k_grav = 2 * n0 * np.cos(g0) * eps / e0 + 2 * n1 * np.sin(g0)
    # Measured 1.5e-16: the Cramer solve and the perturbation solution agree to round-off.
    np.testing.assert_allclose(-jax.jacfwd(lateral)(0.0), k_grav, rtol=2e-15)


# ---------------------------------------------------------------------------------------------
# Flange
# ---------------------------------------------------------------------------------------------
def test_flange_exact(params):
    o = railjax.ModelOptions(flange="exact")
    k, half = float(params.track.k_yr), 0.5 * float(params.track.clearance)
    u = np.linspace(-0.012, 0.012, 241)
    y = np.asarray(flange_force(params, u, o))
    inside = np.abs(u) <= half
    assert np.all(y[inside] == 0.0)
    # Paper eq. (3) as printed, against the branch-free form of the code: measured 0 (the same
    # subtraction either way); a few ulp allowed.
    np.testing.assert_allclose(
        y[~inside], k * (np.abs(u[~inside]) - half) * np.sign(u[~inside]), rtol=1e-15
    )
    np.testing.assert_array_equal(np.asarray(flange_force(params, -u, o)), -y)  # odd, exactly
    np.testing.assert_array_equal(np.asarray(in_flange_contact(params, u)), ~inside)


def test_flange_smooth(params):
    o = railjax.ModelOptions(flange="smooth")
    exact = railjax.ModelOptions(flange="exact")
    k, half = float(params.track.k_yr), 0.5 * float(params.track.clearance)
    w = float(params.track.flange_smoothing)
    u = jnp.linspace(-0.012, 0.012, 2401)
    ys = np.asarray(flange_force(params, u, o))
    ye = np.asarray(flange_force(params, u, exact))
    far = np.abs(np.abs(np.asarray(u)) - half) > 10 * w
    # Beyond 10 w from the hinge the softplus tail is at most k w ln(1 + e^-10) ~ 0.9 N; the
    # grid's first point past 10 w reaches it to 8.5e-12 (round-off of the difference of two
    # ~6e5 N forces), hence 1e-10 on top.
    assert np.max(np.abs(ys - ye)[far]) <= k * w * np.log1p(np.exp(-10)) * (1 + 1e-10)
    # At the hinge the rounding is k w ln 2 (+ k w ln(1 + e^-60) from the far hinge): measured 0.
    assert float(flange_force(params, half, o)) == pytest.approx(k * w * np.log(2), rel=1e-15)
    np.testing.assert_array_equal(np.asarray(flange_force(params, -u, o)), -ys)  # odd, exactly
    assert float(flange_force(params, 0.0, o)) == 0.0
    grads = jax.jit(jax.vmap(jax.grad(lambda x: flange_force(params, x, o))))(u)
    # The slope is k times a sum of two sigmoids, one of them < e^-30 here: at most k (measured
    # k (1 - 9.2e-14) at the ends of the range), a few ulp allowed.
    assert np.all(np.isfinite(grads)) and np.all(grads >= 0)
    assert float(grads.max()) <= k * (1 + 1e-15)
    # Half the rail stiffness at the hinge (sigmoid(0) = 1/2): measured 0.
    slope_at_hinge = float(jax.grad(lambda x: flange_force(params, x, o))(half))
    assert slope_at_hinge == pytest.approx(k / 2, rel=1e-15)


def test_flange_unknown_option_raises(params):
    with pytest.raises(ValueError, match="flange"):
        flange_force(params, 0.0, types.SimpleNamespace(flange="cubic"))


# ---------------------------------------------------------------------------------------------
# Normal loads
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("law", LAWS, ids=LAW_IDS)
def test_centred_wheelset_static_loads(params, patch, law):
    q0 = float(static_wheel_load(params))
    f = _forces(params, patch, law)
    # Symmetric: measured 1.3e-16 (N), 2.5e-16 (Q), round-off.
    np.testing.assert_allclose(f.N[:, 0], f.N[:, 1], rtol=2e-15)
    np.testing.assert_allclose(f.Q, q0, rtol=3e-15)
    # The opposite cone-spin forces (~2 kN) cancel between the wheels: measured 4.6e-13 N.
    np.testing.assert_allclose(f.lateral, 0.0, atol=5e-12)
    # Creep-free loads of the centred wheelset: N cos(gamma0) = Q0. Measured 1.3e-16.
    f0 = _forces(params, patch, law, options=railjax.ModelOptions(normal_load_passes=0))
    np.testing.assert_allclose(f0.N, q0 / np.cos(float(params.contact.gamma0)), rtol=2e-15)


@pytest.mark.parametrize("law", LAWS, ids=LAW_IDS)
def test_lateral_force_amplification_kappa(params, patch, law):
    # docs/contact.md §3: with gamma1 = gamma2 = gamma0, load transfer gives sum Y = kappa sum Ty,
    # kappa = e0 / (e0 cos g0 - r0 sin g0) (1.033 here; N = Q0 would be 3 % off).
    p = railjax.with_values(params, eps_gamma=0.0)
    c = p.contact
    kappa = float(c.e0 / (c.e0 * jnp.cos(c.gamma0) - c.r0 * jnp.sin(c.gamma0)))
    assert kappa == pytest.approx(1.0328, abs=5e-5)  # to its 4 decimals: measured 3.3e-5
    f = _forces(p, patch, law, dy=0.04, yaw=-5e-4)
    sum_y, sum_t = f.Y.sum(-1), f.Ty.sum(-1)
    assert np.all(np.abs(sum_t) > 1e3)
    # The balances hold exactly with the returned Ty, whatever the passes: measured 1.6e-16.
    np.testing.assert_allclose(sum_y, kappa * sum_t, rtol=2e-15)
    assert np.all(np.abs(sum_y / (np.cos(float(c.gamma0)) * sum_t) - 1) > 0.03)


@pytest.mark.parametrize("law", LAWS, ids=LAW_IDS)
def test_normal_load_solve_converges(params, patch, law):
    c = params.contact
    q0 = float(static_wheel_load(params))
    state = dict(
        u=[2e-3, -4e-3, 6.5e-3, -1e-3],
        du=0.02,
        dy=0.03,
        yaw=[1e-3, -2e-3, 5e-4, 3e-3],
        dyaw=0.02,
        spin=0.1,
        moment=[1e3, -2e3, 0.0, 5e2],
    )
    state = {k: jnp.asarray(v, dtype=float) for k, v in state.items()}
    s = _state(**state)
    residual = []
    for passes in (1, 2, 12):
        o = railjax.ModelOptions(normal_load_passes=passes)
        f = _forces(params, patch, law, options=o, **state)
        # Vertical and roll balances (docs/contact.md §3) with the returned forces, exact by design:
        # measured 2.5e-16 (vertical) and 1.7e-11 N m = 3.9e-16 e0 Q0 (roll), round-off.
        np.testing.assert_allclose(f.Q.sum(-1), 2 * q0, rtol=3e-15)
        roll = (
            c.r0 * f.Y.sum(-1)
            + c.e0 * (f.Q[:, 0] - f.Q[:, 1])
            - c.r0 * f.Y_flange
            + s["suspension_roll_moment"]
            + params.bodies.J_yw * SPEED / c.r0 * s["dyaw_w"]
        )
        np.testing.assert_allclose(roll, 0.0, atol=4e-15 * c.e0 * q0)
        # Creep-law consistency T = law(N): the fixed point, reached geometrically.
        tx, ty = law.forces(patch, f.N, f.xi_x, f.xi_y, f.spin, SPEED, params)
        residual.append(float(jnp.max(jnp.abs(ty - f.Ty))) / q0)
    assert residual[0] > residual[1] > residual[2]
    polach = isinstance(law, Polach)
    # After 12 passes: measured 3.5e-16 (Polach) and 2.7e-12 (Kalker) of Q0.
    assert residual[-1] < (4e-15 if polach else 3e-11)
    # Contraction per pass, measured 40x (Polach) and 12.6x (Kalker) at these creepages.
    assert residual[1] < residual[0] / (30.0 if polach else 10.0)


def test_flange_roll_sign(params, patch):
    # Flange contact of wheel 1 (u > 6 mm). 'consistent' (-r0 Y_sigma) loads the flanging
    # wheel, the paper's printed '+r0 Y_sigma' unloads it, by ~2 r0 Y_sigma / e0 in Q1 - Q2.
    c = params.contact
    law = LinearKalker()
    fc = _forces(
        params, patch, law, options=railjax.ModelOptions(flange_roll_sign="consistent"), u=8e-3
    )
    fp = _forces(
        params, patch, law, options=railjax.ModelOptions(flange_roll_sign="printed"), u=8e-3
    )
    y_sigma = float(fc.Y_flange[0])
    assert y_sigma == pytest.approx(1e8 * 2e-3, rel=1e-15)  # k_yr (8 - 6) mm: measured 0
    assert np.all(fc.Q[:, 0] > fp.Q[:, 0]) and np.all(fc.Q[:, 1] < fp.Q[:, 1])
    shift = (fc.Q[:, 0] - fc.Q[:, 1]) - (fp.Q[:, 0] - fp.Q[:, 1])
    # The rest of the roll balance (r0 sum Y) changes a little with the loads: measured 0.78 %.
    np.testing.assert_allclose(shift, 2 * c.r0 * y_sigma / c.e0, rtol=0.08)
    # The accelerations barely move: measured 1.6 % (the creep coefficients follow N^(2/3));
    # 2 % is the claim under test, kept.
    np.testing.assert_allclose(fc.lateral, fp.lateral, rtol=0.02)
    bad = types.SimpleNamespace(
        flange="exact",
        flange_roll_sign="upside",
        normal_load_passes=1,
        lateral_creep_over_cos=False,
        elementary="arithmetic",
    )
    with pytest.raises(ValueError, match="flange_roll_sign"):
        z = jnp.zeros(4)
        wheelset_forces(params, bad, patch, law, z, z, z, z, z, z, SPEED, z)


def test_suspension_roll_moment_unloads_wheel_1(params, patch):
    # A positive moment M about x on the wheelset lifts the wheel-1 side: Q1 < Q2.
    c = params.contact
    law = LinearKalker()
    moment = 5e3
    f = _forces(params, patch, law, options=CONVERGED, moment=moment)
    assert np.all(f.Q[:, 0] < f.Q[:, 1])
    # The transfer is not quite M / e0: r0 sum Y adds to the roll balance, through the tilted
    # normal forces (-sin g0 dN) and the cone spin forces, which stop cancelling
    # (Ty_i = side f23(N_i) s with s = sin(g0)/r0 and f23 = k N, k = f23(N0)/N0). With
    # dN = N1 - N2 the vertical and roll balances then give
    #   dQ = t dN,  t = cos g0 + sin g0 s k,
    #   dQ = -M t / (r0 (cos g0 s k - sin g0) + e0 t).
    g0, r0, e0 = float(c.gamma0), float(c.r0), float(c.e0)
    n0 = float(_forces(params, patch, law, options=CONVERGED).N[0, 0])
    k = float(creep_coefficients(patch, n0)[2]) / n0
    s = np.sin(g0) / r0
    t = np.cos(g0) + np.sin(g0) * s * k
    d_q = -moment * t / (r0 * (np.cos(g0) * s * k - np.sin(g0)) + e0 * t)
    # Exact at the fixed point: measured 3.2e-15.
    np.testing.assert_allclose(f.Q[:, 0] - f.Q[:, 1], d_q, rtol=3e-14)
    assert abs(d_q * e0 / moment + 1) > 0.005  # M / e0 alone is 0.7 % off
    # With the default two passes the creep forces lag by one pass: measured 1.7e-5.
    f = _forces(params, patch, law, moment=moment)
    np.testing.assert_allclose(f.Q[:, 0] - f.Q[:, 1], d_q, rtol=2e-4)


# ---------------------------------------------------------------------------------------------
# Symmetry, transformations, gradients
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("law", LAWS, ids=LAW_IDS)
@pytest.mark.parametrize("flange", ["exact", "smooth"])
def test_mirror_symmetry(params, patch, law, flange):
    o = railjax.ModelOptions(flange=flange)
    st = dict(
        u=jnp.array([2e-3, -4e-3, 7e-3, -1e-3]),
        du=jnp.array([0.01, -0.02, 0.03, 0.0]),
        dy=jnp.array([0.012, -0.02, 0.03, 0.01]),
        yaw=jnp.array([1e-3, -2e-3, 5e-4, 3e-3]),
        dyaw=jnp.array([0.02, -0.01, 0.03, 0.01]),
        spin=jnp.array([0.1, -0.2, 0.0, 0.3]),
        moment=jnp.array([1e3, -2e3, 0.0, 5e2]),
    )
    mirrored = {k: (v if k == "spin" else -v) for k, v in st.items()}  # spin_w is not mirrored
    f = _forces(params, patch, law, options=o, **st)
    g = _forces(params, patch, law, options=o, **mirrored)

    def close(a, b, scale):
        # Measured 5.8e-11 N = 1e-15 Q0: round-off of sums of ~1e5 N.
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14 * scale)

    q0 = float(static_wheel_load(params))
    close(g.lateral, -f.lateral, q0)
    close(g.yaw_moment, -f.yaw_moment, q0)
    close(g.spin_moment, f.spin_moment, q0)
    close(g.Q, f.Q[:, ::-1], q0)
    close(g.N, f.N[:, ::-1], q0)
    close(g.X, f.X[:, ::-1], q0)
    close(g.Y, -f.Y[:, ::-1], q0)
    close(g.Y_flange, -f.Y_flange, q0)


def test_vmap_and_jit_match_loop(params, patch):
    o = railjax.ModelOptions(flange="smooth")
    law = Polach()
    batch = jnp.stack([jnp.linspace(-3e-3, 3e-3, 4), jnp.linspace(1e-3, 7e-3, 4)])

    def one(u):
        return wheelset_forces(
            params, o, patch, law, u, 0.1 * u, 0.2 * u, u / 2, u, 0 * u, jnp.asarray(SPEED), 1e5 * u
        )

    vm = jax.jit(jax.vmap(one))(batch)
    for i in range(2):
        ref = one(batch[i])  # eager
        for name in ("lateral", "yaw_moment", "Q", "Ty"):
            # jit may reassociate: measured 6.5e-16 (every value here is > 3 kN).
            np.testing.assert_allclose(getattr(vm, name)[i], getattr(ref, name), rtol=7e-15)


@pytest.mark.parametrize("law", LAWS, ids=LAW_IDS)
def test_check_grads_wheelset_forces(params, patch, law):
    # One load pass keeps the graph small; every link (loads -> law -> loads) is in it.
    o = railjax.ModelOptions(flange="smooth", normal_load_passes=1)
    # Inputs in mm, mm/s... scaled to O(1) so that finite differences with eps 1e-4 are
    # accurate; one wheelset sits in the smooth flange hinge region (6.1 mm).
    scale = jnp.array([1e-3, 1e-2, 1e-2, 1e-3, 1e-2, 0.1, 1e3, 1.0])

    def f(x):
        x = x * scale[:, None]
        r = wheelset_forces(
            params, o, patch, law, x[0], x[1], x[2], x[3], x[4], x[5], SPEED * x[7, 0], x[6]
        )
        return jnp.concatenate([r.lateral, r.yaw_moment, r.spin_moment, r.Q.ravel()]) / 1e4

    x0 = jnp.array(
        [
            [2.0, -4.0, 6.1, -1.0],
            [1.0, -2.0, 3.0, 0.5],
            [1.2, -2.0, 3.0, 1.0],
            [1.0, -2.0, 0.5, 3.0],
            [2.0, -1.0, 3.0, 1.0],
            [1.0, -2.0, 0.3, 3.0],
            [1.0, -2.0, 0.7, 0.5],
            [1.0, 1.0, 1.0, 1.0],
        ]
    )
    # Central differences, eps 1e-4 on O(1) inputs, O(1) outputs: measured 5.1e-7 (cotangent
    # projection), the eps^2 truncation in the steep smooth hinge (width 0.2 mm = 0.2 input
    # units) and Polach's curvature.
    check_grads(jax.jit(f), (x0,), order=1, modes=("fwd", "rev"), eps=1e-4, atol=2e-6, rtol=2e-6)
