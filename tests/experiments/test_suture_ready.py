"""The suture-ready score and the `error` outcome (docs/scoring.md): known answers of the checks, the
summary's counts, and an exception injected in VERIFY, after the grasp is held, through the real
`Episode` and the real `GroundTruthScorer` (a fake world and task: quick), and (slow) through a real trial.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from estimation.state import TrackStatus
from experiments.config import apply_overrides, build, read_yaml
from experiments.trial import TrialConfig, summarise
from experiments.trial.config import ScoringConfig
from experiments.trial.episode import Episode
from experiments.trial.scorer import GroundTruthScorer
from experiments.trial.suture import SutureReadyChecks, suture_ready
from planner.frames import inverse, transform
from planner.grasp.params import GraspParams, T_needle_tip
from planner.grasp.params import NeedleGeometry as PlannedNeedle
from servo.task import TaskConfig, TaskOutput, TaskState, Transition
from sim_bridge.grasp_eval import GraspOutcome, GraspPlacement
from sim_bridge.needle import NeedleGeometry
from tests.experiments.test_episode import Arm, Assistant, Camera, Clock

REPO = Path(__file__).resolve().parents[2]
TOL_S, TOL_DEG = 0.1, 10.0  # the issue's ±0.1 of the arc and 10 deg


def _placement(s: float = 0.66, angle_deg: float = 90.0, side: int = -1) -> GraspPlacement:
    return GraspPlacement(s, angle_deg, 0.005, 0.0001, side)


def _verdict(**kw: Any) -> Any:
    args = {"held": True, "at_lift_end": _placement(), "planned_fraction": 0.66, "tip_side_planned": -1,
            "vision_check_passed": True, "error": None, "fraction_tolerance": TOL_S,
            "perpendicular_tolerance_deg": TOL_DEG, **kw}
    return suture_ready(**args)


def test_a_grasp_that_passes_every_check_is_suture_ready() -> None:
    v = _verdict()
    assert v.ready
    assert v.checks.failed() == ()
    assert v.measures.fraction_error == pytest.approx(0.0)
    assert v.measures.jaw_off_perpendicular_deg == pytest.approx(0.0)


@pytest.mark.parametrize(("angle_deg", "ok"), [(90.0, True), (80.0, True), (79.5, False), (30.0, False)])
def test_the_jaws_must_be_within_10_degrees_of_perpendicular(angle_deg: float, ok: bool) -> None:
    """90 deg from the plane is 0 off perpendicular; 80 is 10 off (still ready); 30 is the 60 deg case."""
    v = _verdict(at_lift_end=_placement(angle_deg=angle_deg))
    assert v.checks.jaw_perpendicular is ok
    assert v.ready is ok
    assert v.measures.jaw_off_perpendicular_deg == pytest.approx(90.0 - angle_deg)


@pytest.mark.parametrize(("s_true", "ok"), [(0.66, True), (0.75, True), (0.57, True), (0.77, False), (0.40, False)])
def test_the_grasp_must_be_within_0_1_of_the_planned_fraction_not_of_two_thirds(s_true: float, ok: bool) -> None:
    v = _verdict(at_lift_end=_placement(s=s_true), planned_fraction=0.5 + 0.16)
    assert v.checks.at_planned_fraction is ok
    assert v.measures.fraction_error == pytest.approx(s_true - 0.66)
    # Measured against the plan: a plan at s = 0.45 grasped at 0.45 is at its planned fraction, though far
    # from the paper's 2/3.
    assert _verdict(at_lift_end=_placement(s=0.45), planned_fraction=0.45).checks.at_planned_fraction


def test_the_tip_must_be_on_the_planned_side() -> None:
    v = _verdict(at_lift_end=_placement(side=1), tip_side_planned=-1)
    assert v.checks.failed() == ("tip_on_planned_side",)
    assert not v.ready


def test_each_other_check_alone_makes_a_grasp_not_ready() -> None:
    assert _verdict(held=False).checks.failed() == ("held_through_lift",)
    assert _verdict(vision_check_passed=False).checks.failed() == ("vision_check_passed",)
    assert _verdict(error="RuntimeError: boom").checks.failed() == ("no_exception",)


def test_a_trial_that_never_ended_its_lift_or_had_no_plan_fails_the_measured_checks() -> None:
    v = _verdict(at_lift_end=None)
    assert v.checks.failed() == ("at_planned_fraction", "jaw_perpendicular", "tip_on_planned_side")
    assert v.measures.fraction_at_lift_end is None
    v = _verdict(planned_fraction=None, tip_side_planned=None)
    assert v.checks.failed() == ("at_planned_fraction", "tip_on_planned_side")


def _record(i: int, outcome: str, ready: bool | None, failed: tuple[str, ...] = (), frames: tuple[int, ...] = ()
            ) -> dict[str, Any]:
    r: dict[str, Any] = {"trial": i, "controller": "mpc", "outcome": outcome, "task_completed": ready is True,
                         "sim_time_s": 10.0, "calibration": {}}
    if ready is not None:
        r["suture_ready"] = ready
        r["suture_ready_checks"] = {f.name: f.name not in failed for f in dataclasses.fields(SutureReadyChecks)}
    if frames:
        r["estimation_error_tracking"] = dict(zip(("frames", "frames_measured", "frames_coasted", "frames_lost"),
                                                  frames, strict=True))
    return r


def test_the_summary_counts_suture_ready_errors_and_measured_frames() -> None:
    cfg = build(TrialConfig, read_yaml(REPO / "configs" / "default.yaml"))
    recs = [_record(0, "success", True, frames=(250, 200, 40, 10)),
            _record(1, "success", False, ("jaw_perpendicular",), frames=(250, 240, 10, 0)),
            _record(2, "error", False, ("vision_check_passed", "no_exception"), frames=(100, 60, 20, 20)),
            _record(3, "error", None)]  # raised outside the trial (the runner's record): no checks, no frames
    s = summarise(recs, cfg)
    assert (s["n_trials"], s["n_success"], s["n_error"], s["n_suture_ready"]) == (4, 2, 2, 1)
    assert s["suture_ready_rate"] == 0.25
    assert s["suture_ready_failed"] == {"held_through_lift": 0, "at_planned_fraction": 0, "jaw_perpendicular": 1,
                                        "tip_on_planned_side": 0, "vision_check_passed": 1, "no_exception": 1}
    # Over the 30 s of sim time of the three records with frame counts: only MEASURED frames are tracking.
    assert s["tracking_fps"] == pytest.approx(500 / 30.0)
    assert s["coasted_fps"] == pytest.approx(70 / 30.0)
    assert s["lost_fps"] == pytest.approx(30 / 30.0)
    assert s["frame_fps"] == pytest.approx(600 / 30.0)
    both = dataclasses.replace(cfg, controller="both")
    s2 = summarise([{**r, "controller": c} for r in recs for c in ("mpc", "dls")], both)
    assert s2["controllers"]["dls"]["n_suture_ready"] == s2["controllers"]["mpc"]["n_suture_ready"] == 1


# ------------------------------------------------------------------ the real episode and scorer, a fake world

SIM_NEEDLE = NeedleGeometry(radius=0.012, wire_radius=0.0004, marker_fractions=(0.1, 0.5, 0.9))
PLANNED_NEEDLE = PlannedNeedle(SIM_NEEDLE.radius, math.pi, SIM_NEEDLE.phi(1.0))
JAW_LENGTH_M = 0.010
PLAN = GraspParams(2.0 / 3.0, 0.0, 0.0, 0.005)
T_WORLD_NEEDLE = transform(np.eye(3), np.array([0.0, 0.0, 0.1]))
# The task's script: FOLLOW from the start, then one state per tick from tick 2; VERIFY from tick 7.
SCRIPT = {2: TaskState.PLAN, 3: TaskState.PREGRASP, 4: TaskState.GRASP, 5: TaskState.CLOSE, 7: TaskState.VERIFY,
          12: TaskState.RETURN, 14: TaskState.DONE}
RAISE_AT_TICK = 10  # in VERIFY: the needle has been held since tick 7


class World:
    """The ground truth of a needle held in the PSM's jaws at `T_needle_tip_true`, still, in both blades."""

    def __init__(self, T_needle_tip_true: np.ndarray) -> None:
        self.needle_geometry = SIM_NEEDLE
        self.T_world_ws = np.eye(4)
        self._T_world_tip = T_WORLD_NEEDLE @ T_needle_tip_true

    def T_world_rc(self) -> np.ndarray:
        return np.eye(4)

    def T_world_needle(self) -> np.ndarray:
        return T_WORLD_NEEDLE.copy()

    def T_world_tip(self) -> np.ndarray:
        return self._T_world_tip.copy()

    def T_tip_needle(self) -> np.ndarray:
        return inverse(self._T_world_tip) @ T_WORLD_NEEDLE

    def jaw_needle_contacts(self) -> tuple[int, int]:
        return 3, 3

    def assistant_holding(self) -> bool:
        return False


