"""Compute on the sim clock (experiments/trial/compute.py): perception, planning and control latencies.

Known answers on fakes: the real `PickupTask` (DLS controller) on a perfect arm and a scripted needle, so
every transition time is exact; and the episode's loop with the fakes of test_episode.py.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from estimation.state import NeedleEstimate, TrackerCounters, TrackStatus
from experiments.trial.compute import ComputeConfig, ComputeLatency, PerceptionQueue, compute_record
from experiments.trial.episode import Episode
from experiments.trial.timeline import task_time
from planner.frames import inverse, transform
from planner.kinematics import PSM
from servo import make_controller
from servo.config import ServoConfig
from servo.task import PickupTask, TaskConfig, TaskState
from sim_bridge.interfaces import StereoFrame
from tests.experiments.test_episode import FRAME_EVERY_TICKS, PERIOD_S, Assistant, Camera, Clock, Pipeline, Task

# ----------------------------------------------------------------------------------- a scripted world


class PerfectArm:
    """The measured joints are the last command (a perfect servo)."""

    def __init__(self, q0: np.ndarray) -> None:
        self.q = q0.copy()
        self.jaw_angle = 0.0
        self.jaw = SimpleNamespace(measured_js=lambda: SimpleNamespace(position=np.array([self.jaw_angle])),
                                   servo_jp=self._jaw)

    def _jaw(self, a: float) -> None:
        self.jaw_angle = float(a)

    def measured_js(self) -> Any:
        return SimpleNamespace(position=self.q.copy())

    def servo_jp(self, q: np.ndarray) -> None:
        self.q = np.array(q, dtype=float)


class ScriptedNeedle:
    """A still, TRACKING needle 25 mm below the home tip (the follow target is where the arm is); once
    the jaw is closed it moves with the commanded tip, so the lift check passes."""

    def __init__(self, psm: PSM, arm: PerfectArm, T_rc_ee: np.ndarray) -> None:
        self.psm, self.arm, self.T_rc_ee = psm, arm, T_rc_ee
        T_tip = psm.fk(psm.q_home)
        self.T_rc_needle = transform(np.eye(3), T_tip[:3, 3] - np.array([0.0, 0.0, 0.025]))
        self.T_tip_needle: np.ndarray | None = None
        self.processed: list[float] = []

    def process(self, left: np.ndarray, right: np.ndarray, t: float) -> NeedleEstimate:
        self.processed.append(t)
        T_tip = self.psm.fk(self.arm.q)
        if self.arm.jaw_angle < 0.0:  # closed on the needle
            if self.T_tip_needle is None:
                self.T_tip_needle = inverse(T_tip) @ self.T_rc_needle
            self.T_rc_needle = T_tip @ self.T_tip_needle
        T_ee_needle = inverse(self.T_rc_ee) @ self.T_rc_needle
        return NeedleEstimate(t, TrackStatus.TRACKING, True, T_ee_needle, None, None, None, None, (), None, 0,
                              TrackerCounters())


class FixedPlanner:
    def __init__(self, q: np.ndarray) -> None:
        self.q, self.q_pregrasp = q, q - np.array([0.0, 0.0, 0.005, 0.0, 0.0, 0.0])
        self.calls = 0

    def plan(self, T_rc_needle: np.ndarray, q_current: np.ndarray) -> FixedPlanner:
        self.calls += 1
        return self


def scripted_episode(compute: ComputeConfig) -> tuple[Episode, PickupTask, ScriptedNeedle]:
    psm = PSM.default()
    clock = Clock()
    arm = PerfectArm(psm.q_home)
    T_rc_ws, T_ws_ee = np.eye(4), transform(np.eye(3), np.array([0.0, 0.0, 0.1]))
    needle = ScriptedNeedle(psm, arm, T_rc_ws @ T_ws_ee)
    planner = FixedPlanner(psm.q_home + np.array([0.02, -0.01, 0.01, 0.0, 0.0, 0.0]))
    # Durations off the 2 ms tick grid: no transition time sits on a floating-point tie (t - t0 == duration).
    cfg = TaskConfig(jaw_settle_s=0.3003, lift_min_duration_s=1.5011, lift_hold_s=1.0007)
    task = PickupTask(psm, make_controller("dls", ServoConfig(control_rate_hz=1 / PERIOD_S), psm), planner,
                      T_rc_ws, T_ws_ee, cfg)
    ep = Episode(arm, Camera(clock), clock, needle, task, Assistant([]), 20.0,  # type: ignore[arg-type]
                 compute=ComputeLatency.from_config(compute, PERIOD_S))
    return ep, task, needle


def _times(task: PickupTask) -> dict[str, float]:
    return {f"{tr.source.value}->{tr.target.value}": tr.t for tr in task.transitions}


def _task_time(task: PickupTask) -> float:
    tt = task_time([(tr.t, tr.source.value, tr.target.value, tr.reason) for tr in task.transitions])
    assert tt is not None
    return tt


# ----------------------------------------------------------------------------------- tests


def test_the_task_time_grows_by_exactly_the_planning_latency() -> None:
    off = ComputeConfig()
    ep0, task0, _ = scripted_episode(off)
    assert ep0.run().reason == "home with a verified grasp"
    for planning_s, ticks in ((0.010, 5), (0.01175, 6)):  # 11.75 ms is ready on the 6th tick (12 ms)
        ep, task, _ = scripted_episode(ComputeConfig(enabled=True, perception_s=0.0, planning_s=planning_s,
                                                     control_s=0.0))
        assert ep.run().reason == "home with a verified grasp"
        t0, t = _times(task0), _times(task)
        assert t["follow->plan"] == pytest.approx(t0["follow->plan"], abs=1e-12)  # the same until PLAN
        # The plan is ready `ticks` ticks later; every later transition is shifted by exactly that.
        for k in ("plan->pregrasp", "pregrasp->grasp", "grasp->close", "close->verify", "verify->return"):
            assert t[k] - t0[k] == pytest.approx(ticks * PERIOD_S, abs=1e-9), k
        assert _task_time(task) - _task_time(task0) == pytest.approx(ticks * PERIOD_S, abs=1e-9)


def test_the_planner_runs_once_and_the_arm_holds_while_the_plan_is_not_ready() -> None:
    ep, task, _ = scripted_episode(ComputeConfig(enabled=True, perception_s=0.0, planning_s=0.02, control_s=0.0))
    ep.start()
    held: list[np.ndarray] = []
    while ep.step():
        if task.state is TaskState.PLAN:
            held.append(ep.arm.q.copy())  # type: ignore[attr-defined]
    assert task.grasp_planner.calls == 1  # type: ignore[attr-defined]
    # The tick that entered PLAN, then 20 ms / 2 ms = 10 ticks waiting for the plan (without latency: 1).
    assert len(held) == 11
    assert max(float(np.abs(q - held[0]).max()) for q in held) < 1e-9  # at rest: the setpoint held


def test_estimates_reach_the_task_no_earlier_than_capture_plus_the_perception_latency() -> None:
    latency = 0.005  # 2.5 ticks: ready on the 3rd tick after delivery
    clock = Clock()
    task, pipeline = Task({60: TaskState.DONE}, []), Pipeline()
    ep = Episode(SimpleNamespace(measured_js=lambda: SimpleNamespace(position=np.zeros(6)), servo_jp=lambda q: None,
                                 jaw=SimpleNamespace(measured_js=lambda: SimpleNamespace(position=np.zeros(1)),
                                                     servo_jp=lambda a: None)),
                 Camera(clock), clock, pipeline, task, Assistant([]), 10.0,  # type: ignore[arg-type]
                 compute=ComputeLatency(perception_s=latency))
    ep.run()
    for k, est in enumerate(task.estimates):
        t = k * PERIOD_S
        if est is None:
            assert t < latency
            continue
        assert est.t + latency <= t + 1e-12  # never before capture + latency
        newest = math.floor((t - latency + 1e-12) / (FRAME_EVERY_TICKS * PERIOD_S)) * FRAME_EVERY_TICKS * PERIOD_S
        assert est.t == pytest.approx(newest)  # and the newest one that is ready
    assert task.estimates[2] is None  # frame 0 (captured at 0) is ready at 5 ms: the tick at 6 ms
    assert task.estimates[3].t == 0.0


def test_perception_is_one_worker_so_frames_wait_for_the_previous_one() -> None:
    q = PerceptionQueue(0.012)  # slower than the 8 ms frame period of the fake camera
    img = np.zeros((1, 1, 3), np.uint8)
    done: list[tuple[float, int]] = []
    for tick in range(40):
        t = tick * PERIOD_S
        if tick % FRAME_EVERY_TICKS == 0:
            q.submit(StereoFrame(img, img, t, tick // FRAME_EVERY_TICKS), t)
        done += [(t, f.index) for f in q.ready(t)]
    # Frame k is done at 12 (k + 1) ms, first seen on the tick at or after it.
    assert done == [(pytest.approx(0.012 * (k + 1)), k) for k in range(6)]


def test_a_control_latency_of_one_tick_streams_each_command_one_tick_late() -> None:
    cfg = ComputeConfig(enabled=True, perception_s=0.0, planning_s=0.0, control_s=0.002)
    assert ComputeLatency.from_config(cfg, PERIOD_S).control_delay_ticks == 1
    assert ComputeLatency.from_config(ComputeConfig(enabled=True), PERIOD_S).control_delay_ticks == 0  # 0.21 ms
    from tests.experiments.test_episode import Arm

    clock, arm = Clock(), Arm()
    ep = Episode(arm, Camera(clock), clock, Pipeline(), Task({6: TaskState.DONE}, []), Assistant([]), 10.0,  # type: ignore[arg-type]
                 compute=ComputeLatency.from_config(cfg, PERIOD_S))
    ep.run()
    # The fake task commands q = t; the arm gets the start joints (0) first, then each command a tick late.
    np.testing.assert_allclose([q[0] for q in arm.q], [0.0, *(np.arange(5) * PERIOD_S)])
    assert arm.jaw_angles[0] == pytest.approx(0.7)  # the measured jaw held until the first command


def test_disabled_compute_is_no_latency_and_the_record_says_so() -> None:
    assert ComputeLatency.from_config(ComputeConfig(), PERIOD_S) == ComputeLatency()
    assert ComputeLatency.from_config(None, PERIOD_S) == ComputeLatency()
    rec = compute_record(ComputeConfig(), PERIOD_S)
    assert rec == {"enabled": False, "perception_s": 0.00373, "planning_s": 0.01175, "control_s": 0.00021,
                   "control_delay_ticks": 0}


def test_the_scripted_episode_with_latency_is_deterministic() -> None:
    cfg = ComputeConfig(enabled=True, perception_s=0.005, planning_s=0.01175, control_s=0.004)
    runs = []
    for _ in range(2):
        ep, task, needle = scripted_episode(cfg)
        ep.run()
        runs.append(([(tr.t, tr.source, tr.target, tr.reason) for tr in task.transitions], needle.processed,
                     ep.arm.q.tolist()))  # type: ignore[attr-defined]
    assert runs[0] == runs[1]
    assert runs[0][0][-1][2] is TaskState.DONE
