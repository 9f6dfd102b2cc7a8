"""Benchmark of the grasp planner (issue 6): plan time, fallback rate, agreement with a brute-force grid.

Run ``.venv/bin/python -m experiments.bench.grasp [--n 500] [--agree 40] [--seed 0]``. Each plan is on a new
random needle with a known feasible grasp (`planner.grasp.scenarios`), from ``q_current = q_home``,
after a warm-up; the time is the wall time of `GraspPlanner.plan` (warm start, NLP, checks), and also
its thread CPU time (the machine is shared: wall time includes waiting for a core). The
agreement part compares the plan's total cost with the best of a brute-force grid (`AGREEMENT_GRID`)
on the same needle: the plan should never be worse. It also times the fallback alone (the coarse grid
with analytic IK), on needles where the NLP is not used.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from planner.grasp.config import GridSpec
from planner.grasp.errors import GraspUnreachable
from planner.grasp.fallback import evaluate_candidates, fallback_plan, grid_points
from planner.grasp.params import NeedleGeometry
from planner.grasp.plan import GraspPlanner
from planner.grasp.scenarios import NeedleScenario, random_reachable_needle

__all__ = ["AGREEMENT_GRID", "main", "run"]

# Brute force: both flips x 9 s x 48 rolls (7.5 deg) x 3 tilts x 3 depths = 7776 grasps per needle.
AGREEMENT_GRID = GridSpec(s_steps=9, roll_steps=48, tilt_steps=3, depth_steps=3)
# The needle of configs/needle.yaml: 12 mm radius, a half circle.
BENCH_NEEDLE = NeedleGeometry(0.012)
_WARMUP = 10


def scenarios(planner: GraspPlanner, n: int, seed: int) -> list[NeedleScenario]:
    c = planner.config
    rng = np.random.default_rng(seed)
    s_range = planner.s_range(BENCH_NEEDLE)
    return [random_reachable_needle(planner.psm, rng, BENCH_NEEDLE, s_range, c.bounds.tilt_max,
                                    (c.bounds.depth_min, c.bounds.depth_max), c.pregrasp_backoff) for _ in range(n)]


def run(n: int = 500, n_agree: int = 40, seed: int = 0) -> dict[str, object]:
    planner = GraspPlanner()
    sc = scenarios(planner, n + _WARMUP, seed)
    for s in sc[:_WARMUP]:
        planner.plan(s.T_rc_needle, s.needle)
    times, cpu, solvers, iterations, unreachable = [], [], Counter(), [], 0
    for s in sc[_WARMUP:]:
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            plan = planner.plan(s.T_rc_needle, s.needle)
        except GraspUnreachable:
            unreachable += 1
            continue
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        solvers[plan.solver.value] += 1
        iterations.append(plan.iterations)
    t_ms = np.array(times) * 1e3
    cpu_ms = np.array(cpu) * 1e3

    gaps, fb_times = [], []
    c = planner.config
    for s in sc[_WARMUP:_WARMUP + n_agree]:
        plan = planner.plan(s.T_rc_needle, s.needle)
        grid = grid_points(AGREEMENT_GRID, planner.s_range(s.needle), planner.prior, c.bounds)
        cands = evaluate_candidates(planner.problem, planner.ik, s.T_rc_needle, s.needle, planner.psm.q_home,
                                    planner.prior, c.weights, grid.theta, grid.flip, explain=False)
        best = cands.best()
        if best is not None:
            gaps.append(plan.costs.total - float(cands.total[best]))
        t0 = time.perf_counter()
        fallback_plan(planner.problem, planner.ik, s.T_rc_needle, s.needle, planner.psm.q_home, planner.prior,
                      c.weights, c.fallback_grid, planner.s_range(s.needle), c.bounds, c.dls_candidates)
        fb_times.append(time.perf_counter() - t0)
    g = np.array(gaps)
    fb_ms = np.array(fb_times) * 1e3
    return {
        "plans": len(times),
        "plan_time_ms": {"median": float(np.median(t_ms)), "p99": float(np.percentile(t_ms, 99)),
                         "max": float(t_ms.max())},
        # CPU time of the planning thread: what the plan costs without the other processes on the machine.
        "plan_cpu_time_ms": {"median": float(np.median(cpu_ms)), "p99": float(np.percentile(cpu_ms, 99))},
        "target_median_ms": 20.0,
        "solvers": dict(solvers),
        "fallback_rate": 1.0 - solvers.get("nlp", 0) / max(len(times), 1),
        "unreachable": unreachable,
        "nlp_iterations_median": float(np.median(iterations)),
        "agreement": {"needles": int(g.size), "grid_size": AGREEMENT_GRID.size,
                      "plan_minus_grid_max": float(g.max()) if g.size else None,
                      "plan_minus_grid_median": float(np.median(g)) if g.size else None,
                      "worse_than_grid": int((g > 1e-9).sum())},
        "fallback_only_time_ms": {"median": float(np.median(fb_ms)), "p99": float(np.percentile(fb_ms, 99))}
        if fb_ms.size else None,
        "solver": c.solver.name.value,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench.grasp", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500, help="timed plans (random needles)")
    ap.add_argument("--agree", type=int, default=40, help="needles compared with the brute-force grid")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(json.dumps(run(args.n, args.agree, args.seed), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