class Pipeline:
    """A measured estimate of the true needle every frame."""

    def process(self, left: np.ndarray, right: np.ndarray, t: float) -> Any:
        return SimpleNamespace(t=t, T_rc_needle=T_WORLD_NEEDLE.copy(), status=TrackStatus.TRACKING, still=True)


class Task:
    """Enters SCRIPT's states; raises in VERIFY at `raise_at` (None: never)."""

    def __init__(self, raise_at: int | None) -> None:
        self.cfg = TaskConfig()  # the paper's protocol
        self.state = TaskState.HOME
        self.transitions: list[Transition] = []
        self._raise_at = raise_at
        self._ticks = 0

    def start(self, t: float, q: np.ndarray, jaw: float) -> None:
        self._go(t, TaskState.FOLLOW)

    def _go(self, t: float, target: TaskState) -> None:
        self.transitions.append(Transition(t, self.state, target, f"to {target.value}"))
        self.state = target

    def step(self, t: float, estimate: Any) -> TaskOutput:
        if self._ticks == self._raise_at:
            raise RuntimeError("injected failure in VERIFY")
        if self._ticks in SCRIPT:
            self._go(t, SCRIPT[self._ticks])
        self._ticks += 1
        return TaskOutput(t, self.state, np.zeros(6), -0.3, "trajectory")


