"""The `pickup_trial` job: build the world, calibrate once, run the trials through the runner, summarise.

Data flow (docs/architecture.md), with no ground truth anywhere in the loop:

1. `SimWorld` renders stereo pairs at the camera rate and steps physics at the control rate.
2. Calibration from pixels (`experiments.calibration.calibrate`), once per run, in this process: the
   stereo rig from rendered boards, ``T_ws_ee`` from the extrinsic board, ``T_rc_ws`` from touched board
   corners recorded by nominal FK of the measured joints. Ground truth only plays the human.
3. Each trial (`pickup.run_trial`) is a closed-loop `Episode` (camera -> `NeedlePipeline` -> `PickupTask`
   -> arm) watched by the ground-truth scorer and the loggers, and gives a `TrialRecord`.
4. One JSON line per trial (``trials.jsonl``, fsynced as each finishes), ``summary.json``, the report,
   and a picture ``trial_XXX.png`` (and a GIF for the first ``video_trials``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sim_bridge  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from experiments.calibration import Calibration, calibrate
from experiments.config import as_dict
from experiments.environment import environment
from experiments.paper import load_paper_reference
from experiments.report import write_report
from experiments.results import ENVIRONMENT_FILE, SUMMARY_FILE, TrialLog, write_config, write_json
from experiments.runner import Progress, RunOptions, execute
from experiments.stats import printable
from experiments.trial.config import TrialConfig
from experiments.trial.pickup import TrialSetup, run_trial
from experiments.trial.picture import fmt, plot_trial
from experiments.trial.record import base_record, record_key
from experiments.trial.sim import arm_command_rules, prepare_sim
from experiments.trial.summary import controllers_of, summarise
from planner.grasp.plan import GraspPlanner
from sim_bridge.config import SimConfig
from sim_bridge.world import SimWorld


@dataclass(frozen=True)
class PickupWorkerSpec:
    """What a worker process builds once (its own simulator) to run pick-up trials (picklable)."""

    cfg: TrialConfig
    sim_cfg: SimConfig
    cal: Calibration
    out: Path

    def build(self) -> PickupWorker:
        return PickupWorker(self.cfg, self.sim_cfg, self.cal, self.out)


class PickupWorker:
    """A simulator, grasp planner and estimator settings, reused trial after trial (reset each time)."""

    def __init__(self, cfg: TrialConfig, sim_cfg: SimConfig, cal: Calibration, out: Path,
                 world: SimWorld | None = None) -> None:
        self.cfg, self.out = cfg, out
        model = NeedleModel.from_yaml()
        est_config = EstimationConfig.from_yaml()
        # The simulator hands RGB images (sim_bridge.interfaces.StereoFrame); estimation.yaml assumes BGR.
        tool = est_config.tool
        est_config = dataclasses.replace(
            est_config, detector=dataclasses.replace(est_config.detector, colour_order="rgb"),
            features=cfg.needle_features,
            tool=None if tool is None else dataclasses.replace(
                tool, detector=dataclasses.replace(tool.detector, colour_order="rgb")))
        self._own_world = world is None
        world = world if world is not None else SimWorld(sim_cfg, arm_command_rules(sim_cfg, cfg.servo.safety))
        self.setup = TrialSetup(world, cal, GraspPlanner.from_config(), model, est_config)

    def run(self, key: tuple[int, str]) -> dict[str, Any]:
        index, controller = key
        suffix = "" if self.cfg.controller != "both" else f"_{controller}"
        video = self.out / f"trial_{index:03d}{suffix}.gif" if index < self.cfg.video_trials else None
        result = run_trial(self.setup, self.cfg, index, controller, video)
        if self.cfg.picture:
            plot_trial(self.out / f"trial_{index:03d}{suffix}.png", result.record, result.trace,
                       result.estimate_errors, result.tool_samples)
        return result.record.to_json()

    def close(self) -> None:
        if self._own_world:
            self.setup.world.close()


def _describe(record: dict[str, Any]) -> str:
    return (f"trial {record['trial']} {record.get('controller', '')}: {record['outcome']}, "
            f"state {record.get('final_state', 'n/a')}, task time {fmt(record.get('task_time_s'))} s, "
            f"tip error {fmt(record.get('tip_error_mm'))} mm, wall {fmt(record.get('wall_time_s'))} s"
            f" ({str(record.get('end_reason', ''))[:70]})")


def run(cfg: TrialConfig, out: Path, options: RunOptions) -> dict[str, Any]:
    """The `pickup_trial` job: `cfg.trials` trials (per controller) in the simulator of `cfg.sim_config`."""
    return run_on(cfg, prepare_sim(cfg), out, options)


def run_on(cfg: TrialConfig, sim_cfg: SimConfig, out: Path, options: RunOptions,
           perturb: Callable[[Calibration], Calibration] | None = None) -> dict[str, Any]:
    """The trials of `cfg` in the simulator `sim_cfg` (checked with `prepare_sim`'s rules by the caller);
    `perturb`, if given, alters the calibration the pipeline uses (the robustness sweep's calibration
    error), never the simulator."""
    log = TrialLog(out, options.resume, key=record_key)
    write_config(out, as_dict(cfg))
    keys = [(i, c) for i in range(cfg.trials) for c in controllers_of(cfg) if (i, c) not in log.done]
    progress = Progress(cfg.trials * len(controllers_of(cfg)), len(log.records), _describe)
    if keys:
        # Calibrate once, in this process; every worker uses the same calibration (as one would on the robot).
        with SimWorld(sim_cfg) as world:
            cal = calibrate(world, cfg.calibration, cfg.seed)
            if perturb is not None:
                cal = perturb(cal)
            print("calibration: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                              for k, v in cal.report.items()), flush=True)
        # The trials' worlds are their own: their arm refuses what the servo's rules refuse (`arm_command_rules`),
        # where the calibration's operator jogs the tool with the joint rules only.
        execute(PickupWorkerSpec(cfg, sim_cfg, cal, out), keys, base_record, log, options, progress)
    summary = summarise(log.records, cfg)
    write_json(out / SUMMARY_FILE, summary)
    env = environment()
    write_json(out / ENVIRONMENT_FILE, env)
    write_report(out, summary, log.records, as_dict(cfg), load_paper_reference(), env)
    return printable(summary)
