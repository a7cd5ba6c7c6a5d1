"""Tangent of the Polach law at zero translational creepage, and the Polach linearisation.

Polach's ``C_jj = sqrt((c11 xi_x/xi)^2 + (c22 xi_y/xi)^2)`` (docs/contact.md §4 step 2)
depends on the direction of ``(xi_x, xi_y)`` only, so it has no limit at ``xi = 0``. The
centred wheelset sits exactly there, with the cone's static spin ``psi = -+ sin(gamma0) / r0``
keeping ``xi_C = |psi a| > 0`` (docs/contact.md §4 step 7). The law's JVP must give each creep slope
the one-sided limit along its own creepage (``c11`` along ``xi_x``, ``c22`` along ``xi_y``), not the
isotropic mean the safe norm gives the value; these tests hold it to difference quotients of the law
and to central differences of the whole vector field.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import railjax
from railjax.analysis import critical_speed as critical_speed_mod
from railjax.analysis import modes as modes_mod
from railjax.common.units import kmh_to_ms
from railjax.model import linearise
from railjax.model.creep import Polach, creep_coefficients
from railjax.model.dynamics import initial_state, make_vector_field, prepare

POLACH = railjax.ModelOptions(creep_law="polach")
KALKER = railjax.ModelOptions(creep_law="kalker")


def _static_spin(params):
    """Spin creepage [1/m] of wheel 1 of the centred wheelset, ``-sin(gamma0) / r0``."""
    return -np.sin(float(params.contact.gamma0)) / float(params.contact.r0)


def _law(params, patch, spin0, speed=55.0):
    """``x = (xi_x, xi_y, spin - spin0) -> (Tx, Ty)`` of the Polach law at the static load."""

    def f(x):
        tx, ty = Polach().forces(patch, patch.q0, x[0], x[1], spin0 + x[2], speed, params)
        return jnp.stack([tx, ty])

    return f


@pytest.mark.parametrize("spin_sign", [1.0, -1.0], ids=["wheel1", "wheel2"])
def test_centred_tangent_is_the_one_sided_directional_limit(params, patch, spin_sign):
    f = jax.jit(_law(params, patch, spin_sign * _static_spin(params)))
    x0 = jnp.zeros(3)
    jac = np.asarray(jax.jit(jax.jacfwd(f))(x0))
    jac_rev = np.asarray(jax.jit(jax.jacrev(f))(x0))
    np.testing.assert_allclose(jac, jac_rev, rtol=1e-14, atol=0)  # measured: equal
    f0 = np.asarray(f(x0))
    # One-sided difference quotients along each translational creepage, from both sides, at
    # h = 1e-8 (far above the safe-norm eta = 1e-12, far below the creepage psi a ~ 5e-4 over
    # which the law bends). Measured: 6.5e-10 (x), 1.1e-6 (y, the spin rule's curvature, linear
    # in h); the cross quotients are O(h) (Ty is even in xi_x): 3.8e1 N per unit creepage.
    h = 1e-8
    for k in (0, 1):
        e = jnp.zeros(3).at[k].set(h)
        forward = (np.asarray(f(e)) - f0) / h
        backward = (f0 - np.asarray(f(-e))) / h
        for q in (forward, backward):
            assert q[k] == pytest.approx(jac[k, k], rel=1e-5)
            assert abs(q[1 - k]) < 1e-5 * abs(jac[k, k])
        assert jac[1 - k, k] == 0.0
    # The slopes are Kalker's reduced by the saturation at xi_C = |psi a| (docs/contact.md §4
    # step 7), by the same few per cent in both directions (measured 0.9626, 0.9635); the
    # isotropic mean of c11, c22 would give 0.928 and 1.091 on this patch (a/b = 0.64).
    f11, f22, _ = creep_coefficients(patch, patch.q0)
    ratio_x, ratio_y = jac[0, 0] / -float(f11), jac[1, 1] / -float(f22)
    assert 0.95 < ratio_x < 0.98 and 0.95 < ratio_y < 0.98
    assert ratio_x == pytest.approx(ratio_y, abs=0.005)


def test_zero_spin_tangent_is_kalker(params, patch):
    # docs/contact.md §4 step 6: at zero creepage the slopes are -f11, -f22 and -f23 for spin, from
    # every side. Measured: equal (0 and a few ulp).
    f = _law(params, patch, 0.0)
    jac = np.asarray(jax.jit(jax.jacfwd(f))(jnp.zeros(3)))
    f11, f22, f23 = (float(c) for c in creep_coefficients(patch, patch.q0))
    np.testing.assert_allclose(np.diag(jac[:, :2]), [-f11, -f22], rtol=1e-14)
    assert jac[1, 2] == pytest.approx(-f23, rel=1e-14)


def test_second_order_through_the_centred_tangent(params, patch):
    # The creep slope at the centred point as a function of the normal load: its derivative
    # (forward over the custom JVP) equals central differences of the slope. Measured 1e-9.
    spin0 = _static_spin(params)

    def slopes(n):
        def f(x):
            tx, ty = Polach().forces(patch, n, x[0], x[1], spin0, 55.0, params)
            return jnp.stack([tx, ty])

        return jnp.diag(jax.jacfwd(f)(jnp.zeros(2)))

    n0 = float(patch.q0)
    d = np.asarray(jax.jit(jax.jacfwd(slopes))(n0))
    g = jax.jit(slopes)
    dn = 1e-3 * n0
    fd = (np.asarray(g(n0 + dn)) - np.asarray(g(n0 - dn))) / (2 * dn)
    np.testing.assert_allclose(d, fd, rtol=1e-6)


def test_values_are_unchanged_by_the_tangent_rule(params, patch):
    # The custom JVP changes tangents only: the undifferentiated law is the printed one op for
    # op, and the primal of a differentiated call equals it up to the rounding of a program
    # fused differently (measured 8.6e-16 relative, 1 ulp), also at exactly zero creepage.
    rng = np.random.default_rng(3)
    x = rng.normal(size=(3, 64)) * np.array([[1e-3], [1e-3], [0.1]])
    x[:2, :8] = 0.0  # xi = 0 exactly
    x[0, 8:16] = 0.0
    x[1, 16:24] = 0.0
    xs = tuple(jnp.asarray(v) for v in x)
    n = jnp.full(64, float(patch.q0))

    def f(xx, xy, sp):
        return jnp.stack(Polach().forces(patch, n, xx, xy, sp, 55.0, params))

    plain = np.asarray(jax.jit(f)(*xs))
    primal, _ = jax.jit(lambda *a: jax.jvp(f, a, tuple(jnp.ones_like(v) for v in a)))(*xs)
    np.testing.assert_allclose(np.asarray(primal), plain, rtol=2e-15, atol=0)
    # Translational forces vanish with their creepage, so the rule's choice at xi = 0 cannot
    # reach a value.
    assert np.all(plain[0, :8] == 0.0)


def _vector_field_jacobians(params, options, speed_kmh):
    """(``modes.jacobian``, central differences of the vector field) at the centred state."""
    model = prepare(params)
    a = np.asarray(jax.jit(linearise.jacobian, static_argnums=2)(model, speed_kmh, options))
    vf = make_vector_field(options)
    args = (model, linearise.zero_track(), jnp.asarray(kmh_to_ms(speed_kmh)))
    x0 = initial_state()
    n = x0.shape[0]
    # Every state component moves each wheel's creepage along one axis only (u and spin_w: xi_x;
    # yaw_w, dy_w: xi_y; dyaw_w: xi_x and spin), so the central differences are the directional
    # derivatives the tangent must match. Step 1e-7 on O(1e-3)-O(1) states (float64).
    h = 1e-7
    steps = h * jnp.eye(n)
    f = jax.jit(jax.vmap(lambda s: vf(jnp.zeros(()), s, args)))
    fd = (np.asarray(f(x0 + steps)) - np.asarray(f(x0 - steps))).T / (2 * h)
    return a, fd


@pytest.mark.parametrize("options", [POLACH, KALKER], ids=["polach", "kalker"])
def test_jacobian_equals_central_differences_of_the_vector_field(params, options):
    a, fd = _vector_field_jacobians(params, options, 200.0)
    # Per column, relative to the column's largest entry. Measured 9.3e-8 (Polach, the law's
    # curvature over the step) and 1.3e-10 (Kalker, round-off). The mean C_jj at xi = 0 gave
    # 8.2e-2 (Polach).
    scale = np.max(np.abs(fd), axis=0, keepdims=True)
    scale = np.where(scale > 0, scale, np.max(np.abs(fd)))
    np.testing.assert_array_less(np.abs(a - fd) / scale, 1e-6)


def test_polach_hunting_at_200_kmh(params):
    # Least-damped bogie/wheelset mode at 200 km/h and the linear critical speed, Polach vs
    # linear Kalker (reference car). Measured: Polach 4.358 Hz, zeta 0.0724, 233.7 km/h;
    # Kalker 4.415 Hz, zeta 0.0699, 233.1 km/h. With the mean C_jj at xi = 0 the Polach
    # tangent gave 4.370 Hz, zeta 0.1067 and 249.0 km/h.
    ms = modes_mod.modes(params, 200.0, POLACH)
    i = min(
        (i for i, d in enumerate(ms.dominant) if d.startswith(("bogie", "wheelset"))),
        key=lambda i: ms.damping_ratio[i],
    )
    assert ms.dominant[i].startswith("bogie lateral")
    assert ms.frequency_hz[i] == pytest.approx(4.358, abs=0.005)
    assert ms.damping_ratio[i] == pytest.approx(0.0724, abs=0.0005)
    assert critical_speed_mod.critical_speed(params, 150.0, 350.0, options=POLACH) == pytest.approx(
        233.7, abs=0.5
    )
