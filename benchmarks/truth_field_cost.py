"""Where the truth model's safe campaign spends its time: the cost of each part of the closed
loop per vector-field evaluation, measured inside the solver the campaign runs.

    python benchmarks/truth_field_cost.py             # 100 runs, 6 h, 10 s steps
    python benchmarks/truth_field_cost.py --runs 50 --repeats 5

Each case is diffrax Dopri8 (the safe integrator's method, 13 evaluations per step) at a constant
10 s step over `keeping` on the truth model (`formation.model=cartesian`, keeping's dispersions,
seed 0), vmapped over the runs, compiled, then timed warm, the cases alternating in one process
(medians of the repeats). A constant step gives every case the same number of evaluations, so
that differences are costs, whatever each field does to the dynamics:

1. the closed loop (the campaign's field);
2. the formation-keeping law alone (its charges, as the field's only term besides -1e-6 y);
3. the same law with the allocation (`allocation.allocate_charges`: 19 candidate members of the
   product family) replaced by the minimum-norm products, so 2 - 3 is the allocation's cost;
4. the plant under constant charges (the `constant-charge` controller): the dynamics' cost;
5. a linear field -1e-6 y: the solver's own cost per evaluation;
6. the closed loop evaluated in a plain loop outside the solver (a micro-benchmark): what such a
   measurement says, against case 1.

It prints µs per run and evaluation and each case's ratio to case 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

STEP_S = 10.0
STAGES = 13  # diffrax Dopri8: 14 stages, first same as last


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--hours", type=float, default=6.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    import diffrax
    import jax.numpy as jnp

    import coulomb_formation.control.formation_keeping as fk
    from coulomb_formation import campaign as cp
    from coulomb_formation.control.allocation import Allocation, min_norm_solution
    from coulomb_formation.models.conversions import reduced_to_cartesian
    from coulomb_formation.scenario import load_scenario

    steps = int(round(args.hours * 3600 / STEP_S))
    base = ["output_dt_s=600", "formation.model=cartesian", f"duration_h={args.hours}"]
    allocate = fk.allocate_charges

    def min_norm_allocation(g_lengths, b, q_max, **_):
        u = min_norm_solution(g_lengths, b)
        return Allocation(charges=jnp.sqrt(jnp.abs(u)), products=u, fraction=jnp.asarray(1.0))

    def prepare(overrides, field_of):
        sc = load_scenario("keeping", base + overrides)
        plan, _ = cp.plan_for(sc, 8)
        consts = [jnp.asarray(v) for v in plan.leaves]
        inputs = plan.sampled_inputs(0, np.arange(args.runs))
        return plan, consts, inputs, field_of

    def in_solver(plan, consts, field_of):
        def one(dispersed):
            loop, x0 = plan.run_loop(dispersed, consts)
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(field_of(loop)),
                diffrax.Dopri8(),
                0.0,
                steps * STEP_S,
                STEP_S,
                reduced_to_cartesian(x0),
                saveat=diffrax.SaveAt(t1=True),
                stepsize_controller=diffrax.ConstantStepSize(),
                max_steps=steps + 1,
                throw=False,
            )
            return sol.ys

        return jax.jit(jax.vmap(one))

    def in_plain_loop(plan, consts, field_of):
        def one(dispersed):
            loop, x0 = plan.run_loop(dispersed, consts)
            f, y0 = field_of(loop), reduced_to_cartesian(x0)

            def body(i, y):  # a state that moves, so that nothing is folded
                return y + 1e-12 * jnp.sum(f(100.0 + 7.3 * i, y, None))

            return jax.lax.fori_loop(0, steps * STAGES, body, y0)

        return jax.jit(jax.vmap(one))

    closed_loop = lambda loop: loop  # noqa: E731

    def law_only(loop):
        return lambda t, y, _: -1e-6 * y + 1e-3 * loop.charges(t, y)[:, None]

    def linear(loop):
        return lambda t, y, _: -1e-6 * y

    constant = ['controller={name="constant-charge",charges_C=[1e-7,-1e-7,1e-7]}']
    cases = {
        "1 closed loop (in the solver)": (prepare([], closed_loop), in_solver, allocate),
        "2 law alone": (prepare([], law_only), in_solver, allocate),
        "3 law, min-norm products": (prepare([], law_only), in_solver, min_norm_allocation),
        "4 plant, constant charges": (prepare(constant, closed_loop), in_solver, allocate),
        "5 linear field (solver only)": (prepare([], linear), in_solver, allocate),
        "6 closed loop, plain loop": (prepare([], closed_loop), in_plain_loop, allocate),
    }
    programs = {}
    for name, ((plan, consts, inputs, field_of), how, allocation) in cases.items():
        fk.allocate_charges = allocation  # read when the law is traced, on the first call
        fn = how(plan, consts, field_of)
        start = time.perf_counter()
        jax.block_until_ready(fn(inputs))
        fk.allocate_charges = allocate
        programs[name] = (fn, inputs)
        print(f"compiled {name}: {time.perf_counter() - start:.1f} s", flush=True)
    times: dict[str, list[float]] = {name: [] for name in programs}
    for _ in range(args.repeats):
        for name, (fn, inputs) in programs.items():
            start = time.perf_counter()
            jax.block_until_ready(fn(inputs))
            times[name].append(time.perf_counter() - start)

    evaluations = args.runs * steps * STAGES
    per_eval = {name: float(np.median(t)) / evaluations * 1e6 for name, t in times.items()}
    full = per_eval["1 closed loop (in the solver)"]
    print(
        f"\n{args.runs} runs x {steps} Dopri8 steps of {STEP_S:g} s ({STAGES} evaluations each), "
        f"medians of {args.repeats}; {os.cpu_count()} CPU cores, load {os.getloadavg()[0]:.1f}"
    )
    print(f"{'case':34s} {'us/run/evaluation':>18s} {'vs case 1':>10s}")
    for name, cost in per_eval.items():
        print(f"{name:34s} {cost:18.2f} {cost / full:10.2f}")
    allocation_cost = per_eval["2 law alone"] - per_eval["3 law, min-norm products"]
    print(
        f"allocation (2 - 3): {allocation_cost:.2f} us = {allocation_cost / full:.2f} of the "
        f"closed loop; the law without it (3 - 5): "
        f"{per_eval['3 law, min-norm products'] - per_eval['5 linear field (solver only)']:.2f} us"
    )


if __name__ == "__main__":
    main()
