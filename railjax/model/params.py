"""Vehicle parameters as a JAX pytree, the named reference preset, and validation.

Every number of the model lives in :class:`VehicleParams`, a pytree of scalar float64 arrays grouped
by kind (``bodies``, ``geometry``, ``springs``, ``dampers``, ``contact``, ``track``), so changing a
value never recompiles and ``jax.grad`` reaches each one. The tunable damper constants form one
sub-tree, ``params.dampers``, that can be taken and written back as a unit. Choices of model
(which creep law, exact or smoothed flange, ...) are static:
:class:`railjax.model.options.ModelOptions`.

All values are SI and *per element* (docs/model.md §4, §6): Table 1 of the paper gives group
totals, which the preset file divides out, with a source beside every value.

Example:
    >>> import railjax; _ = railjax.configure()
    >>> p = railjax.load_preset("dumitriu2016")
    >>> p2 = railjax.with_values(p, c_yc=20e3)          # by parameter name
    >>> float(p2.dampers.c_yc)
    20000.0
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common.checks import check_numbers, describe

# Defined in railjax.common.errors with the other input errors; importable from here as before.
from railjax.common.errors import ConfigError, ParameterError
from railjax.model.names import UNITS


def _group(cls):
    """Make a frozen dataclass whose fields are all pytree leaves."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


@_group
class Bodies:
    """Masses [kg] and inertias [kg m^2]."""

    m_c: Any
    m_b: Any
    m_w: Any
    J_xc: Any
    J_zc: Any
    J_xb: Any
    J_zb: Any
    J_xw: Any
    J_zw: Any
    J_yw: Any


@_group
class Geometry:
    """Lengths [m]: half-distances and heights of the suspension planes (docs/model.md §3)."""

    a_c: Any
    a_b: Any
    b_c: Any
    b_b: Any
    h_c: Any
    h_b1: Any
    h_b2: Any
    h_floor: Any


@_group
class Springs:
    """Per-element stiffnesses [N/m], the anti-roll bar [N m/rad]."""

    k_yc: Any
    k_zc: Any
    k_xc: Any
    k_roll_c: Any
    k_yb: Any
    k_zb: Any
    k_xb: Any


@_group
class Dampers:
    """Per-element viscous damping constants [N s/m]: the tunable sub-tree."""

    c_yc: Any
    c_zc: Any
    c_xc: Any
    c_yb: Any
    c_zb: Any
    c_xb: Any


@_group
class Contact:
    """Wheel/rail contact: linear geometry, material, friction, Polach factors (docs/contact.md)."""

    r0: Any
    e0: Any
    gamma0: Any
    conicity: Any
    eps_gamma: Any
    roll_coeff: Any
    wheel_transverse_radius: Any
    rail_crown_radius: Any
    young_modulus: Any
    poisson_ratio: Any
    mu: Any
    polach_kA: Any
    polach_kS: Any
    polach_A: Any
    polach_B: Any


@_group
class TrackParams:
    """Track lateral flexibility at the flange and flange clearance (docs/contact.md §5)."""

    k_yr: Any
    clearance: Any
    flange_smoothing: Any


@_group
class VehicleParams:
    """All numbers of the vehicle/track model; each leaf a scalar array (or batched under vmap)."""

    bodies: Bodies
    geometry: Geometry
    springs: Springs
    dampers: Dampers
    contact: Contact
    track: TrackParams
    wheel_rail: Any = None
    """Contact geometry from profiles (:class:`railjax.model.wheelrail.runtime.RunTable`), or
    ``None`` for the linear geometry of ``contact`` (docs/geometry.md §3; see
    :func:`railjax.with_table`)."""


SET_BY_TABLE = ("r0", "gamma0", "conicity", "eps_gamma", "roll_coeff", "wheel_transverse_radius",
                "rail_crown_radius", "young_modulus", "poisson_ratio")  # fmt: skip
