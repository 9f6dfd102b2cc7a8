"""Bench item `whole_trial`: one whole simulated pick-up trial, wall time against sim time.

Runs `experiments.trial.run` (in this process: one local worker) on configs/default.yaml (the README's
main job) into ``OUT/whole_trial`` and reads its record from ``trials.jsonl``: only ``wall_time_s`` (the
trial itself: estimation, planning, control and physics; the world build and calibration come before
it), ``sim_time_s`` and, for the README's comparison with the paper, ``task_time_s`` and ``outcome`` if
present. One trial (n = 1): a trial is tens of seconds, dominated by rendering and physics.

With ``--quick`` the trial is a SMOKE RUN, not a measurement: 3 board views, the ground-truth
registration shortcut, a 1 s time budget and no picture (marked ``smoke_run`` in bench.json).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
TRIAL_CONFIG = REPO / "configs" / "default.yaml"
# --quick: Zhang's minimum of 3 views, no touching, 1 s of sim time (the needle still wanders then).
QUICK_STEREO_VIEWS = 3
QUICK_TIME_BUDGET_S = 1.0  # the schema's minimum (TrialConfig.time_budget_s range)


def whole_trial(out: Path, quick: bool) -> dict[str, Any]:
    """The `whole_trial` entry of bench.json (items schema, n = 1, plus the trial's own figures)."""
    from experiments import trial
    from experiments.config import build, read_yaml
    from experiments.runner import RunOptions

    # No GIF: drawing the overlays is the harness's cost, not the trial's (the picture comes after the record).
    cfg = dataclasses.replace(build(trial.TrialConfig, read_yaml(TRIAL_CONFIG)), video_trials=0)
    if quick:
        cfg = dataclasses.replace(
            cfg, time_budget_s=QUICK_TIME_BUDGET_S, picture=False,
            calibration=dataclasses.replace(cfg.calibration, stereo_views=QUICK_STEREO_VIEWS,
                                            registration="ground_truth"))
    out_dir = out / "whole_trial"
    t0 = time.perf_counter()
    trial.run(cfg, out_dir, RunOptions(resume=False, workers=1, backend="local"))
    total_s = time.perf_counter() - t0
    lines = (out_dir / "trials.jsonl").read_text().splitlines()
    record = json.loads(lines[-1])
    wall, sim = float(record["wall_time_s"]), float(record["sim_time_s"])
    return {
        "what": "one whole pick-up trial (configs/default.yaml): wall time of the trial record",
        "median": wall, "p99": wall, "n": 1, "unit": "s", "target": None, "pass": None,
        "sim_time_s": sim, "real_time_factor": sim / wall if wall > 0.0 else None,
        "wall_time_incl_setup_s": total_s,  # + world build and calibration
        "task_time_s": record.get("task_time_s"), "outcome": record.get("outcome"),
        "smoke_run": quick,
        "overrides": ({"video_trials": 0, "time_budget_s": QUICK_TIME_BUDGET_S, "picture": False,
                       "calibration.stereo_views": QUICK_STEREO_VIEWS, "calibration.registration": "ground_truth"}
                      if quick else {"video_trials": 0}),
    }
