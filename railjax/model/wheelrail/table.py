"""The contact-geometry table: what a run looks up at the lateral displacement ``u``.

Built offline (docs/geometry.md §2) from an :class:`~railjax.model.wheelrail.search.Assembly`:
the rigid contact search on a uniform ``u`` grid, the Hertz ellipse and Kalker coefficients of
each wheel at the static wheel load from the curvatures at its contact point, then the
regularisation of the rigid-contact jumps, and ``d roll / d u``.

Regularisation (stated): every column is smoothed with a Gaussian of standard deviation
``smoothing_m`` in ``u`` (default 0.2 mm), computed on a grid extended by 4 standard deviations
on each side and cut back, so that the interpolant through the jumps of rigid contact does not
ring. It stands for the spread of the contact over the patch that an elastic contact would
give; its effect on the equivalent conicity is reported by :func:`smoothing_effect`.

Hertz (docs/contact.md §4) per wheel at the normal load ``Q0 / cos(gamma)`` of the static wheel load
``Q0``: curvature sums ``A = cos(gamma - side roll) / (2 r)`` (the wheel's rolling curvature in the
contact plane, Meusnier: the angle between the normal and the wheel's own radius) and ``B =
(kappa_rail - kappa_wheel) / 2`` with the transverse curvatures of :meth:`Profile.curvature`. Where
the profiles are nearly conformal (``B < 0.02 A``, the flange root) B is held at ``0.02 A``: one
Hertz ellipse does not describe such a contact, and the table then holds the ellipse of
``B = 0.02 A``; the number of such grid points is recorded (``conformal_points``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os

import numpy as np

from railjax.common.errors import ConfigError
from railjax.model.wheelrail.search import Assembly, contact_search

DEFAULT_HALF_RANGE_M = 0.012
DEFAULT_STEP_M = 0.05e-3
DEFAULT_SMOOTHING_M = 0.2e-3
MAX_POINTS = 20_001
"""Largest u grid a table may have (refused before the search allocates)."""
MIN_B_OVER_A = 0.02
PER_WHEEL = ("r", "gamma", "sin_gamma", "cos_gamma", "wheel_y", "rail_y", "wheel_curvature",
             "rail_curvature", "a", "b", "c11", "c22", "c23")  # fmt: skip
PER_WHEELSET = ("roll", "lift", "droll_du")
PROFILE_KEYS = ("wheel_y", "wheel_z", "rail_y", "rail_z")


@dataclasses.dataclass(frozen=True)
class GeometryTable:
    """Contact geometry on a uniform ``u`` grid (numpy; a run turns it into a parameter leaf).

    Attributes:
        u: (n,) wheelset displacement relative to the track [m], uniform, increasing.
        columns: per wheel (n, 2) ``r`` [m], ``gamma`` [rad], ``sin_gamma``, ``cos_gamma``,
            ``wheel_y`` (contact on wheel 1's profile coordinates [m]), ``rail_y`` (on the
            upright rail [m]), ``wheel_curvature``, ``rail_curvature`` (transverse, at the
            contact [1/m], signed as :meth:`Profile.curvature`), ``a``, ``b`` (Hertz
            semi-axes at the reference load ``q0_n`` [m]), ``c11``, ``c22``, ``c23`` (Kalker
            [1]); per wheelset (n,) ``roll`` [rad], ``lift`` [m], ``droll_du`` [rad/m].
        settings: profiles, inclination [rad], gauge [m], r0 [m], q0_n [N], Young's modulus
            [Pa], Poisson ratio, smoothing [m], and ``conformal_points``.
        raw_delta_r: (n,) ``r_1 - r_2`` [m] before smoothing (for the report).
        profiles: the profiles it was built from, every 0.1 mm: ``wheel_y``, ``wheel_z``
            (wheel 1, wheelset frame), ``rail_y``, ``rail_z`` (upright rail) [m].
    """

    u: np.ndarray
    columns: dict
    settings: dict
    raw_delta_r: np.ndarray
    profiles: dict

    @property
    def delta_r(self) -> np.ndarray:
        """``r_1 - r_2`` [m], (n,)."""
        return self.columns["r"][:, 0] - self.columns["r"][:, 1]

    @property
    def step_m(self) -> float:
        """Grid step [m]."""
        return float(self.u[1] - self.u[0])

    def at(self, name: str, u_m):
        """Column ``name`` at ``u_m`` by linear interpolation (offline use; runs use splines)."""
        col = self.columns[name]
        if col.ndim == 1:
            return np.interp(u_m, self.u, col)
        return np.stack([np.interp(u_m, self.u, col[:, i]) for i in range(2)], axis=-1)

    def save(self, path: str | os.PathLike) -> None:
        """``.npz``: ``u``, every column, ``raw_delta_r`` and the settings as JSON (``meta``)."""
        with open(path, "wb") as fh:  # a file object: np.savez would add ".npz" to a name
            np.savez(
                fh,
                u=self.u,
                raw_delta_r=self.raw_delta_r,
                meta=np.array(json.dumps(self.settings)),
                **self.columns,
                **{f"profile_{k}": v for k, v in self.profiles.items()},
            )


def load_table(path: str | os.PathLike) -> GeometryTable:
    """A table written by :meth:`GeometryTable.save` (a clear error for anything else)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise ConfigError(f"geometry table {os.fspath(path)}: cannot read it ({exc})") from None
    missing = {"u", "meta", "raw_delta_r", *PER_WHEEL, *PER_WHEELSET,
               *(f"profile_{k}" for k in PROFILE_KEYS)} - set(data)  # fmt: skip
    if missing:
        raise ConfigError(f"geometry table {os.fspath(path)}: missing {sorted(missing)}")
    return GeometryTable(u=data["u"], raw_delta_r=data["raw_delta_r"],
                         columns={k: data[k] for k in (*PER_WHEEL, *PER_WHEELSET)},
                         settings=json.loads(str(data["meta"])),
                         profiles={k: data[f"profile_{k}"] for k in PROFILE_KEYS})  # fmt: skip


