"""Latency-aware estimates in the task (`TaskConfig.latency_aware`, servo.freshness): the freshness limit
follows the stream's measured latency, and FOLLOW servos to the estimate predicted to the control tick."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation.state import NeedleEstimate, TrackerCounters, TrackStatus
from planner.frames import transform
from planner.kinematics import PSM
from servo.freshness import StreamLatency
from servo.task import PickupTask, TaskState
from tests.servo.test_task import CENTRE_RC, grasped_script, make_task, run, states

FRAME_S = 0.04  # 25 Hz


def _est(stamp: float, centre: np.ndarray, velocity: np.ndarray | None = None) -> NeedleEstimate:
    return NeedleEstimate(stamp, TrackStatus.TRACKING, True, transform(np.eye(3), centre), None, None, velocity,
                          None if velocity is None else np.zeros(3), (), None, 0, TrackerCounters())


def delayed(script, latency_s: float, drop_every: int = 0):
    """`script`'s estimates as a camera at 25 Hz with `latency_s` delivers them: at tick t, the newest frame
    captured at or before t - latency (every `drop_every`-th frame dropped)."""
    held: dict[str, NeedleEstimate] = {}

    def wrapped(t: float, task: PickupTask) -> NeedleEstimate | None:
        k = math.floor((t - latency_s) / FRAME_S + 1e-9)
        if k < 0 or (drop_every and k % drop_every == 0):
            return held.get("e")
        stamp = k * FRAME_S
        if "e" not in held or held["e"].timestamp < stamp:
            e = script(stamp, task)
            held["e"] = NeedleEstimate(stamp, e.status, e.still, e.T_ee_needle, e.T_rc_needle, e.covariance,
                                       e.velocity, e.angular_velocity, e.observations, e.update, e.still_frames,
                                       e.counters)
        return held["e"]

    return wrapped


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def test_stream_latency_is_the_median_of_the_deliveries() -> None:
    s = StreamLatency(5)
    assert s.latency_s is None
    assert s.frame_period_s is None
    for k in range(10):
        s.observe(k * FRAME_S + 0.2 + (0.1 if k == 7 else 0.0), _est(k * FRAME_S, CENTRE_RC))  # one late frame
        s.observe(k * FRAME_S + 0.21, _est(k * FRAME_S, CENTRE_RC))  # the same frame again: not a delivery
    assert s.latency_s == pytest.approx(0.2)
    assert s.frame_period_s == pytest.approx(FRAME_S)
    e = _est(9 * FRAME_S, CENTRE_RC)
    assert s.is_fresh(9 * FRAME_S + 0.2 + 2 * FRAME_S - 1e-6, e, 2.0, 0.12, 0.5)
    assert not s.is_fresh(9 * FRAME_S + 0.2 + 2 * FRAME_S + 0.002, e, 2.0, 0.12, 0.5)
    assert not s.is_fresh(9 * FRAME_S + 0.2, e, 2.0, 0.12, 0.15)  # never beyond max_prediction_s


@pytest.mark.parametrize("latency_s", [0.1, 0.2])
def test_fixed_age_limit_stalls_and_latency_aware_runs(psm: PSM, latency_s: float) -> None:
    """The fixed 0.12 s limit on the capture time makes a 0.1-0.2 s stream stale between frames, so the
    still flag never holds for 0.5 s (today's 0/4 at 0.1 s); the latency-aware task picks the needle up."""
    fixed = make_task(psm, follow_timeout_s=3.0, latency_aware=False)
    run(fixed, psm, delayed(grasped_script(psm), latency_s), 3.5)
    assert states(fixed) == ["follow", "failed"]
    if latency_s < 0.2:
        return  # the whole pick-up at the worst latency only (the test's time)
    aware = make_task(psm, latency_aware=True)
    run(aware, psm, delayed(grasped_script(psm), latency_s, drop_every=20), 30.0)
    assert states(aware) == ["follow", "plan", "pregrasp", "grasp", "close", "verify", "return", "done"]


def test_latency_aware_holds_on_a_stalled_stream(psm: PSM) -> None:
    """Beyond the measured latency plus 2 frame periods without a new frame, the arm holds (as today)."""
    task = make_task(psm, latency_aware=True, still_hold_s=60.0)
    script = delayed(grasped_script(psm), 0.2)
    outs = run(task, psm, lambda t, tk: script(min(t, 1.0), tk), 1.5)
    modes = {round(o.t, 3): o.mode for o in outs}
    assert modes[1.0] == "servo"
    # The last frame delivered by t = 1.0 was captured at 0.8 s: stale after 0.8 + 0.2 + 2 x 0.04 = 1.08 s.
    assert modes[1.07] == "servo"
    assert modes[1.09] == "hold"


def test_follow_servos_to_the_needle_predicted_to_now(psm: PSM) -> None:
    """A needle moving at constant velocity seen 0.2 s late: the latency-aware task's follow target is the
    needle's present position, the fixed-age one (with a limit that accepts the latency) lags by v x 0.2 s."""
    v = np.array([0.004, 0.0, 0.0])  # 4 mm/s

    def moving(t: float, task: PickupTask) -> NeedleEstimate:
        return _est(t, CENTRE_RC + v * t, v)

    tips = {}
    for aware in (True, False):
        task = make_task(psm, latency_aware=aware, max_estimate_age_s=0.3, still_hold_s=60.0)
        outs = run(task, psm, delayed(moving, 0.2), 2.0)
        assert task.state is TaskState.FOLLOW
        tips[aware] = psm.fk(outs[-1].q)[:3, 3]
    lag = v * 0.2
    # The DLS law lags a ramp by v x time_constant (0.2 s) in both cases; the latency adds v x 0.2 s more.
    assert np.linalg.norm(tips[False] - tips[True] + lag) < 0.2 * np.linalg.norm(lag)
