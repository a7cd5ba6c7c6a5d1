"""Gradient tuning against derivative-free search on six dampers: Nelder-Mead and CMA-ES.

The problem (``railjax.tuning_problem``): the six dampers of the reference car (``c_yc``,
``c_xc``, ``c_zc``, ``c_yb``, ``c_zb``, ``c_xb``), each boxed in [1/4, 4] times its reference
value (log coordinates, sigmoid box); the objective of ``railjax.tune`` (mean over the training
seeds of the worst-point rms floor acceleration at 200 km/h on QN2 track) with its stability
term active (linear critical speed kept above 1.1 x 200 km/h); held-out seeds no method trains
on. Every method calls the same compiled programs.

* ``gradient``: ``railjax.tune`` with adam and with lbfgs (optax's zoom line search), the
  held-out objective at every step and the best held-out step kept; the one of the two that
  reaches the target cheaper (else the better held-out value) is ``gradient``, both are in
  ``gradient_runs``.
* ``nelder_mead``: ``scipy.optimize.minimize(method="Nelder-Mead")`` in the same coordinates.
* ``cmaes``: evosax's ``CMA_ES`` (``pip install "railjax[bench]"``; skipped without it), each
  generation's population in one compiled call (``lax.map`` of the objective over it).

Cost in forward-run equivalents: a training objective counts 1; a value and gradient counts its
wall-time ratio to the objective, measured in this run (``gradient_cost``); a held-out
evaluation a method makes for itself (the tuner's step selection) counts n_validation / n_seeds;
a population counts its size. Each method's incumbent (the point it would return so far: the best
held-out step for the tuner, the best training value for the others) is scored on the held-out
seeds (for the derivative-free methods as a probe, not counted). ``forward_equivalents`` and
``wall_s`` are those at which a method's incumbent first came within ``--target`` (1 %) of the
best held-out value any method found (``null`` where it never did); compilation is not in them
(``compile_s``).

    python benchmarks/tuning.py [--seeds 8] [--length-m 400] [--steps 40] [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

import railjax

PARAMS = ("c_yc", "c_xc", "c_zc", "c_yb", "c_zb", "c_xb")
"""The six dampers: carbody lateral, anti-yaw, vertical; bogie lateral, vertical, longitudinal."""

BOX = (0.25, 4.0)
"""Search box of every damper, as factors on its reference value."""

OPTIMIZERS = {"adam": 0.1, "lbfgs": None}
"""The gradient tuner's optimisers and learning rates (lbfgs sets its own step)."""


class Trace:
    """A method's incumbents: ``(wall_s, forward_equivalents, z, held_out or None)`` each."""

    def __init__(self):
        self.t0 = time.perf_counter()
        self.cost = 0.0
        self.best = np.inf
        self.events: list[list] = []

    def evaluated(self, cost: float, z, value: float, held_out: float | None = None) -> None:
        """Count ``cost``; a better ``value`` makes ``z`` the incumbent."""
        self.cost += cost
        if value < self.best:
            self.best = value
            self.events.append([time.perf_counter() - self.t0, self.cost, np.asarray(z), held_out])


def run_gradient(problem, optimizer: str, steps: int, ratios: dict) -> dict:
    lr = OPTIMIZERS[optimizer]
    r = railjax.tune(problem, steps=steps, optimizer=optimizer, learning_rate=lr or 0.1,
                     patience=None)  # fmt: skip
    events, cost, best = [], 0.0, np.inf
    for h in r.history:
        # Per step: a value and gradient, the held-out objective, and (lbfgs) its line search.
        cost = ratios["gradient"] * (h["step"] + 1 + h["linesearch_evaluations"])
        cost += ratios["held_out"] * (h["step"] + 1)
        if h["validation_objective"] < best:
            best = h["validation_objective"]
            events.append([h["wall_s"], cost, np.asarray(h["z"]), best])
    return {"method": f"gradient ({optimizer})", "events": events,
            "forward_equivalents_total": cost, "wall_s_total": r.wall_s,
            "steps": len(r.history) - 1,
            "linesearch_evaluations": r.history[-1]["linesearch_evaluations"]}  # fmt: skip


def run_nelder_mead(problem, loss, train, maxfev: int) -> dict:
    trace = Trace()

    def f(z):
        value = float(loss(jnp.asarray(z), train)[0])
        trace.evaluated(1.0, z, value)
        return value

    res = scipy.optimize.minimize(
        f, problem.tunable.z0(), method="Nelder-Mead",
        options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-7},
    )  # fmt: skip
    return {"method": "nelder_mead", "events": trace.events, "evaluations": int(res.nfev),
            "forward_equivalents_total": trace.cost,
            "wall_s_total": time.perf_counter() - trace.t0}  # fmt: skip


