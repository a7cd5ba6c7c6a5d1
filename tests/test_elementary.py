"""The contact stage's arithmetic sine, cosine, arctangent and cube root (railjax.model.elementary).

Each against numpy's correctly rounded (or nearly) float64 functions in units in the last place,
their custom derivatives against the analytic ones, and the model evaluated with them against the
model with XLA's library calls.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from railjax.model import elementary as el
from railjax.model.dynamics import evaluate_model, prepare
from railjax.model.options import ModelOptions
from railjax.model.track import Track

RNG = np.random.default_rng(7)


def _ulps(got, want):
    got, want = np.asarray(got), np.asarray(want)
    return np.abs(got - want) / np.spacing(np.abs(want))


def test_sine_and_cosine_within_two_ulp_and_1e_16_absolute():
    special = [0.0, np.pi / 4, -np.pi / 4, np.pi / 2, np.pi, 3 * np.pi / 2, 1e-300]
    x = np.concatenate([RNG.uniform(-1.0, 1.0, 20000), RNG.uniform(-40.0, 40.0, 20000), special])
    s, c = jax.jit(el.sin_cos)(x)
    assert np.max(np.abs(np.asarray(s) - np.sin(x))) < 1.2e-16 * 1.01
    assert np.max(np.abs(np.asarray(c) - np.cos(x))) < 1.2e-16 * 1.01
    away = (np.abs(np.sin(x)) > 0.01) & (np.abs(np.cos(x)) > 0.01)
    assert np.max(_ulps(s, np.sin(x))[away]) <= 2.0
    assert np.max(_ulps(c, np.cos(x))[away]) <= 2.0
    assert np.all(np.asarray(s)[x == 0.0] == 0.0)


def test_arctangent_within_three_ulp_over_the_whole_line():
    special = [1.0, -1.0, np.tan(np.pi / 12), 1 / np.tan(np.pi / 12), 1e300]
    wide = np.exp(RNG.uniform(-40, 40, 20000))
    x = np.concatenate([RNG.uniform(-4.0, 4.0, 20000), wide, -wide[:2000], special])
    got = jax.jit(el.arctan)(x)
    assert np.max(_ulps(got, np.arctan(x))) <= 3.0
    assert float(el.arctan(0.0)) == 0.0


def test_cube_root_within_three_ulp_from_lifted_to_heavy_loads():
    x = np.exp(RNG.uniform(np.log(1e-8), np.log(1e4), 40000))
    got = jax.jit(el.cbrt_positive)(x)
    assert np.max(_ulps(got, np.cbrt(x))) <= 3.0
    assert float(el.cbrt_positive(8.0)) == 2.0


@pytest.mark.parametrize(
    "fn, derivative",
    [
        (el.arctan, lambda x: 1.0 / (1.0 + x * x)),
        (el.cbrt_positive, lambda x: np.cbrt(x) / (3.0 * x)),
        (lambda x: el.sin_cos(x)[0], np.cos),
        (lambda x: el.sin_cos(x)[1], lambda x: -np.sin(x)),
    ],
)
def test_derivatives_are_the_analytic_ones(fn, derivative):
    x = np.array([0.05, 0.3, 0.9, 1.7, 4.0])
    got = jax.vmap(jax.grad(fn))(jnp.asarray(x))
    np.testing.assert_allclose(got, derivative(x), rtol=1e-14)


@pytest.mark.parametrize("law", ["polach", "kalker"])
def test_the_model_evaluates_as_with_the_library_calls(params, law):
    """Contact angles, loads and creep forces over flange-contact states: equal to rounding."""
    model = prepare(params)
    x = jnp.linspace(0.0, 200.0, 801)
    track = Track(values=2e-3 * jnp.sin(x / 7.0), slopes=2e-3 / 7.0 * jnp.cos(x / 7.0), dx=0.25)
    spread = np.r_[np.full(17, 4e-3), np.full(21, 0.05)]  # coordinates, rates and spins
    states = jnp.asarray(RNG.normal(0.0, 1.0, (64, 38)) * spread)

    def dstate(elementary):
        options = ModelOptions(creep_law=law, elementary=elementary)
        f = jax.vmap(lambda y: evaluate_model(model, track, 50.0, 1.5, y, options).dstate)
        return np.asarray(jax.jit(f)(states))

    fast, library = dstate("arithmetic"), dstate("library")
    scale = np.max(np.abs(library), axis=0)
    assert np.max(np.abs(fast - library) / scale) < 1e-13
