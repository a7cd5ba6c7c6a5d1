"""Contact patch, Kalker creep coefficients and creep-force laws (docs/contact.md §4).

Pipeline stage "creep": given the normal load ``N`` [N] of a wheel and its creepages, return the
tangential forces on the wheel in the contact plane.

Design:

* :func:`contact_patch` is evaluated **once per parameter set** (differentiably): Hertz semi-axes
  (:mod:`railjax.model.hertz`) ``a0`` (rolling direction) and ``b0`` (lateral, in the contact
  plane) at the static wheel load ``Q0``, and Kalker's coefficients ``c11, c22, c23`` at
  ``a0 / b0``. At run time the semi-axes are scaled with ``(N / Q0)^(1/3)`` (Hertz:
  ``a, b ~ N^(1/3)`` for fixed curvatures), so the ratio ``a / b`` and hence ``c_ij`` stay
  those of the static load. The curvatures are those of the centred wheelset (linear
  geometry, docs/contact.md §1): their variation with ``u`` is neglected.
* A creep law is an object with one method, :meth:`AbstractCreepLaw.forces`; :class:`LinearKalker`
  and :class:`Polach` are the two final implementations, picked by :func:`creep_law`.
* Everything broadcasts: ``normal_load``, ``xi_x``, ``xi_y``, ``spin`` may be e.g. ``(4, 2)``
  (wheelset x wheel); batching over runs is done by the caller with ``vmap``.

Symbols and signs (see :mod:`railjax.model.conventions`): ``xi_x, xi_y`` [1] longitudinal and
lateral creepage, ``spin`` [1/m] spin creepage, all (wheel material velocity - rail velocity) /
speed at the contact point, lateral and spin measured in the right-handed contact frame (x forward,
y in the contact plane towards +y, normal into the wheel). ``Tx, Ty`` [N]: tangential forces **on
the wheel**, opposing the creepage (linear Kalker ``Tx = -f11 xi_x``, ``Ty = -f22 xi_y - f23
spin``).

Numerics: every norm that can vanish is a safe norm ``sqrt(x^2 + eta^2)`` with
``eta = _ETA = 1e-12`` (a creepage far below any physical one, ~1e-7 at the quietest running), so
values *and* gradients are finite at exactly zero creepage. The one kink of Polach's method (the
spin-corrected lateral creepage rule, step 1) is rounded over ``_ETA_RULE`` (see
:func:`spin_corrected_lateral_creepage`). Polach's ``C_jj`` depends on the direction of
``(xi_x, xi_y)`` and has no limit at ``xi_x = xi_y = 0`` (the centred wheelset, where the static
spin still makes ``xi_C > 0``): there the law's JVP gives each creep slope its one-sided limit
along its own creepage (see :func:`_make_translational`); values are those of the printed law.

References:
    O. Polach, "A fast wheel-rail forces calculation computer code", Vehicle System Dynamics
    Suppl. 33 (1999) 728-739.
    O. Polach, "Creep forces in simulations of traction vehicles running on adhesion limit",
    Wear 258 (2005) 992-1000.
    J. J. Kalker, "Three-dimensional elastic bodies in rolling contact", Kluwer, 1990 (creep
    coefficients c11, c22, c23 for Poisson ratio 0.25, tabulated in docs/contact.md §4).
    K. L. Johnson, "Contact Mechanics", Cambridge University Press, 1985, §4.2 (Hertz ellipse
    from the complete elliptic integrals).
"""

from __future__ import annotations

import abc
import dataclasses
import functools
from typing import Any, final

import jax
import jax.numpy as jnp
import numpy as np

from railjax.model import elementary as elementary_fns
from railjax.model.hertz import hertz_semi_axes
from railjax.model.params import static_wheel_load

_ETA = 1e-12
"""Safe-norm regulariser [1] for creepage norms (docs/contact.md §4 'Numerics')."""

_ETA_RULE = 1e-12
"""Rounding width [1] (squared creepage) of the max() in Polach's xi_yC rule: (1e-6)^2."""

