"""The 21-DOF vehicle/track model as a pure state-derivative function.

Pipeline of one evaluation, one line per stage (docs/model.md §5):

    track      alignment and slope under each wheelset      (railjax.model.track.evaluate)
    kinematics u = y_w - alignment, du = dy_w - speed * slope
    contact    creep, normal and flange forces per wheel     (railjax.model.contact.wheelset_forces)
    suspension M ddq = F_contact + F_gyro - C_s dq - (K_s + K_g) q   (railjax.model.suspension)

The state layout and sign conventions are in :mod:`railjax.model.conventions`. Everything that
depends only on the parameters (matrices, contact patch, wheelset delays) is computed once by
:func:`prepare` into a :class:`PreparedModel` pytree; the vector field then costs four small
mat-vecs and the contact law per evaluation.

Speed is a traced scalar [m/s] (sweeping speeds never recompiles); choices of model are the static
:class:`railjax.model.options.ModelOptions`. Batch with ``jax.vmap`` over states, tracks, speeds or
prepared models.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from railjax.model import conventions as cv
from railjax.model.contact import WheelsetForces, wheelset_forces
from railjax.model.creep import ContactPatch, contact_patch, creep_law
from railjax.model.fusion import materialise
from railjax.model.options import ModelOptions
from railjax.model.params import GRAVITY, VehicleParams
from railjax.model.suspension import SuspensionMatrices, suspension_matrices
from railjax.model.track import Track, evaluate
from railjax.model.wheelrail.runtime import table_cells

START_OFFSET_M = 3.1415926e-4
"""Distance [m] of the leading wheelset before the track origin at ``t = 0``.