def population_loss(problem):
    """Compiled ``(Z (P, n), members) -> (P,)`` training objectives: one call per generation.

    ``lax.map`` over the population, not ``vmap``: with the members split over two host
    devices, the vmapped program stalled in XLA's CPU all-reduce rendezvous (one device never
    arrived) in 2 of 3 runs of a 6-parameter, 4-member population.
    """

    def losses(zs, members):
        return jax.lax.map(lambda z: problem.evaluate(z, members)[0], zs)

    return jax.jit(losses)


def run_cmaes(problem, pop_loss, train, popsize: int, generations: int, std: float, seed: int):
    from evosax.algorithms import CMA_ES

    z0 = jnp.asarray(problem.tunable.z0())
    es = CMA_ES(population_size=popsize, solution=z0)
    params = es.default_params.replace(std_init=std)
    key = jax.random.key(seed)
    key, k = jax.random.split(key)
    state = es.init(k, z0, params)
    trace = Trace()
    for _ in range(generations):
        key, k_ask, k_tell = jax.random.split(key, 3)
        pop, state = es.ask(k_ask, state, params)
        fitness = pop_loss(pop, train)
        values = np.asarray(fitness)
        i = int(np.argmin(values))
        trace.evaluated(float(popsize), pop[i], float(values[i]))
        state, _ = es.tell(k_tell, pop, fitness, state, params)
    return {"method": "cmaes", "events": trace.events, "population": popsize,
            "generations": generations, "forward_equivalents_total": trace.cost,
            "wall_s_total": time.perf_counter() - trace.t0}  # fmt: skip


def _score(problem, loss, held, runs: list[dict], target: float) -> tuple[dict, float]:
    """Held-out values of every incumbent, the best of all, each method's cost to reach it."""
    for run in runs:
        for ev in run["events"]:
            if ev[3] is None:
                ev[3] = float(loss(jnp.asarray(ev[2]), held)[0])
    best = min(ev[3] for run in runs for ev in run["events"])
    out = {}
    for run in runs:
        events = run.pop("events")
        i = int(np.argmin([ev[3] for ev in events]))
        reached = next((ev for ev in events if ev[3] <= best * (1 + target)), None)
        values = problem.tunable.as_dict(events[i][2])
        car = railjax.with_values(problem.params, **values)
        out[run["method"]] = {
            **run,
            "validation_objective": events[i][3],
            "params": values,
            "critical_speed_kmh": float(railjax.critical_speed(car)),
            "forward_equivalents": None if reached is None else float(reached[1]),
            "wall_s": None if reached is None else float(reached[0]),
        }
    return out, best