def _score(raise_at: int | None, T_needle_tip_true: np.ndarray | None = None) -> tuple[Any, Any]:
    T_plan = T_needle_tip(PLAN, PLANNED_NEEDLE)
    plans = SimpleNamespace(last=SimpleNamespace(params=PLAN, T_needle_grasp=T_plan), T_rc_needle=T_WORLD_NEEDLE,
                            geometry=PLANNED_NEEDLE)
    world = World(T_plan if T_needle_tip_true is None else T_needle_tip_true)
    scorer = GroundTruthScorer(world, plans, JAW_LENGTH_M, ScoringConfig())  # type: ignore[arg-type]
    clock = Clock()
    episode = Episode(Arm(), Camera(clock), clock, Pipeline(), Task(raise_at), Assistant([]),  # type: ignore[arg-type]
                      10.0, [scorer])
    end = episode.run()
    return end, scorer.finish(end.error)


def test_a_held_grasp_verified_by_the_task_is_a_success_and_suture_ready() -> None:
    end, score = _score(raise_at=None)
    assert end.error is None
    assert score.held
    assert score.outcome is GraspOutcome.SUCCESS
    assert score.suture.ready, score.suture.checks.failed()
    assert score.suture.measures.fraction_error == pytest.approx(0.0, abs=0.02)


