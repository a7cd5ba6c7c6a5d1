"""Hertz ellipse, Kalker coefficients and the creep laws (docs/contact.md §4)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import railjax
from railjax.model import creep, hertz
from railjax.model.creep import (
    LinearKalker,
    Polach,
    contact_patch,
    creep_coefficients,
    creep_law,
    kalker_coefficients,
    polach_k_m_printed,
    semi_axes,
    spin_corrected_lateral_creepage,
)
from railjax.model.hertz import hertz_m_n, hertz_semi_axes


# ---------------------------------------------------------------------------------------------
# Hertz
# ---------------------------------------------------------------------------------------------
def test_hertz_worked_figure(params):
    # docs/contact.md §4: coned wheel on the 0.30 m rail crown, N = Q0, E = 2.1e11, nu = 0.3.
    p = railjax.with_values(params, wheel_transverse_radius=1e9)
    patch = jax.jit(contact_patch)(p)
    # docs/contact.md §4 prints 57.6 kN: half its last digit (measured 34 N off).
    assert float(patch.q0) == pytest.approx(57.6e3, abs=50.0)
    f11, f22, _ = creep_coefficients(patch, patch.q0)
    # Printed to two digits, so the bound is half the last digit (for b that is 1.1 %: the old
    # 1 % is tighter and kept). Measured: a 41 um, b 17 um, f11 0.019 MN, f22 0.023 MN off.
    assert float(patch.a0) == pytest.approx(6.0e-3, abs=0.05e-3)
    assert float(patch.b0) == pytest.approx(4.5e-3, rel=0.01)
    assert float(f11) == pytest.approx(9.6e6, abs=0.05e6)
    assert float(f22) == pytest.approx(8.8e6, abs=0.05e6)


# docs/contact.md §4 table (theta [deg], m, n) except n(10 deg), see below.
_SPEC_MN = [
    (10.0, 6.612, None),
    (20.0, 3.8, 0.41),
    (30.4, 2.70, 0.496),
    (41.41, 2.07, 0.577),
    (49.46, 1.77, 0.637),
    (60.0, 1.49, 0.717),
    (69.51, 1.29, 0.797),
    (75.52, 1.20, 0.851),
    (81.37, 1.11, 0.907),
    (90.0, 1.00, 1.00),
]


@pytest.mark.parametrize("theta, m_ref, n_ref", _SPEC_MN)
def test_hertz_m_n_against_spec_table(theta, m_ref, n_ref):
    m, n = hertz_m_n(theta)
    # The bound is set by the printed table, not by the code: exact theory is within 0.6 % of
    # the classical values everywhere (measured up to 5.2e-3: m(75.52) = 1.194, printed 1.20).
    assert float(m) == pytest.approx(m_ref, rel=6e-3)
    if n_ref is not None:
        assert float(n) == pytest.approx(n_ref, rel=6e-3)


def _hertz_exact(theta_deg):
    """(g = b/a, m, n) of the Hertz ellipse at theta [deg], from scipy's complete elliptic
    integrals (Johnson 1985 eq. 4.39) and a root finder: independent of railjax's AGM table."""
    from scipy import optimize, special

    def cos_theta(g):
        k_int, e_int = special.ellipk(1.0 - g * g), special.ellipe(1.0 - g * g)
        ratio = (e_int / g**2 - k_int) / (k_int - e_int)  # B/A
        return (ratio - 1.0) / (ratio + 1.0)

    target = np.cos(np.radians(theta_deg))
    g = optimize.brentq(lambda g: cos_theta(g) - target, 1e-3, 1.0 - 1e-6, xtol=1e-17, rtol=1e-15)
    e_int = special.ellipe(1.0 - g * g)
    return g, np.cbrt(2.0 * e_int / (np.pi * g * g)), np.cbrt(2.0 * e_int * g / np.pi)


def test_hertz_m_n_against_elliptic_integrals():
    # On the 0.5 deg nodes and midway between them (where cubic Hermite interpolation errs
    # most), 5.25 .. 89.75 deg.
    thetas = np.arange(5.25, 89.8, 0.25)
    exact = np.array([_hertz_exact(t)[1:] for t in thetas])
    m, n = hertz_m_n(jnp.asarray(thetas))
    # Measured 9.3e-7 (m, near 5 deg) and 4.6e-7 (n): the interpolation error of the table.
    np.testing.assert_allclose(np.asarray(m), exact[:, 0], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(n), exact[:, 1], rtol=5e-6)


