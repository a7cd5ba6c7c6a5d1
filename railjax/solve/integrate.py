"""The differentiable core: one pure, transformable integrator of the car over a track.

:func:`integrate` runs one member, ``(plan, model, track, speed_kmh, y0) -> (Metrics, Series)``.
It is pure JAX with no host work: ``jax.jit``, ``jax.vmap``, ``jax.grad``, ``jax.jvp`` apply to it
over the prepared model (hence every parameter), the track and the speed. ``plan``
(:class:`railjax.solve.plan.RunPlan`) is the only static argument. The drivers in
:mod:`railjax.solve.sweep` are thin host wrappers around it (validate, chunk, shard, convert).

Numerics: classical Runge-Kutta (:func:`rk4_step`) or, with ``plan.integrator == "etdrk4"``,
exponential time differencing RK4 (:func:`etdrk4_step`) whose exponential part is the
Jacobian of the car at the centred state on straight track, computed once per member before the
time loop (differentiable); the step is fixed in distance (``dt = step_m / speed``).
Metrics are reduced inside the time loop over the *evaluated
stretch*, step indices ``[plan.i_start, plan.i_end)``: max and rms of the floor accelerations, max
|u| per wheelset, guiding forces, Y/Q, lowest wheel load, flags; with ``plan.assess`` also the
assessment by the standards, from running filters and windows
(:mod:`railjax.analysis.loop_assessment`). The loop is a scan over checkpointed segments of about
sqrt(n_steps) steps (``jax.checkpoint``): reverse mode stores one carry per segment and recomputes
one segment at a time, memory O(sqrt(n_steps)) for about one extra forward pass; a forward-only run
is unaffected.

Failure handling: a member whose state becomes non-finite, whose wheelset leaves the track
(``|u|`` beyond the half clearance by :data:`DERAIL_MARGIN_M`) or one of whose wheels lifts
(``Q <= 0``; the model has no wheel-lift freedom) is marked ``diverged`` and frozen at its last
state before the failure, so its NaNs never reach the other members of a batch. Its gradient is
not meaningful (and may be NaN).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from railjax.analysis.loop_assessment import Assessor, Layout, RunningAssessment
from railjax.common.units import kmh_to_ms
from railjax.model import conventions as cv
from railjax.model.contact import derailment_quotient
from railjax.model.dynamics import PreparedModel, evaluate_model, floor_acceleration
from railjax.model.track import Track
from railjax.solve.plan import RunPlan

DERAIL_MARGIN_M = 0.03
"""A run is 'diverged' once |u| exceeds the half clearance by this much [m]."""

STATUS_OK, STATUS_FLANGE, STATUS_DIVERGED = 0, 1, 2
STATUS_NAMES = {STATUS_OK: "ok", STATUS_FLANGE: "flange contact", STATUS_DIVERGED: "diverged"}

POINTS = ("centre", "front", "rear")
"""Floor points of the acceleration outputs: carbody centre, above bogie 1, above bogie 2."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Metrics:
    """Per-run metrics over the evaluated stretch (batch axes first).

    Attributes:
        acc_max: (..., 3) max |floor lateral acceleration| at centre, front, rear [m/s^2].
        acc_rms: (..., 3) rms of the same [m/s^2].
        u_max: (..., 4) max |u| per wheelset [m].
        sum_y_max: (..., 4) max |Y_1 + Y_2 - Y_flange| per wheelset [N] (instantaneous; the
            EN 14363 limit applies to its 2 m sliding mean).
        y_over_q_max: (..., 4) max over both wheels of |Y / Q| per wheelset [1], with the
            flange reaction counted on the flanging wheel.
        q_min: (..., 4) min over both wheels of the vertical wheel load Q per wheelset [N].
        flange_contact: (...) bool, |u| reached the half clearance.
        diverged: (...) bool, non-finite state, derailed or a wheel lifted (the run was frozen).
        status: (...) int, 0 ok, 1 flange contact, 2 diverged.
        assessment: the assessment by the standards computed in the time loop
            (:class:`railjax.analysis.loop_assessment.RunningAssessment`) when the plan asks for it,
            else ``None``.
    """

    acc_max: jax.Array
    acc_rms: jax.Array
    u_max: jax.Array
    sum_y_max: jax.Array
    y_over_q_max: jax.Array
    q_min: jax.Array
    flange_contact: jax.Array
    diverged: jax.Array
    status: jax.Array
    assessment: RunningAssessment | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Series:
    """Time series on the save grid (batch axes first, then ``time``).

    Attributes:
        time: (..., n) time [s].
        distance: (..., n) distance of the leading wheelset [m].
        acc: (..., n, 3) floor lateral acceleration at centre, front, rear [m/s^2].
        u: (..., n, 4) wheelset displacement relative to the track [m].
        sum_y: (..., n, 4) guiding force Y_1 + Y_2 - Y_flange per wheelset [N].
        y: (..., n, 4, 2) lateral wheel/rail force per wheel [N], tread plus flange
            (:attr:`railjax.model.contact.WheelsetForces.Y_wheel`).
        q: (..., n, 4, 2) vertical wheel load per wheel [N].
        state: (..., n, 38) state.
    """

    time: jax.Array
    distance: jax.Array
    acc: jax.Array
    u: jax.Array
    sum_y: jax.Array
    y: jax.Array
    q: jax.Array
    state: jax.Array