"""Contact parameters that a car whose geometry is a table takes from it: the run uses the
table in place of the linear geometry and the Hertz radii; ``r0`` must stay the table's centred
rolling radius (the longitudinal creepage is ``(r - r0) / r0``), and the material the one its
Hertz semi-axes were computed for."""

REPORTED_BY_TABLE = ("gamma0", "conicity", "eps_gamma", "roll_coeff")
"""Of :data:`SET_BY_TABLE`, the linear coefficients a car on a table only reports (its
linearisation at an amplitude, docs/geometry.md §4): the run does not use them, so they are
checked finite, not against the linear model's ranges (S1002/60E1 at 1:20 on a 1437 mm gauge
linearises to a negative ``eps_gamma``)."""

GROUPS: dict[str, type] = {
    "bodies": Bodies,
    "geometry": Geometry,
    "springs": Springs,
    "dampers": Dampers,
    "contact": Contact,
    "track": TrackParams,
}


@dataclasses.dataclass(frozen=True)
class _Rule:
    """Accepted values ``low .. high`` of one parameter and why (bounds inclusive if said)."""

    low: float
    high: float = math.inf
    low_incl: bool = False
    high_incl: bool = True
    why: str = ""


_MASS = "a body needs a positive mass"
_INERTIA = "a body needs a positive moment of inertia"
_SPRING = "a suspension spring needs a positive stiffness (use a small one for a weak link)"
_DAMPER = (
    "the model and the tuner (log space) need a positive damping constant; model a failed "
    "damper by a small value such as 1 N s/m"
)
# Refused are only values that are unphysical or outside what the model means: parameter
# studies and the tuner range widely (the tests use 1e-3 N/m "absent" springs and dampers).
_RULES: dict[str, _Rule] = {
    "m_c": _Rule(
        1000.0, low_incl=True,
        why="a railway carbody weighs tonnes (reference 34 000 kg; was it given in tonnes?)",
    ),
    **{n: _Rule(0.0, why=_MASS) for n in ("m_b", "m_w")},
    **{n: _Rule(0.0, why=_INERTIA) for n in ("J_xc", "J_zc", "J_xb", "J_zb", "J_xw", "J_zw")},
    "J_yw": _Rule(0.0, why=_INERTIA),
    "a_c": _Rule(0.0, 50.0, why="half the bogie-centre distance of a car under 100 m"),
    "a_b": _Rule(0.0, 10.0, why="half the wheelbase of a bogie"),
    "b_c": _Rule(0.0, 3.0, why="lateral half-base of the secondary suspension, within the gauge"),
    "b_b": _Rule(0.0, 3.0, why="lateral half-base of the primary suspension, within the gauge"),
    "h_c": _Rule(0.0, 5.0, low_incl=True, why="secondary plane below the carbody centre of mass"),
    "h_b1": _Rule(-2.0, 2.0, low_incl=True, why="a height within the bogie"),
    "h_b2": _Rule(-2.0, 2.0, low_incl=True, why="a height within the bogie"),
    "h_floor": _Rule(-5.0, 5.0, low_incl=True, why="a height within the carbody"),
    **{n: _Rule(0.0, why=_SPRING) for n in ("k_yc", "k_zc", "k_xc", "k_yb", "k_zb", "k_xb")},
    "k_roll_c": _Rule(
        0.0, low_incl=True, why="0 is a car without anti-roll bar (the springs still hold roll)"
    ),
    **{n: _Rule(0.0, why=_DAMPER) for n in ("c_yc", "c_zc", "c_xc", "c_yb", "c_zb", "c_xb")},
    "r0": _Rule(0.1, 1.0, why="rolling radius of a railway wheel (reference 0.4598 m)"),
    "e0": _Rule(0.3, 1.0, why="half the distance between the contact points (about 0.75 m)"),
    "gamma0": _Rule(0.0, 0.5, low_incl=True, why="contact angle of the tread [rad]"),
    "conicity": _Rule(
        0.0, 1.0, high_incl=False,
        why="equivalent conicity of a railway wheel (0.05-0.5 in service; 0 gives no guidance)",
    ),
    "eps_gamma": _Rule(0.0, 100.0, low_incl=True, why="contact-angle difference coefficient"),
    "roll_coeff": _Rule(0.0, 1.0, low_incl=True, why="wheelset roll coefficient"),
    "wheel_transverse_radius": _Rule(0.0, why="a curvature radius (1e9 m: a coned wheel)"),
    "rail_crown_radius": _Rule(0.0, why="a curvature radius"),
    "young_modulus": _Rule(1e9, 1e13, why="Young's modulus of a solid (steel 2.1e11 Pa)"),
    "poisson_ratio": _Rule(0.0, 0.5, why="Poisson's ratio of an isotropic solid"),
    "mu": _Rule(0.0, 1.0, why="wheel/rail friction coefficient (0.1 wet to 0.6 sanded)"),
    "polach_kA": _Rule(0.0, 10.0, why="a Polach reduction factor"),
    "polach_kS": _Rule(0.0, 10.0, why="a Polach reduction factor"),
    "polach_A": _Rule(0.0, 1.0, why="ratio of the limit to the static friction"),
    "polach_B": _Rule(0.0, 100.0, low_incl=True, why="friction fall-off rate"),
    "k_yr": _Rule(0.0, why="a rail needs a positive lateral stiffness"),
    "clearance": _Rule(0.0, 0.1, why="total flange play of the wheelset (reference 12 mm)"),
    "flange_smoothing": _Rule(0.0, 0.01, why="width of the smoothed flange hinge"),
}  # fmt: skip

