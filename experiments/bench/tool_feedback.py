"""Bench item of the tool feedback (issue 15; docs/tool-feedback.md): the per-camera-frame cost of
`experiments.trial.tool_feedback.ToolFeedback.on_frame` on MuJoCo renders with the tool's bands painted.

The scene: configs/sim_bench_dvrk_tool.yaml (the dVRK gap, ~3 mm at the tool, the camera faults of
sim_gap.yaml; the renders of the tool-feedback ablation), reset with episode seed 0, the PSM moved by
``move_jp`` round the joint vectors of tests/experiments/test_tool_bands_on_renders.py (every band in both
images at rest; on the way some may leave the view or face away), the assistant holding the needle still.
Rendered once, before timing: every delivered frame, and the joint history the control loop had recorded
when it arrived (`ToolFeedback.on_tick`, every tick, is part of the control step, not of the frame).

The rig and the calibration are the sim's TRUE ones (a shortcut for timing, as
`experiments.bench.estimation.mujoco_sequence`: the trial's calibrated ones cost the same per frame), so
the filter corrects the kinematic gap only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import EstimationConfig, ToolConfig
from estimation.tool_correction import ToolCorrectionStatus
from experiments.bench.item import Item, no_call
from experiments.trial.tool_feedback import HISTORY_S, JointHistory, ToolFeedback
from planner.kinematics import PSM
from planner.psm_params import PSMParams
from sim_bridge.interfaces import StereoFrame

Array = NDArray[np.float64]

SIM_CONFIG = "sim_bench_dvrk_tool.yaml"
EPISODE_SEED = 0
# Joint vectors [rad, rad, m, rad, rad, rad] with every band in both images (as
# tests/experiments/test_tool_bands_on_renders.py's QS), visited in turn; ~0.6-0.8 s per move_jp.
PATH_Q = ((0.0, 0.0, 0.14, 0.0, 0.0, 0.0), (0.05, 0.0, 0.14, 0.8, 0.3, -0.3), (0.1, -0.08, 0.15, 1.5, 0.5, 0.2),
          (-0.05, -0.05, 0.145, 2.5, -0.3, 0.4))
SETTLE_S = 0.5  # [s] at the first joint vector before the camera streams (the first frame at rest)


@dataclass(frozen=True, eq=False)
class ToolSequence:
    """Delivered stereo frames (RGB) of the moving tool, each with the joint history at its delivery.

    Attributes:
        rig: the sim's TRUE stereo rig.
        T_rc_ee: the TRUE calibration (the left camera's optical frame ``ee`` in ``rc``).
        params: the kinematic config (nominal FK, the bands' model).
        period_s: the control period [s].
        frames: the frames, in delivery order (their `t` is the capture time).
        histories: per frame, the measured joints recorded up to its delivery (read-only by use).
    """

    rig: StereoRig
    T_rc_ee: Array
    params: PSMParams
    period_s: float
    frames: tuple[StereoFrame, ...]
    histories: tuple[JointHistory, ...]


@lru_cache(maxsize=2)
def tool_sequence(n_frames: int) -> ToolSequence:
    """`n_frames` delivered frames of the scene of the module docstring (rendered once per size)."""
    from experiments.estimation_accuracy import true_rig
    from planner.frames import inverse
    from sim_bridge.config import load_sim_config
    from sim_bridge.world import SimWorld

    cfg = load_sim_config(SIM_CONFIG)
    frames: list[StereoFrame] = []
    histories: list[JointHistory] = []
    with SimWorld(cfg) as world:
        world.reset(episode_seed=EPISODE_SEED)
        arm, camera, gt = world.arm, world.camera, world.ground_truth
        camera.set_streaming(False)
        arm.move_jp(np.array(PATH_Q[0]))
        while arm.is_busy():
            world.tick()
        world.run_for(SETTLE_S)
        T_rc_ee = inverse(gt.T_world_rc()) @ gt.T_world_camera("left")
        ticks: list[tuple[float, Array]] = []  # (time, measured joints) of every tick since streaming
        kept = round(HISTORY_S / world.period) + 1  # the ticks a JointHistory keeps
        camera.set_streaming(True)
        target, last_index = 0, -1
        while len(frames) < n_frames:
            if not arm.is_busy():
                target = (target + 1) % len(PATH_Q)
                arm.move_jp(np.array(PATH_Q[target]))
            world.tick()
            ticks.append((world.time, arm.measured_js().position.copy()))
            frame = camera.latest()
            if frame is None or frame.index == last_index:
                continue
            last_index = frame.index
            history = JointHistory(world.period)
            for t, q in ticks[-kept:]:
                history.record(t, q)
            frames.append(frame)
            histories.append(history)
        period = world.period
        params = world.params
    return ToolSequence(true_rig(cfg), T_rc_ee, params, period, tuple(frames), tuple(histories))


def _tool_config(base: EstimationConfig) -> ToolConfig:
    if base.tool is None:
        raise RuntimeError("internal: configs/estimation.yaml has no 'tool' section")
    return dataclasses.replace(base.tool, detector=dataclasses.replace(base.tool.detector, colour_order="rgb"))


def tool_feedback_item(n_frames: int) -> Item:
    """`ToolFeedback.on_frame` per delivered frame: the frame's joints from the history, nominal FK of the
    bands, the filter's prediction, the band detector (windows round the prediction) and the lumped-error
    update, then the pipeline's corrected ``T_rc_ee``. Stateful, from the first frame on (no warm-up), so
    the p99 includes the first frames' larger steps. Count: features used per frame; -1 marks a frame whose
    correction was refused as implausible (the task would hold)."""
    from estimation.needle import NeedleModel
    from estimation.pipeline import NeedlePipeline

    seq = tool_sequence(n_frames)
    base = EstimationConfig.from_yaml()
    tool_cfg = _tool_config(base)
    pipe_cfg = dataclasses.replace(base, detector=dataclasses.replace(base.detector, colour_order="rgb"))
    psm = PSM(seq.params)
    n = len(seq.frames)
    statuses: list[str] = []
    feedback: list[ToolFeedback] = []

    def start() -> None:
        # The pipeline only receives the corrected T_rc_ee here (the item times the tool feedback alone).
        pipeline = NeedlePipeline(seq.rig, NeedleModel.from_yaml(), pipe_cfg, T_rc_ee=seq.T_rc_ee)
        feedback[:] = [ToolFeedback(psm, seq.rig, tool_cfg, seq.T_rc_ee, pipeline, seq.period_s)]

    start()
    item = Item("tool_feedback_frame_640x480", "tool feedback per MuJoCo stereo frame (640x480, bands painted): "
                "nominal FK, prediction, band detection, lumped-error update", no_call, unit="ms",
                count_name="features_used", max_n=n, warmup_n=0)

    def call(i: int) -> None:
        k = i % n
        if k == 0 and i > 0:  # wrapped around: the filter's time cannot go back
            start()
        tool = feedback[0]
        tool.history = seq.histories[k]  # the joints the control loop recorded until this frame arrived
        c = tool.on_frame(seq.frames[k])
        statuses.append(c.status.value)
        item.counts.append(-1 if c.status is ToolCorrectionStatus.IMPLAUSIBLE else c.features_used)

    def extra(samples: NDArray[np.float64]) -> dict[str, Any]:
        timed = statuses[-samples.size:]
        tool = feedback[0]
        last = tool.last
        return {"frames": len(timed), "frames_updated": timed.count(ToolCorrectionStatus.UPDATED.value),
                "statuses": {s: timed.count(s) for s in sorted(set(timed))},
                "filter_counters": tool.filter.counters.as_dict(),
                "detector_counters": tool.detector.counters.as_dict(),
                "final_correction_at_pivot_mm": float(np.linalg.norm(last.displacement_at(last.pivot_ee)) * 1e3),
                "final_correction_deg": float(np.degrees(last.rotation_rad)), "sim_config": SIM_CONFIG}

    item.call, item.extra = call, extra
    return item