def test_hertz_n_at_10_degrees_is_self_consistent():
    # Printed n(10 deg) = 0.319 is 2.6 % off exact theory; the semi-axis ratio n/m must equal
    # b/a, which at cos(theta) = cos(10 deg) is g = 0.04704 (Johnson eq. 4.39, via scipy).
    g, _, n_exact = _hertz_exact(10.0)
    # railjax's AGM elliptic integrals give back cos(10 deg) at that g: measured 2.3e-16.
    cos_theta, _, _ = hertz._hertz_of_ratio_np(np.array([g]))
    assert cos_theta[0] == pytest.approx(np.cos(np.radians(10.0)), rel=2e-15)
    m, n = hertz_m_n(10.0)
    # 10 deg is a table node: measured 3.1e-15 (n/m) and 1.1e-15 (n), round-off of the table.
    assert float(n) / float(m) == pytest.approx(g, rel=3e-14)
    assert float(n) == pytest.approx(n_exact, rel=1e-14)
    assert float(n) == pytest.approx(0.311, abs=5e-4)  # theory to 3 digits, not 0.319
    assert abs(0.319 / 6.612 / g - 1) > 0.02  # the printed pair is inconsistent


def test_hertz_curvature_ratio_by_direct_integration():
    # Independent check of the ellipse shape: integrate the surface displacement under the
    # Hertz pressure (Boussinesq) for b/a = g and read the curvature ratio B/A.
    from scipy import integrate

    g = 0.6
    cos_theta, _, _ = hertz._hertz_of_ratio_np(np.array([g]))

    def disp(x0, y0):
        def inner(phi):
            c, s = np.cos(phi), np.sin(phi)
            qa = (c / 1.0) ** 2 + (s / g) ** 2
            qb = 2.0 * (x0 * c + y0 * s / g**2)
            qc = x0**2 + (y0 / g) ** 2 - 1.0
            rmax = (-qb + np.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)

            def f(r):
                return np.sqrt(max(0.0, 1.0 - (x0 + r * c) ** 2 - ((y0 + r * s) / g) ** 2))

            return integrate.quad(f, 0.0, rmax, epsabs=1e-11, epsrel=1e-11)[0]

        return integrate.quad(inner, 0.0, 2 * np.pi, epsabs=1e-10, epsrel=1e-10, limit=100)[0]

    u0 = disp(0.0, 0.0)
    curv_a = (u0 - disp(0.5, 0.0)) / 0.25
    curv_b = (u0 - disp(0.0, 0.5 * g)) / (0.25 * g * g)
    ratio = curv_b / curv_a
    # Measured 1.1e-12: quadrature at epsrel 1e-10..1e-11 (the displacement is exactly
    # quadratic inside the patch, so the differences add no truncation error).
    assert (ratio - 1) / (ratio + 1) == pytest.approx(cos_theta[0], rel=1e-11)


def test_hertz_circle_and_orientation():
    # Equal curvatures -> circle; swapping the curvatures swaps the semi-axes.
    # Measured 0 in both: the same spline evaluated at t and -t, so a few ulp at most.
    a, b = hertz_semi_axes(5e4, 1.0, 1.0, 2.1e11, 0.3)
    assert float(a) == pytest.approx(float(b), rel=1e-15)
    a1, b1 = hertz_semi_axes(5e4, 1.0, 2.0, 2.1e11, 0.3)
    a2, b2 = hertz_semi_axes(5e4, 2.0, 1.0, 2.1e11, 0.3)
    assert float(a1) > float(b1)  # smaller curvature sum along x -> longer along x
    np.testing.assert_allclose([a1, b1], [b2, a2], rtol=1e-15)


def test_hertz_smooth_through_circle():
    # d a / d B_H is continuous where the roles of m and n swap (A_H = B_H).
    def a_of(by):
        return hertz_semi_axes(5e4, 1.0, by, 2.1e11, 0.3)[0]

    g_lo, g_hi = jax.jit(jax.vmap(jax.grad(a_of)))(jnp.array([1.0 - 1e-7, 1.0 + 1e-7]))
    assert np.isfinite(g_lo) and np.isfinite(g_hi)
    # Measured 2.0e-7, the curvature over the 2e-7 between the two points; a slope jump where
    # m and n swap would be O(1).
    assert float(g_lo) == pytest.approx(float(g_hi), rel=2e-6)


