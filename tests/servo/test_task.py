"""The pick-up state machine on scripted estimate sequences: every transition, LOST and stale holds."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from estimation.state import NeedleEstimate, TrackerCounters, TrackStatus
from planner.errors import JointLimitError
from planner.frames import transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from servo import make_controller
from servo.config import ServoConfig
from servo.task import PickupTask, TaskConfig, TaskState
from servo.types import ServoTarget

DT = 0.001
CENTRE_RC = np.array([-0.01, 0.005, -0.14])  # needle centre in /rc [m]
EYE = np.eye(4)  # T_rc_ws = T_ws_ee = I: /ee, /ws and /rc coincide, so the script is easy to read


def estimate(t: float, centre: np.ndarray, status: TrackStatus = TrackStatus.TRACKING, still: bool = True,
             stamp: float | None = None) -> NeedleEstimate:
    T = None if status is TrackStatus.LOST else transform(np.eye(3), centre)
    return NeedleEstimate(timestamp=t if stamp is None else stamp, status=status, still=still, T_ee_needle=T,
                          T_rc_needle=None, covariance=None, velocity=None, angular_velocity=None,
                          observations=(), update=None, still_frames=0, counters=TrackerCounters())


@dataclass
class Plan:
    q: np.ndarray
    q_pregrasp: np.ndarray


class FakePlanner:
    """Grasps the needle centre with the home orientation; optionally unreachable the first n times."""

    def __init__(self, psm: PSM, unreachable_times: int = 0) -> None:
        self.psm = psm
        self.calls = 0
        self.unreachable_times = unreachable_times

    def plan(self, T_rc_needle: np.ndarray, q_current: np.ndarray) -> Plan:
        self.calls += 1
        if self.calls <= self.unreachable_times:
            raise JointLimitError("wrist_pitch", 1.6, -1.396, 1.396, "scripted")
        R = self.psm.fk(self.psm.q_home)[:3, :3]
        p = T_rc_needle[:3, 3]
        q = analytic_ik(self.psm, transform(R, p))
        q_pre = analytic_ik(self.psm, transform(R, p + np.array([0.0, 0.0, 0.01])))
        return Plan(q, q_pre)


def run(task: PickupTask, psm: PSM, script, t_end: float):
    """Tick the task; `script(t, task)` returns the estimate. The arm tracks its setpoint exactly."""
    task.start(0.0, psm.q_home)
    outs = []
    t = 0.0
    while t < t_end and task.state not in (TaskState.DONE, TaskState.FAILED):
        t += DT
        outs.append(task.step(t, script(t, task)))
    return outs


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def make_task(psm: PSM, planner: FakePlanner | None = None, **cfg: float) -> PickupTask:
    return PickupTask(psm, make_controller("dls", ServoConfig(), psm), planner or FakePlanner(psm), EYE, EYE,
                      TaskConfig(**cfg))


def grasped_script(psm: PSM):
    """The needle is still; once the jaw has closed it moves with the tip (it was grasped)."""
    offset = {}

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        if task.state in (TaskState.VERIFY, TaskState.RETURN):
            tip = psm.fk(task._q)[:3, 3]
            offset.setdefault("d", CENTRE_RC - tip)
            return estimate(t, tip + offset["d"])
        return estimate(t, CENTRE_RC)

    return script


def record_targets(task: PickupTask) -> list[ServoTarget]:
    """The goals the task hands its controller from now on (appended to the returned list)."""
    seen: list[ServoTarget] = []
    step = task.controller.step

    def recording(target: ServoTarget):
        seen.append(target)
        return step(target)

    task.controller.step = recording  # type: ignore[method-assign]
    return seen


def states(task: PickupTask) -> list[str]:
    return [tr.target.value for tr in task.transitions]


def test_full_pickup_sequence(psm: PSM) -> None:
    task = make_task(psm)
    outs = run(task, psm, grasped_script(psm), 30.0)
    assert states(task) == ["follow", "plan", "pregrasp", "grasp", "close", "verify", "return", "done"]
    times = [tr.t for tr in task.transitions]
    assert times == sorted(times)
    # FOLLOW drove the tip toward the point 25 mm above the needle along ws z (from 27 mm away at home);
    # PLAN starts once the needle has been still for 0.5 s, not when the tip has converged (the paper).
    t_plan = task.transitions[1].t
    q_plan = next(o.q for o in outs if o.t >= t_plan)
    follow_target = CENTRE_RC + np.array([0.0, 0.0, 0.025])
    assert np.linalg.norm(psm.fk(q_plan)[:3, 3] - follow_target) < 0.003
    # The grasp pose was reached with the jaw open, then closed, and the arm ended at home.
    grasp_out = [o for o in outs if o.state is TaskState.CLOSE]
    np.testing.assert_allclose(psm.fk(grasp_out[0].q)[:3, 3], CENTRE_RC, atol=1e-9)
    assert grasp_out[-1].jaw == pytest.approx(-0.349)
    np.testing.assert_allclose(outs[-1].q, psm.q_home, atol=1e-12)
    assert "verified" in task.transitions[-2].reason
    # Every streamed setpoint is within the joint limits and the velocity limits (servo or Ruckig).
    Q = np.array([o.q for o in outs])
    assert np.all(Q >= psm.lower - 1e-12)
    assert np.all(Q <= psm.upper + 1e-12)
    assert np.all(np.abs(np.diff(Q, axis=0)) / DT <= psm.max_velocity * (1 + 1e-9))


def test_verify_fails_when_the_needle_does_not_follow(psm: PSM) -> None:
    task = make_task(psm)
    run(task, psm, lambda t, task: estimate(t, CENTRE_RC), 30.0)
    assert task.state is TaskState.FAILED
    assert task.transitions[-1].source is TaskState.VERIFY
    assert "did not follow" in task.transitions[-1].reason


def test_lost_estimate_holds_without_extrapolating(psm: PSM) -> None:
    """While following a moving needle the track is LOST for 1 s: the tip brakes and stays put."""
    task = make_task(psm, follow_timeout_s=5.0)

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        centre = CENTRE_RC + np.array([0.02 * t, 0.0, 0.0])  # moving at 20 mm/s
        if 1.0 <= t < 2.0:
            return estimate(t, centre, status=TrackStatus.LOST)
        return estimate(t, centre, still=False)

    outs = run(task, psm, script, 3.0)
    hold = [o for o in outs if 1.0 <= o.t < 2.0]
    assert all(o.mode == "hold" for o in hold)
    assert all(o.state is TaskState.FOLLOW for o in hold)
    tips = np.array([psm.fk(o.q)[:3, 3] for o in hold])
    # Braking from ~20 mm/s takes a few mm at most; after that the tip does not move at all.
    assert np.linalg.norm(tips[-1] - tips[0]) < 0.005
    np.testing.assert_array_equal(tips[-1], tips[-800])
    assert outs[-1].mode == "servo"  # tracking resumes with valid estimates


def test_stale_estimate_holds(psm: PSM) -> None:
    # The fixed age limit (latency_aware off); the latency-aware one: test_freshness.py's stalled stream.
    task = make_task(psm, max_estimate_age_s=0.1, follow_timeout_s=3.0, latency_aware=False)
    outs = run(task, psm, lambda t, task: estimate(t, CENTRE_RC, still=False, stamp=min(t, 0.5)), 1.5)
    assert all(o.mode == "servo" for o in outs if o.t <= 0.6)
    assert all(o.mode == "hold" for o in outs if o.t > 0.61)


def test_unreachable_plan_returns_to_follow_and_retries(psm: PSM) -> None:
    planner = FakePlanner(psm, unreachable_times=1)
    task = make_task(psm, planner=planner)
    run(task, psm, grasped_script(psm), 30.0)
    s = states(task)
    assert s[:4] == ["follow", "plan", "follow", "plan"]
    assert "wrist_pitch" in task.transitions[2].reason
    assert task.transitions[3].t - task.transitions[2].t >= 0.5  # replan_wait_s + still_hold_s
    assert s[-1] == "done"
    assert planner.calls == 2


def test_follow_timeout(psm: PSM) -> None:
    task = make_task(psm, follow_timeout_s=0.5)
    run(task, psm, lambda t, task: estimate(t, CENTRE_RC, still=False), 2.0)
    assert task.state is TaskState.FAILED
    assert "timeout in follow" in task.transitions[-1].reason


def test_mpc_runs_the_same_sequence(psm: PSM) -> None:
    task = PickupTask(psm, make_controller("mpc", ServoConfig(), psm), FakePlanner(psm), EYE, EYE)
    run(task, psm, grasped_script(psm), 30.0)
    assert states(task)[-1] == "done"


def test_verify_uses_the_newest_estimate_of_the_hold(psm: PSM) -> None:
    """No frame arrives in the last 0.5 s of the hold: the estimate taken earlier in the hold verifies it,
    so a dropped or late frame at the deciding tick does not fail a held grasp."""
    task = make_task(psm)
    grasped = grasped_script(psm)

    def script(t: float, task: PickupTask) -> NeedleEstimate | None:
        if task.state is TaskState.VERIFY and task._traj is not None:
            lift_end = task._traj_t0 + task._traj.duration
            if t > lift_end + 0.5:
                return None
        return grasped(t, task)

    run(task, psm, script, 30.0)
    assert states(task)[-1] == "done"
    assert "verified" in task.transitions[-2].reason


def test_verify_measures_the_rise_on_the_markers_seen(psm: PSM) -> None:
    """After the lift the jaws hide the middle marker and the pose turns 60 deg about the line through the
    two markers still seen (the rotation they cannot observe): the centre moves 6 mm off, but the seen
    markers rose exactly 10 mm. With the marker model the grasp is verified on them; on the centre it fails."""
    from estimation.state import MarkerDetection, MarkerId, MarkerObservation, ViewStatus
    from planner.frames import so3_exp

    r = 0.012  # [m] needle radius; markers at 30, 90 and 150 deg on the arc in the needle's xy plane
    angles = np.radians([30.0, 90.0, 150.0])
    markers = r * np.c_[np.cos(angles), np.sin(angles), np.zeros(3)]
    p0 = markers[0]  # the tail-tip line: y = r sin 30 deg = 6 mm, along x
    turn = transform(so3_exp(np.array([np.pi / 3, 0.0, 0.0])), p0) @ transform(np.eye(3), -p0)
    # The centre moves by 2 * 6 mm * sin(30 deg) = 6 mm: more than the 5 mm tolerance.
    assert np.linalg.norm(turn[:3, 3]) == pytest.approx(0.006)
    det = MarkerDetection(u=1.0, v=1.0, area=10, bbox=(0, 0, 3, 3))
    hidden_middle = tuple(
        MarkerObservation(k, None, None, ViewStatus.HIDDEN, ViewStatus.HIDDEN) if k is MarkerId.MIDDLE
        else MarkerObservation(k, det, det, ViewStatus.SEEN, ViewStatus.SEEN) for k in MarkerId)
    base = grasped_script(psm)

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        e = base(t, task)
        if task.state not in (TaskState.CLOSE, TaskState.VERIFY, TaskState.RETURN):
            return e
        T = e.T_ee_needle if task.state is TaskState.CLOSE else e.T_ee_needle @ turn
        return NeedleEstimate(e.timestamp, e.status, e.still, T, None, None, None, None, hidden_middle, None, 0,
                              TrackerCounters())

    def verify_reason(marker_points: np.ndarray | None) -> str:
        task = PickupTask(psm, make_controller("dls", ServoConfig(), psm), FakePlanner(psm), EYE, EYE,
                          TaskConfig(), marker_points_needle=marker_points)
        run(task, psm, script, 30.0)
        return next(tr.reason for tr in task.transitions if tr.source is TaskState.VERIFY)

    on_markers = verify_reason(markers)
    assert "verified" in on_markers
    assert "on the markers TAIL, TIP" in on_markers
    assert "0.0 mm" in on_markers
    on_centre = verify_reason(None)
    assert "did not follow the lift: off by 6.0 mm (on the centre; before the lift: after closing)" in on_centre


def test_marker_points_must_be_three_points(psm: PSM) -> None:
    from planner.errors import ConfigError

    with pytest.raises(ConfigError) as info:
        PickupTask(psm, make_controller("dls", ServoConfig(), psm), FakePlanner(psm), EYE, EYE,
                   marker_points_needle=np.zeros((2, 3)))
    assert info.value.key_path == "marker_points_needle"


def _lift(psm: PSM, min_duration: float) -> tuple[float, np.ndarray, PickupTask, list]:
    task = make_task(psm, lift_min_duration_s=min_duration)
    outs = run(task, psm, grasped_script(psm), 40.0)
    t_verify = next(tr.t for tr in task.transitions if tr.target is TaskState.VERIFY)
    t_return = next(tr.t for tr in task.transitions if tr.target is TaskState.RETURN)
    lift = [o for o in outs if t_verify <= o.t < t_return]
    z = np.array([psm.fk(o.q)[2, 3] for o in lift])
    moving = np.flatnonzero(np.abs(z - z[-1]) > 1e-9)
    return (moving[-1] + 1) * DT, z, task, lift


def test_lift_takes_at_least_its_minimum_duration(psm: PSM) -> None:
    """The lift is the time-optimal Ruckig segment, time-scaled when shorter than `lift_min_duration_s`:
    same path, the duration asked for, still within every limit."""
    optimal, z0, _, _ = _lift(psm, 0.0)
    assert 0.1 < optimal < 1.0  # the dVRK limits lift 10 mm in about half a second
    for min_duration in (0.5 * optimal, 3.0):
        duration, z, task, lift = _lift(psm, min_duration)
        assert duration == pytest.approx(max(optimal, min_duration), abs=0.01)  # last ms move < 1 nm
        assert z[-1] - z[0] == pytest.approx(0.010, abs=1e-6)  # T_rc_ws = I: ws z is rc z
        Q = np.array([o.q for o in lift])
        assert np.all(np.abs(np.diff(Q, axis=0)) / DT <= psm.max_velocity * (1 + 1e-9))
        assert states(task)[-1] == "done"
    np.testing.assert_allclose(z[-1], z0[-1], atol=1e-12)  # the same end point


def test_verify_falls_back_to_the_estimate_since_planning(psm: PSM) -> None:
    """No measured estimate after the jaws close (they hide the markers: the track coasts): the rise is
    measured from the newest measured estimate since PLAN (the assistant held the needle still since)."""
    grasped = grasped_script(psm)

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        e = grasped(t, task)
        if task.state is TaskState.CLOSE:
            return estimate(t, e.T_ee_needle[:3, 3], status=TrackStatus.COASTING)
        return e

    task = make_task(psm)
    run(task, psm, script, 30.0)
    assert states(task)[-1] == "done"
    assert "before the lift: since planning" in task.transitions[-2].reason


@pytest.mark.parametrize(("shift_m", "replanned"), [(0.002, True), (0.008, False)])
def test_replan_at_pregrasp_takes_the_new_estimate_within_its_bound(psm: PSM, shift_m: float,
                                                                    replanned: bool) -> None:
    """`replan_at_pregrasp`: the needle seen 2 mm elsewhere once the arm is at the pre-grasp (a corrected
    frame) is grasped there; 8 mm (beyond `replan_max_shift_m`, 5 mm) is not trusted: the first plan stands."""
    task = make_task(psm, replan_at_pregrasp=True)
    moved = CENTRE_RC + np.array([shift_m, 0.0, 0.0])

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        at_pregrasp = task.state is TaskState.PREGRASP and task._traj is not None and (
            t >= task._traj_t0 + task._traj.duration)
        later = task.state not in (TaskState.FOLLOW, TaskState.PLAN, TaskState.PREGRASP)
        return estimate(t, moved if at_pregrasp or later else CENTRE_RC)

    outs = run(task, psm, script, 8.0)
    at_close = next(o for o in outs if o.state is TaskState.CLOSE)
    target = moved if replanned else CENTRE_RC
    np.testing.assert_allclose(psm.fk(at_close.q)[:3, 3], target, atol=1e-9)
    reason = next(tr.reason for tr in task.transitions if tr.target is TaskState.GRASP)
    assert ("re-planned" in reason) is replanned
    assert ("the first plan" in reason) is not replanned
    t_arrived = next(tr.t for tr in task.transitions if tr.target is TaskState.GRASP)
    t_pregrasp = next(tr.t for tr in task.transitions if tr.target is TaskState.PREGRASP)
    assert t_arrived - t_pregrasp >= task.cfg.pregrasp_settle_s  # it waited at the pre-grasp


def test_without_replan_the_pregrasp_goes_straight_on(psm: PSM) -> None:
    task = make_task(psm)
    run(task, psm, grasped_script(psm), 30.0)
    reason = next(tr.reason for tr in task.transitions if tr.target is TaskState.GRASP)
    assert reason == "at pre-grasp"


@pytest.mark.parametrize(("shift_m", "corrected"), [(0.0012, True), (0.0005, True), (0.0001, False),
                                                    (0.005, True), (0.012, False)])
def test_correct_at_grasp_moves_the_grasp_with_the_relative_pose(psm: PSM, shift_m: float, corrected: bool) -> None:
    """`correct_at_grasp`: the needle seen `shift_m` elsewhere once the arm is at the grasp pose (the frame
    corrected there) moves the grasp by exactly that before the jaws close; beyond `grasp_correction_max_m`
    (3 mm) by backing out to the pre-grasp and approaching again; under `grasp_correction_min_m` (0.2 mm) or
    beyond `grasp_correction_limit_m` (10 mm) the jaws close where they are, the reason logged."""
    task = make_task(psm, correct_at_grasp=True)
    moved = CENTRE_RC + np.array([0.0, shift_m, 0.0])

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        at_grasp = task.state is TaskState.GRASP and task._traj is not None and (
            t >= task._traj_t0 + task._traj.duration)
        later = task.state not in (TaskState.FOLLOW, TaskState.PLAN, TaskState.PREGRASP, TaskState.GRASP)
        if task.state in (TaskState.VERIFY, TaskState.RETURN):
            return grasped(t, task)
        return estimate(t, moved if at_grasp or later or task._grasp_corrections else CENTRE_RC)

    grasped = grasped_script(psm)
    outs = run(task, psm, script, 12.0)
    assert "close" in states(task)
    at_close = next(o for o in outs if o.state is TaskState.CLOSE)
    np.testing.assert_allclose(psm.fk(at_close.q)[:3, 3], moved if corrected else CENTRE_RC, atol=1e-9)
    steps = [tr for tr in task.transitions if tr.source is TaskState.GRASP and tr.target is TaskState.GRASP]
    assert len(steps) == int(corrected)
    if corrected:
        assert f"{shift_m * 1e3:.2f} mm" in steps[0].reason
        # It settled at the grasp pose before correcting, and again before closing.
        t_grasp = [tr.t for tr in task.transitions if tr.target is TaskState.GRASP]
        assert t_grasp[1] - t_grasp[0] >= task.cfg.grasp_settle_s
    close = next(tr.reason for tr in task.transitions if tr.target is TaskState.CLOSE)
    retreat = task.cfg.grasp_correction_max_m < shift_m <= task.cfg.grasp_correction_limit_m
    if corrected:
        assert ("back to the pre-grasp" in steps[0].reason) is retreat
        # A retreat backs out to the planned pre-grasp (along the approach), then approaches the moved grasp.
        after = [o for o in outs if o.t >= steps[0].t and o.state is TaskState.GRASP]
        q_pre = task.grasp_planner.plan(transform(np.eye(3), CENTRE_RC), psm.q_home).q_pregrasp
        nearest = min(np.linalg.norm(psm.fk(o.q)[:3, 3] - psm.fk(q_pre)[:3, 3]) for o in after)
        assert bool(nearest < 1e-9) is retreat
    if shift_m > task.cfg.grasp_correction_limit_m:
        assert "not trusted" in close
    elif not corrected:
        assert "the next step 0.10 mm" in close
    # The setpoints never left the joint and velocity limits through the corrections.
    Q = np.array([o.q for o in outs])
    assert np.all(Q >= psm.lower - 1e-12)
    assert np.all(Q <= psm.upper + 1e-12)
    assert np.all(np.abs(np.diff(Q, axis=0)) / DT <= psm.max_velocity * (1 + 1e-9))


def test_correct_at_grasp_stops_after_its_maximum(psm: PSM) -> None:
    """A needle seen 1 mm further at every look (the relative pose never settles) gets
    `grasp_corrections_max` corrections, then the jaws close."""
    task = make_task(psm, correct_at_grasp=True, grasp_corrections_max=2)
    grasped = grasped_script(psm)

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        if task.state in (TaskState.VERIFY, TaskState.RETURN):
            return grasped(t, task)
        at_grasp = task.state is TaskState.GRASP and task._traj is not None and (
            t >= task._traj_t0 + task._traj.duration)
        k = task._grasp_corrections + int(at_grasp)
        return estimate(t, CENTRE_RC + np.array([0.001 * k, 0.0, 0.0]))

    run(task, psm, script, 12.0)
    steps = [tr for tr in task.transitions if tr.source is TaskState.GRASP and tr.target is TaskState.GRASP]
    assert len(steps) == 2
    assert "(2 corrections)" in next(tr.reason for tr in task.transitions if tr.target is TaskState.CLOSE)


@pytest.mark.parametrize("predict", [False, True])
def test_predict_target_hands_the_mpc_the_needles_constant_velocity_prediction(psm: PSM, predict: bool) -> None:
    """`predict_target` (issue 16): FOLLOW's goal carries the followed point's filtered velocity, in /rc, so
    the MPC tracks the goal's constant-velocity extrapolation; off, the goal is still (the paper's law)."""
    v_ee, w_ee = np.array([0.004, -0.003, 0.002]), np.array([0.0, 0.0, 0.5])
    point = (0.002, 0.0, 0.0)
    task = make_task(psm, predict_target=predict, follow_point_needle=point)
    seen = record_targets(task)

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        e = estimate(t, CENTRE_RC + v_ee * t, still=False)
        return dataclasses.replace(e, velocity=v_ee, angular_velocity=w_ee)

    run(task, psm, script, 0.2)
    assert task.state is TaskState.FOLLOW
    assert seen
    for target in seen:
        if predict:  # the point 2 mm off the centre also turns at 0.5 rad/s about z: + w x p
            np.testing.assert_allclose(target.v_rc, v_ee + np.cross(w_ee, point), rtol=0, atol=1e-15)
        else:
            assert target.v_rc is None


def test_follow_maps_the_estimate_through_a_changed_camera_calibration(psm: PSM) -> None:
    """`set_camera_calibration` (tool feedback's corrected T_rc_ee): FOLLOW's goal is the needle seen in /ee
    mapped through the new calibration, the follow offset still along /ws z."""
    task = make_task(psm)
    seen = record_targets(task)
    T_rc_ee = transform(np.eye(3), [0.002, -0.001, 0.0015])  # the correction moved the camera 2.7 mm in /rc
    task.start(0.0, psm.q_home)
    task.set_camera_calibration(T_rc_ee)
    task.step(DT, estimate(DT, CENTRE_RC, still=False))
    expected = T_rc_ee[:3, 3] + CENTRE_RC + np.array(task.cfg.follow_offset_ws)  # T_rc_ws = I: /ws is /rc
    np.testing.assert_allclose(seen[-1].p_rc, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(task.T_rc_ws, np.eye(4))