def rk4_step(f, t, y, dt):
    """One classical Runge-Kutta step of ``dy/dt = f(t, y)``; returns ``(y_next, f(t, y))``.

    The first stage is returned so that outputs at ``t`` cost no extra evaluation. The four
    stages run as one loop (``lax.scan``), so a program holds one copy of ``f`` where an unrolled
    step held four: measured on 2 cores (a 2-member sweep chunk, a forward- and a reverse-mode
    gradient), XLA compilation 2.4 -> 1.5 s, 14.6 -> 8.0 s and 31 -> 14 s, run time unchanged;
    results move by round-off (the regression data agree as before, to 3e-12).
    """

    def stage(d_prev, c):
        ev = f(t + c, y + c * d_prev)
        return _derivative(ev), ev

    # The first stage's increment is c * 0 = 0 (y + 0 == y, t + 0 == t).
    c = jnp.stack([jnp.zeros_like(dt), dt / 2, dt / 2, dt])
    _, evs = jax.lax.scan(stage, jnp.zeros_like(y), c)
    d1, k2, k3, k4 = _derivative(evs)
    k1 = jax.tree_util.tree_map(lambda x: x[0], evs)
    return y + dt / 6 * (d1 + 2 * k2 + 2 * k3 + k4), k1


EXP_TAYLOR_DEGREE = 16
"""Degree of the Taylor polynomials of the ``phi``-functions at the scaled argument (norm <= 1/2:
truncation below 1e-18)."""
EXP_MAX_SQUARINGS = 12
"""Most doublings of the ``phi``-functions: balanced ``||dt L||_1`` up to 2^11 (20 km/h at 0.25 m
needs about 2^6)."""


