"""`task.grasp_moving` (issue 16) on scripted estimates: a needle that never holds still is grasped in
closed loop, and the jaws close only when the predicted tool-to-grasp error is inside the tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.state import NeedleEstimate, TrackerCounters, TrackStatus
from planner.frames import rotation_angle, so3_exp, transform
from planner.kinematics import PSM
from servo import make_controller
from servo.config import ServoConfig
from servo.task import PickupTask, TaskConfig, TaskState
from tests.servo.test_task import CENTRE_RC, DT, EYE, FakePlanner, run, states

V_NEEDLE_RC = np.array([0.006, -0.004, 0.0])  # [m/s]: ~7 mm/s, inside the 5-15 mm/s


def moving_estimate(t: float, centre: np.ndarray, velocity: np.ndarray) -> NeedleEstimate:
    """A TRACKING estimate captured at t of a needle at `centre` moving at `velocity` (/ee = /rc here)."""
    return NeedleEstimate(timestamp=t, status=TrackStatus.TRACKING, still=False,
                          T_ee_needle=transform(np.eye(3), centre), T_rc_needle=None, covariance=None,
                          velocity=velocity.copy(), angular_velocity=np.zeros(3), observations=(), update=None,
                          still_frames=0, counters=TrackerCounters())


def moving_script(psm: PSM):
    """The needle moves at V_NEEDLE_RC until the jaws grip it (the commanded jaw at the grip angle in CLOSE):
    then the hand stops (a hand-off), and from VERIFY on the needle moves with the tip (held)."""
    held: dict[str, np.ndarray] = {}

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        if task.state in (TaskState.VERIFY, TaskState.RETURN, TaskState.DONE):
            tip = psm.fk(task._q)[:3, 3]
            if "offset" not in held:
                held["offset"] = held["stopped"] - tip
            return moving_estimate(t, tip + held["offset"], np.zeros(3))
        if "stopped" in held:
            return moving_estimate(t, held["stopped"], np.zeros(3))
        if task.state is TaskState.CLOSE and task._jaw <= task.cfg.moving_grip_jaw_rad:
            held["stopped"] = CENTRE_RC + V_NEEDLE_RC * t
        return moving_estimate(t, CENTRE_RC + V_NEEDLE_RC * t, V_NEEDLE_RC)

    return script


def make_moving_task(psm: PSM, law: str = "mpc", **cfg: float) -> PickupTask:
    config = TaskConfig(**{"grasp_moving": True, "predict_target": True, "motion_timeout_s": 6.0, **cfg})
    return PickupTask(psm, make_controller(law, ServoConfig(), psm), FakePlanner(psm), EYE, EYE, config)


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


@pytest.fixture(scope="module")
def mpc_run(psm: PSM) -> tuple[PickupTask, list]:
    task = make_moving_task(psm)
    return task, run(task, psm, moving_script(psm), 20.0)


def test_a_moving_needle_is_grasped_in_closed_loop(psm: PSM, mpc_run) -> None:
    task, outs = mpc_run
    assert states(task) == ["follow", "plan", "pregrasp", "grasp", "close", "verify", "return", "done"]
    # No still flag ever came: PLAN followed from tracking alone, and the approach was servoed.
    assert "no wait for stillness" in task.transitions[1].reason
    by_state = {o.state: o.mode for o in outs if o.state in (TaskState.PREGRASP, TaskState.GRASP)}
    assert set(by_state.values()) == {"servo"}
    # The jaw opened on the way to the pre-grasp and closed at the grasp, never jumping (its velocity limit).
    jaw = np.array([o.jaw for o in outs])
    assert np.max(np.abs(np.diff(jaw))) <= psm.params.jaw.max_velocity * DT * (1 + 1e-9)
    at_grasp = [o.jaw for o in outs if o.state is TaskState.GRASP]
    assert min(at_grasp) == pytest.approx(task.cfg.jaw_open_rad)


def test_the_jaws_close_inside_the_tolerance_and_on_the_needle(psm: PSM, mpc_run) -> None:
    task, outs = mpc_run
    c = task.cfg
    dp, dr = task.moving_close_error
    assert dp <= c.moving_capture_tolerance_m
    assert dr <= c.moving_capture_tolerance_rad
    # The true grasp pose when the jaws reached the wire (the grip angle): the planned grasp (the needle
    # centre in the home orientation, FakePlanner) carried by the needle, against the streamed setpoint then.
    t_close = next(tr.t for tr in task.transitions if tr.target is TaskState.CLOSE)
    gripped = next(o for o in outs if o.t > t_close and o.jaw <= c.moving_grip_jaw_rad)
    T_tip = psm.fk(gripped.q)
    goal = CENTRE_RC + V_NEEDLE_RC * gripped.t
    assert np.linalg.norm(T_tip[:3, 3] - goal) <= c.moving_close_tolerance_m
    R_home = psm.fk(psm.q_home)[:3, :3]
    assert rotation_angle(T_tip[:3, :3].T @ R_home) <= c.moving_close_tolerance_rad


def test_the_arm_tracks_while_the_jaws_close_and_holds_once_they_reach_the_wire(psm: PSM, mpc_run) -> None:
    """In CLOSE the arm servoes on the grasp while the commanded jaw is wider than the grip angle; from it on
    it holds (brakes to rest), so it never pulls a gripped needle against the hand; VERIFY lifts from rest."""
    task, outs = mpc_run
    closing = [o for o in outs if o.state is TaskState.CLOSE]
    grip = task.cfg.moving_grip_jaw_rad
    assert {o.mode for o in closing if o.jaw > grip} == {"servo"}
    after = [o for o in closing if o.jaw <= grip]
    assert after
    assert {o.mode for o in after} == {"hold"}
    q = np.array([o.q for o in after])
    assert np.array_equal(q[-1], q[-2])  # at rest before the lift
    rest = np.flatnonzero(np.all(np.diff(q, axis=0) == 0.0, axis=1))
    assert rest.size
    assert np.all(np.diff(rest) == 1)


def test_the_jaws_never_close_outside_the_tolerance(psm: PSM) -> None:
    # 10 um: far below what a servo on a moving goal holds; the task waits in GRASP until its timeout.
    task = make_moving_task(psm, moving_close_tolerance_m=1e-5, motion_timeout_s=3.0, moving_grasp_timeout_s=60.0)
    outs = run(task, psm, moving_script(psm), 20.0)
    assert TaskState.CLOSE not in [tr.target for tr in task.transitions]
    assert task.state is TaskState.FAILED
    assert "timeout in grasp" in task.transitions[-1].reason
    assert max(o.jaw for o in outs if o.state is TaskState.GRASP) == pytest.approx(task.cfg.jaw_open_rad)


def test_the_predicted_error_is_the_relative_poses_constant_velocity_extrapolation(psm: PSM) -> None:
    task = make_moving_task(psm)
    task.start(0.0, psm.q_home)
    T_tip = psm.fk(task._q)
    e0, v = np.array([0.002, -0.001, 0.0005]), np.array([-0.004, 0.003, 0.001])  # [m], [m/s] in /rc
    w_tip = np.array([0.0, 0.05, -0.02])  # [rad/s], the goal turning about the tip's own axes
    window, Tc = task.cfg.moving_fit_window_s, 0.4
    assert task.predicted_close_error(Tc) is None  # nothing kept yet
    ts = np.arange(0.0, window + 0.5 * DT, DT)
    for t in ts:
        goal = transform(T_tip[:3, :3] @ so3_exp(w_tip * t), T_tip[:3, 3] + e0 + v * t)
        task._observe_grasp_error(float(t), goal)
    dp_now, dr_now, dp, dr = task.predicted_close_error(Tc)
    t_end = ts[-1]
    # Exact for a straight line: the position error e0 + v t, the rotation vector w_tip t (in the tip frame).
    assert dp_now == pytest.approx(np.linalg.norm(e0 + v * t_end), rel=1e-9)
    assert dp == pytest.approx(np.linalg.norm(e0 + v * (t_end + Tc)), rel=1e-9)
    assert dr_now == pytest.approx(np.linalg.norm(w_tip) * t_end, rel=1e-6)
    assert dr == pytest.approx(np.linalg.norm(w_tip) * (t_end + Tc), rel=1e-6)


def test_without_grasp_moving_the_paper_protocol_waits_for_stillness(psm: PSM) -> None:
    config = TaskConfig(predict_target=True, motion_timeout_s=6.0)
    task = PickupTask(psm, make_controller("mpc", ServoConfig(), psm), FakePlanner(psm), EYE, EYE, config)
    run(task, psm, moving_script(psm), 3.0)  # the needle never stills: the task follows
    assert states(task) == ["follow"]


def test_dls_lags_the_moving_grasp_by_v_tau_and_never_closes(psm: PSM) -> None:
    # The DLS law reacts to the error: its steady lag is |v| tau = 7.2 mm/s x 0.2 s = 1.44 mm, outside the
    # 1 mm tolerance, so on this needle it waits in GRASP until the timeout (the MPC closes: tests above).
    task = make_moving_task(psm, law="dls", motion_timeout_s=3.0, moving_grasp_timeout_s=60.0)
    outs = run(task, psm, moving_script(psm), 20.0)
    assert task.state is TaskState.FAILED
    assert "timeout in grasp" in task.transitions[-1].reason
    t_grasp = next(tr.t for tr in task.transitions if tr.target is TaskState.GRASP)
    late = [o for o in outs if o.state is TaskState.GRASP and o.t > t_grasp + 2.0]  # steady: 10 tau in
    lag = [np.linalg.norm(psm.fk(o.q)[:3, 3] - (CENTRE_RC + V_NEEDLE_RC * o.t)) for o in late]
    tau = ServoConfig().dls.time_constant_s
    assert np.mean(lag) == pytest.approx(np.linalg.norm(V_NEEDLE_RC) * tau, rel=0.05)


def test_a_grasp_not_closed_in_time_is_abandoned_and_planned_again(psm: PSM) -> None:
    task = make_moving_task(psm, moving_close_tolerance_m=1e-5, moving_grasp_timeout_s=1.0, follow_timeout_s=60.0)
    run(task, psm, moving_script(psm), 6.0)
    visits = states(task)
    assert visits[:5] == ["follow", "plan", "pregrasp", "grasp", "follow"]
    assert "not within the closing tolerance in 1 s" in task.transitions[4].reason
    assert visits.count("plan") >= 2  # planned again from FOLLOW


def test_a_jumping_estimate_is_not_followed_and_ends_the_approach(psm: PSM) -> None:
    """In GRASP the estimate jumps 10 mm (a flip round the jaws, say): the arm holds instead of chasing it,
    and after `moving_implausible_s` the task goes back to FOLLOW."""
    base = moving_script(psm)
    jump: dict[str, float] = {}

    def script(t: float, task: PickupTask) -> NeedleEstimate:
        est = base(t, task)
        if task.state is TaskState.GRASP or "t" in jump:
            jump.setdefault("t", t + 0.2)  # 0.2 s into GRASP
        if "t" in jump and t >= jump["t"] and task.state is not TaskState.FOLLOW:
            return moving_estimate(t, CENTRE_RC + V_NEEDLE_RC * t + np.array([0.010, 0.0, 0.0]), V_NEEDLE_RC)
        return est

    task = make_moving_task(psm, moving_grasp_timeout_s=60.0, moving_close_tolerance_m=1e-5)
    outs = run(task, psm, script, 4.0)
    back = next(tr for tr in task.transitions if tr.source is TaskState.GRASP)
    assert back.target is TaskState.FOLLOW
    # 10 mm, plus the needle's own motion since the last goal servoed on (7.2 mm/s for 0.5 s at most)
    jumped_mm = float(back.reason.split("jumped ")[1].split(" mm")[0])
    assert 10.0 <= jumped_mm <= 10.0 + np.linalg.norm(V_NEEDLE_RC) * 1e3 * 0.5 + 0.1
    assert back.t == pytest.approx(jump["t"] + task.cfg.moving_implausible_s, abs=2 * DT)
    held = [o for o in outs if jump["t"] + 0.01 <= o.t < back.t]
    assert held
    assert all(o.mode == "hold" for o in held)
    # The abandon asks the estimator to start over, once; the grasp is planned again only on fresh tracking.
    asked = [o.t for o in outs if o.reacquire]
    assert asked == [pytest.approx(back.t, abs=DT / 2)]
    replan = next(tr for tr in task.transitions if tr.t > back.t and tr.target is TaskState.PLAN)
    assert replan.t - back.t == pytest.approx(task.cfg.moving_track_s, abs=2 * DT)


def test_an_abandon_for_time_or_with_reacquire_off_keeps_the_estimators_track(psm: PSM) -> None:
    task = make_moving_task(psm, moving_close_tolerance_m=1e-5, moving_grasp_timeout_s=1.0, follow_timeout_s=60.0)
    outs = run(task, psm, moving_script(psm), 4.0)
    assert "not within the closing tolerance" in task.transitions[4].reason
    assert not any(o.reacquire for o in outs)
    jumped = make_moving_task(psm, moving_reacquire_on_jump=False, moving_grasp_timeout_s=60.0,
                              moving_close_tolerance_m=1e-5)
    outs = run(jumped, psm, lambda t, task: moving_estimate(t, CENTRE_RC + (0.01 if t > 2.0 else 0.0), V_NEEDLE_RC),
               3.0)
    assert any("jumped" in tr.reason for tr in jumped.transitions)
    assert not any(o.reacquire for o in outs)


def test_a_needle_lost_in_follow_brings_the_tip_home_until_it_is_seen_again(psm: PSM) -> None:
    """No estimate from 1.5 to 5 s: the arm holds for `moving_lost_home_s`, then servoes the tip back to
    where it started; seen again, it follows the needle."""
    def script(t: float, task: PickupTask) -> NeedleEstimate | None:
        return None if 1.5 <= t < 5.0 else moving_estimate(t, CENTRE_RC, np.zeros(3))

    task = make_moving_task(psm, moving_track_s=60.0, follow_timeout_s=60.0)  # never plans: FOLLOW only
    outs = run(task, psm, script, 6.0)
    home = psm.fk(psm.q_home)[:3, 3]
    tip = {round(o.t, 3): psm.fk(o.q)[:3, 3] for o in outs}
    assert np.linalg.norm(tip[1.5] - home) > 0.01  # it had followed the needle away from home
    wait_s = task.cfg.moving_lost_home_s
    assert all(o.mode == "hold" for o in outs if 1.5 < o.t < 1.5 + wait_s - DT)
    assert all(o.mode == "servo" for o in outs if 1.5 + wait_s + DT < o.t < 5.0)
    assert np.linalg.norm(tip[4.999] - home) < 1e-3
    assert np.linalg.norm(tip[6.0] - home) > 0.01  # following again
    never = make_moving_task(psm, moving_track_s=60.0, follow_timeout_s=60.0, moving_lost_home_s=None)
    assert all(o.mode == "hold" for o in run(never, psm, script, 4.0) if o.t > 1.5 + DT)
