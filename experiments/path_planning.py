"""The paper's Table I in the simulator: 15 repetitions of the three-step grasping path under the reality gap.

Each repetition starts from a reset world (arm at home) and drives the paper's path home -> pre-grasp ->
grasp to one "ideal position" of Table I (/rc frame, home orientation, analytic IK as in the dry run). The
path is a chain of rest-to-rest Ruckig segments (`planner.trajectory.TrajectoryPlanner`) sampled at the
control rate and streamed to the sim arm's joint servos with ``servo_jp``; then the last sample is held for
`settle_s` and the tip is read:

- *nominal*: FK of the MEASURED joints, what the dVRK reports and what the paper's "/rc position" column is;
- *true*: the simulator's tool tip (ground truth, scoring only): the nominal reading plus the reality gap.

Row 5 of the paper's table has x = -107/-108 mm where every other row lies within -17..+4 mm, probably a
typo for -10.8 mm. It is run AS PRINTED (it is reachable, see the report) and, when
`row5_typo_check` is on, once more at x = -10.8 mm as an extra, separately labelled repetition that is kept
out of the Table I statistics.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

import sim_bridge  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from experiments.config import as_dict
from experiments.environment import environment
from experiments.paper import Table1, grasp_path_poses, load_paper_reference
from experiments.report import write_report
from experiments.results import SUMMARY_FILE, TrialLog, write_config, write_json
from experiments.runner import RunOptions
from experiments.stats import printable, stats
from planner.errors import ConfigError, PlannerError
from planner.ik import analytic_ik
from planner.kinematics import PSM
from planner.schema import Bool, Float, Int, Str, config_dataclass
from planner.trajectory import MotionLimits, TrajectoryPlanner
from sim_bridge.config import load_sim_config
from sim_bridge.world import SimWorld

Array = NDArray[np.float64]

TABLE_FILE = "table1.md"
# The probable typo of Table I row 5 (1-based): x = -108.0 mm read as -10.8 mm.
ROW5_INDEX = 4
ROW5_TYPO_X_M = -0.0108


@config_dataclass
class PathPlanningConfig:
    job: Literal["path_planning"]
    seed: Int = Field(0, ge=0, le=2**31 - 1)  # the path is deterministic; kept for the CLI
    trials: Int = Field(15, ge=1, le=10_000)  # repetition i drives to Table I row i % 15
    sim_config: Str = "sim_gap.yaml"
    pregrasp_backoff_m: Float = Field(0.010, ge=0.0, le=0.05)
    jaw_open_rad: Float = Field(1.047, ge=-0.698, le=1.396)
    # Hold the grasp sample this long before reading the tip [s]: ~10 time constants of the 20 Hz servos.
    settle_s: Float = Field(0.5, ge=0.0, le=10.0)
    row5_typo_check: Bool = True
    # "parked": the needle and the assistant's grasper wait out of reach (as in calibration mode), so the
    # tool meets nothing and the figure is the servo's and the gap's alone; "in_hand": the bench as is, where
    # the open jaws can hit the sim's needle (Table I's positions were the paper's needle, not ours).
    needle: Literal["parked", "in_hand"] = "parked"


def target_for(table: Table1, index: int, trials: int) -> tuple[int, str, Array]:
    """(Table I row 0-based, variant, ideal position [m]) of repetition `index`; index == trials is the
    extra row-5 typo check."""
    if index == trials:
        p = table.ideal[ROW5_INDEX].copy()
        p[0] = ROW5_TYPO_X_M
        return ROW5_INDEX, "row5_x_typo_check", p
    row = index % len(table.ideal)
    return row, "as_printed", table.ideal[row].copy()


def run_repetition(world: SimWorld, psm: PSM, planner: TrajectoryPlanner, cfg: PathPlanningConfig, index: int,
                   row: int, variant: str, p_ideal: Array, table: Table1) -> dict[str, Any]:
    """One path home -> pre-grasp -> grasp from a reset world; the JSON record."""
    wall0 = time.perf_counter()
    # The episode seed draws the reality gap's random parts per repetition (docs/reality-gap.md, "Presets"),
    # as a pick-up trial's; nothing else here is random (no camera).
    world.reset(episode_seed=cfg.seed * 100_003 + index)
    if cfg.needle == "parked":
        world.calibration_session()  # parks the needle and grasper until the next reset
    gt, arm = world.ground_truth, world.arm
    R_home = psm.fk(psm.q_home)[:3, :3]
    record: dict[str, Any] = {
        "trial": index, "table1_row": row + 1, "variant": variant,
        "ideal_rc_mm": (p_ideal * 1e3).tolist(),
        "paper_reached_rc_mm": (table.reached[row] * 1e3).tolist(),
        "paper_error_mm": float(table.error[row] * 1e3),
    }
    try:
        T_pre, T_grasp = grasp_path_poses(R_home, p_ideal, cfg.pregrasp_backoff_m)  # as in the dry run
        q_grasp = analytic_ik(psm, T_grasp)
        q_pre = analytic_ik(psm, T_pre)
    except PlannerError as exc:  # unreachable: recorded, not dropped
        record.update(reachable=False, error=f"{type(exc).__name__}: {exc}", wall_time_s=time.perf_counter() - wall0)
        return record
    q0 = arm.measured_js().position
    jaw0 = float(arm.jaw.measured_js().position[0])
    waypoints = [np.append(q0, jaw0), np.append(q_pre, cfg.jaw_open_rad), np.append(q_grasp, cfg.jaw_open_rad)]
    traj = planner.through_waypoints(waypoints)
    samples = traj.sample(world.cfg.physics.control_rate)
    track = 0.0  # largest |FK(measured) - FK(commanded)| along the path [m]
    for q in samples.q:
        arm.servo_jp(q[:6])
        arm.jaw.servo_jp(float(q[6]))
        world.tick()
        track = max(track, float(np.linalg.norm(arm.measured_cp().T_rc_tip[:3, 3] - psm.fk(q[:6])[:3, 3])))
    nominal_end = arm.measured_cp().T_rc_tip[:3, 3]
    true_end = gt.T_rc_tip()[:3, 3]
    for _ in range(round(cfg.settle_s * world.cfg.physics.control_rate)):
        arm.servo_jp(samples.q[-1, :6])  # hold the grasp sample (streamed, as the servo loop would)
        arm.jaw.servo_jp(float(samples.q[-1, 6]))
        world.tick()
    q_meas = arm.measured_js().position
    nominal = arm.measured_cp().T_rc_tip[:3, 3]
    true = gt.T_rc_tip()[:3, 3]
    record.update({
        "reachable": True,
        "q_grasp": q_grasp.tolist(),
        "reached_nominal_rc_mm": (nominal * 1e3).tolist(),
        "reached_true_rc_mm": (true * 1e3).tolist(),
        "nominal_error_mm": float(np.linalg.norm(nominal - p_ideal) * 1e3),
        "true_error_mm": float(np.linalg.norm(true - p_ideal) * 1e3),
        "true_error_rc_mm": ((true - p_ideal) * 1e3).tolist(),
        "nominal_error_at_path_end_mm": float(np.linalg.norm(nominal_end - p_ideal) * 1e3),
        "true_error_at_path_end_mm": float(np.linalg.norm(true_end - p_ideal) * 1e3),
        "max_path_tracking_error_mm": track * 1e3,
        "joint_error_after_settle": (q_meas - q_grasp).tolist(),
        "jaw_needle_contacts_after_settle": list(gt.jaw_needle_contacts()),
        "path_duration_s": traj.duration,
        "segment_durations_s": traj.segment_durations.tolist(),
        "gap": arm.gap_state().to_json(),  # the reality gap's parts at the grasp sample (sim_bridge.gap_model)
        "error": None,
        "wall_time_s": time.perf_counter() - wall0,
    })
    return record


def table_rows(records: list[dict[str, Any]]) -> list[str]:
    """Table I as markdown: the paper's row beside ours, one line per repetition."""
    def xyz(v: list[float] | None) -> str:
        return "n/a" if v is None else "(" + ", ".join(f"{x:.1f}" for x in v) + ")"

    def num(v: float | None, digits: int = 2) -> str:
        return "n/a" if v is None else f"{v:.{digits}f}"

    def sci(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.1e}"

    lines = ["| rep | row | ideal /rc [mm] | paper reached /rc [mm] | paper error [mm] | ours: FK of measured joints "
             "[mm] | error [mm] | ours: true tip [mm] | true error [mm] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(records, key=lambda r: r["trial"]):
        tag = f"{r['table1_row']}" + (" (x typo check)" if r["variant"] != "as_printed" else "")
        lines.append(f"| {r['trial'] + 1} | {tag} | {xyz(r['ideal_rc_mm'])} | {xyz(r['paper_reached_rc_mm'])} | "
                     f"{num(r['paper_error_mm'], 1)} | {xyz(r.get('reached_nominal_rc_mm'))} | "
                     f"{sci(r.get('nominal_error_mm'))} | {xyz(r.get('reached_true_rc_mm'))} | "
                     f"{num(r.get('true_error_mm'))} |")
    return lines


def summarise(records: list[dict[str, Any]], table: Table1, cfg: PathPlanningConfig) -> dict[str, Any]:
    main = [r for r in records if r["variant"] == "as_printed"]
    ok = [r for r in main if r.get("reachable")]
    extra = [r for r in records if r["variant"] != "as_printed"]
    no5 = [r for r in ok if r["table1_row"] != ROW5_INDEX + 1]
    paper_no5 = np.delete(table.error, ROW5_INDEX) * 1e3
    return {
        "n_trials": len(main),
        "n_reachable": len(ok),
        "unreachable": [{"trial": r["trial"], "row": r["table1_row"], "error": r.get("error")} for r in main
                        if not r.get("reachable")],
        "paper_error_mm": {"mean": table.mean_error * 1e3, "max": float(table.error.max() * 1e3)},
        # What the paper measured: ideal vs FK of the measured joints (servo accuracy).
        "nominal_error_mm": stats([r["nominal_error_mm"] for r in ok]),
        # What a real tip would be off by: ideal vs the simulator's true tip (servo + reality gap).
        "true_error_mm": stats([r["true_error_mm"] for r in ok]),
        "true_error_per_axis_mm": {a: {"mean": float(np.mean([abs(r["true_error_rc_mm"][k]) for r in ok])),
                                       "max": float(np.max([abs(r["true_error_rc_mm"][k]) for r in ok]))}
                                   for k, a in enumerate("xyz")} if ok else {},
        "true_error_at_path_end_mm": stats([r["true_error_at_path_end_mm"] for r in ok]),
        "max_path_tracking_error_mm": stats([r["max_path_tracking_error_mm"] for r in ok]),
        "path_duration_s": stats([r["path_duration_s"] for r in ok]),
        "without_row5": {"true_error_mm": stats([r["true_error_mm"] for r in no5]),
                         "paper_error_mm_mean": float(paper_no5.mean())},
        "row5_typo_check": [{"ideal_rc_mm": r["ideal_rc_mm"], "true_error_mm": r.get("true_error_mm"),
                             "nominal_error_mm": r.get("nominal_error_mm"), "reachable": r.get("reachable")}
                            for r in extra],
        "note": ("row 5 is run as printed (x = -108 mm) and counted; the typo check at x = -10.8 mm is not "
                 "counted in the statistics"),
        "sim_config": cfg.sim_config,
        "needle": cfg.needle,
        "config": as_dict(cfg),
        "environment": environment(),
    }


def write_table(path: Path, records: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    n, t = summary["nominal_error_mm"], summary["true_error_mm"]
    p = summary["paper_error_mm"]

    def f(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.3g}"

    lines = [f"# Table I: path planning evaluation ({summary['n_trials']} repetitions, {summary['sim_config']}, "
             f"needle {summary['needle']})", "",
             *table_rows(records), "",
             "| error [mm] | mean | max |", "|---|---|---|",
             f"| paper (FK of measured joints, real dVRK) | {f(p['mean'])} | {f(p['max'])} |",
             f"| ours, FK of measured joints (what the paper measured) | {f(n['mean'])} | {f(n['max'])} |",
             f"| ours, true tip (servo + reality gap) | {f(t['mean'])} | {f(t['max'])} |", "",
             f"Note: {summary['note']}.", ""]
    path.write_text("\n".join(lines))


def run(cfg: PathPlanningConfig, out: Path, options: RunOptions) -> dict[str, Any]:
    table = Table1.load()
    sim_cfg = load_sim_config(cfg.sim_config)
    log = TrialLog(out, options.resume)
    write_config(out, as_dict(cfg))
    indices = list(range(cfg.trials)) + ([cfg.trials] if cfg.row5_typo_check else [])
    todo = [i for i in indices if i not in log.done]
    if todo:
        with SimWorld(sim_cfg) as world:
            psm = PSM(world.params)
            planner = TrajectoryPlanner(MotionLimits.for_psm(psm))
            for i in todo:
                row, variant, p = target_for(table, i, cfg.trials)
                record = run_repetition(world, psm, planner, cfg, i, row, variant, p, table)
                log.append(record)
                if record["reachable"]:
                    print(f"rep {i + 1:3d}/{len(indices)}  row {row + 1:2d} {variant:18s} nominal error "
                          f"{record['nominal_error_mm']:.2e} mm  true error {record['true_error_mm']:.3f} mm  "
                          f"(paper {record['paper_error_mm']:.1f} mm)  path {record['path_duration_s']:.2f} s",
                          flush=True)
                else:
                    print(f"rep {i + 1:3d}/{len(indices)}  row {row + 1:2d} UNREACHABLE: {record['error']}", flush=True)
    if not log.records:
        raise ConfigError("trials", cfg.trials, ">= 1 repetition recorded")
    summary = summarise(log.records, table, cfg)
    write_json(out / SUMMARY_FILE, summary)
    write_table(out / TABLE_FILE, log.records, summary)
    write_report(out, {k: v for k, v in summary.items() if k not in ("config", "environment")}, log.records,
                 as_dict(cfg), load_paper_reference(), summary.get("environment") or environment())
    return printable({k: v for k, v in summary.items() if k not in ("config", "environment")})
