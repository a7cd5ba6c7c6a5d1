"""Track lateral alignment: ORE B176 spectrum, UIC 518 quality levels, synthesis and evaluation.

The alignment ``zeta(x)`` [m] is the lateral irregularity of the track centre line as a function
of the distance ``x`` [m] along the track (positive towards wheel 1, see
:mod:`railjax.model.conventions`). This module is the first stage of the pipeline (docs/track.md):

* :func:`ore_b176_psd` and the unit converters: the target spectrum and its conventions (§1).
* :func:`quality_sigma`, :func:`isolated_defect_max`: the UIC 518 / EN 14363 levels (§2).
* :func:`sample_alignment`: one realisation from a random ``key`` on a uniform grid, synthesised
  by inverse FFT and scaled so that its D1-band (3-25 m) standard deviation is exactly the
  requested level (§3). Callers batch with ``jax.vmap`` over keys and/or levels.
* :func:`evaluate`: O(1) cubic-Hermite evaluation of value and slope at any distance, cheap and
  safe inside a vector field (§3, §4).
* :func:`track_from_samples`: a measured alignment, resampled onto the grid (reading and writing
  the files is :mod:`railjax.io.track_files`; the figure is
  :func:`railjax.io.plotting.plot_alignment`).
* :func:`band_sigma`, :func:`band_pass`, :func:`welch_psd`: analysis.

Symbols (ASCII): ``omega`` spatial angular frequency [rad/m] (wavelength ``2 pi / omega``),
``A`` ORE B176 roughness constant [m rad], ``sigma`` standard deviation [m], ``dx`` grid step [m].

PSD conventions. Unless a name says otherwise, a PSD here is **one-sided** (defined for
``omega >= 0``, integrating to the variance over ``[0, inf)``) and **per rad/m**, in
m^2/(rad/m). Converters to per cycle/m, to mm^2, and to two-sided spectra are provided.

Design decisions (documented once here, tested in ``tests/test_track.py``):

* Synthesis grid: the harmonics sit on the bins of an FFT at least twice as long as the track, so
  the realisation does not repeat over the simulated length (docs/track.md §3: a fine enough
  frequency grid; the FFT period replaces the random frequency jitter).
* Scaling domain: the *untapered* stationary realisation is scaled so that
  ``band_sigma`` of its stationary part (``x >= taper_m``) equals ``sigma`` exactly; the lead-in
  taper is applied afterwards. Hence ``band_sigma(track.stationary_values(), dx)`` is the level.
* Lead-in taper (docs/track.md §4): the track is zero before ``x = 0`` and rises with the
  raised-cosine window ``w(x) = (1 - cos(pi x / taper_m)) / 2`` over ``[0, taper_m]``; ``w`` and
  ``w'`` vanish at 0 and ``w' = 0`` at ``taper_m``, so the tapered alignment is C^1 everywhere.
* Interpolation (part of the model, docs/track.md §3): cubic Hermite on the node values and node
  slopes, C^1 between and across nodes. Before ``x = 0`` value and slope are zero; beyond the last
  node the value is held at the last node's value with zero slope (C^0 there, no step: make the
  track longer than the run plus the car's 21.56 m wheelset spread).
* Step rule: ``dx <= lambda_min / 4`` (at least four grid steps per shortest synthesised
  wavelength; with the default 1 m this gives ``dx <= 0.25 m``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common import resources
from railjax.common.checks import check_flag, check_key, check_number
from railjax.model.interp import hermite_uniform
from railjax.model.spectrum import (
    A_HIGH,
    D1_BAND_M,
    OMEGA_C,
    OMEGA_R,
    TrackError,
    cycles_to_omega,
    psd_per_cycle_to_per_rad,
)

# --- Track pytree -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Track:
    """An alignment on the uniform grid ``x_i = i dx``, ``i = 0 .. n-1``, starting at ``x = 0``.

    Attributes:
        values: (n,) alignment ``zeta(x_i)`` [m].
        slopes: (n,) slope ``d zeta/dx (x_i)`` [1] (used by the Hermite interpolation).
        dx: () grid step [m], an array leaf (so it may be traced or batched).
        taper_m: static length of the lead-in taper [m]; statistics of the stationary track use
            ``x >= taper_m`` (0 for a measured track).

    ``n`` is static through the shapes. A batch of tracks (from ``jax.vmap``) has leading axes on
    every leaf: ``values (B, n)``, ``dx (B,)``.

    Constructed with concrete leaves (NumPy or JAX arrays, numbers), a track is checked: values
    at least 1-D with 2 or more nodes, real and finite; slopes of the same shape, finite; ``dx``
    positive and finite, a scalar or one per leading (batch) index; ``taper_m`` finite and
    >= 0. A bad one raises :class:`TrackError`. Tracks built inside ``jit``/``vmap`` (tracer
    leaves) and by ``jax.tree_util`` (``tree_map``, ``tree_unflatten``, a program's outputs,
    which may hold NaN after a diverged run) are not checked: unflattening bypasses the
    constructor, so a tree of arbitrary leaves (axis specs, ``None``) still works.
    """

    values: Any
    slopes: Any
    dx: Any
    taper_m: float = 0.0

    def __post_init__(self):
        _check_track(self)

    @property
    def n(self) -> int:
        """Number of grid nodes (static)."""
        return int(np.shape(self.values)[-1])

    @property
    def length_m(self):
        """Distance of the last node ``(n - 1) dx`` [m] (array, batched like ``dx``)."""
        return (self.n - 1) * jnp.asarray(self.dx)

    @property
    def x(self):
        """(n,) node distances ``i dx`` [m] of an unbatched track."""
        return jnp.arange(self.n) * jnp.asarray(self.dx)

    @property
    def stationary_start(self) -> int:
        """Index of the first node with ``x >= taper_m`` (static)."""
        if self.taper_m <= 0.0:
            return 0
        dx = float(np.ravel(np.asarray(self.dx))[0])
        return int(math.ceil(self.taper_m / dx - 1e-9))

    def stationary_values(self):
        """(..., n - i0) values [m] of the stationary part ``x >= taper_m`` (concrete tracks)."""
        return self.values[..., self.stationary_start :]


def _is_concrete(leaf) -> bool:
    """A leaf whose values can be read now: an array or number, not a tracer or placeholder."""
    if isinstance(leaf, jax.core.Tracer):
        return False
    return isinstance(leaf, np.ndarray | np.generic | jax.Array | int | float)


def _check_track(track: Track) -> None:
    """The construction check of :class:`Track` (concrete leaves only; see its docstring)."""
    try:
        taper = float(track.taper_m)
    except (TypeError, ValueError):
        raise TrackError(f"Track: taper_m must be a number [m], got {track.taper_m!r}") from None
    if not (math.isfinite(taper) and taper >= 0.0):
        raise TrackError(f"Track: taper_m must be finite and >= 0 [m], got {taper:g}")
    leaves = (track.values, track.slopes, track.dx)
    if not all(_is_concrete(leaf) for leaf in leaves):
        return
    values, slopes, dx = (np.asarray(leaf) for leaf in leaves)
    for name, a in (("values", values), ("slopes", slopes), ("dx", dx)):
        if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise TrackError(f"Track: {name} must be real numbers, got dtype {a.dtype}")
    if values.ndim < 1 or values.shape[-1] < 2:
        raise TrackError(
            f"Track: values must be (n,) or batched (..., n) with n >= 2 nodes, "
            f"got shape {values.shape}"
        )
    if slopes.shape != values.shape:
        raise TrackError(
            f"Track: slopes shape {slopes.shape} differs from values shape {values.shape}"
        )
    if dx.shape not in ((), values.shape[:-1]):
        raise TrackError(
            f"Track: dx must be a scalar step [m] (or one per batch index, shape "
            f"{values.shape[:-1]}), got shape {dx.shape}"
        )
    bad_dx = dx[~(np.isfinite(dx) & (dx > 0))]
    if bad_dx.size:
        raise TrackError(f"Track: dx must be a positive finite step [m], got {bad_dx[0]:g}")
    for name, a in (("values", values), ("slopes", slopes)):
        bad = ~np.isfinite(a)
        if bad.any():
            i = np.unravel_index(int(np.flatnonzero(bad)[0]), a.shape)
            where = i[-1] if a.ndim == 1 else i
            raise TrackError(f"Track: {name} must be finite, got {a[i]} at node {where}")


def _flatten_with_keys(track: Track):
    keys = ("values", "slopes", "dx")
    return [(jax.tree_util.GetAttrKey(k), getattr(track, k)) for k in keys], track.taper_m


def _unflatten(taper_m, leaves) -> Track:
    # Bypasses __init__ and its check: leaves may be tracers, axis specs, None or NaN outputs.
    track = object.__new__(Track)
    for name, leaf in zip(("values", "slopes", "dx"), leaves, strict=True):
        object.__setattr__(track, name, leaf)
    object.__setattr__(track, "taper_m", taper_m)
    return track


# As register_dataclass would (leaves values, slopes, dx; static taper_m; GetAttrKey paths),
# but without running the construction check on unflattening.
jax.tree_util.register_pytree_with_keys(
    Track,
    _flatten_with_keys,
    _unflatten,
    lambda t: ((t.values, t.slopes, t.dx), t.taper_m),
)


# --- §3 synthesis ---------------------------------------------------------------------------


def validate_track_config(
    *,
    length_m: float,
    dx_m: float,
    taper_m: float = 20.0,
    lambda_min_m: float = 1.0,
    lambda_max_m: float = 120.0,
) -> tuple[float, float, float, float, float]:
    """Check a sampler configuration (static Python floats); raise :class:`TrackError` if bad.

    Rules: all values finite; ``length_m > 0``; ``dx_m > 0``; ``0 < lambda_min_m < lambda_max_m``;
    the synthesised band overlaps D1 (3-25 m), which the scaling uses; ``dx_m <= lambda_min_m/4``
    (four steps per shortest wavelength); ``0 <= taper_m < length_m``; and a stationary part
    ``length_m - taper_m >= 50 m`` (two of the longest D1 wavelengths) to measure the level on.
    Each value is one number (:func:`railjax.common.checks.check_number`: no string, bool or
    sequence); returned as floats in the order of the arguments.
    """
    names = {
        "length_m": length_m,
        "dx_m": dx_m,
        "taper_m": taper_m,
        "lambda_min_m": lambda_min_m,
        "lambda_max_m": lambda_max_m,
    }
    length_m, dx_m, taper_m, lambda_min_m, lambda_max_m = (
        check_number(v, n, unit="m", error=TrackError) for n, v in names.items()
    )
    if length_m <= 0.0:
        raise TrackError(f"track length must be positive, got {length_m:g} m")
    if dx_m <= 0.0:
        raise TrackError(f"grid step must be positive, got {dx_m:g} m")
    if not 0.0 < lambda_min_m < lambda_max_m:
        raise TrackError(
            f"wavelength band must satisfy 0 < lambda_min < lambda_max, "
            f"got {lambda_min_m:g} m to {lambda_max_m:g} m"
        )
    if not (lambda_min_m < D1_BAND_M[1] and lambda_max_m > D1_BAND_M[0]):
        raise TrackError(
            f"wavelength band {lambda_min_m:g}-{lambda_max_m:g} m does not overlap the D1 band "
            f"{D1_BAND_M[0]:g}-{D1_BAND_M[1]:g} m used to scale the level"
        )
    if dx_m > lambda_min_m / 4.0 * (1.0 + 1e-12):
        raise TrackError(
            f"grid step {dx_m:g} m is too coarse for the shortest wavelength {lambda_min_m:g} m; "
            f"need dx <= lambda_min/4 = {lambda_min_m / 4.0:g} m"
        )
    if taper_m < 0.0:
        raise TrackError(f"taper length must be >= 0, got {taper_m:g} m")
    if taper_m >= length_m:
        raise TrackError(
            f"taper length {taper_m:g} m must be shorter than the track {length_m:g} m"
        )
    if length_m - taper_m < 2.0 * D1_BAND_M[1]:
        raise TrackError(
            f"stationary part {length_m - taper_m:g} m (length minus taper) is too short; "
            f"need at least {2.0 * D1_BAND_M[1]:g} m to measure the D1 level"
        )
    return length_m, dx_m, taper_m, lambda_min_m, lambda_max_m


def _grid_sizes(length_m: float, dx_m: float) -> tuple[int, int]:
    n = int(math.ceil(length_m / dx_m - 1e-9)) + 1
    # Oversampled FFT: period >= 2 x track, so the harmonic sum does not repeat over the track.
    n_fft = 1 << int(math.ceil(math.log2(2 * n)))
    return n, n_fft


def _taper(x, taper_m: float):
    """Raised-cosine window and its derivative on (n,) distances [m] (C^1, docs/track.md §4)."""
    if taper_m <= 0.0:
        return jnp.ones_like(x), jnp.zeros_like(x)
    s = jnp.clip(x / taper_m, 0.0, 1.0)
    w = 0.5 * (1.0 - jnp.cos(jnp.pi * s))
    inside = (x > 0.0) & (x < taper_m)
    dw = jnp.where(inside, 0.5 * jnp.pi / taper_m * jnp.sin(jnp.pi * s), 0.0)
    return w, dw


def sample_alignment(
    key,
    sigma_m=None,
    *,
    length_m: float,
    dx_m: float,
    taper_m: float = 20.0,
    lambda_min_m: float = 1.0,
    lambda_max_m: float = 120.0,
    gaussian: bool = False,
    A: float = A_HIGH,
) -> Track:
    """One alignment realisation with the ORE B176 spectrum, scaled to a D1 level (docs/track.md).

    Harmonic synthesis ``zeta(x) = sum_k a_k cos(omega_k x + theta_k)`` with
    ``a_k = sqrt(2 S(omega_k) d_omega)`` on the bins ``omega_k = k d_omega`` of an FFT at least
    twice as long as the track that fall within ``[2 pi/lambda_max, 2 pi/lambda_min]``; the sum is
    evaluated on the grid by one inverse real FFT, and the slope from the same coefficients times
    ``i omega_k`` (the exact derivative of the sum). The stationary signal is then scaled so that
    ``band_sigma`` of its part ``x >= taper_m`` equals ``sigma_m`` exactly, and multiplied by the
    raised-cosine lead-in taper (slopes by the product rule).

    Args:
        key: a JAX random key (``jax.random.key`` or ``PRNGKey``); vmap over it for batches.
        sigma_m: () target standard deviation of the D1-band (3-25 m, zero-phase FFT band-pass)
            alignment [m], e.g. ``quality_sigma("QN2", 200)``; may be traced. ``None`` keeps the
            unscaled level set by ``A``.
        length_m: track length [m] (static); the grid has ``ceil(length/dx) + 1`` nodes.
        dx_m: grid step [m] (static); must satisfy ``dx <= lambda_min/4``.
        taper_m: lead-in taper length [m] (static); 0 for none.
        lambda_min_m: shortest synthesised wavelength [m] (static).
        lambda_max_m: longest synthesised wavelength [m] (static).
        gaussian: static; ``False`` for deterministic amplitudes with uniform random phases,
            ``True`` for complex Gaussian coefficients (a Gaussian process with the same mean PSD).
        A: ORE B176 constant [m rad]; only the shape matters once scaled to ``sigma_m``.

    Returns:
        A :class:`Track` with ``values (n,)`` [m], ``slopes (n,)`` [1], ``dx`` [m].

    Raises:
        TrackError: invalid configuration (see :func:`validate_track_config`) or a concrete
            ``sigma_m`` that is not finite and positive.
        railjax.common.errors.ResourceError: the grid and its FFT would not fit in the memory limit
            (:mod:`railjax.common.resources`), checked before any array is built.

    Example:
        >>> import railjax; _ = railjax.configure()
        >>> import jax
        >>> tr = sample_alignment(jax.random.key(0), 1.1e-3, length_m=100.0, dx_m=0.25)
        >>> round(float(band_sigma(tr.stationary_values(), 0.25)) * 1e3, 6)
        1.1
    """
    check_key(key, error=TrackError)
    length_m, dx_m, taper_m, lambda_min_m, lambda_max_m = validate_track_config(
        length_m=length_m,
        dx_m=dx_m,
        taper_m=taper_m,
        lambda_min_m=lambda_min_m,
        lambda_max_m=lambda_max_m,
    )
    check_flag(gaussian, "gaussian", error=TrackError)
    A = check_number(A, "A", unit="m rad", error=TrackError, positive=True)
    if sigma_m is not None and not isinstance(sigma_m, jax.core.Tracer):
        s = check_number(sigma_m, "sigma_m", unit="m", error=TrackError, finite=False,
                         hint="vmap over the levels for several")  # fmt: skip
        if not (math.isfinite(s) and s > 0.0):
            raise TrackError(f"target sigma must be finite and positive [m], got {sigma_m!r}")
    # Before the first array: a grid too large for this machine is refused, not allocated.
    resources.check(resources.track_estimate(length_m, dx_m))

    # One compiled program per configuration: called eagerly (a script's or a test's tracks), the
    # synthesis's ~30 array operations were each a program of its own, compiled per grid size.
    sigma = jnp.zeros(()) if sigma_m is None else sigma_m
    return _synthesise(key, sigma, length_m=length_m, dx_m=dx_m, taper_m=taper_m,
                       lambda_min_m=lambda_min_m, lambda_max_m=lambda_max_m, gaussian=gaussian,
                       A=A, scaled=sigma_m is not None)  # fmt: skip


@functools.partial(
    jax.jit,
    static_argnames=(
        "length_m", "dx_m", "taper_m", "lambda_min_m", "lambda_max_m", "gaussian", "A", "scaled"
    ),
)  # fmt: skip
def _synthesise(key, sigma_m, *, length_m, dx_m, taper_m, lambda_min_m, lambda_max_m, gaussian, A,
                scaled) -> Track:  # fmt: skip
    """:func:`sample_alignment` on a validated configuration (``scaled``: to ``sigma_m``)."""
    n, n_fft = _grid_sizes(length_m, dx_m)
    d_omega = 2.0 * math.pi / (n_fft * dx_m)
    k = np.arange(n_fft // 2 + 1)
    omega = k * d_omega
    in_band = (omega >= 2.0 * math.pi / lambda_max_m * (1 - 1e-12)) & (
        omega <= 2.0 * math.pi / lambda_min_m * (1 + 1e-12)
    )
    in_band[0] = in_band[-1] = False  # no mean, no Nyquist term (dx <= lambda_min/4 anyway)
    # Amplitudes are compile-time constants (numpy): only phases/coefficients are random.
    psd = A * OMEGA_C**2 / ((omega**2 + OMEGA_R**2) * (omega**2 + OMEGA_C**2))
    amp = np.where(in_band, np.sqrt(2.0 * psd * d_omega), 0.0)

    if gaussian:
        g = jax.random.normal(key, (2, k.size), dtype=jnp.float64)
        coef = amp * (g[0] + 1j * g[1]) / math.sqrt(2.0)  # E|c_k|^2 = a_k^2
    else:
        theta = jax.random.uniform(key, (k.size,), dtype=jnp.float64, maxval=2.0 * math.pi)
        coef = amp * jnp.exp(1j * theta)

    # irfft(X)[i] = (1/N) [X_0 + 2 Re sum_k X_k e^{2 pi i k i/N} + ...]; X_k = N/2 c_k gives
    # sum_k Re(c_k e^{i omega_k x_i}) with omega_k x_i = 2 pi k i / N.
    half = 0.5 * n_fft
    raw = jnp.fft.irfft(half * coef, n=n_fft)[:n]
    raw_slope = jnp.fft.irfft(half * (1j * omega) * coef, n=n_fft)[:n]

    x = jnp.arange(n, dtype=jnp.float64) * dx_m
    i0 = int(math.ceil(taper_m / dx_m - 1e-9)) if taper_m > 0.0 else 0
    if not scaled:
        scale = 1.0
    else:
        # Scale the untapered stationary part: the tapered track equals it for x >= taper_m.
        scale = jnp.asarray(sigma_m, dtype=jnp.float64) / band_sigma(raw[i0:], dx_m)
    w, dw = _taper(x, taper_m)
    values = scale * raw * w
    slopes = scale * (raw_slope * w + raw * dw)
    return Track(values=values, slopes=slopes, dx=jnp.asarray(dx_m, jnp.float64), taper_m=taper_m)


# --- §3/§4 evaluation -----------------------------------------------------------------------


def evaluate(track: Track, x):
    """Alignment value and slope at distances ``x`` by cubic Hermite interpolation, O(1) per point.

    The model's alignment between grid nodes is the cubic Hermite polynomial through the node
    values and node slopes, so ``zeta`` is C^1 and the returned slope is the exact derivative of
    the returned value (docs/track.md §3: ``d zeta/dx`` enters the wheelset roll rate). The node
    index is found by arithmetic on the uniform grid (``floor(x/dx)``, clamped), not by a search.

    * ``x < 0``: value and slope are 0 (paper eq. (1), docs/track.md §4).
    * ``x >= (n - 1) dx``: value held at the last node, slope 0 (no step; C^0 there).

    Safe inside a vector field: no NaN in values or gradients for any finite ``x``, also traced.

    Args:
        track: one (unbatched) :class:`Track`; vmap over tracks for batches.
        x: (...) distance along the track [m].

    Returns:
        ``(value, slope)``, each (...): alignment [m] and ``d zeta/dx`` [1].

    Example:
        >>> import railjax; _ = railjax.configure()
        >>> import jax.numpy as jnp
        >>> tr = Track(jnp.array([0.0, 1e-3, 0.0]), jnp.zeros(3), jnp.asarray(1.0))
        >>> [float(v) for v in evaluate(tr, 1.0)]
        [0.001, 0.0]
    """
    x = jnp.asarray(x, dtype=jnp.float64)
    dx = jnp.asarray(track.dx, dtype=jnp.float64)
    value, slope = hermite_uniform(x, track.values, track.slopes, dx)
    before = x < 0.0
    beyond = x / dx > track.n - 1
    value = jnp.where(before, 0.0, value)
    slope = jnp.where(before | beyond, 0.0, slope)
    return value, slope


# --- analysis -------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("lambda_min", "lambda_max"))
def band_pass(values, dx, lambda_min: float = D1_BAND_M[0], lambda_max: float = D1_BAND_M[1]):
    """Zero-phase FFT band-pass of (..., n) signals on a uniform grid.

    Jitted: one compiled program per shape, not one per operation, where it is called eagerly.
    The signal's own FFT (length ``n``, no padding) is kept at wavelengths
    ``lambda_min <= 1/f <= lambda_max`` and zeroed elsewhere (mean included), then inverted.

    Args:
        values: (..., n) samples [m] on a grid of step ``dx``.
        dx: () grid step [m].
        lambda_min: shortest kept wavelength [m] (default 3, D1).
        lambda_max: longest kept wavelength [m] (default 25, D1).

    Returns:
        (..., n) band-passed signal [m].
    """
    values = jnp.asarray(values, dtype=jnp.float64)
    n = values.shape[-1]
    f = jnp.arange(n // 2 + 1) / (n * jnp.asarray(dx, dtype=jnp.float64))  # cycle/m
    tol = 1e-12
    keep = (f >= (1.0 - tol) / lambda_max) & (f <= (1.0 + tol) / lambda_min)
    spec = jnp.fft.rfft(values, axis=-1)
    return jnp.fft.irfft(jnp.where(keep, spec, 0.0), n=n, axis=-1)


def band_sigma(values, dx, lambda_min: float = D1_BAND_M[0], lambda_max: float = D1_BAND_M[1]):
    """Standard deviation [m] of the zero-phase FFT band-passed signal (see :func:`band_pass`).

    Args:
        values: (..., n) samples [m]; pass ``track.stationary_values()`` to exclude the taper.
        dx: () grid step [m].
        lambda_min: shortest wavelength [m] (default 3, D1).
        lambda_max: longest wavelength [m] (default 25, D1).

    Returns:
        (...) standard deviation [m] (population, over the ``n`` samples).
    """
    return jnp.std(band_pass(values, dx, lambda_min, lambda_max), axis=-1)


def welch_psd(values, dx: float, *, segment_m: float = 256.0):
    """Welch estimate of the ONE-SIDED PSD in m^2/(rad/m) against omega [rad/m] (numpy, no jit).

    Hann window, 50 % overlap, constant detrend. scipy returns a density per cycle/m; it is
    divided by 2 pi so that it compares directly with :func:`ore_b176_psd`.

    Args:
        values: (..., n) samples [m] on a grid of step ``dx``.
        dx: grid step [m].
        segment_m: segment length [m] (resolution ``2 pi / segment_m`` rad/m); clipped to the
            signal length.

    Returns:
        ``(omega, psd)``: (n_f,) [rad/m] and (..., n_f) one-sided [m^2/(rad/m)].
    """
    from scipy.signal import welch

    values = np.asarray(values, dtype=float)
    nperseg = min(values.shape[-1], max(8, int(round(segment_m / float(dx)))))
    f, p = welch(values, fs=1.0 / float(dx), window="hann", nperseg=nperseg, axis=-1)
    return cycles_to_omega(f), psd_per_cycle_to_per_rad(p)


# --- measured alignment ---------------------------------------------------------------------

MAX_PLAUSIBLE_ALIGNMENT_M = 0.1
"""Larger measured values are rejected: they are almost surely millimetres, not metres."""
MIN_POINTS = 4
_MM_HINT = "alignment must be in metres - was it given in millimetres?"


def check_plausible_alignment(alignment_m, why: str = _MM_HINT) -> None:
    """Refuse alignment values [m] beyond :data:`MAX_PLAUSIBLE_ALIGNMENT_M` (one rule for all).

    The reader of measured alignments (:func:`track_from_samples`) and the writers of track
    files (:func:`railjax.io.track_files.save_alignment`, ``railjax track --out``) apply it, so
    a file railjax writes is one it reads back. ``why`` ends the message.
    """
    a = np.asarray(alignment_m, dtype=float)
    peak = float(np.max(np.abs(a))) if a.size else 0.0
    if peak > MAX_PLAUSIBLE_ALIGNMENT_M:
        raise TrackError(
            f"implausible alignment magnitude {peak:g} m (> {MAX_PLAUSIBLE_ALIGNMENT_M:g} m); {why}"
        )


def track_from_samples(distance_m, alignment_m, *, dx_m: float, taper_m: float = 0.0) -> Track:
    """A :class:`Track` from measured samples (distance [m], alignment [m]), resampled to ``dx_m``.

    The distances are shifted to start at 0 (the first sample is the track's start), then a cubic
    spline (not-a-knot) through the samples gives the node values and its derivative the node
    slopes, on ``x_i = i dx_m`` up to the last sample. Optionally the raised-cosine lead-in taper
    is applied (a measured track that does not start at zero otherwise steps at ``x = 0``).

    Args:
        distance_m: (m,) strictly increasing distances [m].
        alignment_m: (m,) alignment [m] (not mm: ``|alignment| > 0.1 m`` is rejected).
        dx_m: output grid step [m].
        taper_m: lead-in taper [m], 0 for none.

    Raises:
        TrackError: fewer than 4 samples, non-finite values, distances not strictly increasing,
            implausible magnitude, bad step.
        railjax.common.errors.ResourceError: the resampled grid would not fit in the memory limit
            (:mod:`railjax.common.resources`), checked before it is built.
    """
    from scipy.interpolate import CubicSpline

    d = np.asarray(distance_m, dtype=float)
    a = np.asarray(alignment_m, dtype=float)
    if d.ndim != 1 or a.shape != d.shape:
        raise TrackError("distance and alignment must be 1-D sequences of equal length")
    if d.size < MIN_POINTS:
        raise TrackError(f"measured alignment needs at least {MIN_POINTS} points, got {d.size}")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(a))):
        bad = int(np.flatnonzero(~(np.isfinite(d) & np.isfinite(a)))[0])
        raise TrackError(f"non-finite value in measured alignment at sample {bad}")
    if np.any(np.diff(d) <= 0.0):
        bad = int(np.flatnonzero(np.diff(d) <= 0.0)[0]) + 1
        raise TrackError(
            f"distance must be strictly increasing; sample {bad} ({d[bad]:g} m) "
            f"does not exceed the previous one ({d[bad - 1]:g} m)"
        )
    check_plausible_alignment(a)
    try:
        dx_f = float(dx_m)
    except (TypeError, ValueError):
        raise TrackError(f"grid step must be a number [m], got {dx_m!r}") from None
    if not (math.isfinite(dx_f) and dx_f > 0.0):
        raise TrackError(f"grid step must be positive, got {dx_m!r} m")
    span = d[-1] - d[0]
    # Before the grid is laid out: a span of 4e9 m at 0.25 m is refused, not allocated.
    resources.check(resources.resample_estimate(span, dx_f))
    n = int(math.floor(span / dx_f + 1e-9)) + 1
    if n < MIN_POINTS:
        raise TrackError(
            f"measured alignment spans {span:g} m: fewer than {MIN_POINTS} nodes at dx = {dx_f:g} m"
        )
    if not 0.0 <= taper_m < span:
        raise TrackError(f"taper length {taper_m:g} m must be in [0, {span:g}) m")
    spline = CubicSpline(d - d[0], a, bc_type="not-a-knot")
    x = np.arange(n) * dx_f
    x[-1] = min(x[-1], span)
    values = spline(x)
    slopes = spline(x, 1)
    w, dw = (np.asarray(v) for v in _taper(jnp.asarray(x), float(taper_m)))
    return Track(
        values=jnp.asarray(values * w),
        slopes=jnp.asarray(slopes * w + values * dw),
        dx=jnp.asarray(dx_f, jnp.float64),
        taper_m=float(taper_m),
    )