def test_scaled_semi_axes_equal_the_hertz_solution_at_that_load(params, patch):
    # The run-time scaling of the static patch by (N/Q0)^(1/3) must give the same ellipse as
    # solving Hertz afresh at N with the same curvatures (Hertz: a, b ~ N^(1/3)).
    c = params.contact
    curv_x = 0.5 / c.r0
    curv_y = 0.5 * (1.0 / c.rail_crown_radius - 1.0 / c.wheel_transverse_radius)
    for ratio in (0.3, 1.0, 2.5):
        a, b = semi_axes(patch, ratio * patch.q0)
        a_h, b_h = hertz_semi_axes(
            ratio * patch.q0, curv_x, curv_y, c.young_modulus, c.poisson_ratio
        )
        # Measured 2.2e-16: round-off of two cube roots.
        assert float(a) == pytest.approx(float(a_h), rel=2e-15)
        assert float(b) == pytest.approx(float(b_h), rel=2e-15)


def test_patch_is_differentiable(params):
    def f11_of(radius, mu):
        p = railjax.with_values(params, wheel_transverse_radius=radius, mu=mu)
        return creep_coefficients(contact_patch(p), 5e4)[0]

    g = jax.jit(jax.grad(f11_of, argnums=(0, 1)))(0.45, 0.3)
    assert np.isfinite(g[0]) and float(g[0]) != 0.0
    assert float(g[1]) == 0.0  # Kalker coefficients do not depend on friction


# ---------------------------------------------------------------------------------------------
# Kalker table
# ---------------------------------------------------------------------------------------------
def test_kalker_reproduces_table_nodes():
    c = np.stack(kalker_coefficients(jnp.asarray(creep.KALKER_A_OVER_B)), axis=-1)
    # Measured 2.1e-16: the spline of log c passes through the nodes; exp/log round-off.
    np.testing.assert_allclose(c, creep.KALKER_TABLE, rtol=2e-15)


def test_kalker_smooth_and_monotone():
    x = jnp.exp(jnp.linspace(np.log(0.1), np.log(10.0), 801))
    c = np.stack(kalker_coefficients(x), axis=-1)
    assert np.all(np.diff(c, axis=0) > 0)  # all three grow with a/b, no spline overshoot
    grads = jax.jit(jax.vmap(jax.jacfwd(lambda r: jnp.stack(kalker_coefficients(r)))))(x)
    assert np.all(np.isfinite(grads)) and np.all(grads > 0)
    # Between nodes 1/0.9 and 1/0.8 the value stays between its neighbours.
    mid = kalker_coefficients(1.0 / 0.85)
    assert 4.22 < float(mid[0]) < 4.36 and 3.81 < float(mid[1]) < 3.99


# ---------------------------------------------------------------------------------------------
# Creep laws
# ---------------------------------------------------------------------------------------------
def _both(patch, params, n, xx, xy, sp, speed=30.0, law=None):
    law = law or Polach()
    tp = law.forces(patch, n, xx, xy, sp, speed, params)
    tk = LinearKalker().forces(patch, n, xx, xy, sp, speed, params)
    return np.array(tp), np.array(tk)


# Pure creepages (docs/contact.md §4 step 6), tolerance on |T_polach - T_kalker| / |T_kalker|:
# 10x the measured departure from linearity, (2/3) eps^2 for the translational cases (1.5e-5,
# 5.8e-5, 1.1e-5, 4.2e-5: quadratic in the creepage) and 9.3e-7 for pure spin.
@pytest.mark.parametrize(
    "creepage, tol",
    [
        ((1e-5, 0.0, 0.0), 1.5e-4),
        ((-2e-5, 0.0, 0.0), 6e-4),
        ((0.0, 1e-5, 0.0), 1.1e-4),
        ((0.0, -2e-5, 0.0), 4.2e-4),
        ((0.0, 0.0, 1e-3), 1e-5),
    ],
    ids=["long+", "long-", "lat+", "lat-", "spin"],
)
def test_polach_equals_kalker_at_small_creepage(params, patch, creepage, tol):
    tp, tk = _both(patch, params, 0.9 * patch.q0, *creepage)
    scale = np.max(np.abs(tk))
    assert scale > 0
    np.testing.assert_allclose(tp, tk, rtol=0, atol=tol * scale)


