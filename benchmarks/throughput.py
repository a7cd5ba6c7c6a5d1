"""Throughput of railjax sweeps of the full non-linear model against three baselines, one process.

Measured: :func:`railjax.solve.sweep.sweep` with its defaults (Polach creep, exact flange, RK4,
chunks sharded over every host device, tracks synthesised from seeds inside the compiled call),
``--seeds`` QN2 tracks x (lead-in + ``--length-m``) at each speed. Each speed runs its own plan
with its own step (:func:`railjax.solve.step.default_step_m`, or ``--step-m``), as the speed groups
of a sweep over several speeds would run it: one program per speed and variant. Baselines on the
same model and step as the sweep at that speed, all timed in one loop (repeats outside,
variants inside, median of ``--repeats``; every variant returns numpy results, so it has
finished), compared in trajectory·simulated-second per wall-second:

* ``scipy``: :func:`scipy.integrate.solve_ivp` on one track calling the jitted vector field, over
  ``--scipy-length-m`` of the evaluated window from the reference's state there. Per speed each
  of ``--scipy-methods`` is tried at rtol 1e-2, 1e-3, ... (atol = 1e-3 rtol) until the
  floor-acceleration max and rms on that stretch are within the sweep's own error against the
  reference (matched accuracy); the fastest such (method, rtol) is the one timed.
* ``loop``: a Python loop of single-track jitted :func:`railjax.solve.integrate.integrate` runs.
* ``vmap``: one ``jit(vmap(integrate))`` over all the tracks on one device (no chunks, no sharding).
* ``baseline``: the same sweep with the evaluation as it was before the throughput work
  (:data:`BASELINE_OPTIONS`); ``baseline_ratio`` per speed is the sweep's rate over its rate.

The baselines' tracks are made beforehand (the sweep synthesises its own inside the timing).
Accuracy: the same configuration against :func:`railjax.solve.reference.simulate_adaptive` (Dopri8,
rtol 1e-10, atol 1e-12) on the sweep's first ``--reference-seeds`` tracks, sampled at the same
step times: relative error of the floor-acceleration max and rms, worst over points and tracks.
Cost: XLA's ``cost_analysis`` of the vector field under ``vmap`` (parameters as arguments, so
nothing folds), per evaluation; achieved FLOP/s counts the vector field only (4 evaluations per
RK4 step), against a numpy float64 matmul timed in the same loop (best of 3 per repeat, median).
Compile time is the sweep's first call minus its median run; ``--chunk-memory`` (default) also
compiles the chunk ahead of time for XLA's memory figures. ``--profile`` (or ``--profile-only``)
times the stages of one evaluation, each jitted and vmapped over ``--profile-batch`` states in an
XLA loop (dispatch amortised) on one device (median and least of ``--profile-repeats``: the
least is the steadier figure on a shared machine), and counts the transcendental operations of the
compiled vector field by kind, with each kind's measured cost per element.

In the JSON, ``ratio_vs_*`` and ``traj_sim_s_per_s`` are per speed (``{"100": x, "200": x}``,
km/h); the other speed-dependent scalars (``us_per_traj_step``, ``achieved_gflops``,
``peak_fraction``, ``compile_s``) are at the highest speed, with every speed's figure in the
``*_all`` entries (``step_m`` and ``steps_per_traj`` per speed too). A trajectory-step is one RK4
step of one track.

    python benchmarks/throughput.py [--json] [--profile] [--seeds 64] [--length-m 300]
    python benchmarks/throughput.py --profile-only
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
import os
import platform
import re
import resource
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import railjax
from railjax.common.units import kmh_to_ms
from railjax.model import conventions as cv
from railjax.model.contact import contact_geometry, creepages, flange_force, solve_normal_loads
from railjax.model.contact import wheelset_forces as contact_forces
from railjax.model.creep import creep_law
from railjax.model.dynamics import START_OFFSET_M, evaluate_model, make_vector_field, prepare
from railjax.model.spectrum import quality_sigma
from railjax.model.track import evaluate as track_evaluate
from railjax.model.trackspec import TrackSpec
from railjax.solve.integrate import integrate, rk4_step
from railjax.solve.plan import RunConfig, make_plan
from railjax.solve.reference import outputs_at, simulate_adaptive
from railjax.solve.simulate import batch_sharding, sweep_chunk
from railjax.solve.sweep import sweep

RTOL_LADDER = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
"""solve_ivp tolerances, loosest first: the first one at matched accuracy is a method's fastest."""
REFERENCE = dict(solver="dopri8", rtol=1e-10, atol=1e-12)
BASELINE_OPTIONS = dict(elementary="library")
"""The model options that give the evaluation as it was before the throughput work (issue of
December 2026): ``baseline_ratio`` is the sweep's rate over the same sweep with these, in one
run. Each later lever adds the option that turns it off here."""
ELEMENTWISE = {
    "sine": jnp.sin,
    "cosine": jnp.cos,
    "sqrt": jnp.sqrt,
    "rsqrt": jax.lax.rsqrt,
    "cbrt": jnp.cbrt,
    "exponential": jnp.exp,
    "atan2": lambda x: jnp.arctan2(x, 1.3 - x),
    "log": jnp.log,
    "tanh": jnp.tanh,
    "power": lambda x: x**1.7,
    "divide": lambda x: 1.0 / x,
}
"""HLO operations counted in the vector field, with a jnp function that lowers to each."""