def _phi_functions(a, k_max: int):
    """``[phi_0(a), ..., phi_k_max(a)]`` of a square matrix by scaling and doubling.

    ``phi_0(z) = e^z``, ``phi_k(z) = sum_j z^j / (j + k)!`` (Hochbruck & Ostermann 2010, Acta
    Numerica 19, eq. (2.10)). Taylor polynomials of degree :data:`EXP_TAYLOR_DEGREE` at
    ``a / 2^s`` (``||a / 2^s||_1 <= 1/2``), then ``s`` doublings ``phi_k(2z) = 2^-k (phi_0(z)
    phi_k(z) + sum_{j=1..k} phi_j(z) / (k - j)!)`` (Skaflestad & Wright 2009, Appl. Numer. Math.
    59, eq. (3.3)). ``s`` is traced but the loop runs :data:`EXP_MAX_SQUARINGS` masked doublings:
    fixed work under ``vmap``, differentiable, no inverse (``a`` may be singular).
    """
    n = a.shape[-1]
    norm = jnp.max(jnp.sum(jnp.abs(a), axis=0))
    s = jnp.clip(jnp.ceil(jnp.log2(jnp.maximum(norm, 1e-300))) + 1, 0, EXP_MAX_SQUARINGS)
    x = a * 2.0**-s
    # Loops rather than unrolled products: the program holds one copy of each (a step's
    # operators are made once per member; an unrolled copy cost seconds of compilation).
    factorial = jnp.asarray(
        [float(math.factorial(i)) for i in range(EXP_TAYLOR_DEGREE + k_max + 1)]
    )

    def taylor_term(carry, j):
        power, sums = carry
        sums = [sm + power / factorial[j + k] for k, sm in enumerate(sums)]
        return (power @ x, sums), None

    zero = jnp.zeros_like(a)
    eye = jnp.eye(n, dtype=a.dtype)
    (_, phis), _ = jax.lax.scan(
        taylor_term, (eye, [zero] * (k_max + 1)), jnp.arange(EXP_TAYLOR_DEGREE + 1)
    )

    def double(ph, i):
        new = [ph[0] @ ph[0]]
        for k in range(1, k_max + 1):
            acc = ph[0] @ ph[k] + sum(ph[j] / math.factorial(k - j) for j in range(1, k + 1))
            new.append(acc / 2.0**k)
        return [jnp.where(i < s, d, p) for d, p in zip(new, ph, strict=True)], None

    phis, _ = jax.lax.scan(double, phis, jnp.arange(EXP_MAX_SQUARINGS))
    return phis


def exponential_operators(lin, dt):
    """Matrix functions of ``dt * lin`` that the exponential schemes apply at every step.

    The argument is balanced first, ``A' = D^-1 (dt L) D`` with ``D = diag(1 for positions, 1/dt
    for velocities and spins)`` (its norm drops from ~10^3 to ~10 at 100 km/h), and
    ``phi_k(dt L) = D phi_k(A') D^-1``.

    Args:
        lin: (38, 38) linear part ``L`` [1/s] of the vector field.
        dt: step [s].

    Returns:
        ``E = e^{hL}``, ``E2 = e^{hL/2}``, ``P1h = phi_1(hL/2)`` and the weights ``F1, F2, F3``
        of Cox & Matthews (2002, eq. (29)) from ``phi_1..3(hL)``.
    """
    d = jnp.concatenate([jnp.ones(cv.N_Q), jnp.full(cv.N_Q + cv.N_SPIN, 1.0 / dt)])
    a_half = 0.5 * dt * lin * d[None, :] / d[:, None]
    half = _phi_functions(a_half, 3)

    def unbalance(m):
        return m * d[:, None] / d[None, :]

    # One more doubling from hL/2 to hL (Skaflestad & Wright 2009, eq. (3.3)).
    p0, p1, p2, p3 = half
    e = p0 @ p0
    f1 = (p0 @ p1 + p1) / 2
    f2 = (p0 @ p2 + p1 + p2) / 4
    f3 = (p0 @ p3 + p1 / 2 + p2 + p3) / 8
    e, e2, p1h = unbalance(e), unbalance(p0), unbalance(p1)
    f1, f2, f3 = unbalance(f1 - 3 * f2 + 4 * f3), unbalance(f2 - 2 * f3), unbalance(4 * f3 - f2)
    # The step in terms of f = L y + N (etdrk4_step): N = f - L y folded into the matrices by
    # (h/2) L phi_1(hL/2) = e^{hL/2} - I, so that a step takes four products of fused matrices.
    h = dt
    return {
        "E": e,
        "E2": e2,
        "P1h": p1h,
        "F1": f1,
        "F2": f2,
        "F3": f3,
        "Ka": h / 2 * p1h,
        "Kb": jnp.concatenate([-h / 2 * (e2 @ p1h), h / 2 * p1h], axis=1),
        "Kc": jnp.concatenate([e2, p1h], axis=1),
        "Ky": jnp.concatenate(
            [e - h * f1 @ lin, h * f1, -2 * h * f2 @ lin, 2 * h * f2, -h * f3 @ lin, h * f3],
            axis=1,
        ),
    }