def _sine_between(t, xi):
    """sin of the angle between the force (tx, ty) and the creepage (xi_x, xi_y)."""
    return float(t[0] * xi[1] - t[1] * xi[0]) / float(jnp.hypot(*t)) / np.hypot(*xi)


def test_polach_saturates_at_mu_n(params, patch):
    n = patch.q0
    mu = float(params.contact.mu)
    for cr in [(0.3, 0.0, 0.0), (0.0, -0.3, 0.0), (0.2, 0.2, 0.0), (-0.5, 0.1, 0.0)]:
        t = Polach().forces(patch, n, *cr, 30.0, params)
        # Large creepage: F -> mu N up to O(1/eps^3), eps > 100 here (measured 2.8e-7).
        assert float(jnp.hypot(*t)) == pytest.approx(mu * float(n), rel=3e-6)
        # Without spin the force is exactly antiparallel to the creepage (measured 0).
        assert _sine_between(t, cr[:2]) == pytest.approx(0.0, abs=1e-15)
        assert float(t[0] * cr[0] + t[1] * cr[1]) < 0
    a, _ = semi_axes(patch, n)
    for cr in [(0.2, 0.2, 0.1), (-0.5, 0.1, 0.5)]:
        t = Polach().forces(patch, n, *cr, 30.0, params)
        # With spin adding to xi_y, the resultant is mu N xi / xi_C (< mu N): the spin widens
        # the slip (xi_C, from the rule of step 1) but the force stays along (xi_x, xi_y) up
        # to F_yS ~ 1/eps_M^3. Measured 4.6e-7 (magnitude) and 2.5e-6 (direction).
        xi = np.hypot(cr[0], cr[1])
        xi_c = np.sqrt(cr[0] ** 2 + float(spin_corrected_lateral_creepage(cr[1], cr[2], a)))
        assert xi_c > xi
        assert float(jnp.hypot(*t)) == pytest.approx(mu * float(n) * xi / xi_c, rel=5e-6)
        assert _sine_between(t, cr[:2]) == pytest.approx(0.0, abs=3e-5)
        assert float(jnp.hypot(*t)) < mu * float(n)


def test_forces_oppose_creepage(params, patch):
    rng = np.random.default_rng(0)
    for _ in range(20):
        xx, xy = rng.normal(scale=3e-3, size=2)
        for law in (Polach(), LinearKalker()):
            tx, ty = law.forces(patch, patch.q0, xx, xy, 0.0, 30.0, params)
            assert float(tx * xx + ty * xy) < 0  # dissipative: power T . xi < 0
            assert np.sign(float(tx)) == -np.sign(xx)
        # Pure spin: Kalker's sign, Ty = -f23 spin.
        tx, ty = Polach().forces(patch, patch.q0, 0.0, 0.0, 0.05, 30.0, params)
        assert float(ty) < 0 and float(tx) == 0.0


def test_k_m_closed_form_equals_printed():
    # An algebraic identity (the docstring's simplification), checked numerically.
    eps = jnp.geomspace(1e-4, 1e3, 200)
    printed = polach_k_m_printed(eps)
    closed = -(2.0 / 3.0) * eps / (1.0 + eps**2) ** 2
    # Measured 5.7e-13: the printed form cancels (terms ~1, result ~eps^-3), worst at eps = 10.
    np.testing.assert_allclose(closed[eps < 10], printed[eps < 10], rtol=6e-12, atol=0)