def _log(*args):
    print(*args, file=sys.stderr, flush=True)


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cost(compiled, per: int) -> tuple[float, float]:
    """(flops, transcendentals) of a compiled program divided by ``per``."""
    ca = compiled.cost_analysis()
    ca = ca[0] if isinstance(ca, list | tuple) else ca
    return float(ca.get("flops", 0.0)) / per, float(ca.get("transcendentals", 0.0)) / per


def _take(tree, i):
    return jax.tree_util.tree_map(lambda a: a[i], tree)


def _rel_err(got_max, got_rms, ref_acc) -> tuple[float, float]:
    """Worst-point relative errors of max |a| and rms(a) against a reference series (n, 3)."""
    ref_max, ref_rms = np.abs(ref_acc).max(0), np.sqrt((ref_acc**2).mean(0))
    return (
        float(np.max(np.abs(got_max - ref_max) / ref_max)),
        float(np.max(np.abs(got_rms - ref_rms) / ref_rms)),
    )


def _reference(params, track, speed_kmh, plan):
    """Dopri8 reference saved at the plan's step times (where the metrics are sampled)."""
    times = np.arange(plan.i_end) * (plan.step_m / kmh_to_ms(speed_kmh))
    return simulate_adaptive(params, track, speed_kmh, times, options=plan.options, **REFERENCE)


def _closed(vf, args):
    """The vector field as ``(t, y)``, jitted with ``args`` closed over (as a user would)."""
    f = jax.jit(lambda t, y: vf(t, y, args))
    # A Python float, as solve_ivp passes it: a numpy scalar would be another trace.
    return lambda t, y: np.asarray(f(float(t), y))


class _TooSlow(Exception):
    pass


def _scipy_run(f, t_eval, y0, method, rtol, deadline=math.inf):
    """solve_ivp over ``t_eval``'s span; raises _TooSlow once past ``deadline`` (perf_counter)."""

    def rhs(t, y):
        if time.perf_counter() > deadline:
            raise _TooSlow
        return f(t, y)

    sol = solve_ivp(
        rhs, (t_eval[0], t_eval[-1]), y0, method=method, rtol=rtol, atol=1e-3 * rtol, t_eval=t_eval
    )
    if sol.status != 0:
        raise RuntimeError(f"solve_ivp {method} rtol {rtol:g}: {sol.message}")
    return sol


# ------------------------------------------------------------------------------------------------
# Profile: the stages of one evaluation, each as the model computes it (no restructuring).
# ------------------------------------------------------------------------------------------------
def _intermediates(model, track, speed, t, state, options):
    """Per member: what each stage of evaluate_model receives (the code of dynamics.py)."""
    p, m = model.params, model.matrices
    iy, iyaw = np.array(cv.I_Y_W), np.array(cv.I_YAW_W)
    q, dq, spin_w = cv.split_state(state)
    alignment, slope = track_evaluate(track, speed * t - START_OFFSET_M - model.delays)
    u, du = q[iy] - alignment, dq[iy] - speed * slope
    m_susp = m.wheelset_roll_stiffness @ q + m.wheelset_roll_damping @ dq
    geo = contact_geometry(p, u)
    xi_x, xi_y, spin = creepages(p, u, du, dq[iy], q[iyaw], dq[iyaw], spin_w, speed, options)
    f = contact_forces(
        p, options, model.patch, creep_law(options), u, du, dq[iy], q[iyaw], dq[iyaw], spin_w,
        speed, m_susp,
    )  # fmt: skip
    sign = -1.0 if options.flange_roll_sign == "consistent" else 1.0
    gyro = p.bodies.J_yw * (speed / p.contact.r0) * dq[iyaw]
    return dict(
        alignment=alignment, slope=slope, u=u, du=du, gamma=geo.gamma, xi_x=xi_x, xi_y=xi_y,
        spin=spin, n=f.N, ty=f.Ty, roll_moment=m_susp + gyro + sign * p.contact.r0 * f.Y_flange,
        m_susp=m_susp, lateral=f.lateral, yaw_moment=f.yaw_moment,
    )  # fmt: skip


