"""Modal analysis of the linearised car: eigenvalues, mode labels, Campbell data, critical speed.

The linear model is the Jacobian of the *same* vector field the simulations integrate
(:func:`railjax.model.dynamics.make_vector_field`), taken with ``jax.jacfwd`` with respect to the
state at the centred equilibrium: state 0, zero track, ``t = 0``. Nothing is re-derived by hand, so
the modes describe exactly the model that is simulated.

Creep law. The default is linear Kalker (``ModelOptions(creep_law="kalker")``), whose tangent at
zero creepage is the classical linear wheel/rail model. The Polach law is *not* linear at the
centred point: the cone's spin ``psi = -+ sin(gamma0) / r0`` gives a spin-corrected creepage
``xi_yC = psi * a != 0`` at ``xi_y = 0`` (docs/contact.md §4 step 7), so its tangent has a reduced
creep slope. Passing ``creep_law="polach"`` is allowed and gives that tangent, which is a different
(less standard) linear model; say so when you report it. The centred point has ``xi_x = xi_y = 0``
exactly, where Polach's ``C_jj`` (docs/contact.md §4 step 2) has no limit: the law's custom JVP
(:class:`railjax.model.creep.Polach`) gives each creep slope its one-sided directional limit
(``c11`` longitudinal, ``c22`` lateral), so ``A`` equals the central differences of the vector
field. (With the mean ``C_jj`` of the safe norm for both slopes, the Polach hunting mode of the
reference car at 200 km/h would read zeta 0.107 instead of 0.072; Kalker gives 0.070.)

The creep forces do not vanish at the centred point: the static spin gives each wheel a lateral
creep force ``Ty = +- f23 sin(gamma0) / r0`` (Kalker; Polach's spin term is close), +-2.2 kN per
wheel on the reference car, equal and opposite on the two wheels of a wheelset. So the
normal-load iteration (the load transfer by ``Ty`` and the load dependence of the creep
coefficients) does enter ``A``: with ``normal_load_passes=0`` instead of 2 the hunting damping
ratio at 200 km/h is 0.069 instead of 0.070 (Kalker). The flange dead band (clearance
``sigma / 2``) has zero slope there: ``A`` is the tread-contact model.

Symbols and units:

* ``A`` (38, 38): ``d(dstate/dt)/d(state)`` at the centred point, state layout of
  :mod:`railjax.model.conventions` ``[q (17), dq (17), spin_w (4)]``.
* ``lam`` eigenvalue [1/s]; damped natural frequency ``f = |Im lam| / (2 pi)`` [Hz] (the one read
  off a time history), undamped ``f_n = |lam| / (2 pi)`` [Hz], damping ratio
  ``zeta = -Re lam / |lam|`` [1]. ``zeta <= 0`` is an unstable mode.
* Speeds: every public function takes and returns ``speed_kmh`` [km/h] (checked against
  :data:`railjax.common.units.SPEED_MIN_KMH`-:data:`railjax.common.units.SPEED_MAX_KMH` where
  concrete); the vector field gets ``speed`` [m/s], converted by :mod:`railjax.common.units`. The
  speed is traced: sweeping speeds never recompiles.

Mode shapes are labelled by their **kinetic-energy distribution**: for an eigenvector ``v`` the
share of DOF ``i`` is ``m_i |v_dq_i|^2`` (``v_dq = lam * v_q`` are the velocity entries of ``v``;
``m_i`` the mass-matrix diagonal in kg or kg m^2) and ``J_yw |v_spin_j|^2`` for the spin
perturbations, normalised to sum to 1. This puts metres and radians on one footing (it is the
sqrt-of-mass scaling of the positions, times ``|lam|``) and includes the first-order spin DOFs. The
body label sums the shares per body kind (carbody, bogies, wheelsets) and then per DOF kind;
carbody lateral/roll modes are split into lower sway (roll centre below the centre of mass, also
called lower-centre roll; mostly lateral) and upper sway (roll centre above it, upper-centre
roll; mostly roll) from the phase of ``y_c / roll_c``.

Batching: :func:`spectrum` acts on one speed and is pure; :func:`modes_vs_speed` vmaps it over
speeds inside one ``jit``. Over parameter sets (``vary=``, :mod:`railjax.model.vary`),
:func:`critical_speed_map` and :func:`modes_map` prepare the stacked sets with
``jax.vmap(prepare)`` and vmap every evaluation over them: one compiled program for all sets,
results shaped like the design (one axis per varied parameter of a grid). ``jnp.linalg.eig``
runs on the CPU backend only.

Example:
    >>> import railjax; _ = railjax.configure()
    >>> from railjax.analysis.modes import modes
    >>> ms = modes(railjax.load_preset("dumitriu2016"), 200.0)
    >>> print(ms.table().splitlines()[0])  # doctest: +ELLIPSIS
    speed 200 km/h: ... oscillatory modes, ... real, max Re(lam) -... 1/s
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from railjax.common.units import (
    check_speed_kmh,
    check_speeds_kmh,
    kmh_to_ms,
)
from railjax.model import conventions as cv
from railjax.model.dynamics import PreparedModel, prepare
from railjax.model.linearise import KALKER, jacobian_si
from railjax.model.options import ModelOptions, check_options
from railjax.model.params import VehicleParams, validate_params

# Body kind and DOF kind of each of the 21 DOFs (order of conventions.DOF_LABELS).
_BODY_KIND = ("carbody",) * 3 + ("bogie",) * 6 + ("wheelset",) * 12
_DOF_KIND = (
    ("lateral", "roll", "yaw") * 3 + ("lateral", "yaw") * cv.N_WHEELSETS + ("spin",) * cv.N_SPIN
)
# The motions that come in a front/rear pair (the car is symmetric fore and aft), and the DOF
# indices (of q) of the front and the rear member: bogie 1 against bogie 2, wheelsets 1, 2 against
# 3, 4 (the same place in their bogie).
PAIRED_KINDS = (("bogie", "lateral"), ("bogie", "roll"), ("bogie", "yaw"),
                ("wheelset", "lateral"), ("wheelset", "yaw"))  # fmt: skip
_PAIR_INDICES = (
    ((cv.I_Y_B[0],), (cv.I_Y_B[1],)),
    ((cv.I_ROLL_B[0],), (cv.I_ROLL_B[1],)),
    ((cv.I_YAW_B[0],), (cv.I_YAW_B[1],)),
    (cv.I_Y_W[:2], cv.I_Y_W[2:]),
    (cv.I_YAW_W[:2], cv.I_YAW_W[2:]),
)
ONE_SIDED = 0.9
"""Share of a paired motion's energy in one member above which a mode is that member's alone."""
NEUTRAL_RTOL = 1e-9  # |lam| below this times the spectral radius counts as a neutral eigenvalue
# |Im lam| below this times |lam| (zeta > 1 - 5e-9) counts as real: rounding splits the repeated
# real roots of the identical front and rear bogies into such pairs.
_IMAG_RTOL = 1e-4


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Spectrum:
    """Array form of the modal analysis at one speed (a pytree; batch axes first under vmap).

    Attributes:
        eigenvalues: (38,) complex eigenvalues [1/s], in ``eig``'s order.
        shares: (38, 21) kinetic-energy share of each of the 21 DOFs
            (:data:`railjax.model.conventions.DOF_LABELS`) in each eigenvector; rows sum to 1.
        sway: (38,) ``Re(v_y_c * conj(v_roll_c))`` [m rad /s^2]: its sign tells lower sway
            (< 0, roll centre below the carbody's centre of mass) from upper sway (> 0).
        phase: (38, 5) cosine of the phase between the front and the rear bogie's motion in each
            of :data:`PAIRED_KINDS` (bogie lateral, roll, yaw; wheelset lateral, yaw: wheelsets 1,
            2 against 3, 4), ``Re(sum a conj b) / (|a| |b|)``: +1 in phase, -1 in anti-phase.
    """

    eigenvalues: jax.Array
    shares: jax.Array
    sway: jax.Array
    phase: jax.Array


def spectrum_si(model: PreparedModel, speed, options: ModelOptions) -> Spectrum:
    """:func:`spectrum` at ``speed`` [m/s]."""
    a = jacobian_si(model, speed, options)
    lam, vec = jnp.linalg.eig(a)
    vel = vec[cv.N_Q : 2 * cv.N_Q, :]  # velocity entries: lam times the position entries
    spin = vec[2 * cv.N_Q :, :]
    j_yw = model.params.bodies.J_yw
    energy = jnp.concatenate(
        [model.matrices.mass[:, None] * jnp.abs(vel) ** 2, j_yw * jnp.abs(spin) ** 2], axis=0
    )  # (21, 38)
    total = jnp.sum(energy, axis=0)
    # A neutral eigenvector has no velocity entries: keep its shares finite (all zero).
    shares = energy / jnp.where(total > 0, total, 1.0)
    # A point h below the carbody's centre of mass moves by y_c + h roll_c: the roll centre lies at
    # depth -y_c / roll_c, below the centre of mass when Re(y_c / roll_c) < 0 (lower sway). The
    # common factor lam of the velocity entries cancels in the ratio.
    sway = jnp.real(vel[cv.I_Y_C] * jnp.conj(vel[cv.I_ROLL_C]))
    cosines = []
    for front, rear in _PAIR_INDICES:
        a, b = vel[jnp.array(front)], vel[jnp.array(rear)]
        norm = jnp.sqrt(jnp.sum(jnp.abs(a) ** 2, axis=0) * jnp.sum(jnp.abs(b) ** 2, axis=0))
        corr = jnp.real(jnp.sum(a * jnp.conj(b), axis=0))
        cosines.append(corr / jnp.where(norm > 0, norm, 1.0))
    return Spectrum(eigenvalues=lam, shares=shares.T, sway=sway, phase=jnp.stack(cosines, axis=-1))


def spectrum(model: PreparedModel, speed_kmh, options: ModelOptions = KALKER) -> Spectrum:
    """Eigenvalues and kinetic-energy shares at one speed (pure; jit/vmap over ``speed_kmh``).

    Args:
        model: from :func:`railjax.model.dynamics.prepare`.
        speed_kmh: scalar speed [km/h] (may be traced; not range-checked).
        options: static model choices.
    """
    return spectrum_si(model, kmh_to_ms(jnp.asarray(speed_kmh, dtype=jnp.float64)), options)


# The compiled driver takes m/s: the km/h -> m/s conversion is done on the host, once.
@functools.partial(jax.jit, static_argnames=("options",))
def _spectra_jit(model, speeds, options):
    return jax.vmap(lambda v: spectrum_si(model, v, options))(speeds)


def spectrum_at(model: PreparedModel, speed: float, options: ModelOptions) -> Spectrum:
    """The numpy :class:`Spectrum` at one ``speed`` [m/s], by the batch-of-one program.

    :func:`modes` compiles the same program, so a search point costs a call, not a compilation.
    """
    out = _spectra_jit(model, jnp.asarray(np.array([speed], dtype=float)), options)
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[0], out)


def spectra(params: VehicleParams, speeds_kmh, options: ModelOptions = KALKER) -> Spectrum:
    """Array form over speeds: a :class:`Spectrum` with a leading ``(n,)`` axis, one jit call.

    Args:
        params: vehicle parameters.
        speeds_kmh: (n,) speeds [km/h], each in
            [:data:`~railjax.common.units.SPEED_MIN_KMH`,
            :data:`~railjax.common.units.SPEED_MAX_KMH`].
        options: static model choices.

    Returns:
        numpy arrays: ``eigenvalues (n, 38)``, ``shares (n, 38, 21)``, ``sway (n, 38)``,
        ``phase (n, 38, 5)``.

    Raises:
        railjax.ConfigError: a speed outside the accepted range, or none at all; ``options`` not
            a :class:`ModelOptions`.
        railjax.ParameterError: ``params`` not one valid car.
    """
    validate_params(params)
    check_options(options)
    speeds = kmh_to_ms(check_speeds_kmh(speeds_kmh, name="speeds_kmh"))
    out = _spectra_jit(prepare(params), jnp.asarray(speeds), options)
    return jax.tree_util.tree_map(np.asarray, out)


# --- labelling and the numpy mode sets ---------------------------------------------------------


def label_mode(
    share: np.ndarray, sway: float | None = None, phase: np.ndarray | None = None
) -> tuple[str, str]:
    """``(body label, dominant DOF label)`` of one mode from its ``(21,)`` energy shares.

    The body label is the body kind with the largest summed share (carbody, bogie, wheelset),
    then its DOF kind with the largest summed share, e.g. ``"bogie yaw"``, ``"wheelset lateral"``.
    A carbody lateral/roll mode becomes ``"carbody lower sway"`` (``sway < 0``) or
    ``"carbody upper sway"`` (``sway > 0``) when ``sway`` (see :class:`Spectrum`) is given. With
    ``phase`` (``(5,)``, :class:`Spectrum`) a bogie or wheelset mode says which member of its
    front/rear pair moves: ``"bogie lateral, in phase"``, ``", anti-phase"``, or ``", front"`` /
    ``", rear"`` when one member holds more than :data:`ONE_SIDED` of that motion's energy. The
    DOF label is the single entry of :data:`railjax.model.conventions.DOF_LABELS` with the
    largest share.
    """
    share = np.asarray(share)
    if not np.any(share > 0):
        return "neutral", "none"
    bodies = np.array(_BODY_KIND)
    kinds = np.array(_DOF_KIND)
    body_sum = {b: share[bodies == b].sum() for b in ("carbody", "bogie", "wheelset")}
    body = max(body_sum, key=body_sum.get)
    kind_sum = {k: share[(bodies == body) & (kinds == k)].sum() for k in set(kinds[bodies == body])}
    kind = max(sorted(kind_sum), key=kind_sum.get)
    label = f"{body} {kind}"
    if body == "carbody" and kind in ("lateral", "roll") and sway is not None and sway != 0:
        label = f"carbody {'lower sway' if sway < 0 else 'upper sway'}"
    if phase is not None and (body, kind) in PAIRED_KINDS:
        label += f", {_pair_member(share, np.asarray(phase), PAIRED_KINDS.index((body, kind)))}"
    return label, cv.DOF_LABELS[int(np.argmax(share))]


def _pair_member(share: np.ndarray, phase: np.ndarray, k: int) -> str:
    front, rear = (share[list(ix)].sum() for ix in _PAIR_INDICES[k])
    if front > ONE_SIDED * (front + rear):
        return "front"
    if rear > ONE_SIDED * (front + rear):
        return "rear"
    return "in phase" if phase[k] > 0 else "anti-phase"


@dataclasses.dataclass(frozen=True)
class ModeSet:
    """Modes of the linearised car at one speed (numpy).

    Oscillatory modes (one per complex-conjugate pair, ``Im lam > 0``), sorted by damped frequency:

    Attributes:
        speed_kmh: speed [km/h].
        eigenvalues: (n,) complex eigenvalues [1/s] of the oscillatory modes.
        frequency_hz: (n,) damped natural frequency ``|Im lam| / 2 pi`` [Hz].
        undamped_frequency_hz: (n,) ``|lam| / 2 pi`` [Hz].
        damping_ratio: (n,) ``-Re lam / |lam|`` [1].
        dominant: (n,) body label, e.g. ``"bogie yaw, anti-phase"`` (see :func:`label_mode`).
        dominant_dof: (n,) the single DOF with the largest kinetic-energy share.
        energy_share: (n, 21) kinetic-energy shares of the 21 DOFs.
        real_eigenvalues: (k,) real eigenvalues [1/s] (overdamped and creep modes), largest first.
        real_dominant: (k,) their body labels.
        n_neutral: number of neutral eigenvalues (``|lam| ~ 0``) left out of both lists.
        max_real_part: largest real part of all non-neutral eigenvalues [1/s] (< 0: stable).
    """

    speed_kmh: float
    eigenvalues: np.ndarray
    frequency_hz: np.ndarray
    undamped_frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    dominant: tuple[str, ...]
    dominant_dof: tuple[str, ...]
    energy_share: np.ndarray
    real_eigenvalues: np.ndarray
    real_dominant: tuple[str, ...]
    n_neutral: int
    max_real_part: float

    @property
    def stable(self) -> bool:
        """All non-neutral eigenvalues have negative real parts."""
        return self.max_real_part < 0.0

    def records(self) -> list[dict]:
        """One dict per oscillatory mode (for JSON): frequency_hz, damping_ratio, dominant, ..."""
        return [
            {
                "frequency_hz": float(f),
                "damping_ratio": float(z),
                "dominant": d,
                "dominant_dof": dd,
                "share": float(np.max(s)),
            }
            for f, z, d, dd, s in zip(
                self.frequency_hz,
                self.damping_ratio,
                self.dominant,
                self.dominant_dof,
                self.energy_share,
                strict=True,
            )
        ]

    def table(self) -> str:
        """A readable table of the oscillatory modes."""
        lines = [
            f"speed {self.speed_kmh:g} km/h: {len(self.frequency_hz)} oscillatory modes, "
            f"{len(self.real_eigenvalues)} real, max Re(lam) {self.max_real_part:.4g} 1/s",
            f"  {'f [Hz]':>9} {'zeta':>8}  {'mode':<27} dominant DOF (energy share)",
        ]
        for r in self.records():
            lines.append(
                f"  {r['frequency_hz']:9.3f} {r['damping_ratio']:8.4f}  {r['dominant']:<27} "
                f"{r['dominant_dof']} ({r['share']:.2f})"
            )
        return "\n".join(lines)


def _classify(lam: np.ndarray):
    """Masks ``(neutral, real, oscillatory with Im > 0)`` of eigenvalues ``lam (38,)``."""
    mag = np.abs(lam)
    scale = max(float(mag.max()), 1e-300)
    neutral = mag <= NEUTRAL_RTOL * scale
    real = ~neutral & (np.abs(lam.imag) <= _IMAG_RTOL * mag)
    osc = ~neutral & ~real & (lam.imag > 0)
    return neutral, real, osc


def mode_set(speed_kmh: float, spec: Spectrum) -> ModeSet:
    """The :class:`ModeSet` at ``speed_kmh`` [km/h] from its unbatched numpy :class:`Spectrum`."""
    lam = np.asarray(spec.eigenvalues)
    shares = np.asarray(spec.shares)
    sway = np.asarray(spec.sway)
    neutral, real, osc = _classify(lam)
    idx = np.flatnonzero(osc)
    idx = idx[np.argsort(lam.imag[idx], kind="stable")]
    phase = np.asarray(spec.phase)
    labels = [label_mode(shares[i], sway[i], phase[i]) for i in idx]
    ridx = np.flatnonzero(real)
    ridx = ridx[np.argsort(-lam.real[ridx], kind="stable")]
    active = lam[~neutral]
    mag = np.abs(lam)
    return ModeSet(
        speed_kmh=float(speed_kmh),
        eigenvalues=lam[idx],
        frequency_hz=lam.imag[idx] / (2 * np.pi),
        undamped_frequency_hz=mag[idx] / (2 * np.pi),
        damping_ratio=-lam.real[idx] / mag[idx],
        dominant=tuple(lb[0] for lb in labels),
        dominant_dof=tuple(lb[1] for lb in labels),
        energy_share=shares[idx],
        real_eigenvalues=lam.real[ridx],
        real_dominant=tuple(label_mode(shares[i])[0] for i in ridx),
        n_neutral=int(neutral.sum()),
        max_real_part=float(active.real.max()) if active.size else -math.inf,
    )


def modes(params: VehicleParams, speed_kmh: float, options: ModelOptions = KALKER) -> ModeSet:
    """Modes of the car linearised at ``speed_kmh`` [km/h], sorted by damped frequency.

    Raises:
        railjax.ConfigError: not one number, or a speed outside the accepted range (see
            :func:`spectra`); several speeds go to :func:`modes_vs_speed`.
        railjax.ParameterError: ``params`` not one valid car.

    Example:
        >>> import railjax; _ = railjax.configure()
        >>> ms = modes(railjax.load_preset(), 100.0)
        >>> ms.speed_kmh, ms.stable
        (100.0, True)
    """
    v = check_speed_kmh(speed_kmh, hint=SEVERAL_SPEEDS_HINT)
    return modes_vs_speed(params, [v], options).mode_sets[0]


SEVERAL_SPEEDS_HINT = "several speeds: railjax.analysis.modes.modes_vs_speed(params, speeds_kmh)"


@dataclasses.dataclass(frozen=True)
class ModesVsSpeed:
    """Modes at several speeds (Campbell-diagram data).

    Attributes:
        speeds_kmh: (n,) speeds [km/h].
        spectrum: the :class:`Spectrum` arrays with a leading ``(n,)`` speed axis (numpy).
        mode_sets: one :class:`ModeSet` per speed.
    """

    speeds_kmh: np.ndarray
    spectrum: Spectrum
    mode_sets: tuple[ModeSet, ...]

    @property
    def max_real_part(self) -> np.ndarray:
        """(n,) largest real part of the non-neutral eigenvalues at each speed [1/s]."""
        return np.array([m.max_real_part for m in self.mode_sets])


def modes_vs_speed(
    params: VehicleParams, speeds_kmh: Sequence[float], options: ModelOptions = KALKER
) -> ModesVsSpeed:
    """Modes at each of ``speeds_kmh (n,)`` [km/h] (vmapped in one compiled call).

    Modes are not tracked across speeds: each speed's modes are sorted by frequency and carry
    their label, which is what a Campbell diagram coloured by label needs
    (:func:`railjax.io.study_plots.plot_campbell`).

    Raises:
        railjax.ConfigError: a speed outside the accepted range (see :func:`spectra`).
    """
    speeds_kmh = check_speeds_kmh(speeds_kmh, name="speeds_kmh")
    spec = spectra(params, speeds_kmh, options)
    sets = tuple(
        mode_set(v, jax.tree_util.tree_map(lambda a, i=i: a[i], spec))
        for i, v in enumerate(speeds_kmh)
    )
    return ModesVsSpeed(speeds_kmh=speeds_kmh, spectrum=spec, mode_sets=sets)


# --- over parameter sets ------------------------------------------------------------------------


def non_neutral_real_parts(lam: jax.Array) -> jax.Array:
    """``Re lam`` [1/s] of ``lam (..., 38)``, the neutral eigenvalues set to ``-inf`` (traced)."""
    mag = jnp.abs(lam)
    neutral = mag <= NEUTRAL_RTOL * jnp.max(mag, axis=-1, keepdims=True)
    return jnp.where(neutral, -jnp.inf, lam.real)


def hunting_mode_frequency(ms) -> float:
    """Frequency [Hz] of the least-damped bogie or wheelset mode of a ModeSet (NaN if none)."""
    idx = [i for i, lb in enumerate(ms.dominant) if lb.startswith(("bogie", "wheelset"))]
    if not idx:
        return math.nan
    i = min(idx, key=lambda j: ms.damping_ratio[j])
    return float(ms.frequency_hz[i])


def hunting_frequency(params: VehicleParams, speed_kmh: float) -> float:
    """Frequency [Hz] of the least-damped bogie or wheelset mode of the linearised car (host).

    The bogie hunting mode at ``speed_kmh`` (:func:`railjax.analysis.modes.modes`, linear Kalker),
    the centre of the instability band-pass.
    """
    from railjax.analysis.modes import modes  # the modal analysis only when asked (jit of an eig)

    f = hunting_mode_frequency(modes(params, speed_kmh))
    if not math.isfinite(f):
        raise ValueError(f"no bogie or wheelset mode found at {speed_kmh} km/h")
    return f


def hunting_frequencies(params: VehicleParams, speeds_kmh) -> np.ndarray:
    """(n,) :func:`hunting_frequency` at each speed [Hz], one modal analysis for all (host).

    :func:`railjax.analysis.modes.modes_vs_speed` (one compiled call over the speeds); NaN at a
    speed with no bogie or wheelset mode.
    """
    from railjax.analysis.modes import modes_vs_speed

    res = modes_vs_speed(params, np.atleast_1d(np.asarray(speeds_kmh, dtype=float)))
    return np.array([hunting_mode_frequency(ms) for ms in res.mode_sets])
