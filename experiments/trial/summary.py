"""The summary of a run of pick-up trials (``summary.json``), from the records alone.

The `report` command rebuilds it the same way from ``trials.jsonl``, so it takes the records as the JSON
objects they are on disk (`TrialRecord.to_json`, or the runner's error records).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from experiments.stats import stats
from experiments.trial.config import TrialConfig
from experiments.trial.suture import SutureReadyChecks
from sim_bridge.grasp_eval import GraspOutcome

_CHECKS = tuple(f.name for f in dataclasses.fields(SutureReadyChecks))

# The per-trial servo metrics (`experiments.servo_metrics`) the summary aggregates over trials: the counts
# are summed over trials, every other one gets its mean, median, min and max (over trials that have it).
SERVO_COUNTS = ("limit_violations", "clamps", "filter_interventions", "fallbacks")
SERVO_KEYS = ("tracking_rms_mm", "settle_time_s", *SERVO_COUNTS,
              "peak_joint_speed_frac", "peak_joint_jerk_frac", "p99_joint_jerk_frac",
              "servo_peak_joint_jerk_frac", "servo_p99_joint_jerk_frac", "filter_peak_joint_jerk_frac",
              "law_peak_joint_jerk_frac", "brake_peak_joint_jerk_frac", "solved_peak_joint_jerk_frac",
              "constraint_activity", "qp_active_share", "osqp_solved_share",
              "time_to_grasp_s", "time_to_grasp_after_present_s")


def _stats(v: list[float]) -> dict[str, float | None]:
    if not v:
        return {"mean": None, "median": None, "min": None, "max": None}
    return {"mean": float(np.mean(v)), "median": float(np.median(v)), "min": float(np.min(v)),
            "max": float(np.max(v))}


def servo_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The ablation's servo figures over trials: totals of the counts (`SERVO_COUNTS`, and of the steps
    with each kind of filter event), mean, median, min and max of each other per-trial metric, the trials
    with a fallback, and the solve-time percentiles
    (median of the per-trial medians, max of the p99s) [ms]."""
    blocks = [r["servo"] for r in records if isinstance(r.get("servo"), dict)]
    out: dict[str, Any] = {}
    for key in SERVO_KEYS:
        v = [b[key] for b in blocks if b.get(key) is not None]
        out[key] = int(sum(v)) if key in SERVO_COUNTS else _stats(v)
    out["trials_with_fallback"] = sum(bool(b.get("fallbacks")) for b in blocks)
    kinds = sorted({k for b in blocks for k in (b.get("filter_event_steps") or {})})
    out["filter_event_steps"] = {k: int(sum((b.get("filter_event_steps") or {}).get(k, 0) for b in blocks))
                                 for k in kinds}
    med = [b["solve_time_ms"]["median"] for b in blocks if b.get("solve_time_ms", {}).get("median") is not None]
    p99 = [b["solve_time_ms"]["p99"] for b in blocks if b.get("solve_time_ms", {}).get("p99") is not None]
    out["solve_time_ms"] = {"median": float(np.median(med)) if med else None,
                            "p99": float(np.max(p99)) if p99 else None}
    return out