PARAMETER_LIST_HINT = (
    "names, units and meanings: `railjax simulate --help` or railjax.model.params.parameter_names()"
)
"""Where the valid parameter names are listed (ends the unknown-name messages)."""


def unknown_parameters_message(unknown, where: str = "") -> str:
    """``unknown parameter 'c_yx' (nearest: c_yc, c_xc)...`` on one line, for error messages.

    Args:
        unknown: the unknown names.
        where: text placed after the names, e.g. ``" in --set"``.
    """
    names = list(UNITS)
    parts = []
    for n in unknown:
        near = difflib.get_close_matches(str(n), names, n=3)
        parts.append(f"{str(n)!r} (nearest: {', '.join(near)})" if near else repr(str(n)))
    s = "s" if len(parts) > 1 else ""
    return f"unknown parameter{s} {', '.join(parts)}{where}; {PARAMETER_LIST_HINT}"


def _interval(rule: _Rule) -> str:
    if rule.high == math.inf:
        if rule.low == 0.0 and not rule.low_incl:
            return "positive"
        return f"{'>=' if rule.low_incl else '>'} {rule.low:g}"
    lo, hi = "[" if rule.low_incl else "(", "]" if rule.high_incl else ")"
    return f"in {lo}{rule.low:g}, {rule.high:g}{hi}"


def check_value(name: str, value: float) -> float:
    """Check one concrete parameter value [SI] against its rule; return it as a float.

    Raises:
        ParameterError: ``parameter NAME [unit] = value must be ... : reason``.
    """
    unit, rule = UNITS[name], _RULES[name]
    if not math.isfinite(value):
        raise ParameterError(f"parameter {name} [{unit}] must be finite, got {value}")
    ok_low = value >= rule.low if rule.low_incl else value > rule.low
    ok_high = value <= rule.high if rule.high_incl else value < rule.high
    if not (ok_low and ok_high):
        raise ParameterError(
            f"parameter {name} [{unit}] = {value:g} must be {_interval(rule)}: {rule.why}"
        )
    return value


def parameter_names() -> dict[str, str]:
    """Map every parameter name to its group name, e.g. ``{"c_yc": "dampers", ...}``."""
    return {f.name: g for g, cls in GROUPS.items() for f in dataclasses.fields(cls)}