def _gaussian_smooth(values: np.ndarray, step: float, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return values
    half = int(math.ceil(4 * sigma / step))
    x = np.arange(-half, half + 1) * step
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    kernel /= kernel.sum()
    flat = values.reshape(values.shape[0], -1)
    out = np.stack([np.convolve(flat[:, j], kernel, mode="same") for j in range(flat.shape[1])],
                   axis=-1)  # fmt: skip
    return out.reshape(values.shape)


@functools.cache
def _patch_program():
    """``(load, curv_x, curv_y, young, poisson) -> (a, b, c11, c22, c23)``, jitted.

    One program per table shape: called eagerly, the Hertz and Kalker functions' ~80 array
    operations were each compiled on its own for every new grid.
    """
    import jax

    from railjax.model.creep import kalker_coefficients
    from railjax.model.hertz import hertz_semi_axes

    def patch(load, curv_x, curv_y, young, poisson):
        a, b = hertz_semi_axes(load, curv_x, curv_y, young, poisson)
        return (a, b, *kalker_coefficients(a / b))

    return jax.jit(patch)


def _hertz_kalker(cols, q0_n, young, poisson):
    """Semi-axes and Kalker coefficients per wheel and grid point (the jax functions, jitted)."""
    import jax.numpy as jnp

    from railjax.common.precision import require_float64

    require_float64()
    cos_g = np.cos(cols["gamma"])
    # The rolling curvature in the contact plane is cos of the angle between the wheel's normal
    # and its own radius: the contact angle less the wheelset's roll (Meusnier).
    wheel_angle = cols["gamma"] - np.array([1.0, -1.0]) * cols["roll"][:, None]
    curv_x = np.cos(wheel_angle) / (2.0 * cols["r"])
    curv_y = 0.5 * (cols["rail_curvature"] - cols["wheel_curvature"])
    conformal = curv_y < MIN_B_OVER_A * curv_x
    curv_y = np.maximum(curv_y, MIN_B_OVER_A * curv_x)
    a, b, c11, c22, c23 = _patch_program()(
        jnp.asarray(q0_n / cos_g), jnp.asarray(curv_x), jnp.asarray(curv_y), young, poisson
    )
    return {k: np.asarray(v) for k, v in dict(a=a, b=b, c11=c11, c22=c22, c23=c23).items()}, int(
        np.any(conformal, axis=-1).sum()
    )


def build_table(
    assembly: Assembly,
    *,
    half_range_m: float = DEFAULT_HALF_RANGE_M,
    step_m: float = DEFAULT_STEP_M,
    smoothing_m: float = DEFAULT_SMOOTHING_M,
    q0_n: float = 80_000.0,
    young_modulus: float = 2.1e11,
    poisson_ratio: float = 0.3,
) -> GeometryTable:
    """The table of ``assembly`` on ``u`` in [-half_range_m, half_range_m] every ``step_m``.

    Args:
        assembly: profiles and their placement.
        half_range_m: the grid covers +/- this [m] (> 0; 12 mm takes the S1002 flange).
        step_m: grid step [m] (> 0).
        smoothing_m: standard deviation of the Gaussian regularisation [m] (>= 0; 0: none).
        q0_n: static wheel load [N] at which the Hertz ellipses are computed.
        young_modulus: of wheel and rail steel [Pa].
        poisson_ratio: of wheel and rail steel [1].
    """
    for name, value in (("half_range_m", half_range_m), ("step_m", step_m), ("q0_n", q0_n)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a positive number, got {value!r}")
    if not (math.isfinite(smoothing_m) and smoothing_m >= 0):
        raise ConfigError(f"smoothing_m must be >= 0, got {smoothing_m!r}")
    pad = int(math.ceil(4 * smoothing_m / step_m))
    n_half = int(round(half_range_m / step_m))
    if 2 * (n_half + pad) + 1 > MAX_POINTS:
        raise ConfigError(f"a {2 * (n_half + pad) + 1}-point u grid exceeds {MAX_POINTS}: "
                          "use a larger step_m or a smaller half_range_m")  # fmt: skip
    u = np.arange(-(n_half + pad), n_half + pad + 1) * step_m
    cols = contact_search(assembly, u)
    hertz, conformal = _hertz_kalker(cols, q0_n, young_modulus, poisson_ratio)
    cols.update(hertz)
    raw_dr = cols["r"][:, 0] - cols["r"][:, 1]
    keep = slice(pad, u.size - pad)
    names = ("r", "gamma", "wheel_y", "rail_y", "wheel_curvature", "rail_curvature", "a", "b",
             "c11", "c22", "c23", "roll", "lift")  # fmt: skip
    out = {k: _gaussian_smooth(cols[k], step_m, smoothing_m)[keep] for k in names}
    out["sin_gamma"], out["cos_gamma"] = np.sin(out["gamma"]), np.cos(out["gamma"])
    out["droll_du"] = np.gradient(out["roll"], step_m)
    settings = {
        "wheel": assembly.wheel.name, "rail": assembly.rail.name,
        "wheel_source": assembly.wheel.source, "rail_source": assembly.rail.source,
        "inclination_rad": assembly.inclination_rad, "gauge_m": assembly.gauge_m,
        "r0_m": assembly.r0, "gauge_depth_m": assembly.gauge_depth_m, "q0_n": q0_n,
        "young_modulus_pa": young_modulus, "poisson_ratio": poisson_ratio,
        "smoothing_m": smoothing_m, "half_range_m": n_half * step_m, "step_m": step_m,
        "conformal_points": conformal,
    }  # fmt: skip
    return GeometryTable(u=u[keep], columns={k: out[k] for k in (*PER_WHEEL, *PER_WHEELSET)},
                         settings=settings, raw_delta_r=raw_dr[keep],
                         profiles=_profiles_of(assembly))  # fmt: skip


def _profiles_of(assembly: Assembly, spacing_m: float = 1e-4) -> dict:
    """The assembly's profiles every ``spacing_m`` (for the record and the figures)."""
    out = {}
    for name, p in (("wheel", assembly.wheel), ("rail", assembly.rail)):
        every = max(1, int(round(spacing_m / float(p.y[1] - p.y[0]))))
        out[f"{name}_y"], out[f"{name}_z"] = p.y[::every].copy(), p.z[::every].copy()
    return out
