"""Bench item of the grasp planner: one warm-started plan per call, each on a new random reachable needle.

(The former ``python -m experiments.bench.grasp`` is folded in: its plan timing is this item,
``needle-pickup bench --only grasp_plan``, whose count also gives the fallback rate; its agreement with a
brute-force grid is asserted by tests/planner/grasp/test_plan.py.)
"""

from __future__ import annotations

import numpy as np

from experiments.bench.item import Item, no_call
from planner.grasp.params import NeedleGeometry
from planner.grasp.plan import GraspPlanner, PlanSolver
from planner.grasp.scenarios import NeedleScenario, random_reachable_needle

BENCH_NEEDLE = NeedleGeometry(0.012)  # the needle of configs/needle.yaml: 12 mm radius, a half circle
MAX_TIMED_PLANS = 200  # each call is a whole NLP solve (~10 ms)


def scenarios(planner: GraspPlanner, n: int, seed: int) -> list[NeedleScenario]:
    """`n` random needles, each with a grasp the planner's bounds admit and the arm reaches from home."""
    c = planner.config
    rng = np.random.default_rng(seed)
    s_range = planner.s_range(BENCH_NEEDLE)
    return [random_reachable_needle(planner.psm, rng, BENCH_NEEDLE, s_range, c.bounds.tilt_max,
                                    (c.bounds.depth_min, c.bounds.depth_max), c.pregrasp_backoff) for _ in range(n)]


def grasp_items(seed: int, n_cases: int = 400) -> list[Item]:
    """`grasp_plan` on `n_cases` needles in turn, from ``q_current = q_home`` (`GraspPlanner.plan`).

    Count: NLP iterations; -1 marks a plan that came from the grid fallback.
    """
    planner = GraspPlanner()
    cases = scenarios(planner, n_cases, seed)
    item = Item("grasp_plan", "grasp optimisation (NLP, warm-started), random reachable needle", no_call,
                unit="ms", count_name="nlp_iterations", max_n=MAX_TIMED_PLANS)

    def call(i: int) -> None:
        c = cases[i % len(cases)]
        plan = planner.plan(c.T_rc_needle, c.needle)
        item.counts.append(plan.iterations if plan.solver is PlanSolver.NLP else -1)

    item.call = call
    return [item]