def _stages(options, step_m):
    """name -> (fn(model, track, speed, t, state, x) -> outputs, calls per evaluation, what)."""
    law = creep_law(options)
    iy, iyaw = np.array(cv.I_Y_W), np.array(cv.I_YAW_W)
    passes = options.normal_load_passes

    def harness(model, track, speed, t, state, x):
        return x["u"]

    def track_lookup(model, track, speed, t, state, x):
        return track_evaluate(track, speed * t - START_OFFSET_M - model.delays)

    def kinematics_creepages(model, track, speed, t, state, x):
        q, dq, spin_w = cv.split_state(state)
        u, du = q[iy] - x["alignment"], dq[iy] - speed * x["slope"]
        geo = contact_geometry(model.params, u)
        cr = creepages(model.params, u, du, dq[iy], q[iyaw], dq[iyaw], spin_w, speed, options)
        return geo, cr

    def flange(model, track, speed, t, state, x):
        return flange_force(model.params, x["u"], options)

    def normal_loads(model, track, speed, t, state, x):
        return solve_normal_loads(model.params, x["gamma"], x["ty"], x["roll_moment"])

    def polach(model, track, speed, t, state, x):
        s = jnp.broadcast_to(speed, x["n"].shape[:-1])[..., None]
        return law.forces(model.patch, x["n"], x["xi_x"], x["xi_y"], x["spin"], s, model.params)

    def wheelset(model, track, speed, t, state, x):
        q, dq, spin_w = cv.split_state(state)
        return contact_forces(
            model.params, options, model.patch, law, x["u"], x["du"], dq[iy], q[iyaw], dq[iyaw],
            spin_w, speed, x["m_susp"],
        )  # fmt: skip

    def suspension(model, track, speed, t, state, x):
        m = model.matrices
        q, dq, _ = cv.split_state(state)
        m_susp = m.wheelset_roll_stiffness @ q + m.wheelset_roll_damping @ dq
        gen = jnp.zeros(cv.N_Q).at[iy].set(x["lateral"]).at[iyaw].set(x["yaw_moment"])
        return m_susp, model.inv_mass * (gen - m.damping @ dq - model.stiffness_total @ q)

    def whole(model, track, speed, t, state, x):
        return evaluate_model(model, track, speed, t, state, options).dstate

    def step(model, track, speed, t, state, x):
        def rhs(tt, y):
            return evaluate_model(model, track, speed, tt, y, options)

        return rk4_step(rhs, t, state, step_m / speed)[0]

    return {
        "harness": (harness, 1, "the timing loop alone (perturb, sum of 4 values)"),
        "track lookup": (track_lookup, 1, "track.evaluate, 4 wheelsets"),
        "kinematics + creepages": (kinematics_creepages, 1, "contact_geometry + creepages"),
        "flange": (flange, 1, "contact.flange_force"),
        "normal loads": (normal_loads, passes + 1, "contact.solve_normal_loads"),
        "polach forces": (polach, max(passes, 1), "creep.Polach.forces, 8 wheels"),
        "wheelset forces": (wheelset, 1, "contact.wheelset_forces: the 4 rows above and more"),
        "suspension mat-vecs": (suspension, 1, "roll moments, scatter, M^-1 (F - C dq - K q)"),
        "evaluate_model": (whole, 1, "dynamics.evaluate_model: the vector field"),
        "rk4 step": (step, 0.25, "integrate.rk4_step: 4 evaluations"),
    }


def _time_looped(fn, args, vary, iters, repeats) -> tuple[float, float]:
    """Median and least seconds per iteration of ``fn(*args)`` inside one compiled XLA loop.

    The arguments at the positions ``vary`` change every iteration (the states); the others
    (model, tracks) stay as they are in a time loop.
    """

    def looped(*args):
        def body(i, acc):
            # A loop-dependent perturbation (absorbed by rounding) keeps XLA from hoisting the
            # work out of the loop; summing the outputs keeps it from being dropped.
            eps = i.astype(jnp.float64) * 1e-300
            bumped = [
                jax.tree_util.tree_map(lambda v: v + eps, a) if j in vary else a
                for j, a in enumerate(args)
            ]
            return acc + sum(jnp.sum(v) for v in jax.tree_util.tree_leaves(fn(*bumped)))

        return jax.lax.fori_loop(0, iters, body, jnp.zeros(()))

    compiled = jax.jit(looped).lower(*args).compile()
    compiled(*args).block_until_ready()
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        compiled(*args).block_until_ready()
        walls.append(time.perf_counter() - t0)
    return float(np.median(walls)) / iters, float(np.min(walls)) / iters


def _hlo_counts(compiled, per: int) -> dict:
    """Elements per member computed by each operation of ELEMENTWISE in the optimised HLO."""
    counts = collections.Counter()
    for shape, op in re.findall(r"= f64\[([\d,]*)\]\S* ([\w-]+)\(", compiled.as_text()):
        if op in ELEMENTWISE:
            counts[op] += math.prod(int(s) for s in shape.split(",") if s)
    return {op: n / per for op, n in counts.items()}


