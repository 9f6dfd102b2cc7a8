"""The trial's parts (experiments/trial/): the episode's loop with fakes, what it may import, the record's format."""

from __future__ import annotations

import ast
import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from experiments.assistant import AssistantConfig, AssistantScript
from experiments.trial.episode import Episode, EpisodeObserver
from experiments.trial.record import RECORD_FIELDS, PlanSummary, TrialRecord, base_record, record_key
from experiments.trial.suture import SutureReadyChecks, SutureReadyMeasures
from servo.task import TaskConfig, TaskOutput, TaskState, Transition
from sim_bridge.grasp_eval import GraspOutcome, HoldResult
from sim_bridge.interfaces import StereoFrame

REPO = Path(__file__).resolve().parents[2]
PERIOD_S = 0.002
FRAME_EVERY_TICKS = 4  # a 125 Hz fake camera at the 500 Hz control rate


class Clock:
    def __init__(self) -> None:
        self.ticks = 0

    @property
    def period(self) -> float:
        return PERIOD_S

    def now(self) -> float:
        return self.ticks * PERIOD_S

    def tick(self) -> None:
        self.ticks += 1


class Arm:
    """Measured joints for the task's start; records every streamed setpoint."""

    def __init__(self) -> None:
        self.q: list[np.ndarray] = []
        self.jaw_angles: list[float] = []
        self.jaw = SimpleNamespace(measured_js=lambda: SimpleNamespace(position=np.array([0.7])),
                                   servo_jp=self.jaw_angles.append)

    def measured_js(self) -> Any:
        return SimpleNamespace(position=np.zeros(6))

    def servo_jp(self, q: np.ndarray) -> None:
        self.q.append(np.array(q))


class Camera:
    """A new frame every FRAME_EVERY_TICKS ticks of `clock`, the same frame in between."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.image = np.zeros((4, 4, 3), np.uint8)

    def latest(self) -> StereoFrame:
        k = self.clock.ticks // FRAME_EVERY_TICKS
        return StereoFrame(self.image, self.image, k * FRAME_EVERY_TICKS * PERIOD_S, k)


class Pipeline:
    def __init__(self, fail_on_frame: int | None = None) -> None:
        self.processed: list[float] = []
        self.fail_on_frame = fail_on_frame

    def process(self, left: np.ndarray, right: np.ndarray, t: float) -> Any:
        if self.fail_on_frame is not None and len(self.processed) == self.fail_on_frame:
            raise ValueError("synthetic estimator failure")
        self.processed.append(t)
        return SimpleNamespace(t=t)

    def reset(self) -> None:
        self.processed.append(-1.0)  # a reset, in the order of the frames


class Task:
    """Enters `script[tick]` at that tick's step; HOME -> FOLLOW on `start`."""

    def __init__(self, script: dict[int, TaskState], events: list[tuple[Any, ...]],
                 config: TaskConfig | None = None) -> None:
        self.cfg = config or TaskConfig()
        self.state = TaskState.HOME
        self.transitions: list[Transition] = []
        self.script, self.events = script, events
        self.estimates: list[Any] = []
        self.reacquire_at: set[int] = set()  # ticks whose output asks the estimator to start over
        self._ticks = 0

    def _go(self, t: float, target: TaskState) -> None:
        self.transitions.append(Transition(t, self.state, target, f"to {target.value}"))
        self.state = target

    def start(self, t: float, q: np.ndarray, jaw: float) -> None:
        self.events.append(("task.start", t, jaw))
        self._go(t, TaskState.FOLLOW)

    def step(self, t: float, estimate: Any) -> TaskOutput:
        self.estimates.append(estimate)
        if self._ticks in self.script:
            self._go(t, self.script[self._ticks])
        reacquire = self._ticks in self.reacquire_at
        self._ticks += 1
        jaw = self.cfg.jaw_closed_rad if self.state is TaskState.CLOSE else -0.1  # closed once in CLOSE
        return TaskOutput(t, self.state, np.full(6, t), jaw, "servo", reacquire=reacquire)


class Assistant:
    def __init__(self, events: list[tuple[Any, ...]]) -> None:
        self.events = events
        self.updates = 0

    def start(self, t: float) -> None:
        self.events.append(("assistant.start", t))

    def update(self, t: float) -> None:
        self.updates += 1

    def release(self, t: float) -> None:
        self.events.append(("assistant.release", t))