def test_an_exception_after_the_grasp_is_held_makes_the_trial_an_error_not_a_success() -> None:
    """The world shows a needle held at 2/3 (the paper's success), but the loop raised in VERIFY."""
    end, score = _score(raise_at=RAISE_AT_TICK)
    assert end.error is not None
    assert "injected failure in VERIFY" in end.error
    assert score.held  # the ground truth alone would have called it a success
    assert score.outcome is GraspOutcome.ERROR
    assert not score.suture.ready
    assert set(score.suture.checks.failed()) == {"no_exception", "vision_check_passed", "at_planned_fraction",
                                                 "jaw_perpendicular", "tip_on_planned_side"}
    record = {"trial": 0, "controller": "mpc", "outcome": score.outcome.value, "suture_ready": score.suture.ready,
              "suture_ready_checks": dataclasses.asdict(score.suture.checks), "held": score.held}
    s = summarise([record], build(TrialConfig, read_yaml(REPO / "configs" / "default.yaml")))
    assert (s["n_error"], s["n_success"], s["n_miss"], s["n_suture_ready"]) == (1, 0, 0, 0)


def test_a_grasp_60_degrees_off_perpendicular_is_a_success_but_not_suture_ready() -> None:
    """The issue's measured case: held at the desired place, the jaws 60 deg from perpendicular."""
    tilted = T_needle_tip(dataclasses.replace(PLAN, roll=math.radians(60.0)), PLANNED_NEEDLE)
    _end, score = _score(raise_at=None, T_needle_tip_true=tilted)
    assert score.outcome is GraspOutcome.SUCCESS
    assert score.suture.checks.failed() == ("jaw_perpendicular",)
    assert score.suture.measures.jaw_off_perpendicular_deg == pytest.approx(60.0, abs=1e-6)


def test_a_grasp_on_the_other_flip_branch_has_the_tip_on_the_wrong_side() -> None:
    flipped = T_needle_tip(dataclasses.replace(PLAN, flip=True), PLANNED_NEEDLE)
    _end, score = _score(raise_at=None, T_needle_tip_true=flipped)
    assert score.suture.checks.failed() == ("tip_on_planned_side",)
    assert (score.suture.measures.tip_side_planned, score.suture.measures.tip_side_at_lift_end) == (-1, 1)


# ------------------------------------------------------------------ a real trial (slow)


@pytest.mark.slow
def test_an_exception_in_verify_of_a_real_trial_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The main job's trial (tests/experiments/test_main_job.py's fast-render set-up) with the task made to
    raise as it finishes VERIFY: the needle is held by friction at 2/3 (ground truth: a success), yet
    the record says `error`, not suture-ready, and the summary counts it in n_error."""
    from experiments.calibration import calibrate
    from experiments.trial import prepare_sim
    from experiments.trial.job import PickupWorker
    from servo.task import PickupTask
    from sim_bridge.world import SimWorld

    def boom(self: PickupTask, t: float, est: Any) -> None:
        raise RuntimeError("injected failure at the end of VERIFY")

    monkeypatch.setattr(PickupTask, "_finish_verify", boom)
    sim_yaml = tmp_path / "sim_default_fast_render.yaml"
    sim_yaml.write_text(f"base: {REPO / 'configs' / 'sim_default.yaml'}\n"
                        "camera:\n  msaa_samples: 0\n  shadows: false\n")
    doc = apply_overrides(read_yaml(REPO / "configs" / "default.yaml"), [
        f"sim_config={sim_yaml}", "calibration.touch_points=4", "time_budget_s=15", "picture=false", "video_trials=0"])
    cfg = build(TrialConfig, doc)
    sim_cfg = prepare_sim(cfg)
    with SimWorld(sim_cfg) as world:
        cal = calibrate(world, cfg.calibration, cfg.seed)
        rec = PickupWorker(cfg, sim_cfg, cal, tmp_path, world).run((0, cfg.controller))
    assert "injected failure at the end of VERIFY" in rec["error"]
    assert rec["final_state"] == "verify"
    assert rec["held"]
    assert rec["outcome"] == "error"
    assert rec["suture_ready"] is False
    assert not rec["suture_ready_checks"]["no_exception"]
    s = summarise([rec], cfg)
    assert (s["n_error"], s["n_success"], s["n_suture_ready"]) == (1, 0, 0)
