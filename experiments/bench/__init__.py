"""``needle-pickup bench``: time every hot path in one process, write ``bench.json``, print a table.

Each item is timed call by call (``perf_counter_ns``) after a warm-up, on inputs drawn from a seeded
set so no call is a cache-friendly repeat. Where a machine-independent count exists (solver
iterations) it is recorded beside the times. Nothing here asserts a timing: CI only checks the schema.

The items live by concept: planner and servo steps and the grasp plan here; `bench_estimation`
(perception, detection, triangulation, KF), `bench_control` (the task's control step, MPC vs DLS),
`bench_simulator` (sim tick, stereo render), `bench_tracker` (ours vs OpenCV MIL), `bench_trial` (one
whole trial, n = 1; a smoke run with ``--quick``). bench.json: ``items`` {name: {median, p99, n, unit,
target, pass[, count]}}, ``comparisons`` (same inputs, side by side), ``paper`` (the paper's figures).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.bench.config import BenchConfig, Target  # noqa: F401  (re-exported)
from experiments.bench_item import UNIT_SCALE, Item, time_item
from experiments.environment import git_commit, machine_info, versions
from experiments.paper import load_paper_reference
from experiments.results import write_json
from planner.casadi_fk import fk_function
from planner.ik import analytic_ik, dls_ik
from planner.kinematics import PSM
from planner.trajectory import JointState, MotionLimits, TrajectoryPlanner

BENCH_FILE = "bench.json"
README_START = "<!-- bench:start -->"
README_END = "<!-- bench:end -->"


def planner_items(psm: PSM, n_inputs: int, seed: int) -> list[Item]:
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    lo = psm.cartesian_lower.copy()
    lo[psm.insertion_index] = 0.05
    Q = rng.uniform(lo, psm.upper, size=(n_inputs, psm.n_joints))
    Ts = [psm.fk(q) for q in Q]
    noise = rng.uniform(-0.2, 0.2, size=Q.shape)
    noise[:, psm.insertion_index] *= 0.1
    seeds = np.clip(Q + noise, psm.cartesian_lower, psm.upper)
    model, data, fid = psm.pinocchio.model, psm.pinocchio.data, psm.pinocchio.tip_frame_id
    fk_ca = fk_function(psm.params)
    planner = TrajectoryPlanner(MotionLimits.for_psm(psm))
    jaw = psm.params.jaw
    W = np.column_stack([Q, rng.uniform(jaw.lower, jaw.upper, n_inputs)])
    z7 = np.zeros(7)
    starts = [JointState(w, z7, z7) for w in W]
    n = n_inputs

    def pin_fk(i: int) -> None:
        pin.framesForwardKinematics(model, data, Q[i % n])

    def pin_jac(i: int) -> None:
        pin.computeFrameJacobian(model, data, Q[i % n], fid, pin.LOCAL_WORLD_ALIGNED)

    dls_item = Item("dls_ik", "DLS IK (Pinocchio) to 1e-9 m / 1e-9 rad from a seed within 0.2 rad",
                    lambda i: None, count_name="iterations")

    def dls(i: int) -> None:
        r = dls_ik(psm, Ts[i % n], seeds[i % n])
        dls_item.counts.append(r.iterations if r.converged else -1)

    dls_item.call = dls
    return [
        Item("fk_numpy", "numpy FK, T_rc_tip", lambda i: psm.fk(Q[i % n])),
        Item("fk_casadi", "CasADi FK (compiled Function call)", lambda i: fk_ca(Q[i % n])),
        Item("fk_pinocchio", "Pinocchio framesForwardKinematics", pin_fk),
        Item("jacobian_numpy", "numpy geometric Jacobian", lambda i: psm.jacobian(Q[i % n])),
        Item("jacobian_pinocchio", "Pinocchio computeFrameJacobian (LOCAL_WORLD_ALIGNED)", pin_jac),
        Item("analytic_ik", "closed-form IK incl. input and limit checks", lambda i: analytic_ik(psm, Ts[i % n])),
        dls_item,
        Item("ruckig_7dof", "Ruckig rest-to-rest segment, 6 joints + jaw, incl. checks",
             lambda i: planner.segment(starts[i % n], W[(i + 1) % n])),
        Item("ruckig_path_3step", "home, pre-grasp, grasp, home: 3 chained 7-DoF segments",
             lambda i: planner.through_waypoints([W[i % n], W[(i + 1) % n], W[(i + 2) % n], W[i % n]])),
    ]


def servo_items(psm: PSM, n_inputs: int, seed: int) -> list[Item]:
    """Controller steps inside closed-loop runs toward random reachable targets (warm starts as in use).

    Every 500 steps the target jumps to a new random point, so transients (many active constraints)
    and steady tracking both appear in the sample. Counts: OSQP iterations; -1 marks a DLS fallback.
    """
    from servo import make_controller
    from servo.config import MPCConfig, ServoConfig
    from servo.types import ServoTarget

    rng = np.random.default_rng(seed)
    lo = psm.cartesian_lower.copy()
    lo[psm.insertion_index] = 0.08
    goals = [ServoTarget.position(psm.fk(q)[:3, 3]) for q in rng.uniform(lo * 0.5, psm.upper * 0.5, (64, 6))]

    def make(kind: str, horizon: int) -> Item:
        ctrl = make_controller(kind, ServoConfig(mpc=MPCConfig(horizon=horizon)), psm)  # type: ignore[arg-type]
        ctrl.reset(psm.q_home)
        item = Item(f"{kind}_step" + (f"_n{horizon}" if kind == "mpc" else ""),
                    f"{kind.upper()} control step incl. safety filter" + (f", N={horizon}" if kind == "mpc" else ""),
                    lambda i: None, count_name="osqp_iterations" if kind == "mpc" else None)

        def call(i: int) -> None:
            cmd = ctrl.step(goals[(i // 500) % len(goals)])
            if kind == "mpc":
                item.counts.append(cmd.iterations if cmd.source.value == "mpc" else -1)

        item.call = call
        return item

    return [make("mpc", 10), make("mpc", 20), make("dls", 10)]


def grasp_items(seed: int, n_cases: int = 400) -> list[Item]:
    """One grasp plan per call, each on a new random needle with a reachable grasp, from home.

    Count: NLP iterations; -1 marks a plan that came from the grid fallback.
    """
    from experiments.bench.grasp import scenarios
    from planner.grasp.plan import GraspPlanner, PlanSolver

    planner = GraspPlanner()
    cases = scenarios(planner, n_cases, seed)
    item = Item("grasp_plan", "grasp optimisation (NLP, warm-started), random reachable needle",
                lambda i: None, unit="ms", count_name="nlp_iterations", max_n=200)

    def call(i: int) -> None:
        c = cases[i % len(cases)]
        plan = planner.plan(c.T_rc_needle, c.needle)
        item.counts.append(plan.iterations if plan.solver is PlanSolver.NLP else -1)

    item.call = call
    return [item]


# Every item, in the order they are timed (targets are checked against this before anything is built).
ITEM_NAMES = ("fk_numpy", "fk_casadi", "fk_pinocchio", "jacobian_numpy", "jacobian_pinocchio", "analytic_ik",
              "dls_ik", "ruckig_7dof", "ruckig_path_3step", "mpc_step_n10", "mpc_step_n20", "dls_step",
              "control_step", "grasp_plan", "perception_640x480", "perception_1280x1024",
              "marker_detection_640x480", "triangulation_3pts", "kf_step", "sim_step", "stereo_render_640x480",
              "whole_trial")
QUICK_FRAMES, FULL_FRAMES = 25, 100  # rendered 25 Hz frames: 1 s (--quick) or the 4 s sequence
QUICK_RENDERS, FULL_RENDERS = 10, 50  # timed sim stereo renders (~0.1-0.3 s each on llvmpipe)
QUICK_MIL_FRAMES = 6  # --quick: MIL's 6 boxes take ~0.3-0.8 s per frame on this machine
QUICK_COMPARE_STEPS, FULL_COMPARE_STEPS = 300, 2500  # 500 Hz ticks of the MPC-vs-DLS comparison (0.6 s, 5 s)


def _entry(cfg: BenchConfig, item: Item, samples: np.ndarray) -> dict[str, Any]:
    entry: dict[str, Any] = {
        "what": item.what,
        "median": float(np.median(samples)),
        "p99": float(np.percentile(samples, 99)),
        "n": int(samples.size),
        "unit": item.unit,
        "target": None,
        "pass": None,
    }
    target = cfg.targets.get(item.name)
    if target is not None:
        to_target = UNIT_SCALE[target.unit] / UNIT_SCALE[item.unit]
        entry["target"] = target.as_json()
        entry["pass"] = bool(entry["median"] * to_target <= target.median_max
                             and entry["p99"] * to_target <= target.p99_max)
    if item.count_name:
        c = np.array(item.counts[-samples.size:])
        ok = c[c >= 0]
        entry["count"] = {"name": item.count_name, "median": float(np.median(ok)) if ok.size else None,
                          "p99": float(np.percentile(ok, 99)) if ok.size else None,
                          "max": int(c.max()), "failures": int((c < 0).sum())}
    if item.extra is not None:
        entry.update(item.extra(samples))
    return entry


def run(cfg: BenchConfig, out: Path, quick: bool) -> dict[str, Any]:
    from experiments.bench_control import control_step_item, controller_comparison
    from experiments.bench_estimation import detection_item, kf_item, perception_items, triangulation_item
    from experiments.bench_simulator import simulator_items
    from experiments.bench_tracker import tracker_comparison
    from experiments.bench_trial import whole_trial

    unknown = sorted(set(cfg.targets) - set(ITEM_NAMES))
    if unknown:
        from planner.errors import ConfigError

        raise ConfigError(f"targets.{unknown[0]}", unknown[0], f"one of {sorted(ITEM_NAMES)}")
    t_start = time.perf_counter()
    repeats = cfg.quick_repeats if quick else cfg.repeats
    warmup = min(cfg.warmup, repeats) if quick else cfg.warmup
    n_frames = QUICK_FRAMES if quick else FULL_FRAMES
    psm = PSM.default()
    n_inputs = max(repeats, 16)
    # Built group by group, just before they are timed (the simulator's world lives only for its items).
    groups = [
        lambda: planner_items(psm, n_inputs=n_inputs, seed=cfg.seed),
        lambda: servo_items(psm, repeats, cfg.seed),
        lambda: [control_step_item(psm, repeats)],
        lambda: grasp_items(cfg.seed, 20 if quick else 400),
        lambda: perception_items(cfg.seed, n_frames),
        lambda: [detection_item(cfg.seed, n_frames), triangulation_item(cfg.seed, n_inputs),
                 kf_item(cfg.seed, repeats)],
        lambda: simulator_items(QUICK_RENDERS if quick else FULL_RENDERS),
    ]
    results: dict[str, Any] = {}
    for build_group in groups:
        for item in build_group():
            item.counts.clear()
            try:
                samples = time_item(item, repeats, warmup)
            finally:
                if item.finish is not None:
                    item.finish()
            results[item.name] = _entry(cfg, item, samples)
            print(_row(item.name, results[item.name]), flush=True)
    comparisons = {
        "marker_tracker": tracker_comparison(cfg.seed, n_frames, QUICK_MIL_FRAMES if quick else n_frames),
        "mpc_vs_dls": controller_comparison(psm, QUICK_COMPARE_STEPS if quick else FULL_COMPARE_STEPS),
    }
    print("\n".join(_comparison_lines(comparisons)), flush=True)
    results["whole_trial"] = whole_trial(out, quick)
    wt = results["whole_trial"]
    print(f"{'whole_trial':20s} wall {wt['median']:.1f} s  sim {wt['sim_time_s']:.2f} s  real-time factor "
          f"{wt['real_time_factor']:.2f}  n 1{'  (SMOKE RUN)' if quick else ''}", flush=True)
    missing = set(ITEM_NAMES) ^ set(results)
    if missing:
        raise RuntimeError(f"bench items out of sync with ITEM_NAMES: {sorted(missing)}")
    paper = load_paper_reference()
    report = {"items": results, "comparisons": comparisons,
              "paper": {"tracking_fps": paper["tracking_fps"], "task_time_s": paper["task_time_s"],
                        "source": "configs/paper_reference.yaml (D'Ettorre et al., ISMR 2018, real dVRK)"},
              "machine": machine_info(), "versions": versions(), "git_commit": git_commit(),
              "opencv_threads": _cv2_threads(),  # small-window cv2 calls are slower with more threads
              "quick": quick, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "bench_wall_time_s": time.perf_counter() - t_start}
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / BENCH_FILE, report)
    return report


def _cv2_threads() -> int:
    import cv2

    return int(cv2.getNumThreads())


def _row(name: str, e: dict[str, Any]) -> str:
    t = e["target"]
    verdict = "" if t is None else f"{_target_text(t)}: {'pass' if e['pass'] else 'MISS'}"
    count = f"  {e['count']['name']} median {e['count']['median']}" if "count" in e else ""
    u = e["unit"]
    return f"{name:20s} median {e['median']:9.2f} {u}  p99 {e['p99']:9.2f} {u}  n {e['n']}  {verdict}{count}"


def _target_text(t: dict[str, Any]) -> str:
    parts = [f"median <= {t['median_max']:g}"] if t["median_max"] is not None else []
    parts += [f"p99 <= {t['p99_max']:g}"] if t["p99_max"] is not None else []
    return " and ".join(parts) + f" {t['unit']}"


def markdown_table(report: dict[str, Any]) -> str:
    m = report["machine"]
    lines = [
        f"Measured by `needle-pickup bench` on {m['cpu']} ({m['cores']} cores), commit "
        f"`{report['git_commit'][:12]}`, {report['date'][:10]}. One process, after warm-up, per call.",
        "",
        "| item | what | median | p99 | target | |",
        "|---|---|---|---|---|---|",
    ]
    for name, e in report["items"].items():
        t = e["target"]
        target = "" if t is None else _target_text(t)
        verdict = "" if t is None else ("pass" if e["pass"] else "**miss**")
        extra = f" ({e['count']['name']}: median {e['count']['median']:g})" if "count" in e else ""
        lines.append(f"| `{name}` | {e['what']}{extra} | {e['median']:.2f} {e['unit']} | {e['p99']:.2f} {e['unit']} "
                     f"| {target} | {verdict} |")
    lines += _paper_lines(report)
    lines += _comparison_lines(report.get("comparisons"))
    return "\n".join(lines)


def _paper_lines(report: dict[str, Any]) -> list[str]:
    """Our perception rate and whole-trial task time beside the paper's 8 fps and 8 s."""
    paper = report.get("paper")
    if paper is None:
        paper = load_paper_reference()
    items = report["items"]
    perc, trial = items.get("perception_640x480"), items.get("whole_trial")
    ours_rate = "not measured"
    if perc is not None:
        ours_rate = (f"**{1.0 / (perc['median'] / UNIT_SCALE[perc['unit']]):.0f} Hz** (640x480 stereo pair -> "
                     f"filtered pose, median {perc['median']:.2f} {perc['unit']}, one core)")
    ours_task = "not measured"
    if trial is not None:
        task = trial.get("task_time_s")
        smoke = " (SMOKE RUN: `--quick`, not a measurement)" if trial.get("smoke_run") else ""
        ours_task = (f"**{task:.1f} s**" if isinstance(task, int | float) else "no task time (task not completed)")
        ours_task += (f" in one trial ({trial.get('outcome')}), sim; the trial took {trial['median']:.1f} s wall for "
                      f"{trial['sim_time_s']:.1f} s sim (real-time factor {trial['real_time_factor']:.2f}){smoke}")
    return ["", "Beside the paper (D'Ettorre et al., real dVRK; `configs/paper_reference.yaml`):", "",
            "| | paper | ours |", "|---|---|---|",
            f"| needle tracking rate | **{paper['tracking_fps']:g} fps** (STRUCK, 25 fps stream) | {ours_rate} |",
            f"| task time (end of following to grasp) | **{paper['task_time_s']:g} s** | {ours_task} |"]