_MIN_LOAD_FRACTION = 1e-6
"""Normal loads are floored at this fraction of Q0 before the Hertz scaling (no wheel lift)."""


# ----------------------------------------------------------------------------------------------
# Kalker coefficients, Poisson ratio 0.25 (table in docs/contact.md §4), natural cubic spline, log.
# ----------------------------------------------------------------------------------------------
_KALKER_G = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
_KALKER_LOW = np.array(  # a/b = g (a <= b): c11, c22, c23
    [
        [3.31, 2.52, 0.473],
        [3.37, 2.63, 0.603],
        [3.44, 2.75, 0.715],
        [3.53, 2.88, 0.823],
        [3.62, 3.01, 0.929],
        [3.72, 3.14, 1.03],
        [3.81, 3.28, 1.14],
        [3.91, 3.41, 1.25],
        [4.01, 3.54, 1.36],
        [4.12, 3.67, 1.47],
    ]
)
_KALKER_HIGH = np.array(  # a/b = 1/g for g = 0.9, 0.8, ..., 0.1
    [
        [4.22, 3.81, 1.59],
        [4.36, 3.99, 1.75],
        [4.54, 4.21, 1.95],
        [4.78, 4.50, 2.23],
        [5.10, 4.90, 2.62],
        [5.57, 5.48, 3.24],
        [6.34, 6.40, 4.32],
        [7.78, 8.14, 6.63],
        [11.7, 12.8, 14.6],
    ]
)
KALKER_A_OVER_B = np.concatenate([_KALKER_G, 1.0 / _KALKER_G[-2::-1]])
"""(19,) semi-axis ratios a/b of the tabulated Kalker coefficients (docs/contact.md §4)."""
KALKER_TABLE = np.concatenate([_KALKER_LOW, _KALKER_HIGH])
"""(19, 3) tabulated c11, c22, c23 [1] at :data:`KALKER_A_OVER_B`, Poisson ratio 0.25."""


