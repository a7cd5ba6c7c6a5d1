"""The table's own flange (docs/geometry.md §5): the rails give way in series with the contact,
no dead-band spring acts as well, and a table without a flange keeps the linear model's spring.

The rail balance ``u_c + G(u_c) / k_yr = u`` is checked against an independent root: ``G``
rebuilt from the lookup's angles through the normal-load solve of the contact module, the root
found by scipy's brentq.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import railjax
from railjax.model.contact import solve_normal_loads, wheelset_forces
from railjax.model.creep import contact_patch, creep_law
from railjax.model.wheelrail import runtime as rt


@pytest.fixture(scope="module")
def car():
    railjax.configure()
    return railjax.load_preset("dumitriu2016-s1002")


def _resultant(car, cells, u):
    """``G(u)`` [N] at the creep-free loads, from the lookup and the contact module's solve."""
    tc = rt.lookup(cells, jnp.asarray(u))
    zeros = jnp.zeros_like(tc.r)
    sin_cos = (tc.sin_gamma, tc.cos_gamma)
    n = solve_normal_loads(car, None, zeros, zeros[..., 0], sin_cos_gamma=sin_cos)
    return np.asarray(n[..., 0] * tc.sin_gamma[..., 0] - n[..., 1] * tc.sin_gamma[..., 1])


def test_the_rails_give_way_under_the_wheelsets_creep_free_force(car):
    cells = rt.table_cells(car.wheel_rail, car)
    k_yr = float(car.track.k_yr)
    # From the tread through the flange root to the flange, both sides, up to the lifted wheel.
    u = np.concatenate([np.linspace(-8e-3, 8e-3, 81), [4.9e-3, 6.1e-3, 6.6e-3, 7.3e-3]])
    u_c, rate = jax.jit(rt.rail_contact)(cells, jnp.asarray(u))
    peak = float(cells.peak_m[1])
    for x, got in zip(u, np.asarray(u_c), strict=True):
        if abs(x) < 1e-12:  # centred: the rails carry nothing
            assert abs(got) < 1e-12
            continue
        lo, hi = sorted((0.0, float(np.clip(x, -peak, peak))))
        root = brentq(lambda y, x=x: y + _resultant(car, cells, y) / k_yr - x, lo, hi, xtol=1e-15)
        # The run's resultant is the spline of G, the check's G of the splines of the angles.
        assert got == pytest.approx(root, abs=2e-8), x
    assert np.any(np.abs(u - np.asarray(u_c)) > 1e-3)  # the flange pressed the rail by > 1 mm
    # The rate is the implicit function's derivative, and autodiff gives the same.
    grad = jax.vmap(jax.grad(lambda x: rt.rail_contact(cells, x)[0]))(jnp.asarray(u))
    np.testing.assert_allclose(grad, rate, rtol=1e-10)
    h = 1e-9
    fd = (np.asarray(rt.rail_contact(cells, jnp.asarray(u + h))[0])
          - np.asarray(rt.rail_contact(cells, jnp.asarray(u - h))[0])) / (2 * h)  # fmt: skip
    np.testing.assert_allclose(rate, fd, rtol=1e-5, atol=1e-6)


def test_the_flange_stiffness_is_the_table_and_the_rail_in_series(car):
    def force(k_yr, u):
        p = dataclasses.replace(car, track=dataclasses.replace(car.track, k_yr=k_yr))
        cells = rt.table_cells(p.wheel_rail, p)
        u_c, _ = rt.rail_contact(cells, u)
        return k_yr * (u - u_c)  # what the rails carry

    k_yr = car.track.k_yr
    for u in (5.0e-3, 6.2e-3, 7.0e-3):
        stiffness = float(jax.grad(force, argnums=1)(k_yr, u))
        cells = rt.table_cells(car.wheel_rail, car)
        u_c = float(rt.rail_contact(cells, u)[0])
        h = 1e-8
        table = (_resultant(car, cells, u_c + h) - _resultant(car, cells, u_c - h)) / (2 * h)
        series = 1.0 / (1.0 / table + 1.0 / float(k_yr))
        assert stiffness == pytest.approx(series, rel=2e-3), u
        # The gradient with respect to k_yr is that of the balance (central differences).
        dk = 1e-4 * k_yr
        fd = (force(k_yr + dk, u) - force(k_yr - dk, u)) / (2 * dk)
        assert float(jax.grad(force)(k_yr, u)) == pytest.approx(float(fd), rel=1e-5)
    # Stiff rails: the wheelset meets them where it is.
    stiff = dataclasses.replace(car, track=dataclasses.replace(car.track, k_yr=1e16))
    u = jnp.linspace(-6.5e-3, 6.5e-3, 27)
    u_c, _ = rt.rail_contact(rt.table_cells(stiff.wheel_rail, stiff), u)
    np.testing.assert_allclose(u_c, u, atol=1e-10)


@jax.jit
def _forces(params, u):
    z = jnp.zeros_like(u)
    o = railjax.ModelOptions()
    return wheelset_forces(params, o, contact_patch(params), creep_law(o), u, z, z, z, z, z,
                           jnp.asarray(40.0), z)  # fmt: skip


def test_a_flange_table_guides_alone_without_the_dead_band_spring(car):
    # (A cone on a knife-edge rail, no flange in its table, keeps the spring: test_table_run.)
    assert float(car.wheel_rail.flange_from_table) == 1.0
    u = jnp.asarray([2e-3, 6.3e-3, 7.0e-3, -7.0e-3])
    f = _forces(car, u)
    np.testing.assert_array_equal(f.Y_flange, 0.0)  # no dead-band spring beside the flange
    np.testing.assert_array_equal(f.Y_wheel, f.Y)
    # The flange guides: far more force than the tread's, nearly all on the flanging wheel,
    # odd in u, and against the displacement.
    lateral = np.asarray(f.lateral)
    assert np.all(np.sign(lateral) == -np.sign(u))
    assert lateral[2] == pytest.approx(-lateral[3], rel=1e-9)
    assert -lateral[2] > 20.0 * -lateral[0] and -lateral[1] > 5.0 * -lateral[0]
    y = np.asarray(f.Y)
    assert abs(y[2, 0]) > 5.0 * abs(y[2, 1]) and abs(y[3, 1]) > 5.0 * abs(y[3, 0])
    # The flanging wheel's normal load carries it: N sin(gamma) at the contact.
    tc = rt.lookup(rt.table_cells(car.wheel_rail, car),
                   rt.rail_contact(rt.table_cells(car.wheel_rail, car), u)[0])  # fmt: skip
    normal_part = -np.asarray(f.N[2, 0] * tc.sin_gamma[2, 0])
    assert normal_part < 0.0 and abs(normal_part) > abs(y[2, 0])  # creep partly offsets it
