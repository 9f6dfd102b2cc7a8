"""The closed loop of one pick-up trial: camera -> `NeedlePipeline` -> `PickupTask` -> arm, tick by tick.

The episode sees the world only as the robot would: the arm (`ArmInterface`, measured joints in,
``servo_jp`` out), the stereo endoscope (`CameraInterface`) and the clock (`ClockInterface`), plus the
scripted assistant that plays the human (`AssistantScript`: it moves the needle, holds it still, and lets
go when the task enters VERIFY, so the lift tests a grasp held by friction; with `task.grasp_moving` its
hand moves until the PSM's jaws have closed, then holds still, as a hand-off does). No ground truth reaches it.

Everything else a trial does (scoring on ground truth, the picture's arrays, the GIF, the streamed
setpoints) is an `EpisodeObserver`: the episode calls each observer's hooks at fixed points of `step`
and never reads anything back from them.
"""

from __future__ import annotations

import traceback
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from estimation.pipeline import NeedlePipeline
from estimation.state import NeedleEstimate
from experiments.assistant import AssistantScript
from experiments.trial.compute import ComputeLatency, PerceptionQueue
from experiments.trial.tool_feedback import ToolFeedback
from servo.task import TERMINAL, PickupTask, TaskOutput, TaskState
from sim_bridge.interfaces import ArmInterface, CameraInterface, ClockInterface, StereoFrame


class EpisodeObserver:
    """Hooks of `Episode.step`, in the order they are called within a tick; each default does nothing.

    Observers belong to the harness and may read ground truth; the episode never does.
    """

    def on_frame(self, frame: StereoFrame, estimate: NeedleEstimate, state: TaskState) -> None:
        """A new stereo frame and the pipeline's estimate of it; `state` is the task's before this tick."""

    def on_transition(self, t: float, source: TaskState, target: TaskState) -> None:
        """The task changed state this tick (at sim time `t` [s]); the assistant has already reacted."""

    def on_step(self, t: float, state: TaskState) -> None:
        """After the task's step, every tick, including the one the episode ends on."""

    def on_tick(self, t: float, out: TaskOutput) -> None:
        """`out` was streamed to the arm and the world advanced by one control period to `t` [s]."""


@dataclass(frozen=True)
class EpisodeEnd:
    """Why the episode ended: the task's last reason, the time budget, or an exception (`error` holds
    its type, message and traceback; the trial's outcome is then `error`, docs/scoring.md)."""

    reason: str
    error: str | None = None


class Episode:
    """One closed-loop trial from the task's start to a terminal state or the time budget.

    Call `start` once, then `step` until it returns False (or `run` for both); `end` then says why.
    """

    def __init__(self, arm: ArmInterface, camera: CameraInterface, clock: ClockInterface,
                 pipeline: NeedlePipeline, task: PickupTask, assistant: AssistantScript, time_budget_s: float,
                 observers: Sequence[EpisodeObserver] = (), compute: ComputeLatency | None = None,
                 tool: ToolFeedback | None = None) -> None:
        self.arm, self.camera, self.clock = arm, camera, clock
        self.tool = tool  # `servo.tool_feedback`: the tool's bands correct the pipeline's T_rc_ee each frame
        self.pipeline, self.task, self.assistant = pipeline, task, assistant
        self.time_budget_s = time_budget_s
        self.observers = tuple(observers)
        self.estimate: NeedleEstimate | None = None  # the latest estimate (the task keeps using it between frames)
        self.end: EpisodeEnd | None = None
        self._frame_index = -1
        self._state = task.state
        # Compute on the sim clock (experiments/trial/compute.py): all latencies 0 unless the config enables them.
        self.compute = compute or ComputeLatency()
        self._perception = PerceptionQueue(self.compute.perception_s)
        self.task.planning_latency_s = self.compute.planning_s
        self._commands: deque[TaskOutput] = deque()  # computed, not yet streamed (control latency)

    def start(self) -> None:
        """The assistant starts its script and the task starts from the measured joints and jaw."""
        t = self.clock.now()
        self.assistant.start(t)
        q0, jaw0 = self.arm.measured_js().position, float(self.arm.jaw.measured_js().position[0])
        self.task.start(t, q0, jaw0)
        self._state = self.task.state
        # Until the first command is computed the arm holds where it is.
        self._commands.extend(TaskOutput(t, self._state, q0, jaw0, "hold")
                              for _ in range(self.compute.control_delay_ticks))

    def step(self) -> bool:
        """One control tick; False once the episode has ended (nothing is streamed on that tick)."""
        if self.end is not None:
            return False
        t = self.clock.now()
        self.assistant.update(t)
        if self.tool is not None:
            self.tool.on_tick(t, self.arm.measured_js().position)
        frame = self.camera.latest()
        if frame is not None and frame.index != self._frame_index:
            self._frame_index = frame.index
            self._perception.submit(frame, t)
        for frame in self._perception.ready(t):  # with no perception latency: the frame just delivered
            if self.tool is not None:  # first the correction, so that this frame's estimate is mapped with it
                self.tool.on_frame(frame)
                self.task.set_camera_calibration(self.tool.pipeline.T_rc_ee)  # FOLLOW and VERIFY map through it
            self.estimate = self.pipeline.process(frame.left, frame.right, frame.t)
            for o in self.observers:
                o.on_frame(frame, self.estimate, self.task.state)
        # A correction refused as implausible withholds the estimate: the task holds (docs/tool-feedback.md).
        out = self.task.step(t, None if self.tool is not None and self.tool.refused else self.estimate)
        if out.reacquire:  # the task distrusts the track (a moving grasp abandoned on a jump): start over
            self.pipeline.reset()
            self.estimate = None
        state = self.task.state
        if state is not self._state:
            if state is TaskState.VERIFY:
                self.assistant.release(t)  # the lift must test the PSM's grasp, not the assistant's
            for o in self.observers:
                o.on_transition(t, self._state, state)
            self._state = state
        for o in self.observers:
            o.on_step(t, state)
        if state in TERMINAL:
            self.end = EpisodeEnd(self.task.transitions[-1].reason)
            return False
        if t >= self.time_budget_s:
            self.end = EpisodeEnd(f"trial time budget of {self.time_budget_s:g} s spent in state {state.value}")
            return False
        self._commands.append(out)
        sent = self._commands.popleft()  # `out` itself unless control latency delays it
        self.arm.servo_jp(sent.q)
        self.arm.jaw.servo_jp(sent.jaw)
        self.clock.tick()
        t_next = self.clock.now()
        for o in self.observers:
            o.on_tick(t_next, sent)
        return True

    def run(self) -> EpisodeEnd:
        """`start`, then `step` to the end. An exception in a step ends the episode with its error (the
        run of trials goes on, issue 7); one in `start` propagates."""
        self.start()
        try:
            while self.step():
                pass
        except Exception as exc:
            self.end = EpisodeEnd(f"exception: {type(exc).__name__}: {exc}",
                                  f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")
        assert self.end is not None
        return self.end