def _natural_spline_np(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Second derivatives of the natural cubic spline through (x, y[:, j]) (numpy)."""
    n = x.shape[0]
    h = np.diff(x)
    mat = np.zeros((n, n))
    rhs = np.zeros((n,) + y.shape[1:])
    mat[0, 0] = mat[-1, -1] = 1.0
    for i in range(1, n - 1):
        mat[i, i - 1] = h[i - 1]
        mat[i, i] = 2.0 * (h[i - 1] + h[i])
        mat[i, i + 1] = h[i]
        rhs[i] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1])
    return np.linalg.solve(mat, rhs)


# Interpolating log c against log(a/b): the nodes are symmetric in log(a/b) and both log c and
# log(a/b) vary smoothly (C-infinity) through the circular contact a = b.
_KX = np.log(KALKER_A_OVER_B)
_KY = np.log(KALKER_TABLE)
_KM = _natural_spline_np(_KX, _KY)


def kalker_coefficients(a_over_b):
    """Kalker's creep coefficients at the semi-axis ratio a/b (Poisson ratio 0.25).

    Args:
        a_over_b: (...) semi-axis ratio [1], a along the rolling direction. Clamped to the
            table's range [0.1, 10].

    Returns:
        (c11, c22, c23): (...) each [1]. A natural cubic spline of log c in log(a/b) through all
        19 nodes of the table in docs/contact.md §4: reproduces every node, C2-smooth, monotone
        between nodes.
    """
    x = jnp.clip(jnp.log(jnp.asarray(a_over_b, dtype=jnp.float64)), _KX[0], _KX[-1])
    i = jnp.clip(jnp.searchsorted(jnp.asarray(_KX), x, side="right") - 1, 0, _KX.shape[0] - 2)
    kx, ky, km = jnp.asarray(_KX), jnp.asarray(_KY), jnp.asarray(_KM)
    x0, x1 = kx[i], kx[i + 1]
    h = x1 - x0
    wl, wr = (x1 - x) / h, (x - x0) / h
    w = (wl, wr)
    logc = (
        w[0][..., None] * ky[i]
        + w[1][..., None] * ky[i + 1]
        + ((w[0] ** 3 - w[0]) * h**2 / 6.0)[..., None] * km[i]
        + ((w[1] ** 3 - w[1]) * h**2 / 6.0)[..., None] * km[i + 1]
    )
    c = jnp.exp(logc)
    return c[..., 0], c[..., 1], c[..., 2]


# ----------------------------------------------------------------------------------------------
# Contact patch (once per parameter set)
# ----------------------------------------------------------------------------------------------
@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ContactPatch:
    """Hertz patch and Kalker coefficients at the static wheel load (all scalars, or batched).

    Attributes:
        a0: semi-axis along the rolling direction at ``q0`` [m].
        b0: lateral semi-axis at ``q0`` [m].
        c11: Kalker longitudinal coefficient at ``a0 / b0`` [1] (Poisson 0.25 table).
        c22: Kalker lateral coefficient [1].
        c23: Kalker lateral/spin coefficient [1].
        shear_modulus: G = E / (2 (1 + nu)) [Pa].
        q0: static wheel load [N].
    """

    a0: Any
    b0: Any
    c11: Any
    c22: Any
    c23: Any
    shear_modulus: Any
    q0: Any


def contact_patch(params) -> ContactPatch:
    """Hertz ellipse and Kalker coefficients of the centred wheel at the static load.

    See docs/contact.md §4.

    Curvature sums (Hertz): ``A_H = (1/r0 + 1/R_rail_x) / 2`` with a straight rail
    (``1/R_rail_x = 0``), ``B_H = (1/rail_crown_radius - 1/wheel_transverse_radius) / 2``: the
    worn wheel hollow is concave (negative curvature); a coned wheel is
    ``wheel_transverse_radius -> inf`` (e.g. 1e9). Requires ``wheel_transverse_radius >
    rail_crown_radius`` (non-conformal contact).

    Args:
        params: :class:`railjax.model.params.VehicleParams` (leaves scalars, or batched under vmap).

    Returns:
        :class:`ContactPatch`, differentiable in every contact parameter and in the masses (Q0).

    Example:
        >>> import railjax; _ = railjax.configure()
        >>> from railjax.model.creep import contact_patch
        >>> p = contact_patch(railjax.load_preset("dumitriu2016"))
        >>> bool(p.a0 < p.b0)  # worn hollow on a crowned rail: patch wider than long
        True
    """
    c = params.contact
    q0 = static_wheel_load(params)
    curv_x = 0.5 / c.r0
    curv_y = 0.5 * (1.0 / c.rail_crown_radius - 1.0 / c.wheel_transverse_radius)
    a0, b0 = hertz_semi_axes(q0, curv_x, curv_y, c.young_modulus, c.poisson_ratio)
    c11, c22, c23 = kalker_coefficients(a0 / b0)
    shear = c.young_modulus / (2.0 * (1.0 + c.poisson_ratio))
    return ContactPatch(a0=a0, b0=b0, c11=c11, c22=c22, c23=c23, shear_modulus=shear, q0=q0)


def _cube_root(x, elementary: str):
    """``x^(1/3)`` of positive ``x``: :func:`railjax.model.elementary.cbrt_positive` or XLA's."""
    return elementary_fns.cbrt_positive(x) if elementary == "arithmetic" else jnp.cbrt(x)


def semi_axes(patch: ContactPatch, normal_load, elementary: str = "arithmetic"):
    """Semi-axes ``(a, b)`` [m] at normal load N [N] (...): ``a0, b0`` times ``(N/Q0)^(1/3)``.

    Loads below ``1e-6 Q0`` (a lifting wheel) are floored there, so the patch never vanishes.
    ``elementary``: how the cube root is evaluated (:class:`railjax.model.options.ModelOptions`).
    """
    load = jnp.maximum(normal_load, _MIN_LOAD_FRACTION * patch.q0)
    scale = _cube_root(load / patch.q0, elementary)
    return patch.a0 * scale, patch.b0 * scale


def creep_coefficients(patch: ContactPatch, normal_load, elementary: str = "arithmetic"):
    """Linear Kalker creep coefficients ``(f11, f22, f23)`` at normal load N.

    See docs/contact.md §4, step 6.

    Args:
        patch: :class:`ContactPatch`.
        normal_load: (...) normal load [N].
        elementary: how the cube root is evaluated (``ModelOptions.elementary``).

    Returns:
        f11 [N], f22 [N], f23 [N m], each (...): ``f11 = G a b c11``, ``f22 = G a b c22``,
        ``f23 = G (a b)^(3/2) c23`` with a, b scaled by ``(N/Q0)^(1/3)``.
    """
    a, b = semi_axes(patch, normal_load, elementary)
    gab = patch.shear_modulus * a * b
    return gab * patch.c11, gab * patch.c22, gab * jnp.sqrt(a * b) * patch.c23


# ----------------------------------------------------------------------------------------------
# Creep laws
# ----------------------------------------------------------------------------------------------
class AbstractCreepLaw(abc.ABC):
    """A creep law: tangential contact forces from creepages. Subclasses are final."""

    @abc.abstractmethod
    def forces(self, patch, normal_load, xi_x, xi_y, spin, speed, params):
        """Tangential forces on the wheel in the contact plane.

        Args:
            patch: :class:`ContactPatch` (at the static load).
            normal_load: (...) normal load N [N].
            xi_x: (...) longitudinal creepage [1].
            xi_y: (...) lateral creepage [1].
            spin: (...) spin creepage [1/m].
            speed: () or (...) running speed [m/s] (falling friction: slip velocity xi_C V).
            params: :class:`railjax.model.params.VehicleParams` (friction and Polach factors).

        Returns:
            (Tx, Ty): broadcast shape of the inputs, [N]; they oppose the creepage.
        """


def _stateless(cls):
    """Frozen, hashable dataclass registered as a pytree without leaves (its fields are static)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    static = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=[], meta_fields=static)


@final
@_stateless
class LinearKalker(AbstractCreepLaw):
    """Kalker's linear theory: ``Tx = -f11 xi_x``, ``Ty = -f22 xi_y - f23 spin``.

    The coefficients use semi-axes scaled with ``(N/Q0)^(1/3)``, so the forces grow as
    ``N^(2/3)`` (``f23`` as ``N``). No saturation: valid at small creepage only.

    ``elementary``: how the cube root is evaluated (``ModelOptions.elementary``).

    References:
        Kalker (1990); docs/contact.md §4 step 6.
    """

    elementary: str = "arithmetic"

    def forces(self, patch, normal_load, xi_x, xi_y, spin, speed, params):  # noqa: D102
        f11, f22, f23 = creep_coefficients(patch, normal_load, self.elementary)
        return -f11 * xi_x, -f22 * xi_y - f23 * spin


def _smooth_max(p, q, width):
    """max(p, q) rounded over ``width``: (p + q)/2 + d^2 / (2 sqrt(d^2 + width^2)), d = p - q.

    C-infinity; exact (no cancellation, so no rounding noise) where p = q; between
    (p + q)/2 and max(p, q), and within ~0.15 ``width`` of max(p, q). (The common form
    ``(p+q)/2 + sqrt(d^2/4 + w^2) - w`` leaves rounding noise ~1e-16 w at p = q, which is not
    small next to the squared safe-norm floor ``_ETA^2``.)
    """
    d = p - q
    return 0.5 * (p + q) + 0.5 * d * d / jnp.sqrt(d * d + width * width)


def spin_corrected_lateral_creepage(xi_y, spin, a):
    """Square of Polach's spin-corrected lateral creepage, ``xi_yC^2`` [1].

    See docs/contact.md §4, step 1.

    Polach (1999), section on spin: ``xi_yC = xi_y + spin a`` if ``|xi_y + spin a| > |xi_y|``,
    else ``xi_yC = xi_y``. That is ``|xi_yC| = max(|xi_y|, |xi_y + spin a|)``: the spin only
    ever *increases* the resultant creepage that governs saturation. This is the rule printed
    in Polach's paper and the only one consistent with its own pure-spin limit: with the
    opposite inequality, pure spin (xi_x = xi_y = 0) gives xi_yC = 0, hence eps_M = 0 and no
    lateral force at all, whereas Kalker's theory (which Polach reproduces at small creepage,
    docs/contact.md §4 step 6) gives ``Ty = -f23 spin``. Physically, when lateral and spin
    creepage act the same way the slip area grows; when they oppose, the spin's slip field
    (linear in x across the patch) does not cancel the uniform lateral slip, so the creepage is
    not reduced.

    Only ``xi_yC^2`` enters the method (through ``xi_C`` and ``|xi_yC|``), so the max is taken
    of the squares; it is rounded over ``_ETA_RULE`` to keep the law differentiable where the
    two branches meet (``spin a (2 xi_y + spin a) = 0``), and it is exact for spin = 0.

    Args:
        xi_y: (...) lateral creepage [1].
        spin: (...) spin creepage [1/m].
        a: (...) semi-axis in the rolling direction [m].

    Returns:
        (...) ``xi_yC^2`` >= 0.
    """
    shifted = xi_y + spin * a
    return _smooth_max(xi_y * xi_y, shifted * shifted, _ETA_RULE)


def _translational_impl(gpiab, c11, c22, n_mu, k_a, k_s, xi_x, xi_y, xi_c, *, directional,
                        arctan=jnp.arctan):  # fmt: skip
    """Polach steps 2-5 for the translational forces: ``(Tx, F xi_y / xi_C)`` [N].

    ``gpiab = G pi a b`` [N]; ``n_mu = N mu`` [N]; the other arguments as in
    :meth:`Polach.forces`. ``directional=False`` is the law as printed, with the safe norm's
    isotropic mean ``sqrt((c11^2 + c22^2)/2)`` for ``C_jj`` at ``xi = 0``; ``directional=True``
    gives each force, at ``xi = 0`` exactly, the limit of ``C_jj`` along its own creepage
    (``c11`` for ``Tx``, ``c22`` for ``Ty``). The two agree everywhere in value (at ``xi = 0``
    both forces carry a zero creepage factor) and differ in their tangent at ``xi = 0`` only.
    """
    xi2 = xi_x * xi_x + xi_y * xi_y + _ETA * _ETA
    c_mean2 = 0.5 * (c11**2 + c22**2)
    c_jj = jnp.sqrt((c11**2 * xi_x * xi_x + c22**2 * xi_y * xi_y + c_mean2 * _ETA * _ETA) / xi2)

    def magnitude(c):
        # Steps 3-4: eps = G pi a b C_jj xi_C / (4 N mu), F = (2 N mu / pi) [...].
        eps = gpiab * c * xi_c / (4.0 * n_mu)
        ka_eps = k_a * eps
        return (2.0 * n_mu / jnp.pi) * (ka_eps / (1.0 + ka_eps**2) + arctan(k_s * eps))

    if directional:
        at_zero = xi_x * xi_x + xi_y * xi_y == 0.0
        force_x = magnitude(jnp.where(at_zero, c11, c_jj))
        force_y = magnitude(jnp.where(at_zero, c22, c_jj))
    else:
        force_x = force_y = magnitude(c_jj)
    return -force_x * xi_x / xi_c, force_y * xi_y / xi_c


def _make_translational(arctan):
    """:func:`_translational_impl` with ``arctan``: the printed law, directional tangent at 0.

    ``C_jj = sqrt((c11 xi_x/xi)^2 + (c22 xi_y/xi)^2)`` (docs/contact.md §4 step 2) depends on the
    direction of ``(xi_x, xi_y)`` only, so it has no limit at ``xi = 0``, where the safe norm
    sets it to the mean of c11 and c22. Each translational force is its creepage component
    times ``F / xi_C``, so at ``xi = 0`` its derivative along that component is the *value*
    ``F / xi_C`` there: with the mean, ``jax.jvp`` would give ``dTx/dxi_x`` about 7 % too small
    and ``dTy/dxi_y`` about 9 % too large on the reference car (a/b = 0.64). The rule returns
    instead the one-sided limits of the difference quotients along each creepage (``C_jj = c11``
    along ``xi_x``, ``c22`` along ``xi_y``): at zero spin they are Kalker's ``-f11``, ``-f22``
    (docs/contact.md §4 step 6), and with the cone's static spin (``xi_C = |psi a| > 0`` at
    ``xi = 0``, docs/contact.md §4 step 7) the saturated slopes ``-F(c11) / xi_C``,
    ``-F(c22) / xi_C``. Everywhere else the tangent is the ordinary one. The primal is the
    printed law, op for op, so values (and the cost of undifferentiated runs) are unchanged; a
    differentiated run evaluates the force magnitude twice.
    """

    @jax.custom_jvp
    def translational(gpiab, c11, c22, n_mu, k_a, k_s, xi_x, xi_y, xi_c):
        return _translational_impl(gpiab, c11, c22, n_mu, k_a, k_s, xi_x, xi_y, xi_c,
                                   directional=False, arctan=arctan)  # fmt: skip

    @translational.defjvp
    def _jvp(primals, tangents):
        impl = functools.partial(_translational_impl, directional=True, arctan=arctan)
        return jax.jvp(impl, primals, tangents)

    return translational


_TRANSLATIONAL = {
    "library": _make_translational(jnp.arctan),
    "arithmetic": _make_translational(elementary_fns.arctan),
}
"""The translational forces by ``ModelOptions.elementary``."""


@final
@_stateless
class Polach(AbstractCreepLaw):
    """Polach's method with spin (1999), reduction factors and falling friction (2005).

    Steps (docs/contact.md §4, steps 1-7), forces written as on the wheel, opposing the creepage:

    1. ``xi_yC`` by :func:`spin_corrected_lateral_creepage`.
    2. ``xi_C = |(xi_x, xi_yC)|``, ``xi = |(xi_x, xi_y)|``,
       ``C_jj = sqrt((c11 xi_x/xi)^2 + (c22 xi_y/xi)^2)``; at ``xi -> 0`` (pure spin) the
       direction is undefined and the safe norms give the isotropic mean
       ``sqrt((c11^2 + c22^2)/2)`` (it multiplies a zero translational force there). The
       tangent there is not that of the mean but the one-sided directional limit (``c11``
       along ``xi_x``, ``c22`` along ``xi_y``; a custom JVP, see :func:`_make_translational`), so
       linearisations at the centred point (:mod:`railjax.analysis.modes`) match finite differences.
    3. ``eps = G pi a b C_jj xi_C / (4 N mu)``.
    4. ``F = (2 N mu / pi) [k_A eps / (1 + (k_A eps)^2) + atan(k_S eps)]``.
    5. ``Tx = -F xi_x / xi_C``, ``Ty = -(F xi_y / xi_C + F_yS)``, with
       ``F_yS = -(9/16) a N mu K_M (1 + 6.3 (1 - exp(-a/b))) spin / xi_C``. Polach states his
       forces in the direction of the creepage; the sign flip makes them act on the wheel.
       ``K_M`` as printed, ``|eps_M| (d^3/3 - d^2/2 + 1/6) - sqrt((1 - d^2)^3)/3`` with
       ``d = (eps_M^2 - 1)/(eps_M^2 + 1)``, simplifies exactly to
       ``-(2/3) eps_M / (1 + eps_M^2)^2`` (``eps_M >= 0``); that form is used (no cancellation,
       no square root at 0) and a test checks it against the printed one.
    6. Small creepage: ``Tx -> -f11 xi_x``, ``Ty -> -f22 xi_y - f23 spin`` (k_A = k_S = 1).

    Friction: ``mu = mu0 ((1 - A) exp(-B w) + A)``, slip velocity ``w = xi_C speed``, with
    ``mu0 = params.contact.mu``, ``A, B, k_A, k_S = params.contact.polach_A, polach_B,
    polach_kA, polach_kS``.

    ``elementary``: how the cube root and the arctangent are evaluated
    (``ModelOptions.elementary``; :mod:`railjax.model.elementary`).

    References:
        Polach, Vehicle System Dynamics Suppl. 33 (1999) 728-739;
        Polach, Wear 258 (2005) 992-1000; docs/contact.md §4.
    """

    elementary: str = "arithmetic"

    def forces(self, patch, normal_load, xi_x, xi_y, spin, speed, params):  # noqa: D102
        c = params.contact
        load = jnp.maximum(normal_load, _MIN_LOAD_FRACTION * patch.q0)
        # The semi-axes of semi_axes(patch, load), with their common scale kept: a / b and
        # sqrt(a b) / scale are those of the static patch (parameter-only, once per patch).
        scale = _cube_root(load / patch.q0, self.elementary)
        a, b = patch.a0 * scale, patch.b0 * scale
        sqrt_ab = jnp.sqrt(patch.a0 * patch.b0) * scale
        g = patch.shear_modulus
        # Step 1-2: creepage norms (safe).
        xi_yc2 = spin_corrected_lateral_creepage(xi_y, spin, a)
        xi_c = jnp.sqrt(xi_x * xi_x + xi_yc2 + _ETA * _ETA)
        abs_xi_yc = jnp.sqrt(xi_yc2 + _ETA * _ETA)
        # Polach 2005 falling friction.
        slip_velocity = xi_c * speed
        mu = c.mu * ((1.0 - c.polach_A) * jnp.exp(-c.polach_B * slip_velocity) + c.polach_A)
        n_mu = load * mu
        # Steps 2-5, translational part: C_jj, eps, F and (Tx, F xi_y / xi_C), with the
        # directional tangent at xi = 0 (see _make_translational).
        tx, ty_translational = _TRANSLATIONAL[self.elementary](
            *jnp.broadcast_arrays(
                g * jnp.pi * a * b,
                patch.c11,
                patch.c22,
                n_mu,
                c.polach_kA,
                c.polach_kS,
                xi_x,
                xi_y,
                xi_c,
            )
        )
        # Step 5: spin part.
        shape = 1.0 + 6.3 * (1.0 - jnp.exp(-patch.a0 / patch.b0))
        eps_m = (8.0 / 3.0) * g * b * sqrt_ab * patch.c23 * abs_xi_yc / (n_mu * shape)
        k_m = -(2.0 / 3.0) * eps_m / (1.0 + eps_m**2) ** 2
        f_ys = -(9.0 / 16.0) * a * n_mu * k_m * shape * spin / xi_c
        ty = -(ty_translational + f_ys)
        return tx, ty


def polach_k_m_printed(eps_m):
    """K_M exactly as printed by Polach (1999) (docs/contact.md §4 step 5); for tests."""
    d = (eps_m**2 - 1.0) / (eps_m**2 + 1.0)
    return (
        jnp.abs(eps_m) * (d**3 / 3.0 - d**2 / 2.0 + 1.0 / 6.0)
        - jnp.sqrt(jnp.maximum(1.0 - d**2, 0.0) ** 3) / 3.0
    )


def creep_law(options) -> AbstractCreepLaw:
    """The creep law named by ``options.creep_law`` (``'polach'`` or ``'kalker'``).

    Raises:
        ValueError: unknown name.
    """
    name = options.creep_law
    if name == "polach":
        return Polach(elementary=options.elementary)
    if name == "kalker":
        return LinearKalker(elementary=options.elementary)
    raise ValueError(f"creep_law must be 'polach' or 'kalker', got {name!r}")