def _comparison_lines(c: dict[str, Any] | None) -> list[str]:
    if c is None:
        return []
    out = ["", "Side by side on the same inputs (`comparisons` in bench.json):", ""]
    mt = c["marker_tracker"]
    for name, label in (("ours", "our marker tracker (pipeline, stereo pair)"), ("mil", "OpenCV TrackerMIL (6 boxes)")):
        r = mt[name]
        if not r.get("available", True):
            out.append(f"- {label}: not available ({r['reason']})")
            continue
        err = r["centroid_error_px"]
        err_text = ("no views found" if err is None
                    else f"centroid error median {err['median']:.2f} px, p95 {err['p95']:.2f} px")
        out.append(f"- {label}: {r['frame_ms']['median']:.2f} ms per frame median, {err_text}, "
                   f"{r['lost_views']}/{r['views']} views lost")
    for name in ("mpc", "dls"):
        s, cl = c["mpc_vs_dls"]["same_states"][name], c["mpc_vs_dls"]["closed_loop"][name]
        out.append(f"- {name.upper()} at 500 Hz: step {s['step_ms']['median']:.3f} ms median (p99 "
                   f"{s['step_ms']['p99']:.3f} ms) on the same states; closed-loop tip error median "
                   f"{cl['tip_error_mm']['median']:.2f} mm (max {cl['tip_error_mm']['max']:.2f} mm), same target path")
    return out


def update_readme(readme: Path, report: dict[str, Any]) -> None:
    text = readme.read_text()
    start, end = text.find(README_START), text.find(README_END)
    if start < 0 or end < start:
        from planner.errors import ConfigError

        raise ConfigError(str(readme), None, f"a README with {README_START} ... {README_END} markers")
    new = text[: start + len(README_START)] + "\n" + markdown_table(report) + "\n" + text[end:]
    readme.write_text(new)
