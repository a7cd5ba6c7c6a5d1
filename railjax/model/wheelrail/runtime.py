"""The geometry table in the run: a parameter leaf, looked up by cubic Hermite interpolation.

docs/geometry.md §3. :func:`run_table` turns an offline
:class:`~railjax.model.wheelrail.table.GeometryTable` (numpy) into a :class:`RunTable`, a pytree
of arrays that rides in :class:`railjax.model.params.VehicleParams` (``params.wheel_rail``): one
compiled program serves every table of the same grid size, ``vmap`` runs several (profile pairs,
inclinations) at once, and ``jax.grad`` reaches the table's values. :func:`lookup` evaluates it
at the wheelsets' displacements ``u``; :mod:`railjax.model.contact` uses what it returns in place
of the linear geometry.

Interpolant: per column, the node values and the node slopes of scipy's C2 cubic spline
(not-a-knot) through them; once per run (:func:`table_cells`, in
:func:`railjax.model.dynamics.prepare`) the cubic Hermite polynomial of every grid cell, which
the run evaluates with one gather per point and Horner's rule (no search), so it reproduces the
spline and its derivative exactly (the polynomial of
:func:`railjax.model.interp.hermite_uniform`). The contact angles enter only through their
tabulated sine and cosine: no trigonometric function at run time. The wheelset's roll rate is
the interpolant's own derivative, ``droll_w = (d roll / d u) du``.

What the table replaces (the rest of the model is unchanged): the rolling radii ``r_i``, the
contact angles (``sin gamma_i``, ``cos gamma_i``), the wheelset roll and roll rate, and the Hertz
patch with its Kalker coefficients per wheel (semi-axes tabulated at the normal load
``q0_n / cos gamma_i`` and scaled by ``(N / N_ref)^(1/3)`` as docs/contact.md §4). The lever arms
of the contact forces stay the nominal ``e0`` and ``r0`` (docs/contact.md §3), taken from the
table's centred wheelset when the table is attached (:func:`with_table`).

Flange (model choice, stated; docs/geometry.md §5): where the table covers the flange (a
contact angle passes :data:`FLANGE_ANGLE_RAD`), the flange is the table's: the lookup runs to the
table's end, the normal load of the flange contact and its ``N sin(gamma)`` guide the wheelset,
and the dead-band spring of docs/contact.md §5 is off (nothing counted twice). The rails give way
laterally in series with the contact: the wheelset meets them at ``u_c`` with
``u_c + G(u_c) / k_yr = u`` (:func:`rail_contact`), ``G`` the lateral force of the wheelset on
the track at its creep-free loads (:func:`lateral_resultant`), the same ``k_yr`` that is the
dead-band spring's stiffness in the linear model (there in series with a rigid flange). Both rails
shift together (one ``u`` per table: the gauge widening is not modelled), and the creepages are
taken against the rails' moving material. The root is taken on the branch where ``G`` rises: past
the flange's peak force the wheel climbs (S1002/60E1 1:40: 332 kN at u_c = 6.65 mm; the other
wheel's normal load has reached zero before, at about 190 kN, which ends a run as a lifted wheel,
:mod:`railjax.solve.integrate`). A table without a flange (a cone on a knife-edge rail) is held at
``|u| = clearance / 2`` with the dead-band spring beyond, as the linear model, and its rails do not
give way.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common.errors import ConfigError

PER_WHEEL_COLUMNS = ("r", "sin_gamma", "cos_gamma", "a", "b", "c11", "c22", "c23")
"""Per-wheel columns of a run table, each two columns (wheel 1, wheel 2) of ``values``."""
COLUMNS = tuple(f"{c}_{w}" for c in PER_WHEEL_COLUMNS for w in (1, 2)) + ("roll",)
"""Column names of :attr:`RunTable.values`, in order."""
FLANGE_ANGLE_RAD = 0.5
"""Contact angle [rad] (29 deg) above which a contact is on the flange, not the tread: S1002's
tread stays under 0.1 rad until the flange root, whose angle then rises to 1.2 rad."""


class Origin:
    """A table's ``"geometry"`` preset block (:func:`railjax.preset_geometry`): where it came from.

    Pytree metadata that is not part of the computation, so every ``Origin`` compares equal to
    every other: tables of different profiles share compiled programs and stack into one batch
    (the batch keeps the first one's). :func:`railjax.save_preset` writes it. For the same
    reason a compiled function's output may carry the origin of the table it was first traced
    with: read it from the car you built, not from a result.
    """

    __slots__ = ("block",)

    def __init__(self, block=None):
        self.block = None if block is None else dict(block)

    def __eq__(self, other):
        return isinstance(other, Origin)

    def __hash__(self):
        return 0

    def __repr__(self):
        return f"Origin({self.block!r})"


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["u0", "step", "values", "slopes", "q0_n", "flange_from_table"],
    meta_fields=["origin"],
)
@dataclasses.dataclass(frozen=True)
class RunTable:
    """A geometry table as run-time parameters (every field a leaf; batched under ``vmap``).

    Attributes:
        u0: () first grid node [m].
        step: () grid step [m].
        values: (n, 17) node values of :data:`COLUMNS`: ``r`` [m], ``sin_gamma``, ``cos_gamma``
            [1], Hertz ``a``, ``b`` [m] at ``q0_n / cos gamma``, Kalker ``c11``, ``c22``,
            ``c23`` [1] per wheel, and the wheelset ``roll`` [rad].
        slopes: (n, 17) node derivatives ``d values / d u`` [1/m times the column's unit].
        q0_n: () static wheel load the Hertz semi-axes were computed for [N].
        flange_from_table: () 1.0 where the table covers the flange (a contact angle passes
            :data:`FLANGE_ANGLE_RAD`): its flange guides the wheelset, with the rail's lateral
            compliance in series; 0.0 for a tread-only table (a cone on a knife-edge rail),
            held at the clearance with the dead-band spring beyond, as the linear model.
        origin: the preset block it was built from (:class:`Origin`; metadata).
    """

    u0: Any
    step: Any
    values: Any
    slopes: Any
    q0_n: Any
    flange_from_table: Any
    origin: Origin = Origin()

    @property
    def n_points(self) -> int:
        """Grid points (static)."""
        return self.values.shape[-2]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TableContact:
    """The table at the displacements ``u`` (...): per wheel (..., 2), per wheelset (...).

    Attributes:
        r: rolling radii [m].
        sin_gamma, cos_gamma: sine and cosine of the contact angles [1].
        roll_w: wheelset roll [rad].
        droll_du: ``d roll_w / d u`` [rad/m].
        a0, b0: Hertz semi-axes at ``n_ref`` [m].
        c11, c22, c23: Kalker coefficients [1].
        n_ref: normal load the semi-axes belong to, ``q0_n / cos gamma`` [N].
    """

    r: Any
    sin_gamma: Any
    cos_gamma: Any
    roll_w: Any
    droll_du: Any
    a0: Any
    b0: Any
    c11: Any
    c22: Any
    c23: Any
    n_ref: Any


def run_table(table, origin=None) -> RunTable:
    """The run-time form of a :class:`~railjax.model.wheelrail.table.GeometryTable` (offline).

    ``origin``: its ``"geometry"`` preset block; ``None``: made from the table's settings where
    both profiles are named ones (a table of profile files has none: saving its car as a preset
    then needs ``geometry=``).
    """
    from scipy.interpolate import CubicSpline

    u = np.asarray(table.u, dtype=np.float64)
    cols = table.columns
    values = np.column_stack(
        [cols[c][:, w] for c in PER_WHEEL_COLUMNS for w in (0, 1)] + [cols["roll"]]
    )
    if not np.all(np.isfinite(values)):
        raise ConfigError("geometry table: non-finite values; rebuild it")
    slopes = CubicSpline(u, values, axis=0, bc_type="not-a-knot")(u, 1)
    f64 = lambda v: jnp.asarray(v, dtype=jnp.float64)  # noqa: E731
    if origin is None:
        origin = _settings_block(table.settings)
    return RunTable(u0=f64(u[0]), step=f64(u[1] - u[0]), values=f64(values), slopes=f64(slopes),
                    q0_n=f64(table.settings["q0_n"]),
                    flange_from_table=f64(float(math.isfinite(flange_onset(table)))),
                    origin=Origin(origin))  # fmt: skip


def _settings_block(settings) -> dict | None:
    """The preset block of a table of named profiles, from its settings; else ``None``."""
    from railjax.model.wheelrail.geometry import RAILS, WHEELS

    if settings.get("wheel") not in WHEELS or settings.get("rail") not in RAILS:
        return None
    metres = {"gauge_m": "gauge_m", "back_to_back_m": "back_to_back_m", "r0_m": "tape_radius_m",
              "half_range_m": "table_half_range_m", "step_m": "table_step_m",
              "smoothing_m": "table_smoothing_m"}  # fmt: skip
    block = {"wheel": settings["wheel"], "rail": settings["rail"],
             "inclination": float(settings["inclination_rad"])}  # fmt: skip
    for key, name in metres.items():
        if key in settings:
            block[name] = {"value": float(settings[key]), "unit": "m"}
    block["source"] = f"{settings['wheel']} on {settings['rail']} (railjax.geometry)"
    return block


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TableCells:
    """A :class:`RunTable` as one cubic per grid cell, for the run (:func:`table_cells`).

    Attributes:
        u0: () first grid node [m].
        step: () grid step [m].
        coefficients: (n - 1, 4, 17) per cell the coefficients of ``t^0 .. t^3`` of each
            column, ``t`` in [0, 1] across the cell.
        q0_n: () as :class:`RunTable`.
        hold_m: () ``|u|`` beyond which the lookup is held [m]: the table's last node where it
            covers the flange, else half the flange clearance (module docstring).
        resultant: (n - 1, 4) or ``None``: the cubic of the creep-free lateral resultant
            ``G(u)`` [N] (:func:`lateral_resultant`), which sets the rail deflection.
        compliance: () or ``None``: ``flange_from_table / k_yr`` [m/N], the lateral rail
            compliance in series with the contact (zero for a table without a flange).
        peak_m: (2,) or ``None``: the nodes of the least and the greatest ``G`` [m], the ends
            of the branch on which the wheelset stays on its rails.
        branch: ``(first, spacing, brackets)`` or ``None``, to start the rail balance's solve
            (:func:`rail_contact`): per cell ``k`` of the uniform grid ``first + k spacing``
            [m] over the range of ``x + compliance G(x)`` (continued with slope 1 beyond the
            branch's ends, so that it rises), ``brackets`` (2n - 1, 4) the nodes ``x_lo, x_hi``
            [m] that bracket the root of every ``u`` in it and their ``x + compliance G`` [m].
    """

    u0: Any
    step: Any
    coefficients: Any
    q0_n: Any
    hold_m: Any
    resultant: Any = None
    compliance: Any = None
    peak_m: Any = None
    branch: Any = None


def _hermite_cells(y, m, h):
    """(n - 1, 4, ...) coefficients of ``t^0 .. t^3`` per cell from node values and slopes."""
    y0, y1 = y[..., :-1, :], y[..., 1:, :]
    m0, m1 = m[..., :-1, :] * h, m[..., 1:, :] * h
    c2 = 3.0 * (y1 - y0) - 2.0 * m0 - m1
    c3 = 2.0 * (y0 - y1) + m0 + m1
    return jnp.stack([y0, m0, c2, c3], axis=-2)


def _table_end(table):
    """``|u|`` [m] of the table's nearer end."""
    return jnp.minimum(-table.u0, table.u0 + table.step * (table.n_points - 1))


def _hold(table, clearance):
    """``|u|`` [m] where the lookup is held: the table's end, or the clearance's half."""
    return jnp.where(table.flange_from_table > 0.0, _table_end(table), 0.5 * clearance)


def table_cells(table: RunTable, params=None) -> TableCells:
    """The cubic Hermite polynomial of every cell (once per parameter set, in ``prepare``).

    One gather of a cell's coefficients and Horner's rule then give every column at ``u``:
    the interpolant of :func:`railjax.model.interp.hermite_uniform`, differentiable with respect
    to the table's values and slopes. With ``params`` (the car the table runs in), also the
    cubic of the lateral resultant and the rail compliance of :func:`rail_contact`; without
    them the lookup is held at the table's end (a table that covers the flange) or at
    ``u = +/- clearance / 2`` of ``params``.
    """
    from railjax.model.params import static_wheel_load

    h = table.step
    coefficients = _hermite_cells(table.values, table.slopes, h)
    if params is None:
        return TableCells(u0=table.u0, step=h, coefficients=coefficients, q0_n=table.q0_n,
                          hold_m=_table_end(table))  # fmt: skip
    c = params.contact

    def resultant(values):
        return lateral_resultant(values[..., _SIN], values[..., _COS], c.r0, c.e0,
                                 static_wheel_load(params))  # fmt: skip

    g, dg = jax.jvp(resultant, (table.values,), (table.slopes,))
    nodes = table.u0 + h * jnp.arange(table.n_points)
    compliance = table.flange_from_table / params.track.k_yr
    peak = jnp.stack([nodes[jnp.argmin(g)], nodes[jnp.argmax(g)]])
    along = nodes + compliance * g
    ends = jnp.stack([along[jnp.argmin(g)], along[jnp.argmax(g)]])
    along = jnp.where(nodes < peak[0], ends[0] + (nodes - peak[0]),
                      jnp.where(nodes > peak[1], ends[1] + (nodes - peak[1]), along))  # fmt: skip
    grid = jnp.linspace(along[0], along[-1], 2 * table.n_points)
    below = jnp.clip(jnp.searchsorted(along, grid, side="right") - 1, 0, table.n_points - 1)
    i_lo, i_hi = below[:-1], jnp.minimum(below[1:] + 1, table.n_points - 1)
    brackets = jnp.stack([nodes[i_lo], nodes[i_hi], along[i_lo], along[i_hi]], axis=-1)
    branch = (grid[0], grid[1] - grid[0], brackets)
    return TableCells(
        u0=table.u0, step=h, coefficients=coefficients, q0_n=table.q0_n,
        hold_m=_hold(table, params.track.clearance),
        resultant=_hermite_cells(g[:, None], dg[:, None], h)[..., 0],
        compliance=compliance, peak_m=peak, branch=branch,
    )  # fmt: skip


def lateral_resultant(sin_gamma, cos_gamma, r0, e0, q0):
    """(...) ``G`` [N]: lateral force of a wheelset on the track at its creep-free loads.

    ``G = sum_i side_i N_i sin(gamma_i)`` with ``N`` from the vertical and roll balances of
    docs/contact.md §3 at ``Ty = 0`` and no moment but the loads' own (the roll balance's
    closed form, :func:`railjax.model.contact.solve_normal_loads`). Odd in ``u`` for symmetric
    profiles; its rise at the flange is the flange's guiding force.

    Args:
        sin_gamma: (..., 2) sine of the contact angle per wheel [1].
        cos_gamma: (..., 2) its cosine [1].
        r0: rolling radius, the vertical lever arm [m].
        e0: half the contact distance, the lateral lever arm [m].
        q0: static wheel load [N].
    """
    s1, s2, c1, c2 = sin_gamma[..., 0], sin_gamma[..., 1], cos_gamma[..., 0], cos_gamma[..., 1]
    a21, a22 = e0 * c1 - r0 * s1, r0 * s2 - e0 * c2
    det = c1 * a22 - c2 * a21
    n1 = 2.0 * q0 * a22 / det
    n2 = -a21 * 2.0 * q0 / det
    return n1 * s1 - n2 * s2


RAIL_NEWTON_STEPS = 2
"""Newton steps of the rail balance (:func:`rail_contact`) inside its bracket, before the final
one: residual 4e-7 m after one step, 6e-11 m after two, 5e-17 m after three (the final one) over
the presets' tables to the lifted wheel (test_table_flange checks it against a brentq root)."""


def _resultant_at(cells, u):
    """``(G, dG/du)`` (...) of the resultant's cubic at ``u``, held beyond ``hold_m``."""
    s = (jnp.clip(u, -cells.hold_m, cells.hold_m) - cells.u0) / cells.step
    i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, cells.resultant.shape[0] - 1)
    t = s - i.astype(s.dtype)
    c = cells.resultant[i]
    g = ((c[..., 3] * t + c[..., 2]) * t + c[..., 1]) * t + c[..., 0]
    dg = ((3.0 * c[..., 3] * t + 2.0 * c[..., 2]) * t + c[..., 1]) / cells.step
    return g, jnp.where(jnp.abs(u) < cells.hold_m, dg, 0.0)


def rail_contact(cells: TableCells, u):
    """``(u_c, du_c/du)`` (...): the wheelset's displacement relative to the deflected rails.

    The rails give way laterally under the wheelset's lateral force, the stiffness ``k_yr`` in
    series with the contact (docs/geometry.md §3): ``u_c + compliance G(u_c) = u``, ``G`` the
    creep-free resultant (:func:`lateral_resultant`). The root is sought on the branch where
    ``G`` rises, between 0 and the flange's peak force (``peak_m``): beyond the peak the wheel
    climbs its flange (the non-flanging wheel has lifted before that, which ends the run).
    Started in a bracket of one or two grid cells, :data:`RAIL_NEWTON_STEPS` Newton steps kept
    inside it, then one Newton step outside the iteration that gives the value its derivatives:
    the implicit function's, ``du_c/du = 1 / (1 + compliance G')``, and those with respect to
    the table and ``k_yr``. A table without a flange has ``compliance = 0``: ``u_c = u``.
    Where ``G`` falls (past the peak) the steps take ``G' = 0``.
    """
    u = jnp.asarray(u, dtype=jnp.float64)
    w = cells.compliance

    def residual(x):
        g, dg = _resultant_at(cells, x)
        return x + w * g - u, 1.0 + w * jnp.maximum(dg, 0.0)

    # The start: the node map u(x) = x + compliance G(x), which rises along the branch, inverted
    # on a uniform grid once per run (``branch``): a bracket of one or two cells around the root
    # and the linear interpolation in it, from a few gathers (no search in the run).
    u_s = jax.lax.stop_gradient(u)
    first, spacing, brackets = cells.branch
    j = jnp.clip(jnp.floor((u_s - first) / spacing).astype(jnp.int32), 0, brackets.shape[0] - 1)
    b = brackets[j]  # (..., 4): one gather
    lo = jnp.maximum(b[..., 0], cells.peak_m[0])
    hi = jnp.minimum(b[..., 1], cells.peak_m[1])
    frac = (u_s - b[..., 2]) / (b[..., 3] - b[..., 2])
    x = jnp.clip(b[..., 0] + frac * (b[..., 1] - b[..., 0]), lo, hi)
    for _ in range(RAIL_NEWTON_STEPS):
        f, df = residual(x)
        x = jnp.clip(x - f / df, lo, hi)
    x = jax.lax.stop_gradient(x)
    f, df = residual(x)
    return x - f / df, 1.0 / df


_ROLL = COLUMNS.index("roll")
_SIN = [COLUMNS.index("sin_gamma_1"), COLUMNS.index("sin_gamma_2")]
_COS = [COLUMNS.index("cos_gamma_1"), COLUMNS.index("cos_gamma_2")]


def lookup(table, u, clearance=None) -> TableContact:
    """The table at ``u`` (...) [m], held beyond ``hold_m`` (module docstring).

    Args:
        table: a :class:`RunTable`, or its :class:`TableCells` (computed once per run).
        u: (...) displacement of the wheelset relative to the rails [m].
        clearance: () flange clearance [m], for a :class:`RunTable` (a table without a flange
            is held at ``+/- clearance / 2``).
    """
    if isinstance(table, TableCells):
        cells = table
    else:
        cells = dataclasses.replace(table_cells(table), hold_m=_hold(table, clearance))
    half = cells.hold_m
    u = jnp.asarray(u, dtype=jnp.float64)
    s = (jnp.clip(u, -half, half) - cells.u0) / cells.step
    n_cells = cells.coefficients.shape[0]
    i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, n_cells - 1)
    t = (s - i.astype(s.dtype))[..., None]
    c = cells.coefficients[i]  # (..., 4, 17): one gather per point
    v = ((c[..., 3, :] * t + c[..., 2, :]) * t + c[..., 1, :]) * t + c[..., 0, :]
    cr = c[..., _ROLL]
    t = t[..., 0]
    droll = ((3.0 * cr[..., 3] * t + 2.0 * cr[..., 2]) * t + cr[..., 1]) / cells.step
    # Held beyond the table (or the clearance): the roll no longer grows (its rate is zero).
    inside = jnp.abs(u) < half
    k = {name: i for i, name in enumerate(COLUMNS)}

    def wheels(c):  # wheel 1 and wheel 2 are adjacent columns
        return v[..., k[f"{c}_1"] : k[f"{c}_1"] + 2]

    cos_g = wheels("cos_gamma")
    return TableContact(
        r=wheels("r"), sin_gamma=wheels("sin_gamma"), cos_gamma=cos_g, roll_w=v[..., _ROLL],
        droll_du=jnp.where(inside, droll, 0.0), a0=wheels("a"), b0=wheels("b"),
        c11=wheels("c11"), c22=wheels("c22"), c23=wheels("c23"), n_ref=cells.q0_n / cos_g,
    )  # fmt: skip


def flange_onset(table) -> float:
    """Smallest ``|u|`` [m] at which either wheel's contact angle exceeds the flange angle.

    ``inf`` where the table has no flange contact (a cone on a knife-edge rail).
    """
    u = np.asarray(table.u)
    on_flange = np.any(np.asarray(table.columns["gamma"]) > FLANGE_ANGLE_RAD, axis=-1)
    return float(np.min(np.abs(u[on_flange]))) if np.any(on_flange) else float("inf")


def with_table(params, table, *, amplitude_m: float = 3e-3, origin=None):
    """``params`` with its contact geometry replaced by ``table`` (docs/geometry.md §3).

    Sets ``params.wheel_rail`` to :func:`run_table` of ``table``; ``r0`` and ``e0`` (the lever
    arms) to the table's centred wheelset; the linear contact values, which the run no longer
    uses, to the table's linearisation at ``amplitude_m`` (so that a report of the car's
    ``conicity`` gives its equivalent conicity); and, where the profiles have a flange, the
    clearance to twice the displacement at which the flange contact begins
    (:func:`flange_onset`: the flange-contact flag; the table's own flange guides, module
    docstring); Young's modulus and Poisson's ratio to those of the table's Hertz ellipses.

    Args:
        params: one car, linear (:class:`railjax.model.params.VehicleParams`).
        table: a :class:`~railjax.model.wheelrail.table.GeometryTable` (:func:`railjax.geometry`).
        amplitude_m: wheelset amplitude of the linear values [m].
        origin: the table's ``"geometry"`` preset block (:func:`run_table`).

    Raises:
        railjax.ParameterError: ``params`` not one car, or the table not covering the clearance.
        railjax.ConfigError: ``table`` not a geometry table.
    """
    from railjax.common.errors import ParameterError
    from railjax.model.params import check_one_car, replace_values, validate_params
    from railjax.model.wheelrail.linear_preset import linear_contact_values
    from railjax.model.wheelrail.table import GeometryTable

    check_one_car(params)
    if not isinstance(table, GeometryTable):
        raise ConfigError(
            f"table must be a GeometryTable (railjax.geometry(...) or "
            f"railjax.model.wheelrail.table.load_table(path)), got {type(table).__name__}"
        )
    linear, _ = linear_contact_values(table, amplitude_m)
    linear["young_modulus"] = float(table.settings["young_modulus_pa"])
    linear["poisson_ratio"] = float(table.settings["poisson_ratio"])
    onset = flange_onset(table)
    if math.isfinite(onset):
        linear["clearance"] = 2.0 * onset
    if origin is None and (block := _settings_block(table.settings)) is not None:
        origin = {**block, "amplitude_m": {"value": float(amplitude_m), "unit": "m"}}
    table_car = replace_values(dataclasses.replace(params, wheel_rail=run_table(table, origin)),
                               linear)  # fmt: skip
    try:  # the lever arms, the material and the clearance must hold; the rest is a report
        return validate_params(table_car)
    except ParameterError as exc:
        s = table.settings
        raise ParameterError(
            f"{s.get('wheel', 'the wheel')} on {s.get('rail', 'the rail')} at "
            f"{s.get('inclination_rad', float('nan')):.4g} rad: {exc}; not a contact this model "
            "runs on"
        ) from None
