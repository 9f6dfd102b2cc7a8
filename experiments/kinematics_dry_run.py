"""The kinematics dry run: the paper's three-step grasp path, planned and checked without a simulator.

For each trial, the target is one "ideal position" of the paper's Table I (RCM frame) with the home
orientation. Both IK methods solve the pre-grasp and grasp poses, Ruckig times the path home ->
pre-grasp -> grasp (jaw open) -> close jaw -> home under the dVRK limits, and FK along the sampled path
checks it. This proves the planning chain is consistent; it says nothing about physical accuracy, which
needs the simulator (issue 4) and the experiment configs (issue 7).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from experiments.config import as_dict
from experiments.paper import Table1, grasp_path_poses
from experiments.results import SUMMARY_FILE, TrialLog, write_config, write_json
from experiments.runner import RunOptions
from planner.ik import analytic_ik, dls_ik
from planner.kinematics import PSM
from planner.schema import Float, Int, config_dataclass
from planner.trajectory import JointTrajectory, MotionLimits, TrajectoryPlanner, TrajectorySamples


@config_dataclass
class DryRunConfig:
    job: Literal["kinematics_dry_run"]
    seed: Int = Field(0, ge=0, le=2**31 - 1)
    trials: Int = Field(15, ge=1, le=10_000)
    control_rate_hz: Float = Field(1000.0, ge=1.0, le=10_000.0)
    pregrasp_backoff_m: Float = Field(0.010, ge=0.0, le=0.05)
    jaw_open_rad: Float = Field(1.047, ge=-0.698, le=1.396)
    jaw_closed_rad: Float = Field(-0.349, ge=-0.698, le=1.396)
    dls_seed_noise_rad: Float = Field(0.1, ge=0.0, le=0.5)


def run_trial(psm: PSM, planner: TrajectoryPlanner, cfg: DryRunConfig, index: int, p_goal: np.ndarray,
              rng: np.random.Generator) -> tuple[dict[str, Any], np.ndarray, JointTrajectory, TrajectorySamples]:
    R_home = psm.fk(psm.q_home)[:3, :3]
    T_pre, T_grasp = grasp_path_poses(R_home, p_goal, cfg.pregrasp_backoff_m)

    t0 = time.perf_counter()
    q_grasp = analytic_ik(psm, T_grasp)
    q_pre = analytic_ik(psm, T_pre)
    t_analytic = (time.perf_counter() - t0) / 2

    noise = rng.uniform(-cfg.dls_seed_noise_rad, cfg.dls_seed_noise_rad, psm.n_joints)
    noise[psm.insertion_index] *= 0.1  # rad -> m at a 0.1 m lever
    seed = np.clip(psm.q_home + noise, psm.cartesian_lower, psm.upper)
    t0 = time.perf_counter()
    dls = dls_ik(psm, T_grasp, seed)
    t_dls = time.perf_counter() - t0
    dls.raise_if_failed(psm)

    home7 = np.append(psm.q_home, 0.0)
    pre7 = np.append(q_pre, cfg.jaw_open_rad)
    grasp_open = np.append(q_grasp, cfg.jaw_open_rad)
    grasp_closed = np.append(q_grasp, cfg.jaw_closed_rad)
    closed_home = np.append(psm.q_home, cfg.jaw_closed_rad)
    traj = planner.through_waypoints([home7, pre7, grasp_open, grasp_closed, closed_home])
    samples = traj.sample(cfg.control_rate_hz)
    tips = np.array([psm.fk(q[:6])[:3, 3] for q in samples.q])

    lim = planner.limits
    grasp_time = float(traj.segment_start_times[2])
    k_grasp = int(np.argmin(np.abs(samples.t - grasp_time)))
    record = {
        "trial": index,
        "table1_row": index % 15 + 1,
        "goal_rc_mm": (p_goal * 1000).round(3).tolist(),
        "q_grasp": q_grasp.tolist(),
        "analytic_vs_dls_max_joint_diff": float(np.abs(dls.q - q_grasp).max()),
        "dls_iterations": dls.iterations,
        "dls_status": dls.status.value,
        "tip_error_at_grasp_mm": float(np.linalg.norm(tips[k_grasp] - p_goal) * 1000),
        "path_duration_s": traj.duration,
        "segment_durations_s": traj.segment_durations.tolist(),
        "peak_velocity_fraction": float(np.max(np.abs(samples.qd) / lim.max_velocity)),
        "peak_acceleration_fraction": float(np.max(np.abs(samples.qdd) / lim.max_acceleration)),
        "min_insertion_m": float(samples.q[:, psm.insertion_index].min()),
        "samples": int(samples.t.size),
        "analytic_ik_s": t_analytic,
        "dls_ik_s": t_dls,
    }
    return record, tips, traj, samples


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    def stat(key: str) -> dict[str, float]:
        v = np.array([r[key] for r in records], dtype=float)
        return {"median": float(np.median(v)), "max": float(v.max()), "min": float(v.min())}

    return {
        "trials": len(records),
        "path_duration_s": stat("path_duration_s"),
        "tip_error_at_grasp_mm": stat("tip_error_at_grasp_mm"),
        "analytic_vs_dls_max_joint_diff": stat("analytic_vs_dls_max_joint_diff"),
        "dls_iterations": stat("dls_iterations"),
        "peak_velocity_fraction": stat("peak_velocity_fraction"),
        "min_insertion_m": stat("min_insertion_m"),
        "note": "nominal kinematics only (no simulator yet): errors are planning consistency, not accuracy",
    }


def plot(path: Path, tips_by_trial: dict[int, np.ndarray], goals: np.ndarray, psm: PSM,
         planner: TrajectoryPlanner, first_path: tuple[JointTrajectory, TrajectorySamples]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for tips in tips_by_trial.values():
        ax.plot(*(tips * 1000).T, lw=0.8)
    ax.scatter(*(goals * 1000).T, c="k", marker="x", label="Table I ideal positions")
    home = psm.fk(psm.q_home)[:3, 3] * 1000
    ax.scatter(*home, c="tab:orange", s=40, label="home")
    ax.set(xlabel="x_rc [mm]", ylabel="y_rc [mm]", zlabel="z_rc [mm]", title="Tool-tip paths in /rc")
    ax.legend(loc="upper left", fontsize=8)

    ax2 = fig.add_subplot(1, 2, 2)
    first = min(tips_by_trial)
    traj, s = first_path
    lim = planner.limits
    for i, name in enumerate(lim.names):
        ax2.plot(s.t, s.qd[:, i] / lim.max_velocity[i], label=name)
    for t0 in traj.segment_start_times[1:]:
        ax2.axvline(t0, c="grey", lw=0.5, ls="--")
    ax2.set(xlabel="t [s]", ylabel="joint velocity / dVRK limit", ylim=(-1.05, 1.05),
            title=f"Trial {first}: home, pre-grasp, grasp, close, home ({traj.duration:.2f} s)")
    ax2.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(cfg: DryRunConfig, out: Path, options: RunOptions) -> dict[str, Any]:
    psm = PSM.default()
    planner = TrajectoryPlanner(MotionLimits.for_psm(psm))
    goals = Table1.load().ideal
    log = TrialLog(out, options.resume)
    write_config(out, as_dict(cfg))
    tips_by_trial: dict[int, np.ndarray] = {}
    first_path: tuple[JointTrajectory, TrajectorySamples] | None = None
    for i in range(cfg.trials):
        rng = np.random.default_rng([cfg.seed, i])  # per-trial stream: resumed runs draw the same numbers
        if i in log.done:
            continue
        record, tips, traj, samples = run_trial(psm, planner, cfg, i, goals[i % len(goals)], rng)
        log.append(record)
        tips_by_trial[i] = tips
        if first_path is None:
            first_path = (traj, samples)
        print(f"trial {i + 1:3d}/{cfg.trials}  Table I row {record['table1_row']:2d}  "
              f"path {record['path_duration_s']:.2f} s  DLS {record['dls_iterations']:2d} it  "
              f"tip error at grasp {record['tip_error_at_grasp_mm']:.2e} mm", flush=True)
    summary = summarise(log.records)
    write_json(out / SUMMARY_FILE, summary)
    if tips_by_trial and first_path is not None:
        plot(out / "dry_run.png", tips_by_trial, goals, psm, planner, first_path)
    return summary
