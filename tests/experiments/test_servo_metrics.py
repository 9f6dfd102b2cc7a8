"""The ablation's servo metrics, on command streams whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.servo_metrics import (
    SETTLE_TOLERANCE_M,
    CommandStream,
    ServoRecorder,
    ServoStep,
    limit_violations,
    servo_metrics,
)
from planner.kinematics import PSM
from servo.types import CommandSource

DT = 0.002  # [s] the trial's 500 Hz


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def _stream(q: np.ndarray) -> CommandStream:
    s = CommandStream(DT)
    for row in q:
        s.append(row)
    return s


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
    rec = ServoRecorder.__new__(ServoRecorder)  # no controller: the steps are written by hand
    rec.steps, rec.brakes = [], 0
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
    rec = ServoRecorder.__new__(ServoRecorder)
    rec.steps, rec.brakes = [], 0
    m = servo_metrics(psm, rec, _stream(q), None, None)
    assert m["peak_joint_jerk_frac"] == pytest.approx(6 * c / psm.max_jerk[0], rel=1e-6)
    assert m["p99_joint_jerk_frac"] == pytest.approx(6 * c / psm.max_jerk[0], rel=1e-6)
    v_max = (q[-1, 0] - q[-2, 0]) / DT  # the last difference is the largest (q'' > 0)
    assert m["peak_joint_speed_frac"] == pytest.approx(v_max / psm.max_velocity[0], rel=1e-9)
    assert m["tracking_rms_mm"] is None
    assert m["settle_time_s"] is None