def _timed(fn, *args, repeats: int = 3) -> float:
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--validation-seeds", type=int, default=8)
    ap.add_argument("--length-m", type=float, default=400.0)
    ap.add_argument("--speed-kmh", type=float, default=200.0)
    ap.add_argument("--steps", type=int, default=40, help="gradient tuner steps")
    ap.add_argument("--nm-maxfev", type=int, default=600)
    ap.add_argument("--popsize", type=int, default=10, help="CMA-ES population")
    ap.add_argument("--generations", type=int, default=60)
    ap.add_argument("--cmaes-std", type=float, default=0.5, help="CMA-ES initial step in z")
    ap.add_argument(
        "--params",
        nargs="+",
        default=list(PARAMS),
        choices=PARAMS,
        help="the tuned dampers (default all six)",
    )
    ap.add_argument("--optimizers", nargs="+", default=list(OPTIMIZERS), choices=OPTIMIZERS)
    ap.add_argument("--target", type=float, default=0.01, help="relative distance to the best")
    ap.add_argument("--creep-law", choices=["polach", "kalker"], default="polach")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    # A compilation cache (RAILJAX_CACHE_DIR's, else one of its own); lbfgs's line-search update
    # is compiled by the warm-up call below and reused by the timed run in this process.
    cache = os.environ.get("RAILJAX_CACHE_DIR") or tempfile.mkdtemp(prefix="railjax-tuning-")
    railjax.configure(host_devices=os.environ.get("RAILJAX_HOST_DEVICES") or "all",
                      cache_dir=cache)  # fmt: skip
    ref = railjax.load_preset()
    reference = {n: float(getattr(ref.dampers, n)) for n in a.params}
    bounds = {n: (BOX[0] * v, BOX[1] * v) for n, v in reference.items()}
    problem = railjax.tuning_problem(
        ref,
        a.params,
        bounds=bounds,
        speeds_kmh=[a.speed_kmh],
        n_seeds=a.seeds,
        n_validation_seeds=a.validation_seeds,
        length_m=a.length_m,
        options=railjax.ModelOptions(creep_law=a.creep_law),
    )
    z0 = jnp.asarray(problem.tunable.z0())
    train, held = problem.members(problem.seeds), problem.members(problem.validation_seeds)
    loss, vg = problem.compiled("loss"), problem.compiled("value_and_grad")
    have_evosax = importlib.util.find_spec("evosax") is not None
    pop_loss = population_loss(problem)
    compile_s = {}
    for name, fn, args in (
        ("loss", loss, (z0, train)),
        ("value_and_grad", vg, (z0, train)),
        ("held_out", loss, (z0, held)),
        ("population", pop_loss, (jnp.tile(z0, (a.popsize, 1)), train)),
    ):
        if name == "population" and not have_evosax:
            continue
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        compile_s[name] = time.perf_counter() - t0  # fmt: skip
    if "lbfgs" in a.optimizers:
        t0 = time.perf_counter()
        railjax.tune(problem, steps=1, optimizer="lbfgs", patience=None)
        compile_s["lbfgs_update"] = time.perf_counter() - t0
    forward_s = _timed(loss, z0, train)
    ratios = {
        "gradient": _timed(vg, z0, train) / forward_s,
        "held_out": a.validation_seeds / a.seeds,
    }
    if have_evosax:
        ratios["population"] = _timed(pop_loss, jnp.tile(z0, (a.popsize, 1)), train) / forward_s
    print(f"tuning: forward {forward_s:.3f} s, gradient {ratios['gradient']:.1f} x forward",
          file=sys.stderr)  # fmt: skip
    runs = [run_gradient(problem, opt, a.steps, ratios) for opt in a.optimizers]
    runs.append(run_nelder_mead(problem, loss, train, a.nm_maxfev))
    if have_evosax:
        runs.append(run_cmaes(problem, pop_loss, train, a.popsize, a.generations, a.cmaes_std, 0))
    else:
        print("tuning: evosax not installed (pip install 'railjax[bench]'): no CMA-ES",
              file=sys.stderr)  # fmt: skip
    methods, best = _score(problem, loss, held, runs, a.target)
    grads = {k: v for k, v in methods.items() if k.startswith("gradient")}
    pick = min(grads.values(), key=lambda m: (m["forward_equivalents"] is None,
                                             m["forward_equivalents"] or 0.0,
                                             m["validation_objective"]))  # fmt: skip
    out = {
        "device": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "jax_version": jax.__version__,
        "n_params": len(a.params),
        "problem": problem.settings(),
        "initial_validation_objective": float(loss(z0, held)[0]),
        "best_validation_objective": best,
        "target": a.target,
        "forward_s": forward_s,
        "gradient_cost": ratios["gradient"],
        "population_cost": ratios.get("population"),
        "compile_s": compile_s,
        "methods": {
            "gradient": pick,
            "nelder_mead": methods["nelder_mead"],
            "cmaes": methods.get("cmaes"),
        },
        "gradient_runs": grads,
    }
    if a.json:
        print(json.dumps(out))
        return
    print(
        f"# tuning six dampers: {out['device']}, jax {out['jax_version']}; {a.seeds} + "
        f"{a.validation_seeds} seeds x {a.length_m:g} m at {a.speed_kmh:g} km/h, "
        f"{a.creep_law}; forward {forward_s:.3f} s, gradient {ratios['gradient']:.1f} x"
    )
    print(
        f"held out: start {out['initial_validation_objective']:.5f}, best of all {best:.5f} "
        f"m/s^2; target within {100 * a.target:g} %"
    )
    print(
        "| method | held out m/s^2 | critical km/h | forward equivalents to target "
        "| wall s to target | forward equivalents in all | wall s in all |"
    )
    print("|---|---|---|---|---|---|---|")
    for m in [*grads.values(), *(v for k, v in methods.items() if k not in grads)]:
        fe = "never" if m["forward_equivalents"] is None else f"{m['forward_equivalents']:.0f}"
        wall = "never" if m["wall_s"] is None else f"{m['wall_s']:.1f}"
        print(
            f"| {m['method']} | {m['validation_objective']:.5f} | "
            f"{m['critical_speed_kmh']:.0f} | {fe} | {wall} | "
            f"{m['forward_equivalents_total']:.0f} | {m['wall_s_total']:.1f} |"
        )


if __name__ == "__main__":
    main()