def test_pure_spin_force_peaks_at_nine_sixteenths_of_kalker(params, patch):
    # Pure spin: Ty = (9/16) N mu (1 + 6.3 (1 - e^(-a/b))) K_M(eps_M) with eps_M ~ |spin|, so
    # Ty / (-f23 spin) = K_M(eps_M) / (-(2/3) eps_M) (the small-spin limit is Kalker's). The
    # printed K_M peaks at eps_M = 1/sqrt(3), where that ratio is 9/16: the law's own K_M must
    # give a force peak of 9/16 of the linear Kalker force at the same spin.
    from scipy import optimize

    n = patch.q0
    _, _, f23 = creep_coefficients(patch, n)

    def ty(spin):
        return Polach().forces(patch, n, 0.0, 0.0, spin, 30.0, params)[1]

    slope = jax.jit(jax.grad(ty))
    spin_peak = optimize.brentq(lambda s: float(slope(s)), 0.3, 3.0, xtol=1e-15, rtol=1e-15)
    ratio = float(ty(spin_peak)) / (-float(f23) * spin_peak)
    e_peak = optimize.brentq(
        lambda e: float(jax.grad(polach_k_m_printed)(e)), 0.3, 0.9, xtol=1e-15, rtol=1e-15
    )
    printed_ratio = float(polach_k_m_printed(e_peak)) / (-(2.0 / 3.0) * e_peak)
    # Peaks located by root-finding the slope. Measured 2.0e-16 (printed K_M) and 7.9e-16 (the
    # law, through its eps_M, semi-axes and f23): round-off.
    assert e_peak == pytest.approx(1.0 / np.sqrt(3.0), rel=1e-14)
    assert printed_ratio == pytest.approx(9.0 / 16.0, rel=1e-14)
    assert ratio == pytest.approx(9.0 / 16.0, rel=1e-14)


@pytest.mark.parametrize("law", [Polach(), LinearKalker()], ids=["polach", "kalker"])
def test_finite_values_and_gradients_at_zero_creepage(params, patch, law):
    def f(x):
        tx, ty = law.forces(patch, patch.q0, x[0], x[1], x[2], 30.0, params)
        return jnp.stack([tx, ty])

    x0 = jnp.zeros(3)
    val = jax.jit(f)(x0)
    jac = jax.jit(jax.jacfwd(f))(x0)
    jac_rev = jax.jit(jax.jacrev(f))(x0)
    assert np.all(val == 0.0)
    assert np.all(np.isfinite(jac)) and np.all(np.isfinite(jac_rev))
    np.testing.assert_allclose(jac, jac_rev, rtol=2e-15)  # measured 1.8e-16: round-off
    f11, f22, f23 = creep_coefficients(patch, patch.q0)
    # Spin slope is Kalker's (docs/contact.md §4 step 6). Measured 0 for both laws: a few ulp.
    assert float(jac[1, 2]) == pytest.approx(-float(f23), rel=1e-15)
    # Linear Kalker: the law itself. Polach: at exactly zero the creepage direction, hence
    # C_jj, is undefined; the law's JVP takes the one-sided limit along each creepage (C_jj =
    # c11 along xi_x, c22 along xi_y), which is Kalker's slope (docs/contact.md §4 step 6), not the
    # isotropic mean of c11, c22 the safe norm gives the value. Measured 0 for both (Polach:
    # F / xi_C at xi_C = eta, where the saturation's eps^2 is ~1e-30).
    np.testing.assert_allclose(jac[0, 0], -f11, rtol=1e-15)
    np.testing.assert_allclose(jac[1, 1], -f22, rtol=1e-15)


def test_polach_gradients_check(params, patch):
    # Generic combined creepage, scaled to O(1) inputs and outputs for the finite differences.
    def f(x):
        tx, ty = Polach().forces(
            patch, patch.q0 * (1 + 0.1 * x[3]), 1e-3 * x[0], 1e-3 * x[1], 0.1 * x[2], 30.0, params
        )
        return jnp.stack([tx, ty]) / 1e4

    # Central differences with eps 1e-4 on O(1) inputs: measured 1.1e-8 (truncation, eps^2).
    check_grads(
        jax.jit(f),
        (jnp.array([0.7, -0.4, 0.9, 0.3]),),
        order=1,
        modes=("fwd", "rev"),
        eps=1e-4,
        atol=3e-8,
        rtol=3e-8,
    )


