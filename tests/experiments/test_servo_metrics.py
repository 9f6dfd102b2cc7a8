"""The ablation's servo metrics, on command streams whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.servo_metrics import (
    FALLBACK_LOG_CAP,
    SETTLE_TOLERANCE_M,
    CommandStream,
    ServoRecorder,
    ServoStep,
    limit_violations,
    servo_metrics,
)
from planner.kinematics import PSM
from servo.types import CommandSource, ServoCommand, ServoTarget

DT = 0.002  # [s] the trial's 500 Hz


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def _stream(q: np.ndarray) -> CommandStream:
    s = CommandStream(DT)
    for row in q:
        s.append(row)
    return s


def _bare_recorder() -> ServoRecorder:
    rec = ServoRecorder.__new__(ServoRecorder)
    rec.steps, rec.holds, rec.brakes = [], [], 0
    return rec


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class _Scripted:
    """A controller that returns the commands it is given, one per step or brake (the recorder's input)."""

    def __init__(self) -> None:
        self.next: ServoCommand | None = None

    def step(self, target: ServoTarget) -> ServoCommand:
        assert self.next is not None
        return self.next

    def brake(self) -> ServoCommand:
        assert self.next is not None
        return self.next


def _command(q: np.ndarray, source: CommandSource = CommandSource.MPC, events: tuple[str, ...] = (),
             active_rows: int = 0, status: str = "solved") -> ServoCommand:
    return ServoCommand(q=q.copy(), qd=np.zeros(6), source=source, solver_status=status, iterations=5,
                        solve_time_s=1e-4, events=events, active_rows=active_rows)


def test_limit_violations_count_each_kind_once(psm: PSM) -> None:
    q = np.tile(psm.q_home, (10, 1))
    assert limit_violations(psm, q, DT) == 0
    bad = q.copy()
    bad[3, 0] = psm.upper[0] + 1e-6  # outside a joint limit (and the jumps in and out exceed the speed)
    assert limit_violations(psm, bad, DT) == 2  # row 3 (position and speed), row 4 (speed back)
    shallow = q.copy()
    shallow[5:, psm.insertion_index] = psm.params.safety.min_insertion - 1e-4  # the RCM rule, held
    n = limit_violations(psm, shallow, DT)
    assert n == 5  # rows 5..9 break the insertion rule (the 0.1 mm step is within the speed limit)
    fast = q.copy()
    fast[6:, 1] += 1.01 * psm.max_velocity[1] * DT  # one step 1 % over the velocity limit
    assert limit_violations(psm, fast, DT) == 1


def test_tracking_rms_settle_time_and_solve_times(psm: PSM) -> None:
    rec = _bare_recorder()  # no controller: the steps are written by hand
    p = psm.fk(psm.q_home)[:3, 3]
    errors = [0.002] * 50 + [0.0003] * 50  # 2 mm while moving, then 0.3 mm (under the 0.5 mm tolerance)
    for k, e in enumerate(errors):
        rec.steps.append(ServoStep(k * DT, p + np.array([e, 0.0, 0.0]), psm.q_home.copy(), CommandSource.MPC,
                                   1e-3 * (1 + k % 2), 10, ("clamp:velocity:yaw",) if k < 3 else ()))
    t_still = 20 * DT
    m = servo_metrics(psm, rec, _stream(np.tile(psm.q_home, (5, 1))), t_still, t_close=1.5)
    assert m["tracking_rms_mm"] == pytest.approx(math.sqrt((50 * 2.0**2 + 50 * 0.3**2) / 100), rel=1e-9)
    assert m["settle_time_s"] == pytest.approx(49 * DT - t_still)  # last step above the tolerance: k = 49
    assert errors[49] > SETTLE_TOLERANCE_M > errors[50]
    assert m["clamps"] == 3
    assert m["fallbacks"] == 0
    assert m["solve_time_ms"]["median"] == pytest.approx(1.5)
    assert m["time_to_grasp_s"] == 1.5
    assert m["limit_violations"] == 0


def test_peak_speed_and_jerk_of_a_cubic(psm: PSM) -> None:
    """q(t) = c t^3 on joint 0: the third difference at step dt is exactly 6 c dt^3."""
    c = 0.5  # [rad/s^3]
    t = np.arange(200) * DT
    q = np.tile(psm.q_home, (len(t), 1))
    q[:, 0] += c * t**3
    rec = _bare_recorder()
    m = servo_metrics(psm, rec, _stream(q), None, None)
    assert m["peak_joint_jerk_frac"] == pytest.approx(6 * c / psm.max_jerk[0], rel=1e-6)
    assert m["p99_joint_jerk_frac"] == pytest.approx(6 * c / psm.max_jerk[0], rel=1e-6)
    v_max = (q[-1, 0] - q[-2, 0]) / DT  # the last difference is the largest (q'' > 0)
    assert m["peak_joint_speed_frac"] == pytest.approx(v_max / psm.max_velocity[0], rel=1e-9)
    assert m["tracking_rms_mm"] is None
    assert m["settle_time_s"] is None


def _drive(rec: ServoRecorder, clock: _Clock, inner: _Scripted, t: float, cmd: ServoCommand,
           brake: bool = False) -> None:
    clock.t, inner.next = t, cmd
    rec.brake() if brake else rec.step(ServoTarget.position((0.0, 0.0, -0.12)))


def test_servo_only_jerk_skips_windows_across_a_gap_and_splits_filter_and_law_windows(psm: PSM) -> None:
    """Controller steps on q0 = c t^3 (third difference 6 c dt^3 exactly); a skipped tick followed by a
    0.1 rad jump (a Ruckig path between two FOLLOWs) is in no servo window; a bump d on q4 at one step with
    a filter event shows only in the 4 windows that contain it: the third difference's weights (1, -3, 3, -1)
    make it d, 3 d, 3 d, d there. The same bump at a DLS fallback step (no event) is a law window's, not an
    OSQP-solved one's."""
    c, bump, m = 0.5, 1.5e-7, 15  # [rad/s^3], [rad] (d alone: 0.78 of the law's jerk, 3 d: 2.3), the bumped step
    fb = 45  # a fallback step with the same bump
    clock, inner = _Clock(), _Scripted()
    rec = ServoRecorder(inner, clock)  # type: ignore[arg-type]
    ticks = [*range(30), *range(31, 60)]  # tick 30 skipped
    for k in ticks:
        q = psm.q_home.copy()
        q[0] += c * (k * DT) ** 3 + (0.1 if k > 30 else 0.0)
        q[4] += bump if k in (m, fb) else 0.0
        src = CommandSource.DLS_FALLBACK if k == fb else CommandSource.MPC
        _drive(rec, clock, inner, k * DT, _command(q, src, ("clamp:velocity:wrist_pitch",) if k == m else ()))
    law = 6 * c / psm.max_jerk[0]
    filt = 3 * bump / DT**3 / psm.max_jerk[4]
    assert filt > 2 * law  # the bump is the filter windows' peak
    out = servo_metrics(psm, rec, _stream(np.tile(psm.q_home, (4, 1))), None, None)
    assert out["law_peak_joint_jerk_frac"] == pytest.approx(filt, rel=1e-6)  # the fallback's bump
    assert out["solved_peak_joint_jerk_frac"] == pytest.approx(law, rel=1e-6)  # the cubic alone
    assert out["filter_event_steps"] == {"clamp:velocity": 1}
    assert out["filter_peak_joint_jerk_frac"] == pytest.approx(filt, rel=1e-6)
    assert out["servo_peak_joint_jerk_frac"] == pytest.approx(filt, rel=1e-6)
    # 27 + 26 windows; the 4 largest are `filt` (a bump in the middle of the window; at its ends d alone is
    # below `law`): numpy's linear p99 at rank 0.99 x 52 = 51.48 lies among them.
    assert filt / 3 < law
    assert out["servo_p99_joint_jerk_frac"] == pytest.approx(filt, rel=1e-6)
    assert out["clamps"] == out["filter_interventions"] == 1
    assert out["constraint_activity"] == pytest.approx(1 / len(ticks))
    assert out["brake_peak_joint_jerk_frac"] is None  # no brake


def test_brake_windows_and_the_join_from_the_law(psm: PSM) -> None:
    """Steps on q0 = c t^3, then brakes holding the last setpoint: the brake windows' peak is the third
    difference across the join, -2 q[K-1] + 3 q[K-2] - q[K-3] (the held samples equal q[K-1])."""
    c, K = 0.5, 20
    clock, inner = _Clock(), _Scripted()
    rec = ServoRecorder(inner, clock)  # type: ignore[arg-type]
    q_of = [c * (k * DT) ** 3 for k in range(K)]
    for k in range(K):
        q = psm.q_home.copy()
        q[0] += q_of[k]
        _drive(rec, clock, inner, k * DT, _command(q, source=CommandSource.DLS, status=""))
    for k in range(K, K + 5):
        q = psm.q_home.copy()
        q[0] += q_of[-1]
        _drive(rec, clock, inner, k * DT, _command(q, source=CommandSource.HOLD, status=""), brake=True)
    out = servo_metrics(psm, rec, _stream(np.tile(psm.q_home, (4, 1))), None, None)
    join = abs(-2 * q_of[-1] + 3 * q_of[-2] - q_of[-3]) / DT**3 / psm.max_jerk[0]
    assert out["brake_peak_joint_jerk_frac"] == pytest.approx(join, rel=1e-6)
    assert out["brake_steps"] == 5
    assert len(rec.holds) == 5
    assert out["servo_peak_joint_jerk_frac"] == pytest.approx(6 * c / psm.max_jerk[0], rel=1e-6)
    # DLS: no QP, so no OSQP share, no active rows, no OSQP-solved windows.
    assert out["osqp_solved_share"] is None
    assert out["solved_peak_joint_jerk_frac"] is None
    assert out["qp_active_share"] == 0.0
    assert out["fallbacks"] == 0
    assert out["fallback_log"] == []


def test_mpc_fallbacks_active_rows_and_time_after_presentation(psm: PSM) -> None:
    clock, inner = _Clock(), _Scripted()
    rec = ServoRecorder(inner, clock)  # type: ignore[arg-type]
    n = 100
    fallback_at = {10: "maximum iterations reached", 57: "primal infeasible"}
    active = set(range(20, 30))  # QP rows bind here
    events = {25, 80}  # the filter acts at one step with and one without active rows
    for k in range(n):
        src = CommandSource.DLS_FALLBACK if k in fallback_at else CommandSource.MPC
        _drive(rec, clock, inner, k * DT, _command(psm.q_home, src, ("trim:velocity:yaw",) if k in events else (),
                                                   3 if k in active else 0, fallback_at.get(k, "solved")))
    out = servo_metrics(psm, rec, _stream(np.tile(psm.q_home, (4, 1))), None, t_close=6.5, t_presented=1.25)
    assert out["osqp_solved_share"] == pytest.approx((n - 2) / n)
    assert out["fallbacks"] == 2
    assert out["fallback_log"] == [[pytest.approx(10 * DT), "maximum iterations reached"],
                                   [pytest.approx(57 * DT), "primal infeasible"]]
    assert out["qp_active_share"] == pytest.approx(10 / n)
    assert out["constraint_activity"] == pytest.approx(11 / n)  # 10 active + step 80 (25 is among the active)
    assert out["filter_event_steps"] == {"trim:velocity": 2}
    assert out["time_to_grasp_s"] == 6.5
    assert out["time_to_grasp_after_present_s"] == pytest.approx(5.25)
    assert servo_metrics(psm, rec, _stream(np.zeros((0, 6))), None, None, 1.0)["time_to_grasp_after_present_s"] is None


def test_fallback_log_is_capped_but_the_count_is_not(psm: PSM) -> None:
    rec = _bare_recorder()
    for k in range(FALLBACK_LOG_CAP + 10):
        rec.steps.append(ServoStep(k * DT, np.zeros(3), psm.q_home.copy(), CommandSource.DLS_FALLBACK, 0.0, 400, (),
                                   f"status {k}", 0))
    out = servo_metrics(psm, rec, _stream(np.tile(psm.q_home, (4, 1))), None, None)
    assert out["fallbacks"] == FALLBACK_LOG_CAP + 10
    assert len(out["fallback_log"]) == FALLBACK_LOG_CAP
    assert out["fallback_log"][-1][1] == f"status {FALLBACK_LOG_CAP - 1}"
    assert out["osqp_solved_share"] == 0.0