def to_dict(params: VehicleParams) -> dict[str, float]:
    """Flat ``{name: value}`` of a concrete (unbatched) parameter set, SI units."""
    out = {}
    for g in GROUPS:
        group = getattr(params, g)
        for f in dataclasses.fields(group):
            out[f.name] = float(np.asarray(getattr(group, f.name)))
    return out


def from_dict(values: Mapping[str, float], *, validate: bool = True) -> VehicleParams:
    """Build parameters from a flat ``{name: value}`` mapping holding every parameter (SI).

    Raises:
        ParameterError: unknown, missing or invalid parameters.
        railjax.ConfigError: float64 is off (see :func:`railjax.configure`).
    """
    from railjax.common.precision import require_float64

    require_float64()
    names = parameter_names()
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ParameterError(unknown_parameters_message(unknown))
    missing = sorted(set(names) - set(values))
    if missing:
        raise ParameterError(f"missing parameter(s): {', '.join(missing)}")
    groups = {}
    for g, cls in GROUPS.items():
        fields = {
            f.name: jnp.asarray(values[f.name], dtype=jnp.float64) for f in dataclasses.fields(cls)
        }
        groups[g] = cls(**fields)
    params = VehicleParams(**groups)
    if validate:
        validate_params(params)
    return params


ONE_CAR_HINT = "several parameter sets run as a design: vary={name: values} (railjax.sweep)"
"""Where parameter sets go when one car is expected (ends the batched-parameters messages)."""


def check_one_car(params, name: str = "params") -> VehicleParams:
    """Refuse anything but one concrete car: a :class:`VehicleParams` of scalar values.

    Raises:
        ParameterError: not a :class:`VehicleParams` (a dict, a track, a preset name...), or a
            batched one (e.g. from :func:`with_values` with an array), naming the first value
            with a batch axis.
    """
    if not isinstance(params, VehicleParams):
        hint = "; load one with railjax.load_preset(...)" if isinstance(params, str | dict) else ""
        raise ParameterError(
            f"{name} must be a VehicleParams (railjax.load_preset()), got {describe(params)}{hint}"
        )
    for g in GROUPS:
        group = getattr(params, g)
        for f in dataclasses.fields(group):
            shape = np.shape(getattr(group, f.name))
            if shape != ():
                raise ParameterError(
                    f"{name} must be one car, but parameter {f.name} holds values of shape "
                    f"{shape}; {ONE_CAR_HINT}"
                )
    return params


def validate_params(params: VehicleParams) -> VehicleParams:
    """Check a concrete parameter set; raise :class:`ParameterError` naming the first bad value.

    ``params`` must be one car (:func:`check_one_car`), every value finite. Refused are only
    values that are unphysical or that the model cannot mean, each message giving the reason;
    wide parameter studies stay possible:

    * ``m_c >= 1000`` kg: a railway carbody weighs tonnes (a value in tonnes is caught);
    * ``m_b, m_w`` and every inertia ``J_*`` > 0: a body needs a mass;
    * springs ``k_yc, k_zc, k_xc, k_yb, k_zb, k_xb`` and the rail's ``k_yr`` > 0;
      the anti-roll bar ``k_roll_c >= 0`` (0: none; the springs still restrain the roll);
    * dampers ``c_*`` > 0: the tuner works in log space; a failed damper is a small value
      (the tests use 1e-3 N s/m for an absent one);
    * geometry [m]: ``0 < a_c <= 50``, ``0 < a_b <= 10``, ``0 < b_c, b_b <= 3``,
      ``0 <= h_c <= 5``, ``-2 <= h_b1, h_b2 <= 2``, ``-5 <= h_floor <= 5``;
    * contact: ``0.1 < r0 <= 1`` m, ``0.3 < e0 <= 1`` m, ``0 <= gamma0 <= 0.5`` rad,
      ``0 < conicity < 1`` (0 gives no guidance; in service 0.05-0.5), ``0 <= eps_gamma <= 100``,
      ``0 <= roll_coeff <= 1``, curvature radii > 0 m, ``1e9 < young_modulus <= 1e13`` Pa,
      ``0 < poisson_ratio <= 0.5``, friction ``0 < mu <= 1``, Polach ``0 < kA, kS <= 10``,
      ``0 < A <= 1``, ``0 <= B <= 100`` s/m;
    * track: flange play ``0 < clearance <= 0.1`` m, ``0 < flange_smoothing <= 0.01`` m;
    * a geometry table (``wheel_rail``): finite, covering ``|u| <= clearance / 2``; the
      linear coefficients it only reports (:data:`REPORTED_BY_TABLE`) finite.
    """
    check_one_car(params)
    on_table = params.wheel_rail is not None
    for name, value in to_dict(params).items():
        if on_table and name in REPORTED_BY_TABLE:
            if not math.isfinite(value):
                raise ParameterError(
                    f"parameter {name} [{UNITS[name]}] must be finite, got {value}"
                )
            continue
        check_value(name, value)
    if params.wheel_rail is not None:
        _check_table(params.wheel_rail, float(params.track.clearance))
    return params