def _profile(model, track, speed, times, states, options, step_m, iters, repeats):
    """Per stage: ns per member (median), XLA's flops; transcendentals by kind with their cost."""
    b = states.shape[0]
    # The model and the tracks are arguments (nothing folds); the states and t vary per call.
    tracks = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (b,) + jnp.shape(a)), track)
    speeds, t, states = jnp.full(b, speed), jnp.asarray(times), jnp.asarray(states)
    x = jax.jit(jax.vmap(lambda tr, s, tt, y: _intermediates(model, tr, s, tt, y, options)))(
        tracks, speeds, t, states
    )
    stages, whole_hlo = {}, None
    for name, (fn, calls, what) in _stages(options, step_m).items():
        batched = jax.vmap(fn, in_axes=(None, 0, 0, 0, 0, 0))
        args = (model, tracks, speeds, t, states, x)
        compiled = jax.jit(batched).lower(*args).compile()
        flops, trans = _cost(compiled, b)
        if name == "evaluate_model":
            whole_hlo = _hlo_counts(compiled, b)
        med, least = _time_looped(batched, args, (3, 4, 5), iters, repeats)
        stages[name] = {
            "what": what,
            "calls_per_eval": calls,
            "us_per_batch_call": med * 1e6,
            "ns_per_member": med / b * 1e9,
            "ns_per_member_min": least / b * 1e9,
            "flops_per_member": flops,
            "transcendentals_per_member": trans,
        }
    whole = stages["evaluate_model"]["ns_per_member"]
    for s in stages.values():
        s["share_of_evaluate_model"] = s["ns_per_member"] * s["calls_per_eval"] / whole

    # Each kind of operation alone on a (batch, 8) array: its cost per element.
    arr = jnp.linspace(0.01, 0.5, b * 8).reshape(b, 8)
    ops = {}
    for op, n in sorted(whole_hlo.items(), key=lambda kv: -kv[1]):
        med, least = _time_looped(ELEMENTWISE[op], (arr,), (0,), iters * 4, repeats)
        ns, ns_min = med * 1e9 / arr.size, least * 1e9 / arr.size
        ops[op] = {
            "per_eval": n,
            "ns_per_element": ns,
            "ns_per_element_min": ns_min,
            "ns_per_eval": n * ns,
        }
    return {
        "batch": b,
        "iters": iters,
        "repeats": repeats,
        "device": "one XLA device",
        "stages": stages,
        "elementwise_ops": ops,
        "elementwise_ns_per_eval": sum(o["ns_per_eval"] for o in ops.values()),
    }