class Recorder(EpisodeObserver):
    def __init__(self, events: list[tuple[Any, ...]]) -> None:
        self.events = events
        self.steps = 0
        self.ticks: list[float] = []
        self.frames: list[tuple[int, TaskState]] = []

    def on_frame(self, frame: StereoFrame, estimate: Any, state: TaskState) -> None:
        self.frames.append((frame.index, state))

    def on_transition(self, t: float, source: TaskState, target: TaskState) -> None:
        self.events.append(("on_transition", t, source, target))

    def on_step(self, t: float, state: TaskState) -> None:
        self.steps += 1

    def on_tick(self, t: float, out: TaskOutput) -> None:
        self.ticks.append(t)


def _episode(script: dict[int, TaskState], budget_s: float = 10.0, pipeline: Pipeline | None = None,
             config: TaskConfig | None = None) -> tuple[Episode, SimpleNamespace]:
    events: list[tuple[Any, ...]] = []
    clock = Clock()
    parts = SimpleNamespace(events=events, clock=clock, arm=Arm(), camera=Camera(clock),
                            pipeline=pipeline or Pipeline(), task=Task(script, events, config),
                            assistant=Assistant(events),
                            observer=Recorder(events))
    ep = Episode(parts.arm, parts.camera, clock, parts.pipeline, parts.task, parts.assistant,  # type: ignore[arg-type]
                 budget_s, [parts.observer])
    return ep, parts


def test_the_episode_streams_every_tick_until_the_task_ends() -> None:
    ep, p = _episode({3: TaskState.VERIFY, 6: TaskState.DONE})
    end = ep.run()
    assert end.reason == "to done"
    assert end.error is None
    # Ticks 0..5 stream a setpoint and advance the world; tick 6 (DONE) streams nothing.
    assert len(p.arm.q) == len(p.arm.jaw_angles) == 6 == p.clock.ticks
    np.testing.assert_allclose([q[0] for q in p.arm.q], np.arange(6) * PERIOD_S)
    assert p.observer.ticks == pytest.approx(list(np.arange(1, 7) * PERIOD_S))
    assert p.observer.steps == 7  # every tick, including the last
    assert p.assistant.updates == 7
    assert ep.step() is False
    assert p.clock.ticks == 6


def test_the_assistant_lets_go_as_verify_begins_then_the_observers_hear_of_it() -> None:
    ep, p = _episode({3: TaskState.VERIFY, 6: TaskState.DONE})
    ep.run()
    t3 = 3 * PERIOD_S
    assert p.events == [
        ("assistant.start", 0.0), ("task.start", 0.0, 0.7),
        ("assistant.release", t3), ("on_transition", t3, TaskState.FOLLOW, TaskState.VERIFY),
        ("on_transition", 6 * PERIOD_S, TaskState.VERIFY, TaskState.DONE),
    ]