def _check_table(table, clearance: float) -> None:
    from railjax.model.wheelrail.runtime import RunTable

    if not isinstance(table, RunTable):
        raise ParameterError(
            f"wheel_rail must be a RunTable (railjax.with_table(params, railjax.geometry(...))), "
            f"got {describe(table)}"
        )
    arrays = [np.asarray(v, dtype=float) for v in (table.values, table.slopes, table.u0,
                                                   table.step, table.q0_n)]  # fmt: skip
    if not all(np.all(np.isfinite(a)) for a in arrays) or arrays[0].ndim != 2:
        raise ParameterError("wheel_rail: the geometry table holds non-finite values")
    lo, step = float(arrays[2]), float(arrays[3])
    hi = lo + step * (arrays[0].shape[0] - 1)
    if not (step > 0 and lo <= -0.5 * clearance and hi >= 0.5 * clearance):
        raise ParameterError(
            f"wheel_rail: the geometry table covers u = {lo * 1e3:g} to {hi * 1e3:g} mm, less "
            f"than the flange clearance +/- {0.5e3 * clearance:g} mm it is held at"
        )


def _check_entries(name: str, value) -> None:
    """:func:`check_value` on every entry of a concrete array of values, naming the entry."""
    a = np.asarray(value, dtype=float)
    rule = _RULES[name]
    with np.errstate(invalid="ignore"):
        low = a >= rule.low if rule.low_incl else a > rule.low
        high = a <= rule.high if rule.high_incl else a < rule.high
    bad = np.flatnonzero(~(np.isfinite(a) & low & high))
    if bad.size:
        i = np.unravel_index(int(bad[0]), a.shape)
        if a.ndim == 0:
            check_value(name, float(a))
        try:
            check_value(name, float(a[i]))
        except ParameterError as exc:
            where = i[0] if len(i) == 1 else i
            raise ParameterError(f"{exc} (entry {where} of values shaped {a.shape})") from None


def parameter_value(name: str, value) -> float:
    """One concrete value of parameter ``name`` as a float (as :func:`load_preset` takes it).

    Raises:
        ParameterError: a string, bool or ``None`` (not a number), or several values.
    """
    if np.ndim(value) != 0 or isinstance(value, list | tuple):
        raise ParameterError(
            f"parameter {name} takes one value [{UNITS[name]}], got {describe(value)}; "
            "several cars: with_values(params, name=array) or vary= (railjax.sweep)"
        )
    try:
        return float(check_numbers(value, f"parameter {name}"))
    except ConfigError:
        raise ParameterError(
            f"parameter {name}: {value!r} is not a number [{UNITS[name]}]"
        ) from None


def replace_values(params: VehicleParams, values: Mapping[str, float]) -> VehicleParams:
    """A copy with parameters replaced by name [SI], *not* validated (then :func:`validate_params`).

    For a builder that sets values the checks judge together (:func:`railjax.with_table`).
    """
    names = parameter_names()
    new = params
    for n, v in values.items():
        g = names[n]
        group = dataclasses.replace(getattr(new, g), **{n: jnp.asarray(v, dtype=jnp.float64)})
        new = dataclasses.replace(new, **{g: group})
    return new