# ------------------------------------------------------------------------------------------------
def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=64, help="tracks per speed")
    ap.add_argument("--speeds-kmh", type=float, nargs="+", default=[100.0, 200.0])
    ap.add_argument("--length-m", type=float, default=300.0, help="evaluated length [m]")
    ap.add_argument("--lead-in-m", type=float, default=100.0)
    ap.add_argument(
        "--step-m", type=float, default=None, help="default: each speed's own (default_step_m)"
    )
    ap.add_argument("--chunk-size", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--loop-seeds", type=int, default=2, help="tracks of the Python loop")
    ap.add_argument("--scipy-length-m", type=float, default=50.0, help="solve_ivp stretch [m]")
    ap.add_argument(
        "--scipy-methods", nargs="+", default=["RK45", "DOP853", "LSODA", "Radau", "BDF"]
    )
    ap.add_argument("--scipy-trial-cap-s", type=float, default=15.0, help="per selection trial")
    ap.add_argument("--reference-seeds", type=int, default=2)
    ap.add_argument("--reference-length-m", type=float, help="Dopri8 window; default length-m")
    ap.add_argument("--matmul-n", type=int, default=2048)
    ap.add_argument("--chunk-memory", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--profile", action="store_true", help="also time the stages of one eval")
    ap.add_argument("--profile-only", action="store_true", help="only the profile")
    ap.add_argument("--profile-batch", type=int, default=64)
    ap.add_argument("--profile-iters", type=int, default=200, help="calls per timing")
    ap.add_argument("--profile-repeats", type=int, default=9)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout, rest stderr")
    return ap.parse_args(argv)


def main(argv=None):
    a = _args(argv)
    # Before any JAX computation; RAILJAX_HOST_DEVICES=1 compares with one device.
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all")
    params = railjax.load_preset()
    speeds = sorted(a.speeds_kmh)
    keys = [f"{v:g}" for v in speeds]
    top = keys[-1]
    n_dev = jax.local_device_count()
    device = f"{_cpu_name()}, {os.cpu_count()} cores, {n_dev} XLA {jax.default_backend()} devices"
    _log(f"# throughput: {device}, jax {jax.__version__}")

    # Each speed its own plan (its own default step, or --step-m), as the speed groups of a
    # sweep run it; every variant of a speed runs that speed's plan.
    base = RunConfig(length_m=a.length_m, lead_in_m=a.lead_in_m, step_m=a.step_m)
    plans = {k: make_plan(base, params, [v]) for k, v in zip(keys, speeds, strict=True)}
    configs = {k: dataclasses.replace(base, step_m=plans[k].step_m) for k in keys}
    ref_len = a.length_m if a.reference_length_m is None else a.reference_length_m
    ref_plans = {
        k: make_plan(dataclasses.replace(configs[k], length_m=ref_len), params, [v])
        for k, v in zip(keys, speeds, strict=True)
    }
    plan, ref_plan = plans[top], ref_plans[top]  # the headline speed's
    spec, model = TrackSpec(), prepare(params)
    sigma = quality_sigma("QN2", 200.0)
    n = a.seeds
    steps = {k: plans[k].n_steps for k in keys}
    # The sweep's own tracks (same seeds, spec and length), for the baselines and the reference.
    n_tracks = 1 if a.profile_only else max(n, a.loop_seeds, a.reference_seeds)

    def sweep_tracks(length_m):
        sample = jax.vmap(lambda s: spec.sample(jax.random.key(s), sigma, length_m))
        return jax.jit(sample)(jnp.arange(n_tracks))

    made = {length: sweep_tracks(length) for length in {p.track_length_m for p in plans.values()}}
    tracks = {k: made[plans[k].track_length_m] for k in keys}
    track0 = {k: _take(tracks[k], 0) for k in keys}

    def profile(ref):
        t0 = time.perf_counter()
        pick = np.linspace(ref_plan.i_start, ref_plan.i_end - 1, a.profile_batch).astype(int)
        out = _profile(
            model, track0[top], kmh_to_ms(speeds[-1]), ref.time[pick], ref.state[pick],
            plan.options, plan.step_m, a.profile_iters, a.profile_repeats,
        )  # fmt: skip
        out["speed_kmh"] = speeds[-1]
        _log(f"profile: {time.perf_counter() - t0:.1f} s")
        return out

    if a.profile_only:
        prof = profile(_reference(params, track0[top], speeds[-1], ref_plan))
        out = {"device": device, "jax_version": jax.__version__, "profile": prof}
        if a.json:
            print(json.dumps(_finite(out), allow_nan=False))
        _profile_table(prof, sys.stderr if a.json else sys.stdout)
        return

    sim_s = {k: plans[k].distance_m / kmh_to_ms(v) for k, v in zip(keys, speeds, strict=True)}
    for k in keys:
        _log(
            f"{k} km/h: {n} tracks x {plans[k].distance_m:g} m ({steps[k]} steps of "
            f"{plans[k].step_m:g} m)"
        )
    single = jax.jit(integrate, static_argnames=("plan",))
    vmapped = {
        k: jax.jit(
            jax.vmap(lambda m, tr, v, p=plans[k]: integrate(p, m, tr, v), in_axes=(None, 0, 0))
        )
        for k in keys
    }
    dev0 = jax.devices()[0]
    vm_tracks = {k: jax.device_put(_take(tracks[k], slice(0, n)), dev0) for k in keys}
    loop_tracks = {k: [_take(tracks[k], i) for i in range(a.loop_seeds)] for k in keys}

    def run_sweep(k, v, config=None):
        config = configs[k] if config is None else config
        res = sweep(params, speeds_kmh=[v], n_seeds=n, config=config, chunk_size=a.chunk_size)
        return res.metrics

    # The evaluation as it was before the throughput work (BASELINE_OPTIONS), same sweep.
    baseline_configs = {
        k: dataclasses.replace(c, options=dataclasses.replace(c.options, **BASELINE_OPTIONS))
        for k, c in configs.items()
    }

    def run_baseline(k, v):
        return run_sweep(k, v, baseline_configs[k])

    def run_loop(k, v):
        out = [single(plans[k], model, tr, jnp.asarray(v)) for tr in loop_tracks[k]]
        return jax.tree_util.tree_map(np.asarray, out)

    def run_vmap(k, v):
        speeds_b = jax.device_put(jnp.full(n, v), dev0)
        return jax.tree_util.tree_map(np.asarray, vmapped[k](model, vm_tracks[k], speeds_b))

    variants = (
        ("sweep", run_sweep),
        ("baseline", run_baseline),
        ("loop", run_loop),
        ("vmap", run_vmap),
    )
    first_call, sweep_first = {name: {} for name, _ in variants}, None
    for k, v in zip(keys, speeds, strict=True):  # one program per speed and variant
        for name, run in variants:
            t0 = time.perf_counter()
            res = run(k, v)
            first_call[name][k] = time.perf_counter() - t0
            if name == "sweep" and k == top:
                sweep_first = res
                rss_after_sweep = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
            _log(f"{name} at {k} km/h: first call (compile + run) {first_call[name][k]:.1f} s")

    # XLA's figures for the sweep's chunk: lowered and compiled again, ahead of time.
    chunk = -(-min(a.chunk_size, n) // n_dev) * n_dev  # as sweep rounds it
    chunk_info = None
    if a.chunk_memory:
        chunk_args = [jnp.arange(chunk), jnp.full(chunk, sigma), jnp.full(chunk, speeds[-1])]
        sharding = batch_sharding()
        if sharding is not None and chunk % n_dev == 0:
            chunk_args = jax.device_put(chunk_args, sharding)
        t0 = time.perf_counter()
        lowered = sweep_chunk.lower(plan, spec, model, *chunk_args)
        t1 = time.perf_counter()
        mem = lowered.compile().memory_analysis()
        chunk_info = {
            "lower_s": t1 - t0,
            "compile_s": time.perf_counter() - t1,
            "argument_bytes": int(mem.argument_size_in_bytes),
            "output_bytes": int(mem.output_size_in_bytes),
            "temp_bytes": int(mem.temp_size_in_bytes),
        }
        _log(f"sweep chunk ahead of time: compile {chunk_info['compile_s']:.1f} s")

    # --- accuracy of the configuration against Dopri8 on the same tracks ------------------------
    accuracy, ref_series = {}, {}
    t0 = time.perf_counter()
    for k, v in zip(keys, speeds, strict=True):
        errs, rp = [], ref_plans[k]
        for i in range(a.reference_seeds):
            tr = _take(tracks[k], i)
            ref = _reference(params, tr, v, rp)
            got = jax.tree_util.tree_map(np.asarray, single(rp, model, tr, jnp.asarray(v)))
            window = ref.acc[rp.i_start : rp.i_end]
            errs.append(_rel_err(got[0].acc_max, got[0].acc_rms, window))
            ref_series.setdefault(k, ref)  # first track: scipy's start and the profile's states
        accuracy[k] = {"max": max(e[0] for e in errs), "rms": max(e[1] for e in errs)}
    reference_s = time.perf_counter() - t0
    accuracy_rel_err = max(max(e.values()) for e in accuracy.values())
    _log(f"reference (Dopri8, {a.reference_seeds} tracks per speed): {reference_s:.1f} s")
    # The sweep's members are single runs (same tracks, same numerics): check it.
    one = np.asarray(single(plan, model, track0[top], jnp.asarray(speeds[-1]))[0].acc_rms)
    sweep_vs_single = float(np.max(np.abs(sweep_first.acc_rms.reshape(-1, 3)[0] - one) / one))

    # --- scipy: the fastest (method, rtol) at matched accuracy on the stretch --------------------
    vf = make_vector_field(plan.options)
    scipy_setup, selection = {}, []
    for k, v in zip(keys, speeds, strict=True):
        rp = ref_plans[k]
        n_s = min(round(a.scipy_length_m / rp.step_m), rp.i_end - rp.i_start - 1) + 1
        f = _closed(vf, (model, track0[k], jnp.asarray(kmh_to_ms(v))))
        ref = ref_series[k]
        sl = slice(rp.i_start, rp.i_start + n_s)
        t_eval, y0, ref_acc = ref.time[sl], ref.state[rp.i_start], ref.acc[sl]
        span = float(t_eval[-1] - t_eval[0])
        f(t_eval[0], y0)  # compile
        target = max(accuracy[k].values())
        best = None
        for method in a.scipy_methods:
            for rtol in RTOL_LADDER:
                # A trial slower than the best so far cannot win: stop it there.
                cap = min(a.scipy_trial_cap_s, best[2]) if best else a.scipy_trial_cap_s
                t0 = time.perf_counter()
                try:
                    sol = _scipy_run(f, t_eval, y0, method, rtol, deadline=t0 + cap)
                except _TooSlow:
                    selection.append(dict(speed=k, method=method, rtol=rtol, gave_up_after_s=cap))
                    break  # tighter tolerances only take longer
                wall = time.perf_counter() - t0
                acc = outputs_at(params, track0[k], v, sol.t, sol.y.T, options=plan.options).acc
                e = max(_rel_err(np.abs(acc).max(0), np.sqrt((acc**2).mean(0)), ref_acc))
                selection.append(
                    dict(
                        speed=k,
                        method=method,
                        rtol=rtol,
                        wall_s_per_sim_s=wall / span,
                        nfev_per_sim_s=sol.nfev / span,
                        rel_err=e,
                        matched=e <= target,
                    )
                )
                if e <= target:
                    if best is None or wall < best[2]:
                        best = (method, rtol, wall)
                    break
                if best is not None and wall >= best[2]:
                    break  # not yet accurate and already slower than the best
        if best is None:
            raise RuntimeError(f"no scipy method reached the accuracy {target:.2g} at {k} km/h")
        scipy_setup[k] = dict(f=f, t_eval=t_eval, y0=y0, span=span, method=best[0], rtol=best[1])
        _log(f"scipy at {k} km/h: {best[0]} rtol {best[1]:g}, the fastest within {target:.2g}")

    def run_scipy(k):
        s = scipy_setup[k]
        return _scipy_run(s["f"], s["t_eval"], s["y0"], s["method"], s["rtol"])

    mat = np.random.default_rng(0).standard_normal((2, a.matmul_n, a.matmul_n))

    # --- timed repeats: repeat loop outside, variants inside ------------------------------------
    walls = {name: {k: [] for k in keys} for name, _ in (*variants, ("scipy", None))}
    matmul = []
    for r in range(a.repeats):
        for k, v in zip(keys, speeds, strict=True):
            for name, run in (*variants, ("scipy", lambda k, v: run_scipy(k))):
                t0 = time.perf_counter()
                run(k, v)
                walls[name][k].append(time.perf_counter() - t0)
        for _ in range(3):  # a peak rate: the best of a few
            t0 = time.perf_counter()
            np.matmul(mat[0], mat[1])
            matmul.append(time.perf_counter() - t0)
        _log(f"repeat {r + 1}/{a.repeats} done")
    med = {name: {k: float(np.median(w)) for k, w in d.items()} for name, d in walls.items()}
    best = np.min(np.reshape(matmul, (a.repeats, 3)), axis=1)
    matmul_gflops = 2 * a.matmul_n**3 / float(np.median(best)) / 1e9

    # Trajectory·simulated-second per wall-second of each variant.
    work = {
        "sweep": {k: n * sim_s[k] for k in keys},
        "baseline": {k: n * sim_s[k] for k in keys},
        "vmap": {k: n * sim_s[k] for k in keys},
        "loop": {k: a.loop_seeds * sim_s[k] for k in keys},
        "scipy": {k: scipy_setup[k]["span"] for k in keys},
    }
    thr = {name: {k: work[name][k] / med[name][k] for k in keys} for name in work}
    us_step = {
        name: {k: med[name][k] / (runs * steps[k]) * 1e6 for k in keys}
        for name, runs in (("sweep", n), ("baseline", n), ("vmap", n), ("loop", a.loop_seeds))
    }

    # --- vector-field cost: XLA's count under vmap of a batch, parameters as arguments ----------
    b = 64
    ref = ref_series[top]
    pick = np.linspace(ref_plan.i_start, ref_plan.i_end - 1, b).astype(int)
    vf_args = (
        jnp.asarray(ref.time[pick]),
        jnp.asarray(ref.state[pick]),
        (model, _take(tracks[top], np.zeros(b, int)), jnp.full(b, kmh_to_ms(speeds[-1]))),
    )
    vf_batched = jax.jit(jax.vmap(vf, in_axes=(0, 0, (None, 0, 0))))
    flops, trans = _cost(vf_batched.lower(*vf_args).compile(), b)
    achieved = {k: 4 * flops / (us_step["sweep"][k] * 1e-6) for k in keys}

    prof = profile(ref) if a.profile else None
    ratio = {base: {k: thr["sweep"][k] / thr[base][k] for k in keys} for base in thr}
    out = {
        "ratio_vs_scipy": ratio["scipy"],
        "ratio_vs_loop": ratio["loop"],
        "ratio_vs_vmap": ratio["vmap"],
        "baseline_ratio": ratio["baseline"],
        "baseline_options": BASELINE_OPTIONS,
        "traj_sim_s_per_s": thr["sweep"],
        "us_per_traj_step": us_step["sweep"][top],
        "accuracy_rel_err": accuracy_rel_err,
        "flops_per_eval": flops,
        "transcendentals_per_eval": trans,
        "achieved_gflops": achieved[top] / 1e9,
        "peak_fraction": achieved[top] / (matmul_gflops * 1e9),
        "compile_s": first_call["sweep"][top] - med["sweep"][top],
        "peak_memory_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "device": device,
        "jax_version": jax.__version__,
        "headline_speed_kmh": speeds[-1],
        "matmul_gflops": matmul_gflops,
        "matmul_n": a.matmul_n,
        "seeds": n,
        "chunk_size": chunk,
        "repeats": a.repeats,
        "step_m": {k: plans[k].step_m for k in keys},
        "lead_in_m": a.lead_in_m,
        "length_m": a.length_m,
        "steps_per_traj": steps,
        "sim_s_per_traj": sim_s,
        "model": dataclasses.asdict(plan.options),
        "first_call_s": first_call,
        "compile_s_all": {
            name: {k: first_call[name][k] - med[name][k] for k in keys} for name in first_call
        },
        "peak_memory_after_sweep_bytes": rss_after_sweep,
        "chunk": chunk_info,
        "run_s": med,
        "run_s_all": walls,
        "traj_sim_s_per_s_all": thr,
        "us_per_traj_step_all": us_step,
        "achieved_gflops_all": {k: x / 1e9 for k, x in achieved.items()},
        "accuracy": {
            "reference": f"diffrax Dopri8 rtol {REFERENCE['rtol']:g} atol {REFERENCE['atol']:g}",
            "tracks": a.reference_seeds,
            "window_m": {
                k: [p.i_start * p.step_m, p.i_end * p.step_m] for k, p in ref_plans.items()
            },
            "rel_err": accuracy,
            "sweep_vs_single_rel_diff": sweep_vs_single,
            "seconds": reference_s,
        },
        "baselines": {
            "scipy": {
                k: {
                    "method": s["method"],
                    "rtol": s["rtol"],
                    "atol": 1e-3 * s["rtol"],
                    "stretch_sim_s": s["span"],
                    "matched_to": max(accuracy[k].values()),
                }
                for k, s in scipy_setup.items()
            },
            "scipy_selection": selection,
            "loop_tracks": a.loop_seeds,
            "vmap_tracks": n,
        },
        "profile": prof,
    }
    if a.json:
        print(json.dumps(_finite(out), allow_nan=False))
    _table(out, keys, sys.stderr if a.json else sys.stdout)


def _finite(x):
    """Non-finite floats as null: the output stays strict JSON."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _table(o, keys, out):
    def p(*s):
        print(*s, file=out)

    p(f"# throughput: {o['device']}, jax {o['jax_version']}")
    per_speed = ", ".join(
        f"{k} km/h {o['steps_per_traj'][k]} steps of {o['step_m'][k]:g} m" for k in keys
    )
    p(
        f"{o['seeds']} tracks x ({o['lead_in_m']:g} m lead-in + {o['length_m']:g} m): "
        f"{per_speed}; {o['model']['creep_law']} + {o['model']['flange']} flange, median of "
        f"{o['repeats']}; compile {o['compile_s']:.1f} s"
    )
    p("| variant | km/h | step m | run s | traj·sim-s/s | µs/traj-step | sweep ÷ variant |")
    p("|---|---|---|---|---|---|---|")
    for name in ("sweep", "baseline", "vmap", "loop", "scipy"):
        for k in keys:
            us = o["us_per_traj_step_all"].get(name, {}).get(k)
            thr = o["traj_sim_s_per_s_all"][name][k]
            p(
                f"| {name} | {k} | {o['step_m'][k]:g} | {o['run_s'][name][k]:.3g} | {thr:.4g} | "
                f"{'–' if us is None else f'{us:.3g}'} | {o['traj_sim_s_per_s'][k] / thr:.3g} |"
            )
    for k, s in o["baselines"]["scipy"].items():
        p(
            f"scipy at {k} km/h: {s['method']} rtol {s['rtol']:g} (error within "
            f"{s['matched_to']:.2g}) over {s['stretch_sim_s']:.2f} s"
        )
    p(
        f"accuracy vs Dopri8 (worst of max/rms, points, tracks): {o['accuracy_rel_err']:.2e}; "
        f"vector field {o['flops_per_eval']:.0f} FLOP + {o['transcendentals_per_eval']:.0f} "
        f"transcendentals per evaluation; {o['achieved_gflops']:.2f} GFLOP/s = "
        f"{100 * o['peak_fraction']:.2f} % of the {o['matmul_gflops']:.0f} GFLOP/s matmul"
    )
    c = o["chunk"]
    chunk = "" if c is None else f"chunk (XLA) {c['temp_bytes'] / 1e6:.2f} MB temporaries, "
    p(f"memory: {chunk}process peak RSS {o['peak_memory_bytes'] / 1e6:.0f} MB")
    if o["profile"]:
        _profile_table(o["profile"], out)


def _profile_table(prof, out):
    def p(*s):
        print(*s, file=out)

    p(
        f"profile at {prof['speed_kmh']:g} km/h, batch {prof['batch']} on {prof['device']}, "
        f"{prof['iters']} calls per timing, median (least) of {prof['repeats']}:"
    )
    p("| stage | ns per member | calls per eval | share of evaluate_model | FLOP | transc. |")
    p("|---|---|---|---|---|---|")
    for name, s in prof["stages"].items():
        p(
            f"| {name} | {s['ns_per_member']:.0f} ({s['ns_per_member_min']:.0f}) | "
            f"{s['calls_per_eval']:g} | "
            f"{100 * s['share_of_evaluate_model']:.0f} % | {s['flops_per_member']:.0f} | "
            f"{s['transcendentals_per_member']:.0f} |"
        )
    p("| operation in the vector field | per eval | ns per element | ns per eval |")
    p("|---|---|---|---|")
    for op, s in prof["elementwise_ops"].items():
        p(
            f"| {op} | {s['per_eval']:g} | {s['ns_per_element']:.2f} "
            f"({s['ns_per_element_min']:.2f}) | {s['ns_per_eval']:.0f} |"
        )
    p("(a stage timed alone fuses less than inside evaluate_model: shares need not add up)")


if __name__ == "__main__":
    main()
