"""Sine, cosine, arctangent and cube root of the contact stage as arithmetic only.

On XLA's CPU backend the float64 ``sin``, ``cos``, ``atan`` and ``cbrt`` cost 8-14 ns per
element on the development machine, where multiplications, additions and divisions run in the
vector units at well under 1 ns (benchmarks/README.md, ``throughput.py``). These forms use only
the latter (1-3 ns per element), to within a few units in the last place (the bounds are
stated per function and checked in tests/test_elementary.py against numpy), each with its exact
derivative as a custom JVP.
They replace the library calls in the model's contact and creep stages when
``ModelOptions.elementary == "arithmetic"`` (the default); ``"library"`` keeps the calls (the
baseline of ``benchmarks/throughput.py``).

The polynomials are truncated Taylor series, after a range reduction where one is needed; the
cube root starts from the exponent divided by three and refines by Halley's method.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_SIN_TERMS = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(9))
_COS_TERMS = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(10))
# pi/2 in two parts (Cody-Waite): the high part has 32 significant bits, so k * _HALF_PI_HIGH
# is exact for |k| < 2^21 and the reduction loses nothing below |x| ~ 1.6e6 rad.
_HALF_PI_HIGH = 1.5707963267341256
_HALF_PI_LOW = 6.077100506506192e-11  # pi/2 - _HALF_PI_HIGH, from pi/2 to 40 digits


def _horner(coefficients, z):
    """``sum_k c_k z^k`` by Horner's rule (coefficients lowest degree first)."""
    acc = jnp.full_like(z, coefficients[-1])
    for c in coefficients[-2::-1]:
        acc = acc * z + c
    return acc


@jax.custom_jvp
def sin_cos(x):
    """``(sin x, cos x)`` [1] of ``x`` [rad], arithmetic only (2 ulp, 1.2e-16 absolute; tests).

    Reduction by the nearest multiple ``k`` of pi/2 (``r = x - k pi/2``, ``|r| <= pi/4``, pi/2
    in two parts), Taylor polynomials of ``r`` cut after ``r^17`` and ``r^18`` (the first
    omitted terms are below 1e-19 at pi/4), and the quadrant ``k mod 4`` chooses signs and
    roles. Accurate for ``|x|`` up to about 1e6 rad; the model's contact angles are below 1.
    """
    k = jnp.round(x * (2.0 / math.pi))
    r = (x - k * _HALF_PI_HIGH) - k * _HALF_PI_LOW
    z = r * r
    s, c = r * _horner(_SIN_TERMS, z), _horner(_COS_TERMS, z)
    quadrant = k - 4.0 * jnp.floor(0.25 * k)  # 0, 1, 2, 3
    swap = (quadrant == 1.0) | (quadrant == 3.0)
    sin_x = jnp.where(swap, c, s) * jnp.where(quadrant >= 2.0, -1.0, 1.0)
    cos_x = jnp.where(swap, s, c) * jnp.where((quadrant == 1.0) | (quadrant == 2.0), -1.0, 1.0)
    return sin_x, cos_x


@sin_cos.defjvp
def _sin_cos_jvp(primals, tangents):
    # The exact derivatives from the values: differentiating the polynomials and the quadrant
    # selection instead doubled the operations of every tangent (forward-mode gradients).
    (x,), (dx,) = primals, tangents
    s, c = sin_cos(x)
    return (s, c), (c * dx, -s * dx)


_ATAN_TERMS = tuple((-1.0) ** (j + 1) / (2 * j + 3) for j in range(17))
"""Taylor coefficients of ``g(z) = (atan(t) - t) / t^3`` in ``z = t^2``: cut after ``z^16``,
whose successor is below 1e-20 of ``g`` at ``|t| = tan(pi/12)``."""
_TAN_PI_12 = math.tan(math.pi / 12.0)
_SQRT3 = math.sqrt(3.0)


@jax.custom_jvp
def arctan(x):
    """``atan(x)`` [rad] for real ``x``, with arithmetic only (within 3 ulp; tests).

    Reduction to ``|t| <= tan(pi/12)``: ``atan(x) = pi/2 - atan(1/x)`` for ``|x| > 1``, then
    ``atan(s) = pi/6 + atan((sqrt(3) s - 1) / (sqrt(3) + s))`` for ``s > tan(pi/12)``; both
    reductions share one division. On the reduced interval ``t + t^3 g(t^2)``, ``g`` its Taylor
    series. Odd in ``x``; the derivative is ``1 / (1 + x^2)``.
    """
    a = jnp.abs(x)
    big = a > 1.0
    shift = jnp.where(big, a < 1.0 / _TAN_PI_12, a > _TAN_PI_12)  # s = 1/a or a > tan(pi/12)
    # t = s, or (sqrt(3) s - 1) / (sqrt(3) + s) with s = a or 1/a, as one quotient.
    num = jnp.where(shift, jnp.where(big, _SQRT3 - a, _SQRT3 * a - 1.0), jnp.where(big, 1.0, a))
    den = jnp.where(shift, jnp.where(big, _SQRT3 * a + 1.0, _SQRT3 + a), jnp.where(big, a, 1.0))
    t = num / den
    z = t * t
    r = t + t * z * _horner(_ATAN_TERMS, z)
    r = jnp.where(shift, math.pi / 6.0 + r, r)
    r = jnp.where(big, math.pi / 2.0 - r, r)
    return jnp.where(x < 0.0, -r, r)


@arctan.defjvp
def _arctan_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    return arctan(x), dx / (1.0 + x * x)


@jax.custom_jvp
def cbrt_positive(x):
    """``x^(1/3)`` for positive normal float64 ``x``, with arithmetic only (within 3 ulp; tests).

    Start: the exponent divided by three in the bit pattern (the high word ``hx / 3 + 715094163``,
    the classic constant of fdlibm's ``cbrt``, relative error below 1/15), then three Halley
    steps ``y <- y (y^3 + 2x) / (2 y^3 + x)``, each cubing the relative error (1/15 -> 3e-4 ->
    3e-12 -> rounding). The derivative is ``y / (3x)``.
    """
    bits = jax.lax.bitcast_convert_type(x, jnp.int64)
    high = jax.lax.shift_right_logical(bits, jnp.int64(32))
    start = jax.lax.shift_left(high // 3 + 715094163, jnp.int64(32))
    y = jax.lax.bitcast_convert_type(start, jnp.float64)
    for _ in range(3):
        y3 = y * y * y
        y = y * (y3 + 2.0 * x) / (2.0 * y3 + x)
    return y


@cbrt_positive.defjvp
def _cbrt_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = cbrt_positive(x)
    return y, dx * y / (3.0 * x)