def test_each_new_frame_is_estimated_once_and_the_latest_estimate_is_used_between_frames() -> None:
    ep, p = _episode({9: TaskState.DONE})
    ep.run()
    assert p.pipeline.processed == pytest.approx([0.0, FRAME_EVERY_TICKS * PERIOD_S, 2 * FRAME_EVERY_TICKS * PERIOD_S])
    assert [e.t for e in p.task.estimates] == pytest.approx([(k // FRAME_EVERY_TICKS) * FRAME_EVERY_TICKS * PERIOD_S
                                                           for k in range(10)])
    # Observers see each frame with the task's state before that tick's step.
    assert p.observer.frames == [(0, TaskState.FOLLOW), (1, TaskState.FOLLOW), (2, TaskState.FOLLOW)]


def test_a_task_that_distrusts_the_track_resets_the_estimator_and_waits_for_the_next_frame() -> None:
    ep, p = _episode({9: TaskState.DONE})
    p.task.reacquire_at = {5}
    ep.run()
    dt_frame = FRAME_EVERY_TICKS * PERIOD_S
    assert p.pipeline.processed == pytest.approx([0.0, dt_frame, -1.0, 2 * dt_frame])
    assert p.task.estimates[6:8] == [None, None]  # no estimate until frame 2
    assert p.task.estimates[8].t == pytest.approx(2 * dt_frame)


def test_the_time_budget_ends_the_episode_in_its_state() -> None:
    ep, p = _episode({}, budget_s=5 * PERIOD_S)
    end = ep.run()
    assert end.reason == f"trial time budget of {5 * PERIOD_S:g} s spent in state follow"
    assert len(p.arm.q) == 5  # ticks at t = 0 .. 4 periods; the one at the budget streams nothing


def test_an_exception_in_a_step_ends_the_episode_with_its_error() -> None:
    ep, p = _episode({}, pipeline=Pipeline(fail_on_frame=1))
    end = ep.run()
    assert end.reason == "exception: ValueError: synthetic estimator failure"
    assert end.error is not None
    assert "Traceback" in end.error
    assert "synthetic estimator failure" in end.error
    assert len(p.arm.q) == FRAME_EVERY_TICKS  # the ticks before the failing frame


def test_a_moving_hand_stops_when_it_feels_the_grip_and_only_then() -> None:
    """A hand-off: the wandering hand stops on the tick it feels the jaws grip the needle, not before; with
    no grip to feel (the paper's protocol) it wanders to its end."""
    gripped = {"now": False}
    g = Grasper()
    a = AssistantScript(g, AssistantConfig(wander_s=60.0), np.eye(4), 7,  # type: ignore[arg-type]
                        grip_felt=lambda: gripped["now"])
    a.start(0.0)
    a.update(1.0)
    assert g.calls == ["wander"]
    assert a.t_still is None
    gripped["now"] = True
    a.update(1.5)
    a.update(2.0)  # already still: nothing more
    assert g.calls == ["wander", "hold_still"]
    assert a.t_still == 1.5
    g2 = Grasper()
    b = AssistantScript(g2, AssistantConfig(wander_s=60.0), np.eye(4), 7)  # type: ignore[arg-type]
    b.start(0.0)
    b.update(1.5)
    assert g2.calls == ["wander"]
    assert b.t_still is None


def test_feel_grasp_stops_a_wandering_hand_and_leaves_a_still_one() -> None:
    g = Grasper()
    a = AssistantScript(g, AssistantConfig(wander_s=60.0), np.eye(4), 7)  # type: ignore[arg-type]
    a.start(0.0)
    a.feel_grasp(1.0)
    a.feel_grasp(1.5)  # already still: nothing more
    assert g.calls == ["wander", "hold_still"]
    assert a.t_still == 1.0


class Grasper:
    def __init__(self) -> None:
        self.calls: list[str] = []

    def wander(self, *args: Any) -> None:
        self.calls.append("wander")

    def hold_still(self) -> None:
        self.calls.append("hold_still")

    def release(self, t: float) -> None:
        self.calls.append(f"release {t}")


def test_the_assistant_script_stops_once_it_has_let_go() -> None:
    """Released mid-wander, the script never touches the grasper again (no late hold_still)."""
    g = Grasper()
    a = AssistantScript(g, AssistantConfig(wander_s=1.0), np.eye(4), 7)  # type: ignore[arg-type]
    a.start(0.0)
    a.release(0.5)
    a.update(2.0)
    assert g.calls == ["wander", "release 0.5"]
    assert (a.released_at, a.t_still) == (0.5, None)


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_the_episode_can_reach_no_ground_truth() -> None:
    """The closed loop imports only the robot's interfaces, the estimator, the task and the assistant: the
    ground truth, the grasp scoring and the simulated world are out of its reach."""
    mods = _imports(REPO / "experiments" / "trial" / "episode.py")
    assert mods <= {"__future__", "traceback", "collections", "collections.abc", "dataclasses", "estimation.pipeline",
                    "estimation.state", "experiments.assistant", "experiments.trial.compute", "servo.task",
                    "sim_bridge.interfaces", "experiments.trial.tool_feedback"}, mods
    # ... and so does its tool feedback (issue 15): the estimator, the kinematic model, the camera's frames.
    tool = _imports(REPO / "experiments" / "trial" / "tool_feedback.py")
    assert {m for m in tool if m.split(".")[0] in ("sim_bridge", "experiments")} <= {"sim_bridge.interfaces"}, tool


# The keys of a trials.jsonl line, in order: what report, robustness, --resume and old runs read.
FILE_FORMAT = (
    "trial", "outcome", "held", "suture_ready", "suture_ready_checks", "suture_ready_measures", "final_state",
    "task_completed", "true_needle_rise_ws_mm", "end_reason",
    "verify_measure", "task_time_s", "sim_time_s", "wall_time_s", "controller", "tip_error_mm", "tip_error_ws_mm",
    "jaws_to_wire_mm_at_close", "jaws_to_wire_mm_at_end", "grasp_arc_fraction_from_tip", "grasp_jaw_plane_angle_deg",
    "grasp_depth_in_jaws_mm", "assistant_released_at_s", "hold", "estimation_error_at_plan",
    "estimation_error_tracking", "estimator_counters", "state_durations_s", "transitions", "plan", "servo",
    "needle_start_offset_mm", "video", "calibration", "shortcuts", "compute", "error", "gap", "unplanned_contacts",
    "tool_feedback",
)


def test_the_record_serialises_to_the_file_format() -> None:
    assert RECORD_FIELDS == FILE_FORMAT
    values: dict[str, Any] = {name: None for name in FILE_FORMAT}
    values.update(trial=3, outcome=GraspOutcome.HELD_ELSEWHERE, held=True, final_state=TaskState.DONE,
                  hold=HoldResult(True, 1e-5, 2e-4, 3, 4), plan=PlanSummary("nlp", "optimal", 0.66, 88.0, 0.05),
                  transitions=[(0.0, "home", "follow", "started")], controller="mpc", suture_ready=False,
                  suture_ready_checks=SutureReadyChecks(True, False, True, True, True, True),
                  suture_ready_measures=SutureReadyMeasures(0.66, 0.52, -0.14, 85.0, 5.0, -1, -1))
    doc = json.loads(json.dumps(TrialRecord(**values).to_json()))
    assert list(doc) == list(FILE_FORMAT)
    assert (doc["outcome"], doc["final_state"]) == ("held_elsewhere", "done")
    assert doc["hold"] == {"held": True, "drift_max": 1e-5, "rotation_drift_max": 2e-4,
                           "contacts_a": 3, "contacts_b": 4}
    assert doc["plan"]["s"] == 0.66
    assert doc["suture_ready"] is False
    assert doc["suture_ready_checks"]["at_planned_fraction"] is False
    assert doc["suture_ready_measures"]["jaw_off_perpendicular_deg"] == 5.0
    assert base_record((3, "mpc"))["suture_ready"] is False  # a trial that raised outside the loop is not ready
    assert doc["transitions"] == [[0.0, "home", "follow", "started"]]
    assert record_key(doc) == (3, "mpc") == record_key(base_record((3, "mpc")))


def test_the_joint_history_interpolates_at_the_capture_time() -> None:
    """experiments.trial.tool_feedback.JointHistory: linear between ticks, clamped outside its span."""
    from experiments.trial.tool_feedback import JointHistory
    from planner.errors import InvalidInput

    h = JointHistory(0.002)
    with pytest.raises(InvalidInput, match="empty"):
        h.at(0.0)
    for k in range(10):
        h.record(0.002 * k, np.full(6, float(k)))
    h.record(0.018, np.full(6, 99.0))  # the same tick again: ignored
    np.testing.assert_allclose(h.at(0.005), np.full(6, 2.5))
    np.testing.assert_allclose(h.at(-1.0), np.zeros(6))
    np.testing.assert_allclose(h.at(1.0), np.full(6, 9.0))


def test_the_picture_gets_a_tool_feedback_column_when_there_are_samples(tmp_path: Path) -> None:
    """trial_XXX.png: 2x2 without tool feedback, 2x3 with its per-frame samples (issue 15, "Report")."""
    import matplotlib.image

    from experiments.trial.picture import plot_trial
    from experiments.trial.tool_log import CorrectionSample

    values: dict[str, Any] = {name: None for name in FILE_FORMAT}
    values.update(trial=0, outcome=GraspOutcome.SUCCESS, held=True, final_state=TaskState.DONE, controller="mpc",
                  transitions=[(0.0, "home", "follow", "started"), (1.0, "grasp", "close", "at grasp pose")],
                  end_reason="home", sim_time_s=2.0, suture_ready=True)
    record = TrialRecord(**values)
    trace = SimpleNamespace(t=[], tip_ws=[], needle_ws=[], grasp_frame=None, last_frame=None)
    samples = [CorrectionSample(0.04 * k, 0.5, 1.0, 2.0, 2.5, "updated", 0.3, 0.9, 0.4, 0.8) for k in range(40)]
    plot_trial(tmp_path / "plain.png", record, trace, [])  # type: ignore[arg-type]
    plot_trial(tmp_path / "tool.png", record, trace, [], samples)  # type: ignore[arg-type]
    plain, tool = (matplotlib.image.imread(tmp_path / f"{n}.png") for n in ("plain", "tool"))
    assert plain.shape[0] == tool.shape[0]
    assert tool.shape[1] > 1.4 * plain.shape[1]