Fixed steps commensurate with the track grid (25 or 50 mm steps on a 0.25 m grid, delays in
whole centimetres) would put stage points exactly on grid nodes; there, the batched and the
unbatched compiled programs were seen to pick different cells for a point one ulp below a node,
which made them differ by ~1e-4 in a force. An incommensurate 0.31 mm offset keeps every
evaluation off the nodes; the track is zero before its origin, so the offset changes no physics.
"""

_I_Y_W = np.array(cv.I_Y_W)  # numpy: no JAX array (nor backend) at import
_I_YAW_W = np.array(cv.I_YAW_W)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PreparedModel:
    """Per-parameter-set precomputation (a pytree; differentiable w.r.t. ``params``).

    Attributes:
        params: the parameters it was built from.
        matrices: suspension matrices.
        stiffness_total: (17, 17) ``K_s + K_g``.
        inv_mass: (17,) reciprocal of the mass diagonal.
        patch: contact patch and Kalker coefficients at the static load.
        table: the geometry table's cells (:func:`railjax.model.wheelrail.runtime.table_cells`)
            for a car on a table, else ``None``.
        delays: (4,) distance of each wheelset behind the leading one [m]: 0, 2a_b, 2a_c,
            2a_c + 2a_b (docs/track.md §4; the paper's ``x - a_b`` is a misprint).
    """

    params: VehicleParams
    matrices: SuspensionMatrices
    stiffness_total: jax.Array
    inv_mass: jax.Array
    patch: ContactPatch
    delays: jax.Array
    table: Any = None


def wheelset_delays(params: VehicleParams) -> jax.Array:
    """(4,) distance [m] by which wheelset j trails the leading wheelset."""
    a_b, a_c = params.geometry.a_b, params.geometry.a_c
    zero = jnp.zeros_like(a_b)
    return jnp.stack([zero, 2 * a_b, 2 * a_c, 2 * a_c + 2 * a_b])


@jax.jit
def prepare(params: VehicleParams) -> PreparedModel:
    """Build the :class:`PreparedModel` of a parameter set (call once, outside the time loop).

    Jitted: called eagerly, its ~60 array operations would each be a program of their own, traced
    and compiled (or loaded from the cache) in every new process, about 0.4 s of a command line's
    start-up; as one program it is one cache entry.
    """
    m = suspension_matrices(params)
    return PreparedModel(
        params=params,
        matrices=m,
        stiffness_total=m.stiffness + m.gravity,
        inv_mass=1.0 / m.mass,
        patch=contact_patch(params),
        delays=wheelset_delays(params),
        table=None if params.wheel_rail is None else table_cells(params.wheel_rail, params),
    )


def initial_state() -> jax.Array:
    """(38,) centred state at rest: every coordinate, velocity and spin perturbation zero."""
    return jnp.zeros(cv.N_STATE)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Evaluation:
    """Everything one evaluation of the model computes (for outputs and diagnostics).

    Attributes:
        dstate: (38,) time derivative of the state.
        ddq: (17,) accelerations [m/s^2, rad/s^2].
        u: (4,) wheelset displacement relative to the track [m].
        forces: the wheel/rail forces of the four wheelsets.
    """

    dstate: jax.Array
    ddq: jax.Array
    u: jax.Array
    forces: WheelsetForces


def evaluate_model(
    model: PreparedModel,
    track: Track,
    speed: jax.Array,
    t: jax.Array,
    state: jax.Array,
    options: ModelOptions = ModelOptions(),
) -> Evaluation:
    """One evaluation of the model at time ``t`` [s] (the leading wheelset at ``x = speed * t``).

    Args:
        model: from :func:`prepare`.
        track: the alignment (zero before ``x = 0``).
        speed: scalar speed [m/s].
        t: scalar time [s].
        state: (38,) state.
        options: static model choices.
    """
    p = model.params
    q, dq, spin_w = cv.split_state(state)

    # Track under each wheelset. The leading wheelset starts START_OFFSET_M before the track
    # origin so that no Runge-Kutta stage lands exactly on a track grid node (see the constant).
    x_w = speed * t - START_OFFSET_M - model.delays
    alignment, slope = evaluate(track, x_w)

    # Wheelset kinematics relative to the track.
    y_w, dy_w = q[_I_Y_W], dq[_I_Y_W]
    yaw_w, dyaw_w = q[_I_YAW_W], dq[_I_YAW_W]
    u, du = materialise(y_w - alignment, dy_w - speed * slope)

    # Contact.
    m = model.matrices
    susp_roll_moment = m.wheelset_roll_stiffness @ q + m.wheelset_roll_damping @ dq
    forces = wheelset_forces(
        p, options, model.patch, creep_law(options), u, du, dy_w, yaw_w, dyaw_w, spin_w, speed,
        susp_roll_moment, model.table,
    )  # fmt: skip

    # Gyroscopic yaw moment of the spinning wheelset, -J_yw (V / r0) droll_w (paper eq. (11)),
    # with the roll rate from the contact geometry (linear: droll_w = roll_coeff * du / e0).
    c = p.contact
    gyro = -p.bodies.J_yw * (speed / c.r0) * forces.roll_rate

    generalised = jnp.zeros(cv.N_Q)
    generalised = generalised.at[_I_Y_W].set(forces.lateral)
    generalised = generalised.at[_I_YAW_W].set(forces.yaw_moment + gyro)
    ddq = model.inv_mass * (generalised - m.damping @ dq - model.stiffness_total @ q)
    dspin = forces.spin_moment / p.bodies.J_yw
    return Evaluation(dstate=cv.join_state(dq, ddq, dspin), ddq=ddq, u=u, forces=forces)


def make_vector_field(options: ModelOptions = ModelOptions()):
    """The diffrax-style vector field ``(t, state, args) -> dstate/dt`` for static ``options``.

    ``args = (model, track, speed)``: a :class:`PreparedModel`, a :class:`railjax.model.track.Track`
    and a scalar speed [m/s]. The returned function is pure and batchable.
    """

    def vector_field(t, state, args):
        model, track, speed = args
        return evaluate_model(model, track, speed, t, state, options).dstate

    return vector_field


def state_derivative(
    params: VehicleParams,
    state: jax.Array,
    t: jax.Array,
    track: Track,
    speed: jax.Array,
    options: ModelOptions = ModelOptions(),
) -> jax.Array:
    """``params, state, t -> dstate/dt`` (38,), preparing the model on the fly (convenience)."""
    return evaluate_model(prepare(params), track, speed, t, state, options).dstate


def floor_acceleration(
    params: VehicleParams,
    ddq: jax.Array,
    q: jax.Array | None = None,
    *,
    include_gravity: bool = False,
) -> jax.Array:
    """(..., 3) carbody lateral floor acceleration at centre, front and rear bogie [m/s^2].

    ``a(x) = ddy_c + x ddyaw_c + h_floor ddroll_c`` at x = 0, +a_c, -a_c (docs/assessment.md
    §1, roll convention of :mod:`railjax.model.conventions`: the floor lies ``h_floor`` below the
    centre of mass). With ``include_gravity`` the accelerometer's gravity component ``g * roll_c``
    is added (a real floor accelerometer measures it; the paper's figures are kinematic).
    """
    g = params.geometry
    x = jnp.stack([jnp.zeros_like(g.a_c), g.a_c, -g.a_c])
    a = (
        ddq[..., cv.I_Y_C, None]
        + x * ddq[..., cv.I_YAW_C, None]
        + g.h_floor * ddq[..., cv.I_ROLL_C, None]
    )
    if include_gravity:
        if q is None:
            raise ValueError("include_gravity needs the coordinates q")
        a = a + GRAVITY * q[..., cv.I_ROLL_C, None]
    return a