def etdrk4_step(f, ops, t, y, dt):
    """One ETDRK4 step of ``dy/dt = L y + N(t, y)``, ``N = f - L y``; returns ``(y_next, f(t, y))``.

    Exponential time differencing RK4 of Cox & Matthews (2002, J. Comput. Phys. 176, eqs.
    (26)-(29)): the variation-of-constants formula with ``N`` interpolated over the step, exact
    for ``N = 0`` and for constant ``N``, so the stiff linear part no longer bounds the step
    (Hochbruck & Ostermann 2010, section 2.5). The weights are ``phi``-functions of ``hL``
    (:func:`exponential_operators`, made for this ``dt``). Four evaluations of ``f`` like
    :func:`rk4_step`, plus four
    products with fused matrices (38 x 38, 76, 76 and 228); the stages run as one loop like
    :func:`rk4_step`'s (compilation of a sweep chunk 8.2 -> 5.8 s, of a reverse-mode gradient
    84 -> 49 s on 2 cores, with the loops of :func:`_phi_functions`).
    """

    # Cox & Matthews' stages a, b, c with N = f - L y eliminated (exponential_operators):
    # a = y + h/2 phi_1 f0, b = a + h/2 phi_1 (fa - e^{hL/2} f0), c = e^{hL/2} (a - 2b + y)
    # + 2b - y + phi_1 (h fb - h/2 f0) (phi_1 at hL/2), and the update as one product.
    def argument(i, f0, a, fa, b, fb):
        return jax.lax.switch(
            i,
            [
                lambda: y,
                lambda: y + ops["Ka"] @ f0,
                lambda: a + ops["Kb"] @ jnp.concatenate([f0, fa]),
                lambda: (
                    2 * b - y + ops["Kc"] @ jnp.concatenate([a - 2 * b + y, dt * fb - dt / 2 * f0])
                ),
            ],
        )

    def stage(known, i):
        f0, a, fa, b, fb = known
        x = argument(i, f0, a, fa, b, fb)
        ev = f(t + c[i], x)
        d = _derivative(ev)
        known = (
            jnp.where(i == 0, d, f0),
            jnp.where(i == 1, x, a),
            jnp.where(i == 1, d, fa),
            jnp.where(i == 2, x, b),
            jnp.where(i == 2, d, fb),
        )
        return known, (x, ev)

    # The four stages as one loop: the program holds the vector field once, not four times.
    c = jnp.stack([jnp.zeros_like(dt), dt / 2, dt / 2, dt])
    zero = jnp.zeros_like(y)
    (f0, a, fa, b, fb), (xs, evs) = jax.lax.scan(stage, (zero,) * 5, jnp.arange(4))
    ev = jax.tree_util.tree_map(lambda v: v[0], evs)
    c_stage, fc = xs[3], _derivative(evs)[3]
    y_next = ops["Ky"] @ jnp.concatenate([y, f0, a + b, fa + fb, c_stage, fc])
    return y_next, ev


def _derivative(value):
    # f may return the derivative itself or an Evaluation carrying it (and the outputs).
    return getattr(value, "dstate", value)


def _zero_accumulator():
    z3, z4 = jnp.zeros(3), jnp.zeros(4)
    return {
        "acc_max": z3,
        "acc_sq": z3,
        "u_max": z4,
        "sum_y_max": z4,
        "yq_max": z4,
        "q_min": jnp.full(4, jnp.inf),
        "n_in": jnp.zeros(()),
        "flange": jnp.zeros((), bool),
        "diverged": jnp.zeros((), bool),
    }


def _assessor(plan: RunPlan, dt, hunting_hz) -> Assessor | None:
    if not plan.assess:
        return None
    layout = Layout(plan.step_m, plan.i_start, plan.i_end, plan.n_comfort_blocks)
    return Assessor(layout, dt, hunting_hz)


# The model as one nested program: every program with the same shapes shares its trace and its
# batched, differentiated and partially evaluated forms (with the stages unrolled, each stage
# used to be traced and transformed anew). XLA inlines it: the sweeps are bitwise the same.
# Measured on 2 cores, stages unrolled: tracing a sweep chunk 1.0-1.2 s -> 0.1-0.4 s, a
# forward-mode gradient 2.5 -> 1.2 s, a reverse-mode one 4.7 -> 3.3 s (its gradient moves by
# 1 ulp).
_evaluate_once = jax.jit(evaluate_model, static_argnames="options")


