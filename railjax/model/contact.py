"""Wheel/rail contact per wheelset: linear geometry, creepages, flange, normal loads, forces.

Pipeline stage "contact" (docs/contact.md §1-§3, §5), between the track and the equations of
motion. In: each wheelset's lateral displacement relative to the track ``u = y_w - alignment``
and the velocities; out: :class:`WheelsetForces`, the contact forces on each wheel and their
resultants on the wheelset (the right-hand sides of the wheelset equations, docs/model.md §5).

Shapes: per-wheelset quantities are ``(...)`` (``(4,)`` for the car), per-wheel ones ``(..., 2)``
with the wheel axis last, ``[wheel 1 at y = +e0, wheel 2 at y = -e0]``. Functions act on one
run; batch with ``vmap``.

Signs (:mod:`railjax.model.conventions`): ``y`` towards wheel 1, yaw and roll right-handed about z
and x, forces on the wheelset. Contact point of wheel i at ``(0, side_i e0, -r0)`` from the axle
centre, ``side = (+1, -1)``. The contact normal (into the wheel) of wheel i is
``(0, -side_i sin(gamma_i), cos(gamma_i))`` and the in-plane lateral axis
``(0, cos(gamma_i), side_i sin(gamma_i))``, which gives (docs/contact.md §3, paper eqs. (13)-(17))::

    X_i = Tx_i
    Y_i = Ty_i cos(gamma_i) - side_i N_i sin(gamma_i)
    Q_i = side_i Ty_i sin(gamma_i) + N_i cos(gamma_i)

Symbols: ``r0, e0`` rolling radius and half contact distance [m], ``conicity`` [1],
``eps_gamma`` [1] (``d gamma / d u = eps_gamma / e0``), ``roll_coeff`` [1] (wheelset roll
``roll_w = roll_coeff u / e0`` [rad]), ``speed`` [m/s] (must be > 0: creepages are divided by it).

References:
    docs/contact.md §1-§3, §5 and docs/model.md §5; M. Dumitriu (2016), eqs. (3), (10)-(17).
    O. Polach, Vehicle System Dynamics Suppl. 33 (1999) 728-739; O. Polach, Wear 258 (2005)
    992-1000 (creep forces, :mod:`railjax.model.creep`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from railjax.model import elementary
from railjax.model.creep import AbstractCreepLaw, ContactPatch
from railjax.model.fusion import materialise
from railjax.model.params import static_wheel_load

_SIDE = (1.0, -1.0)
"""``side_i`` of wheel 1 (y = +e0) and wheel 2 (y = -e0)."""


def _side():
    return jnp.asarray(_SIDE)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ContactGeometry:
    """Linearised contact geometry (docs/contact.md §1).

    Attributes:
        r: (..., 2) rolling radii ``r0 +/- conicity u`` [m].
        gamma: (..., 2) contact angles ``gamma0 +/- (eps_gamma / e0) u`` [rad].
        roll_w: (...) wheelset roll ``roll_coeff u / e0`` [rad].
    """

    r: Any
    gamma: Any
    roll_w: Any


def contact_geometry(params, u) -> ContactGeometry:
    """Linear tread-contact geometry of a wheelset displaced by ``u`` (docs/contact.md §1).

    Args:
        params: :class:`railjax.model.params.VehicleParams`.
        u: (...) lateral displacement relative to the track [m], positive towards wheel 1.

    Returns:
        :class:`ContactGeometry` with ``r, gamma (..., 2)`` and ``roll_w (...)``; for a car whose
        geometry is a table (``params.wheel_rail``), the table's (the run itself uses the
        tabulated sines and cosines, :func:`table_contact_at`).
    """
    if params.wheel_rail is not None:
        tc = table_contact_at(params, u)
        return ContactGeometry(r=tc.r, gamma=jnp.arctan2(tc.sin_gamma, tc.cos_gamma),
                               roll_w=tc.roll_w)  # fmt: skip
    c = params.contact
    u = jnp.asarray(u, dtype=jnp.float64)
    su = _side() * u[..., None]
    return ContactGeometry(
        r=c.r0 + c.conicity * su,
        gamma=c.gamma0 + (c.eps_gamma / c.e0) * su,
        roll_w=c.roll_coeff * u / c.e0,
    )


def _sin_cos(gamma, options):
    """``(sin(gamma), cos(gamma))`` by ``options.elementary`` (:mod:`railjax.model.elementary`).

    The library calls are made once per evaluation (:func:`materialise`). The arithmetic forms
    are left to XLA, which copies their few dozen operations into each fusion that uses them:
    that costs less than the fusion boundary ``materialise`` adds (a 64-member sweep at 200 km/h,
    0.23-0.25 s against 0.26-0.28 s, medians of 7).
    """
    if options.elementary == "arithmetic":
        return elementary.sin_cos(gamma)
    return materialise(jnp.sin(gamma), jnp.cos(gamma))


def creepages(params, u, du, dy_w, yaw_w, dyaw_w, spin_w, speed, options, *, sin_cos_gamma=None,
              table_contact=None):  # fmt: skip
    """Linear creepages of both wheels (docs/contact.md §2).

    With side = (+1, -1) for wheels (1, 2) and the wheelset spinning at ``speed/r0 + spin_w``::

        xi_x  = -side (e0 dyaw_w / speed + conicity u / r0) - r0 spin_w / speed
        xi_y  = (dy_w + r0 droll_w) / speed - yaw_w      [/ cos(gamma) if lateral_creep_over_cos]
        spin  = dyaw_w / speed - side sin(gamma) / r

    (wheel material velocity minus rail velocity, over speed; the rail is fixed in space, so
    the absolute ``dy_w`` enters and the alignment only through ``u``; ``droll_w = roll_coeff
    du / e0``). Derivation: the material point at ``(0, side e0, -r)`` of a wheelset rotating
    at ``(droll_w, speed/r0 + spin_w, dyaw_w)`` with its axle yawed by ``yaw_w``; the spin is the
    angular velocity along the contact normal ``(0, -side sin(gamma), cos(gamma))``.

    Args:
        params: :class:`railjax.model.params.VehicleParams`.
        u: (...) displacement relative to the track [m].
        du: (...) its rate [m/s] (``dy_w - speed d(alignment)/dx``).
        dy_w: (...) absolute lateral velocity [m/s].
        yaw_w: (...) yaw angle [rad].
        dyaw_w: (...) yaw rate [rad/s].
        spin_w: (...) spin perturbation [rad/s].
        speed: () or (...) running speed [m/s], > 0.
        options: :class:`railjax.model.options.ModelOptions` (``lateral_creep_over_cos``).
        sin_cos_gamma: optional ``(sin(gamma), cos(gamma))`` of the contact angles of ``u``
            (as :func:`wheelset_forces` computes them once); computed here when omitted.
        table_contact: for a car whose geometry is a table (``params.wheel_rail``), its
            :class:`~railjax.model.wheelrail.runtime.TableContact` at ``u`` (looked up here when
            omitted): ``conicity u`` becomes ``side (r - r0)``, ``roll_coeff / e0`` the table's
            ``d roll / d u`` and ``sin(gamma)`` the tabulated sine.

    Returns:
        (xi_x, xi_y, spin): (..., 2) each; [1], [1], [1/m].
    """
    if params.wheel_rail is not None:
        return _table_creepages(params, u, du, dy_w, yaw_w, dyaw_w, spin_w, speed, options,
                                table_contact)  # fmt: skip
    c = params.contact
    side = _side()
    geo = contact_geometry(params, u)
    u, du, dy_w, yaw_w, dyaw_w, spin_w, speed = (
        jnp.asarray(v, dtype=jnp.float64)[..., None]
        for v in (u, du, dy_w, yaw_w, dyaw_w, spin_w, speed)
    )
    droll_w = c.roll_coeff * du / c.e0
    xi_x = -side * (c.e0 * dyaw_w / speed + c.conicity * u / c.r0) - c.r0 * spin_w / speed
    xi_y = (dy_w + c.r0 * droll_w) / speed - yaw_w
    xi_y = jnp.broadcast_to(xi_y, xi_x.shape)
    if sin_cos_gamma is None:
        sin_cos_gamma = _sin_cos(geo.gamma, options)
    sin_g, cos_g = sin_cos_gamma
    if options.lateral_creep_over_cos:
        xi_y = xi_y / cos_g
    spin = dyaw_w / speed - side * sin_g / geo.r
    return xi_x, xi_y, spin


def _table_creepages(params, u, du, dy_w, yaw_w, dyaw_w, spin_w, speed, options, tc):
    """:func:`creepages` with the geometry of the table (docs/geometry.md §3).

    With ``tc`` (as :func:`wheelset_forces` passes it), ``u, du`` are relative to the rails,
    deflected or not, and ``dy_w`` is the wheelset's velocity relative to the rail's material at
    the contact (the absolute one less the deflection rate); without, ``u, du, dy_w`` are those
    of the wheelset and the rails' give is solved here.
    """
    c = params.contact
    side = _side()
    if tc is None:
        tc, _, du_c = _table_on_rails(params, u, du, None)
        du, dy_w = du_c, dy_w - (du - du_c)
    du, dy_w, yaw_w, dyaw_w, spin_w, speed = (
        jnp.asarray(v, dtype=jnp.float64)[..., None]
        for v in (du, dy_w, yaw_w, dyaw_w, spin_w, speed)
    )
    droll_w = tc.droll_du[..., None] * du
    xi_x = -side * c.e0 * dyaw_w / speed - (tc.r - c.r0) / c.r0 - c.r0 * spin_w / speed
    xi_y = (dy_w + c.r0 * droll_w) / speed - yaw_w
    xi_y = jnp.broadcast_to(xi_y, xi_x.shape)
    if options.lateral_creep_over_cos:
        xi_y = xi_y / tc.cos_gamma
    spin = dyaw_w / speed - side * tc.sin_gamma / tc.r
    return xi_x, xi_y, spin


def table_contact_at(params, u, cells=None):
    """The geometry table of ``params`` for the wheelset displaced by ``u`` (...) [m].

    Looked up at the displacement relative to the rails as they give way laterally
    (:func:`~railjax.model.wheelrail.runtime.rail_contact`; the same ``u`` for a table
    without a flange), held beyond the table's end (or the clearance).

    ``cells``: the table's :class:`~railjax.model.wheelrail.runtime.TableCells`, computed once
    per run (:func:`railjax.model.dynamics.prepare`); from ``params`` when omitted.
    """
    return _table_on_rails(params, u, jnp.zeros_like(jnp.asarray(u, dtype=jnp.float64)),
                           cells)[0]  # fmt: skip


def _table_on_rails(params, u, du, cells):
    """``(TableContact, u_c, du_c)``: the table where the wheel meets the deflected rails."""
    from railjax.model.wheelrail.runtime import lookup, rail_contact, table_cells

    if cells is None:
        cells = table_cells(params.wheel_rail, params)
    u_c, rate = rail_contact(cells, u)
    return lookup(cells, u_c), u_c, rate * du


def wheelset_roll_rate(params, u, du, cells=None):
    """(...) wheelset roll rate ``droll_w`` [rad/s] of the contact geometry at ``u``, rate ``du``.

    Linear: ``roll_coeff du / e0`` (docs/contact.md §1); a table: ``(d roll / d u_c) du_c``,
    at the displacement relative to the deflected rails.
    """
    if params.wheel_rail is None:
        c = params.contact
        return c.roll_coeff * du / c.e0
    tc, _, du_c = _table_on_rails(params, u, du, cells)
    return tc.droll_du * du_c


def flange_force(params, u, options):
    """Flange reaction ``Y_sigma`` [N] (...) of the dead-band rail spring (paper eq. (3)).

    See docs/contact.md §5.

    ``'exact'``: ``k_yr H(|u| - sigma/2) sign(u) (|u| - sigma/2)``, written without branches as
    ``k_yr (u - clip(u, -sigma/2, sigma/2))``. ``'smooth'``: the two hinges rounded by softplus
    of width ``w = params.track.flange_smoothing``,
    ``k_yr w [softplus((u - sigma/2)/w) - softplus((-u - sigma/2)/w)]``: odd in ``u``,
    C-infinity, within ``k_yr w ln 2`` of the exact force at the hinges and exponentially close
    (``~ k_yr w exp(-||u| - sigma/2| / w)``) away from them. It enters the wheelset lateral
    equation as ``-Y_sigma``.

    Args:
        params: :class:`railjax.model.params.VehicleParams` (``track.k_yr, clearance,
            flange_smoothing``).
        u: (...) displacement relative to the track [m].
        options: :class:`railjax.model.options.ModelOptions` (``flange``).
    """
    t = params.track
    half = 0.5 * t.clearance
    u = jnp.asarray(u, dtype=jnp.float64)
    if options.flange == "exact":
        return t.k_yr * (u - jnp.clip(u, -half, half))
    if options.flange == "smooth":
        w = t.flange_smoothing
        sp = jax.nn.softplus
        return t.k_yr * w * (sp((u - half) / w) - sp((-u - half) / w))
    raise ValueError(f"flange must be 'exact' or 'smooth', got {options.flange!r}")


def flange_on_wheels(y_flange):
    """(..., 2) the flange reaction ``Y_sigma`` (...) split onto the wheel that flanges [N].

    For ``u > 0`` wheel 1's flange meets its rail (``Y_sigma > 0``), for ``u < 0`` wheel 2's;
    the reaction acts on the wheelset as ``-Y_sigma``, so the returned pair adds up to
    ``Y_sigma`` and enters each wheel's lateral force with a minus sign.
    """
    y_flange = y_flange[..., None]
    return jnp.concatenate([jnp.maximum(y_flange, 0.0), jnp.minimum(y_flange, 0.0)], axis=-1)


LIFT_LOAD_FRACTION = 1e-3
"""Y/Q divides by a load floored at this fraction of Q0: a lifted wheel reads large, not inf."""


def derailment_quotient(params, forces: WheelsetForces):
    """(..., 2) ``|Y / Q|`` per wheel [1], with the flange reaction on the flanging wheel.

    EN 14363's derailment quotient (docs/assessment.md §4, limit 0.8), instantaneous. ``Q`` is
    floored at :data:`LIFT_LOAD_FRACTION` of the static load, so a lifting wheel gives a large
    finite quotient.
    """
    q_floor = LIFT_LOAD_FRACTION * static_wheel_load(params)
    return jnp.abs(forces.Y_wheel) / jnp.maximum(forces.Q, q_floor)


def in_flange_contact(params, u):
    """(...) bool: the flange clearance is consumed, ``|u| > sigma/2`` (docs/contact.md §5 flag)."""
    return jnp.abs(u) > 0.5 * params.track.clearance


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WheelsetForces:
    """Contact forces on a wheelset (all on the wheelset, SI; wheel axis last).

    Attributes:
        X: (..., 2) longitudinal contact forces [N] (= Tx).
        Y: (..., 2) lateral contact forces [N], ``Ty cos(gamma) -/+ N sin(gamma)``.
        Q: (..., 2) vertical wheel loads [N], ``+/- Ty sin(gamma) + N cos(gamma)``.
        N: (..., 2) normal loads [N].
        Tx: (..., 2) longitudinal creep forces [N].
        Ty: (..., 2) lateral creep forces in the contact plane [N].
        Y_flange: (...) flange reaction Y_sigma [N] (acts on the wheelset as -Y_sigma).
        Y_wheel: (..., 2) lateral force of the rail on each wheel [N]: tread ``Y`` plus the
            flange reaction on the flanging wheel (wheel 1 for ``u > 0``, wheel 2 for
            ``u < 0``); the two add up to ``lateral``. The force EN 14363's Y/Q reads.
        lateral: (...) resultant lateral force ``Y1 + Y2 - Y_flange`` [N] (the track-shift
            force ΣY of docs/assessment.md §4).
        yaw_moment: (...) ``-e0 (X1 - X2)`` [N m].
        spin_moment: (...) ``-r0 (X1 + X2)`` [N m].
        roll_rate: (...) wheelset roll rate of the contact geometry [rad/s]
            (:func:`wheelset_roll_rate`), for the gyroscopic yaw moment.
        xi_x: (..., 2) longitudinal creepages [1].
        xi_y: (..., 2) lateral creepages [1].
        spin: (..., 2) spin creepages [1/m].
    """

    X: Any
    Y: Any
    Q: Any
    N: Any
    Tx: Any
    Ty: Any
    Y_flange: Any
    Y_wheel: Any
    lateral: Any
    yaw_moment: Any
    spin_moment: Any
    roll_rate: Any
    xi_x: Any
    xi_y: Any
    spin: Any


def solve_normal_loads(params, gamma, ty, roll_moment, *, sin_cos_gamma=None):
    """Normal loads ``N (..., 2)`` [N] from the vertical and roll balances, given ``Ty``.

    See docs/contact.md §3.

    Vertical: ``Q1 + Q2 = 2 Q0``. Roll about the axle (x), with the moment of a force at
    ``(0, side e0, -r0)`` being ``side e0 F_z + r0 F_y``::

        r0 (Y1 + Y2) + e0 (Q1 - Q2) + roll_moment = 0

    (``J_xw roll_w''`` dropped). Substituting Y, Q gives the 2x2 linear system

        [ cos g1,                 cos g2                ] [N1]   [2 Q0 - Ty1 sin g1 + Ty2 sin g2]
        [ e0 cos g1 - r0 sin g1,  r0 sin g2 - e0 cos g2 ] [N2] = [-M - r0 (Ty1 cos g1 + Ty2 cos g2)
                                                                     - e0 (Ty1 sin g1 + Ty2 sin g2)]

    with determinant ``r0 sin(g1 + g2) - 2 e0 cos g1 cos g2`` (about -1.5 m, never 0 for tread
    contact), solved in closed form (Cramer).

    Args:
        params: :class:`railjax.model.params.VehicleParams`.
        gamma: (..., 2) contact angles [rad].
        ty: (..., 2) lateral creep forces [N].
        roll_moment: (...) all other moments about the axle [N m] (suspension, gyroscopic,
            flange).
        sin_cos_gamma: optional ``(sin(gamma), cos(gamma))``; computed here when omitted.
    """
    c = params.contact
    r0, e0 = c.r0, c.e0
    q0 = static_wheel_load(params)
    if sin_cos_gamma is None:
        sin_cos_gamma = (jnp.sin(gamma), jnp.cos(gamma))
    s, co = sin_cos_gamma
    s1, s2, c1, c2 = s[..., 0], s[..., 1], co[..., 0], co[..., 1]
    t1, t2 = ty[..., 0], ty[..., 1]
    a11, a12 = c1, c2
    a21, a22 = e0 * c1 - r0 * s1, r0 * s2 - e0 * c2
    b1 = 2.0 * q0 - t1 * s1 + t2 * s2
    b2 = -roll_moment - r0 * (t1 * c1 + t2 * c2) - e0 * (t1 * s1 + t2 * s2)
    det = a11 * a22 - a12 * a21
    n1 = (b1 * a22 - a12 * b2) / det
    n2 = (a11 * b2 - a21 * b1) / det
    return jnp.stack([n1, n2], axis=-1)


def wheelset_forces(
    params,
    options,
    patch: ContactPatch,
    law: AbstractCreepLaw,
    u,
    du,
    dy_w,
    yaw_w,
    dyaw_w,
    spin_w,
    speed,
    suspension_roll_moment,
    table_cells=None,
) -> WheelsetForces:
    """All contact forces on each wheelset, with the coupled normal-load solve (docs/contact.md §3).

    Roll balance of the wheelset about its axle (J_xw roll_w'' dropped, a documented
    simplification; docs/contact.md §3)::

        0 = r0 (Y1 + Y2) + e0 (Q1 - Q2) -/+ r0 Y_sigma + suspension_roll_moment
            + J_yw (speed / r0) dyaw_w

    The flange reaction on the wheelset is ``-Y_sigma`` at rail level (z = -r0), so its moment
    is ``-r0 Y_sigma`` (``flange_roll_sign='consistent'``, loads the flanging wheel);
    ``'printed'`` uses the paper's ``+r0 Y_sigma``. The gyroscopic term follows from
    ``dL_x/dt = J_xw roll'' - J_yw (speed/r0) dyaw_w = M_x``.

    Normal-load solve (approximation stated): creep forces depend on N through the law and N on
    the creep forces through the balances. Start from the loads with the creep forces left out
    (``Ty = 0``: ``N = Q0 / cos(gamma0)`` for a centred wheelset), then
    ``options.normal_load_passes`` fixed-point passes, each ``T = law(N)``, ``N = solve(T)``.
    The returned ``N, Y, Q`` satisfy both balances exactly with the returned ``Tx, Ty``; the
    creep forces are those of the loads of the previous pass (one pass short of the fixed
    point; the residual ``|Ty - law(N)|`` shrinks ~17x (Kalker) to ~30x (Polach) per pass at
    hunting-level creepages, the load sensitivity of the law times that of the transfer). With 0
    passes the forces are evaluated once at the creep-free loads and the balances hold only
    with ``Ty = 0``. No Python control flow on values: differentiable, vmappable.

    Args:
        params: :class:`railjax.model.params.VehicleParams`.
        options: :class:`railjax.model.options.ModelOptions`.
        patch: :class:`railjax.model.creep.ContactPatch` of ``params`` (computed once).
        law: creep law, e.g. ``railjax.model.creep.creep_law(options)``.
        u: (...) displacement relative to the track [m].
        du: (...) its rate [m/s].
        dy_w: (...) absolute lateral velocity [m/s].
        yaw_w: (...) yaw [rad].
        dyaw_w: (...) yaw rate [rad/s].
        spin_w: (...) spin perturbation [rad/s].
        speed: () running speed [m/s], > 0.
        suspension_roll_moment: (...) moment of the primary vertical suspension on the wheelset
            about x, ``2 b_b^2 (k_zb roll_b + c_zb droll_b)`` [N m].
        table_cells: for a car on a geometry table, its cells as ``prepare`` computes them
            once (:func:`table_contact_at`).

    Returns:
        :class:`WheelsetForces`.

    Example:
        >>> import railjax; _ = railjax.configure()
        >>> import jax.numpy as jnp
        >>> from railjax.model.creep import contact_patch, creep_law
        >>> p, o = railjax.load_preset("dumitriu2016"), railjax.ModelOptions()
        >>> z = jnp.zeros(4)
        >>> f = wheelset_forces(p, o, contact_patch(p), creep_law(o), z + 1e-3, z, z, z, z, z,
        ...                     jnp.asarray(40.0), z)
        >>> bool(jnp.all(f.yaw_moment < 0))  # displaced to +y: steered back
        True
    """
    c = params.contact
    side = _side()
    u, du, dy_w, yaw_w, dyaw_w, spin_w, speed, m_susp = jnp.broadcast_arrays(
        *(
            jnp.asarray(v, dtype=jnp.float64)
            for v in (u, du, dy_w, yaw_w, dyaw_w, spin_w, speed, suspension_roll_moment)
        )
    )
    if params.wheel_rail is None:
        gamma = contact_geometry(params, u).gamma
        roll_rate = wheelset_roll_rate(params, u, du)
        sin_cos = _sin_cos(gamma, options)  # once per evaluation: creepages, loads, resolution
        xi_x, xi_y, spin = creepages(
            params, u, du, dy_w, yaw_w, dyaw_w, spin_w, speed, options, sin_cos_gamma=sin_cos
        )
    else:  # the table's geometry and its patch per wheel (docs/geometry.md §3)
        tc, u_c, du_c = _table_on_rails(params, u, du, table_cells)
        roll_rate = tc.droll_du * du_c  # wheelset_roll_rate, from the same rail balance
        gamma, sin_cos = None, (tc.sin_gamma, tc.cos_gamma)
        # Against the rails' material, which moves at the deflection rate du - du_c.
        xi_x, xi_y, spin = creepages(
            params,
            u_c,
            du_c,
            dy_w - (du - du_c),
            yaw_w,
            dyaw_w,
            spin_w,
            speed,
            options,
            table_contact=tc,
        )
        patch = dataclasses.replace(patch, a0=tc.a0, b0=tc.b0, c11=tc.c11, c22=tc.c22,
                                    c23=tc.c23, q0=tc.n_ref)  # fmt: skip
    y_flange = flange_force(params, u, options)
    if params.wheel_rail is not None:  # a table's own flange guides: no dead-band spring too
        y_flange = (1.0 - params.wheel_rail.flange_from_table) * y_flange
    if options.flange_roll_sign == "consistent":
        flange_moment = -c.r0 * y_flange
    elif options.flange_roll_sign == "printed":
        flange_moment = c.r0 * y_flange
    else:
        raise ValueError(f"flange_roll_sign: unknown {options.flange_roll_sign!r}")
    gyro = params.bodies.J_yw * (speed / c.r0) * dyaw_w
    roll_moment = m_susp + gyro + flange_moment

    speed_w = speed[..., None]

    def forces_at(n):
        return law.forces(patch, n, xi_x, xi_y, spin, speed_w, params)

    def loads_at(ty):
        return solve_normal_loads(params, gamma, ty, roll_moment, sin_cos_gamma=sin_cos)

    n = loads_at(jnp.zeros_like(xi_x))
    if options.normal_load_passes == 0:
        tx, ty = forces_at(n)
    for _ in range(options.normal_load_passes):
        tx, ty = forces_at(n)
        n = loads_at(ty)

    sin_g, cos_g = sin_cos
    y = ty * cos_g - side * n * sin_g
    q = side * ty * sin_g + n * cos_g
    x = tx
    return WheelsetForces(
        X=x,
        Y=y,
        Q=q,
        N=n,
        Tx=tx,
        Ty=ty,
        Y_flange=y_flange,
        Y_wheel=y - flange_on_wheels(y_flange),
        lateral=y[..., 0] + y[..., 1] - y_flange,
        yaw_moment=-c.e0 * (x[..., 0] - x[..., 1]),
        spin_moment=-c.r0 * (x[..., 0] + x[..., 1]),
        roll_rate=roll_rate,
        xi_x=xi_x,
        xi_y=xi_y,
        spin=spin,
    )