def test_falling_friction_lowers_force_at_high_slip(params, patch):
    # Polach 2005, A = 0.4, B = 0.6 s/m: mu falls from mu0 at zero slip velocity w to A mu0 as
    # w -> inf, its excess over A mu0 halving every ln(2)/B = 1.16 m/s of slip velocity.
    wet = railjax.with_values(params, polach_A=0.4, polach_B=0.6)

    def ratio(xx, speed):
        t_const = Polach().forces(patch, patch.q0, xx, 0.0, 0.0, speed, params)[0]
        t_fall = Polach().forces(patch, patch.q0, xx, 0.0, 0.0, speed, wet)[0]
        return float(t_fall / t_const)

    # Slip velocity 5e-5 m/s, linear range: the force does not depend on mu at first order.
    # Measured 4.9e-12.
    assert ratio(1e-6, 50.0) == pytest.approx(1.0, rel=5e-11)
    # Saturated, w = 500 m/s: the force is A mu0 N. Measured 4.3e-12 (O(1/eps^3)).
    assert ratio(10.0, 50.0) == pytest.approx(0.4, rel=5e-11)
    # Saturated, w = ln(2)/B: halfway, (1 + A)/2 = 0.7. Measured 1.1e-7 (O(1/eps^3), eps ~ 100).
    assert ratio(0.3, np.log(2.0) / (0.6 * 0.3)) == pytest.approx(0.7, rel=1.2e-6)


def test_spin_corrected_creepage_rule():
    a = 5e-3
    # The max of the squares is rounded over _ETA_RULE = 1e-12: at a distance d from the kink it
    # errs by ~_ETA_RULE^2 / (4 d). Measured 8.9e-14, 3.3e-13 and 1.1e-15 below.
    # Same sense: the spin adds to |xi_y|.
    assert float(spin_corrected_lateral_creepage(1e-3, 0.1, a)) == pytest.approx(
        1.5e-3**2, rel=1e-12
    )
    # Opposite sense: |xi_y + spin a| < |xi_y| -> xi_yC = xi_y (Polach 1999), not the reduction.
    assert float(spin_corrected_lateral_creepage(1e-3, -0.1, a)) == pytest.approx(
        1e-3**2, rel=3e-12
    )
    # Opposite but large spin: |xi_y + spin a| = 4e-3 > |xi_y| again.
    assert float(spin_corrected_lateral_creepage(1e-3, -1.0, a)) == pytest.approx(
        4e-3**2, rel=1e-14
    )
    # No spin: exact (rounding vanishes where the two branches are equal).
    assert float(spin_corrected_lateral_creepage(3e-4, 0.0, a)) == 3e-4**2


def test_spin_rule_choice_in_forces(params, patch):
    # With the rule as printed, pure spin gives Kalker's -f23 spin (tested above); with the
    # opposite inequality it would give no force. Here: a lateral creepage opposing a moderate
    # spin must give the force computed with xi_yC = xi_y, i.e. the same saturation (F part)
    # as without spin.
    n = patch.q0
    xy, sp = 2e-3, -0.2  # spin a ~ -1.1e-3: |xy + sp a| < |xy|
    a, _ = semi_axes(patch, n)
    assert abs(xy + sp * float(a)) < abs(xy)
    tx, ty = Polach().forces(patch, n, 1e-3, xy, sp, 30.0, params)
    tx0, _ = Polach().forces(patch, n, 1e-3, xy, 0.0, 30.0, params)
    # Tx depends on spin only through xi_C: unchanged when xi_yC = xi_y. Measured 4.5e-15: the
    # rounded max shifts xi_yC^2 by ~_ETA_RULE^2 / (4 d) with d ~ 3e-6 here.
    assert float(tx) == pytest.approx(float(tx0), rel=5e-14)
    # Same-sense spin increases xi_C and lowers the longitudinal force.
    tx_same, _ = Polach().forces(patch, n, 1e-3, xy, -sp, 30.0, params)
    assert abs(float(tx_same)) < abs(float(tx0)) * 0.99


def test_creep_law_factory():
    assert isinstance(creep_law(railjax.ModelOptions(creep_law="polach")), Polach)
    assert isinstance(creep_law(railjax.ModelOptions(creep_law="kalker")), LinearKalker)

    class Fake:
        creep_law = "fastsim"

    with pytest.raises(ValueError, match="creep_law"):
        creep_law(Fake())


def test_laws_are_hashable_and_jittable(params, patch):
    assert hash(Polach()) == hash(Polach()) and Polach() == Polach()

    @jax.jit
    def f(law, x):
        return law.forces(patch, patch.q0, x, 0.0, 0.0, 30.0, params)[0]

    # Measured 1.4e-5: Polach's (2/3) eps^2 departure from Kalker at xi_x = 1e-5.
    assert float(f(Polach(), 1e-5)) == pytest.approx(float(f(LinearKalker(), 1e-5)), rel=1.5e-4)