def member_operators(plan: RunPlan, model: PreparedModel, speed_kmh):
    """The exponential operators an ``"etdrk4"`` run of ``model`` at ``speed_kmh`` steps with.

    The Jacobian at the centred state on straight track (its stiff creep 'dampings' ~ C /
    speed) and its ``phi``-functions at the plan's step (:func:`exponential_operators`). Made
    once per parameter set and speed: members that share both can share them
    (:func:`integrate`'s ``operators``), and then each step's products with them are one matrix
    product over the batch rather than one matrix-vector product per member.
    """
    return _operators_si(plan, model, kmh_to_ms(jnp.asarray(speed_kmh, dtype=jnp.float64)))


def _operators_si(plan: RunPlan, model: PreparedModel, speed):
    """:func:`member_operators` at ``speed`` [m/s]."""
    from railjax.model.linearise import jacobian_si

    return exponential_operators(jacobian_si(model, speed, plan.options), plan.step_m / speed)


def _step_function(plan: RunPlan, model: PreparedModel, track: Track, speed, assessor,
                   operators=None):  # fmt: skip
    """``(carry, k) -> (carry, outputs at step k)``: one RK4 step plus the metric updates."""
    p = model.params
    dt = plan.step_m / speed
    half_clear = 0.5 * p.track.clearance
    derail = half_clear + DERAIL_MARGIN_M

    def rhs(t, y):
        return _evaluate_once(model, track, speed, t, y, options=plan.options)

    if plan.integrator == "rk4":
        step = rk4_step
    else:
        # Linear part: the Jacobian at the centred state on straight track for this member's
        # parameters and speed (its stiff creep 'dampings' ~ C / speed), once before the loop.
        ops = _operators_si(plan, model, speed) if operators is None else operators

        def step(f, t, y, h):
            return etdrk4_step(f, ops, t, y, h)

    def one_step(carry, k):
        y, acc = carry
        t = k * dt
        y_new, ev = step(rhs, t, y, dt)
        a = floor_acceleration(p, ev.ddq, y[: cv.N_Q], include_gravity=plan.include_gravity)
        f = ev.forces
        abs_u = jnp.abs(ev.u)
        yq = jnp.max(derailment_quotient(p, f), axis=-1)
        q_min = jnp.min(f.Q, axis=-1)
        inside = (k >= plan.i_start) & (k < plan.i_end) & ~acc["diverged"]
        w = inside.astype(y.dtype)

        def upd_max(old, new):
            return jnp.where(inside, jnp.maximum(old, new), old)

        acc_old = acc

        # A lifted wheel (Q <= 0) leaves the model's validity (no wheel-lift DOF): derailment.
        bad = ~jnp.all(jnp.isfinite(y_new)) | jnp.any(abs_u > derail) | jnp.any(q_min <= 0.0)
        diverged = acc["diverged"] | bad
        acc = {
            "acc_max": upd_max(acc["acc_max"], jnp.abs(a)),
            "acc_sq": acc["acc_sq"] + w * a**2,
            "u_max": upd_max(acc["u_max"], abs_u),
            "sum_y_max": upd_max(acc["sum_y_max"], jnp.abs(f.lateral)),
            "yq_max": upd_max(acc["yq_max"], yq),
            "q_min": jnp.where(inside, jnp.minimum(acc["q_min"], q_min), acc["q_min"]),
            "n_in": acc["n_in"] + w,
            "flange": acc["flange"] | (inside & jnp.any(abs_u > half_clear)),
            "diverged": diverged,
        }
        if assessor is not None:
            acc["assess"] = assessor.update(acc_old["assess"], k, a, f.lateral, f.Y_wheel, f.Q)
        # Freeze a diverged member at its last state before the failure.
        y_next = jnp.where(diverged, y, y_new)
        out = (t, a, ev.u, f.lateral, f.Y_wheel, f.Q, y) if plan.save else None
        return (y_next, acc), out

    return one_step