def outcome_summary(records: list[dict[str, Any]], controller: str) -> dict[str, Any]:
    """The issue's summary block for one controller's trials."""
    n = len(records)
    counts = {o.value: sum(r["outcome"] == o.value for r in records) for o in GraspOutcome}
    tips = [r["tip_error_ws_mm"] for r in records if r.get("tip_error_ws_mm") is not None]
    tip_norm = [r["tip_error_mm"] for r in records if r.get("tip_error_mm") is not None]
    per_axis = {}
    for k, name in enumerate("xyz"):
        v = [abs(e[k]) for e in tips]
        per_axis[name] = {"mean": float(np.mean(v)) if v else None, "max": float(np.max(v)) if v else None}
    tt = [r["task_time_s"] for r in records if r.get("task_time_s") is not None]
    n_ready = sum(r.get("suture_ready") is True for r in records)
    return {
        "n_trials": n,
        "n_success": counts["success"],
        "n_miss": counts["miss"],
        "n_fail": counts["fail"],
        "n_held_elsewhere": counts["held_elsewhere"],
        "n_no_grasp": counts["no_grasp"],
        "n_error": sum(r["outcome"] == "error" for r in records),
        # Suture-ready (docs/scoring.md): every check held. A record without the field (a run from before
        # the score, or one that raised outside the trial) is not suture-ready.
        "n_suture_ready": n_ready,
        "suture_ready_rate": n_ready / n if n else None,
        # How many trials failed each check (a trial may fail several).
        "suture_ready_failed": {name: sum(isinstance(r.get("suture_ready_checks"), dict)
                                          and not r["suture_ready_checks"].get(name) for r in records)
                                for name in _CHECKS},
        "n_task_completed": sum(bool(r.get("task_completed")) for r in records),
        # Held by ground truth, yet the task's own (vision) check did not confirm it: false alarms of VERIFY.
        "n_held_not_verified": sum(bool(r.get("held")) and not r.get("task_completed") for r in records),
        "success_rate": counts["success"] / n if n else None,
        "tip_error_mm": {**stats(tip_norm), "per_axis": per_axis},
        "task_time_s": {"mean": float(np.mean(tt)) if tt else None, "max": float(np.max(tt)) if tt else None},
        **tracking_rates(records),
        "wall_time_s": {"mean": float(np.mean([r.get("wall_time_s", 0.0) for r in records])) if n else None},
        "controller": controller,
        "servo": servo_summary(records),
    }


def tracking_rates(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Estimates per second of sim time over the trials (the paper tracked at 8 fps): ``tracking_fps``
    counts frames with a MEASURED pose (a measurement accepted that frame), ``coasted_fps`` those the
    filter only predicted, ``lost_fps`` those with no track, ``frame_fps`` every processed frame (the
    camera's rate minus dropped frames). Records without the per-status counts (older runs) are left
    out of all four; None when no record has them."""
    blocks = [(r["estimation_error_tracking"], r.get("sim_time_s", 0.0)) for r in records
              if isinstance(r.get("estimation_error_tracking"), dict)
              and "frames_measured" in r["estimation_error_tracking"]]
    sim_time = sum(t for _b, t in blocks)
    keys = {"tracking_fps": "frames_measured", "coasted_fps": "frames_coasted", "lost_fps": "frames_lost",
            "frame_fps": "frames"}
    return {name: (sum(b.get(key, 0) for b, _t in blocks) / sim_time if sim_time > 0 else None)
            for name, key in keys.items()}


def controllers_of(cfg: TrialConfig) -> tuple[str, ...]:
    """The controllers a run compares: one, or both for the ablation."""
    return ("mpc", "dls") if cfg.controller == "both" else (cfg.controller,)


def shortcuts(cfg: TrialConfig) -> list[str]:
    """The ground-truth shortcuts `cfg` takes, in words (none on the paper's protocol)."""
    out = []
    if cfg.calibration.registration == "ground_truth":
        out.append("T_rc_ws = TRUE value from the simulator (no touch registration)")
    return out


def summarise(records: list[dict[str, Any]], cfg: TrialConfig) -> dict[str, Any]:
    """summary.json from the trial records alone (the `report` command rebuilds it the same way)."""
    records = sorted(records, key=lambda r: (r["trial"], r.get("controller", "")))
    names = controllers_of(cfg)
    blocks = {c: outcome_summary([r for r in records if r.get("controller") == c], c) for c in names}
    cal = next((r["calibration"] for r in records if isinstance(r.get("calibration"), dict)), {})
    head = blocks[names[0]] if len(names) == 1 else {"n_trials": len(records), "controller": "both"}
    summary: dict[str, Any] = {**head}
    if len(names) > 1:
        summary["controllers"] = blocks
    summary["calibration"] = {k: v for k, v in cal.items() if isinstance(v, int | float | str)}
    summary["shortcuts"] = shortcuts(cfg)
    return summary
