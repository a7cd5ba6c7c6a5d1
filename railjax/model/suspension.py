"""Suspension of the car: mass matrix and the linear stiffness and damping matrices.

Every Kelvin-Voigt element of docs/model.md §4 is described by the row ``B`` that maps the 17
coordinates ``q`` (layout in :mod:`railjax.model.conventions`) to the element's deflection at its
attachment points, with a stiffness ``k`` and damping ``c`` (already multiplied by the number of
identical elements it stands for). Virtual work then gives

    K_s = sum_e k_e B_e^T B_e,    C_s = sum_e c_e B_e^T B_e,

symmetric and positive semi-definite by construction, so no printed equation of the paper is
retyped (its misprints, listed in docs/model.md §5, cannot creep in). The gravity terms of the
paper are a separate, destabilising diagonal ``K_g`` on the roll coordinates.

The matrices depend only on the parameters: build them once per parameter set
(:func:`suspension_matrices`) and apply them as matrix products in the vector field.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from railjax.model import conventions as cv
from railjax.model.params import GRAVITY, VehicleParams


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SuspensionMatrices:
    """Matrices of the linear part of the model (all ``float64``).

    Attributes:
        mass: (17,) diagonal of the mass matrix [kg, kg m^2].
        stiffness: (17, 17) suspension stiffness K_s [N/m, N, N m/rad], without gravity.
        damping: (17, 17) suspension damping C_s [N s/m, N s, N m s/rad].
        gravity: (17, 17) gravity stiffness K_g (diagonal, roll coordinates, negative).
        wheelset_roll_stiffness: (4, 17) rows giving the primary vertical suspension's moment on
            each wheelset about x from ``q`` [N m per unit q]; the moment is
            ``wheelset_roll_stiffness @ q + wheelset_roll_damping @ dq``.
        wheelset_roll_damping: (4, 17) the same for ``dq``.
    """

    mass: jax.Array
    stiffness: jax.Array
    damping: jax.Array
    gravity: jax.Array
    wheelset_roll_stiffness: jax.Array
    wheelset_roll_damping: jax.Array


def _unit(index: int) -> jax.Array:
    return jnp.zeros(cv.N_Q).at[index].set(1.0)


def suspension_elements(params: VehicleParams) -> list[tuple[str, jax.Array, jax.Array, jax.Array]]:
    """The element tables of docs/model.md §4 as ``(name, B (17,), k, c)``.

    ``B @ q`` is the element's deflection [m] (or [rad] for the anti-roll bar); ``k`` [N/m] and
    ``c`` [N s/m] are the constants of the element group (count times per-element constant).
    Deflections use the attachment points: the secondary plane is ``h_c`` below the carbody's
    centre of mass and ``h_b2`` above the bogie's; the primary plane ``h_b1`` below the bogie's.
    """
    g, k, c = params.geometry, params.springs, params.dampers
    e = _unit
    elements = []
    for i in range(cv.N_BOGIES):
        s_i = cv.BOGIE_SIGN[i]
        yb, rb, ab = cv.I_Y_B[i], cv.I_ROLL_B[i], cv.I_YAW_B[i]
        # Secondary lateral: 2 springs + 1 damper per bogie.
        b_lat = (
            e(cv.I_Y_C)
            + g.h_c * e(cv.I_ROLL_C)
            + s_i * g.a_c * e(cv.I_YAW_C)
            - e(yb)
            + g.h_b2 * e(rb)
        )
        elements.append((f"secondary lateral {i + 1}", b_lat, 2 * k.k_yc, c.c_yc))
        # Secondary vertical springs and dampers at +-b_c: deflections +-b_c (roll_c - roll_b).
        b_roll = e(cv.I_ROLL_C) - e(rb)
        elements.append((f"secondary vertical {i + 1}", g.b_c * b_roll, 2 * k.k_zc, 2 * c.c_zc))
        elements.append((f"anti-roll bar {i + 1}", b_roll, k.k_roll_c, jnp.zeros(())))
        # Secondary longitudinal springs and anti-yaw dampers at +-b_c.
        b_yaw = g.b_c * (e(cv.I_YAW_C) - e(ab))
        elements.append((f"secondary longitudinal {i + 1}", b_yaw, 2 * k.k_xc, 2 * c.c_xc))
        for j in (2 * i, 2 * i + 1):
            s_j = cv.WHEELSET_SIGN[j]
            yw, aw = cv.I_Y_W[j], cv.I_YAW_W[j]
            b_prim = e(yb) + g.h_b1 * e(rb) + s_j * g.a_b * e(ab) - e(yw)
            elements.append((f"primary lateral {j + 1}", b_prim, 2 * k.k_yb, 2 * c.c_yb))
            b_long = g.b_b * (e(ab) - e(aw))
            elements.append((f"primary longitudinal {j + 1}", b_long, 2 * k.k_xb, 2 * c.c_xb))
            # Wheelset roll neglected in this deflection, as in the paper (docs/model.md §4).
            b_vert = g.b_b * e(rb)
            elements.append((f"primary vertical {j + 1}", b_vert, 2 * k.k_zb, 2 * c.c_zb))
    return elements


def mass_diagonal(params: VehicleParams) -> jax.Array:
    """(17,) diagonal of the mass matrix [kg, kg m^2] in the order of ``conventions.Q_NAMES``."""
    b = params.bodies
    body = [b.m_c, b.J_xc, b.J_zc] + [b.m_b, b.J_xb, b.J_zb] * 2 + [b.m_w, b.J_zw] * 4
    return jnp.stack([jnp.asarray(v, dtype=jnp.float64) for v in body])


def gravity_stiffness(params: VehicleParams) -> jax.Array:
    """(17, 17) destabilising gravity stiffness on the roll coordinates (paper eqs. (5), (8)).

    ``-m_c g h_c`` on the carbody roll, ``-g (h12 m_c / 2 + h_b1 m_b)`` on each bogie roll with
    ``h12 = h_b1 + h_b2`` (docs/model.md §4).
    """
    b, g = params.bodies, params.geometry
    h12 = g.h_b1 + g.h_b2
    diag = jnp.zeros(cv.N_Q).at[cv.I_ROLL_C].set(-b.m_c * GRAVITY * g.h_c)
    for rb in cv.I_ROLL_B:
        diag = diag.at[rb].set(-GRAVITY * (h12 * b.m_c / 2 + g.h_b1 * b.m_b))
    return jnp.diag(diag)


def suspension_matrices(params: VehicleParams) -> SuspensionMatrices:
    """Assemble M, K_s, C_s, K_g and the wheelset roll-moment rows, differentiably.

    Args:
        params: the vehicle parameters (scalar leaves; vmap over this function to batch).

    Returns:
        The :class:`SuspensionMatrices` of the parameter set.

    Example:
        >>> import railjax; _ = railjax.configure()
        >>> import jax.numpy as jnp
        >>> m = suspension_matrices(railjax.load_preset("dumitriu2016"))
        >>> m.stiffness.shape
        (17, 17)
        >>> bool(jnp.allclose(m.damping, m.damping.T))  # sum of c B^T B: symmetric
        True
    """
    elements = suspension_elements(params)
    rows = jnp.stack([b for _, b, _, _ in elements])
    ks = jnp.stack([jnp.asarray(k) for _, _, k, _ in elements])
    cs = jnp.stack([jnp.asarray(c) for _, _, _, c in elements])
    stiffness = rows.T @ (ks[:, None] * rows)
    damping = rows.T @ (cs[:, None] * rows)
    # Moment of the primary vertical elements on wheelset j about x. Were the wheelset roll phi_w a
    # coordinate, the deflection would be b_b (roll_b - phi_w); its generalised force on phi_w is
    # +k b_b (B q) (docs/contact.md §3, the 2 b_b^2 (k_zb roll_b + c_zb droll_b) term).
    g, k, c = params.geometry, params.springs, params.dampers
    roll_rows = jnp.stack(
        [g.b_b**2 * _unit(cv.I_ROLL_B[cv.BOGIE_OF_WHEELSET[j]]) for j in range(cv.N_WHEELSETS)]
    )
    return SuspensionMatrices(
        mass=mass_diagonal(params),
        stiffness=stiffness,
        damping=damping,
        gravity=gravity_stiffness(params),
        wheelset_roll_stiffness=2 * k.k_zb * roll_rows,
        wheelset_roll_damping=2 * c.c_zb * roll_rows,
    )


def dissipated_power(matrices: SuspensionMatrices, dq: jax.Array) -> jax.Array:
    """Power dissipated by the suspension dampers, ``dq^T C_s dq`` [W] (>= 0)."""
    return dq @ matrices.damping @ dq


def potential_energy(matrices: SuspensionMatrices, q: jax.Array) -> jax.Array:
    """Elastic plus gravity potential energy ``q^T (K_s + K_g) q / 2`` [J]."""
    return 0.5 * q @ (matrices.stiffness + matrices.gravity) @ q