def _segment_function(plan: RunPlan, one_step, first_out):
    """``(carry, first save block, n blocks) -> (carry, outputs)``, checkpointed as a unit.

    One copy of the step in the program: a save block is a scan over its ``n_sub`` steps that
    keeps the outputs of the first (``first_out``: their zeros), and blocks past ``n_saves`` (the
    padding of the last segment, :func:`railjax.solve.plan.segment_length`) leave the carry as it
    was. Both are selections, so the run is bitwise the one step after the other.
    """
    padded = plan.n_segments * plan.saves_per_segment > plan.n_saves

    def save_block(carry, s):
        k0 = s * plan.n_sub
        if plan.n_sub == 1:
            new, out = one_step(carry, k0)
        else:

            def sub_step(c, j):
                state, kept = c
                state, out = one_step(state, k0 + j)
                if kept is not None:
                    kept = jax.tree_util.tree_map(lambda o, p: jnp.where(j == 0, o, p), out, kept)
                return (state, kept), None

            (new, out), _ = jax.lax.scan(sub_step, (carry, first_out), jnp.arange(plan.n_sub))
        if padded:
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(s < plan.n_saves, a, b), new, carry)
        return new, out

    def segment(carry, s0, n_blocks: int):
        return jax.lax.scan(save_block, carry, s0 + jnp.arange(n_blocks))

    return segment


def integrate(
    plan: RunPlan, model: PreparedModel, track: Track, speed_kmh, y0=None, hunting_hz=None,
    operators=None,
):  # fmt: skip
    """Integrate one member over ``plan``; pure and transformable (jit, vmap, grad, jvp).

    Args:
        plan: static layout from :func:`railjax.solve.plan.make_plan` (the only static argument).
        model: :func:`railjax.model.dynamics.prepare` of the parameters (traced: differentiate
            through ``prepare`` to reach any parameter).
        track: alignment covering ``plan.distance_m`` (zero before its origin).
        speed_kmh: scalar speed [km/h] (traced; > 0).
        y0: (38,) initial state; default centred at rest.
        hunting_hz: centre of the instability band [Hz] when ``plan.assess`` (traced; e.g.
            :func:`railjax.analysis.modes.hunting_frequency`); ``None``: no instability rms (NaN).
        operators: for ``plan.integrator == "etdrk4"``, :func:`member_operators` of this
            ``model`` and ``speed_kmh``, made once for members that share them; ``None``:
            made here.

    Returns:
        ``(Metrics, Series | None)``; series only when ``plan.save``; ``Metrics.assessment``
        only when ``plan.assess``.

    Example:
        >>> import jax, railjax
        >>> from railjax.model.dynamics import prepare
        >>> from railjax.solve.plan import RunConfig, make_plan
        >>> from railjax.model.track import sample_alignment
        >>> _ = railjax.configure()
        >>> p = railjax.load_preset()
        >>> plan = make_plan(RunConfig(length_m=5.0, lead_in_m=1.0), p, 200.0)
        >>> tr = sample_alignment(jax.random.key(0), 1.1e-3, length_m=100.0, dx_m=0.25)
        >>> # Shapes only (traces, compiles nothing): jax.jit(integrate, static_argnames="plan")
        >>> metrics, series = jax.eval_shape(lambda m: integrate(plan, m, tr, 200.0), prepare(p))
        >>> metrics.acc_rms.shape, series is None  # centre, front, rear; metrics only
        ((3,), True)

        ``jax.grad`` of a function of ``metrics`` with respect to the parameters works the same
        way (see docs/api.md, "The differentiable core").
    """
    speed = kmh_to_ms(jnp.asarray(speed_kmh, dtype=jnp.float64))
    y0 = jnp.zeros(cv.N_STATE) if y0 is None else jnp.asarray(y0, dtype=jnp.float64)
    f_h = jnp.asarray(jnp.nan if hunting_hz is None else hunting_hz, dtype=jnp.float64)
    assessor = _assessor(plan, plan.step_m / speed, f_h)
    one_step = _step_function(plan, model, track, speed, assessor, operators)
    start = _zero_accumulator()
    if assessor is not None:
        start["assess"] = assessor.init()
    inputs = (model, track, speed, y0, f_h)
    carry = _as_if_after_a_step((y0, start), inputs)
    first_out = None
    if plan.save:
        shapes = jax.eval_shape(one_step, carry, 0)[1]
        zeros = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
        first_out = _as_if_after_a_step(zeros, inputs)
    segment = _segment_function(plan, one_step, first_out)
    per_seg = plan.saves_per_segment

    # Whole segments in one scan, each a jax.checkpoint unit (reverse mode stores one carry per
    # segment); the last one's padding is masked out and cut from the series.
    full = jax.checkpoint(lambda c, s0: segment(c, s0, per_seg))
    carry, out = jax.lax.scan(full, carry, jnp.arange(plan.n_segments) * per_seg)
    if plan.save:
        out = jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:])[: plan.n_saves], out)
    _, acc = carry
    metrics = _finish_metrics(acc)
    if assessor is not None:
        metrics = dataclasses.replace(
            metrics, assessment=assessor.finish(acc["assess"], metrics.diverged)
        )
    if not plan.save:
        return metrics, None
    t, a, u, sum_y, y_wheel, q_wheel, state = out
    series = Series(
        time=t, distance=speed * t, acc=a, u=u, sum_y=sum_y, y=y_wheel, q=q_wheel, state=state
    )
    return metrics, series