def with_values(params: VehicleParams, **values: Any) -> VehicleParams:
    """Return a copy with parameters replaced by name (SI). Values may be arrays or tracers.

    Concrete values are validated, every entry of an array (the message names the first bad
    one); traced ones (inside ``jit``/``grad``) are passed through.

    Raises:
        ParameterError: ``params`` not a :class:`VehicleParams`, an unknown name, a value that is
            not numbers (a string, a bool, ``None``, an empty array) or an invalid value.
    """
    if not isinstance(params, VehicleParams):
        raise ParameterError(
            f"params must be a VehicleParams (railjax.load_preset()), got {describe(params)}"
        )
    names = parameter_names()
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ParameterError(unknown_parameters_message(unknown))
    fixed = sorted(set(values) & set(SET_BY_TABLE)) if params.wheel_rail is not None else []
    if fixed:
        raise ParameterError(
            f"parameter{'s' * (len(fixed) > 1)} {', '.join(fixed)}: set by this car's contact "
            "geometry table (params.wheel_rail; docs/geometry.md §3); vary the profiles, or use "
            "a linear car"
        )
    by_group: dict[str, dict[str, Any]] = {}
    for n, v in values.items():
        if not isinstance(v, jax.core.Tracer):
            try:
                v = check_numbers(v, f"parameter {n}")
            except ConfigError:
                raise ParameterError(f"parameter {n}: {v!r} is not a number [{UNITS[n]}]") from None
            if v.size == 0:
                raise ParameterError(f"parameter {n}: an empty array holds no value [{UNITS[n]}]")
        by_group.setdefault(names[n], {})[n] = jnp.asarray(v, dtype=jnp.float64)
    new = params
    for g, repl in by_group.items():
        new = dataclasses.replace(new, **{g: dataclasses.replace(getattr(new, g), **repl)})
    leaves = jax.tree_util.tree_leaves([getattr(new, g) for g in GROUPS])
    if all(not isinstance(v, jax.core.Tracer) for v in leaves):
        if all(np.ndim(v) == 0 for v in leaves):
            validate_params(new)
        else:  # a batch of cars: every entry of every value
            for g in GROUPS:
                for f in dataclasses.fields(GROUPS[g]):
                    _check_entries(f.name, getattr(getattr(new, g), f.name))
    return new


def parse_assignments(items: list[str] | None) -> dict[str, float]:
    """Parse CLI ``NAME=VALUE`` strings; raise :class:`ParameterError` with a one-line reason.

    A name given twice is refused (naming it), not settled by the last value.
    """
    out: dict[str, float] = {}
    given: dict[str, str] = {}
    names = parameter_names()
    for item in items or []:
        if "=" not in item:
            raise ParameterError(f"--set expects NAME=VALUE, got {item!r}")
        n, v = item.split("=", 1)
        n = n.strip()
        if n not in names:
            raise ParameterError(unknown_parameters_message([n], " in --set"))
        if n in out:
            raise ParameterError(
                f"--set {n} given twice ({given[n]} and {v.strip()}): give each parameter once"
            )
        given[n] = v.strip()
        try:
            out[n] = float(v)
        except ValueError:
            raise ParameterError(f"--set {n}: {v!r} is not a number [{UNITS[n]}]") from None
    return out


def static_wheel_load(params: VehicleParams) -> jnp.ndarray:
    """Static wheel load Q0 = g (m_c + 2 m_b + 4 m_w) / 8 [N] (docs/model.md §6)."""
    b = params.bodies
    return GRAVITY * (b.m_c + 2.0 * b.m_b + 4.0 * b.m_w) / 8.0


GRAVITY = 9.81
"""Gravitational acceleration [m/s^2]."""