def _as_if_after_a_step(carry, inputs):
    """``carry`` unchanged in value, batched and with a tangent wherever one of ``inputs`` is.

    A loop's starting carry (the car at rest, empty accumulators) is built from constants, so
    under ``vmap``, ``jvp`` or ``grad`` it starts unbatched, without a tangent, known; after one
    step it depends on the inputs. ``lax.scan`` then transforms its body once more with the
    carry's new status, at each of the nested scans and for each transformation. Measured
    (2 cores): tracing a sweep's chunk took 2.6-3.6 s, 1.0-1.5 s with this; tracing and lowering
    a gradient's program 5.4-6.1 s in forward mode and 8-12 s in reverse mode, 2.8-3.3 s and
    5.5-6.6 s with this.
    The compiled sweep is the same program (XLA folds the selection between two equal values);
    a gradient's gains the tangents of the loop's counters (2-5 % more optimised HLO).
    """
    leaves = [
        jnp.ravel(x)[0]
        for x in jax.tree_util.tree_leaves(inputs)
        if jnp.size(x) and jnp.issubdtype(jnp.result_type(x), jnp.floating)
    ]
    # One scalar that is batched, has a tangent or is unknown wherever any input is.
    ref = sum(jnp.where(jnp.isfinite(x), x, 0.0) for x in leaves)
    return jax.tree_util.tree_map(lambda z: _start_value(z, ref), carry)


@jax.custom_jvp
def _start_value(z, ref):
    """``z``, batched like ``ref`` (a selection between two equal values, folded by XLA)."""
    return jnp.where(ref == ref, z, z)


@_start_value.defjvp
def _start_value_jvp(primals, tangents):
    z, ref = primals
    d_ref = tangents[1]
    out = _start_value(z, ref)
    if not jnp.issubdtype(out.dtype, jnp.floating):
        return out, jnp.zeros(out.shape, jax.dtypes.float0)
    # A tangent of exact zeros that depends on the inputs' (so it is not a symbolic zero).
    return out, jnp.zeros_like(out) * d_ref


def _finish_metrics(acc) -> Metrics:
    diverged, flange = acc["diverged"], acc["flange"]
    status = jnp.where(diverged, STATUS_DIVERGED, jnp.where(flange, STATUS_FLANGE, STATUS_OK))
    return Metrics(
        acc_max=acc["acc_max"],
        # A diverged member stopped accumulating: divide by the steps it did add.
        acc_rms=jnp.sqrt(acc["acc_sq"] / jnp.maximum(acc["n_in"], 1.0)),
        u_max=acc["u_max"],
        sum_y_max=acc["sum_y_max"],
        y_over_q_max=acc["yq_max"],
        q_min=acc["q_min"],
        flange_contact=flange,
        diverged=diverged,
        status=status.astype(jnp.int32),
    )
