"""Physical grasps: contacts and friction only (the assistant's weld is off while the grasp is judged)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.errors import SimStateError
from sim_bridge.grasp_eval import GraspOutcome, HoldMonitor, classify, grasp_placement
from tests.sim_bridge.helpers import grasp_pose_world, scripted_grasp

LIFT = 0.010  # [m] the verification lift
HOLD = 1.0  # [s]
FRACTION = 0.4  # arc fraction from the tip of the scripted grasp


@pytest.fixture
def fresh(world):
    world.reset()
    return world


def test_scripted_grasp_at_a_good_pose_holds_through_the_lift(fresh):
    r = scripted_grasp(fresh, FRACTION, lift=LIFT, hold=HOLD)
    gt = fresh.ground_truth
    assert not gt.assistant_holding()
    assert fresh.env.sim.data._data.eq_active[fresh.env.ids.weld_id] == 0  # no weld holds the needle
    a, b = gt.jaw_needle_contacts()
    assert a > 0
    assert b > 0
    assert r["drift_max_m"] < 1e-4  # the needle stays put in the jaws: < 0.1 mm through lift and hold
    assert r["drift_rad"] < 1e-3
    assert r["needle_rise_m"] == pytest.approx(LIFT, abs=5e-4)
    placement = grasp_placement(gt, fresh.params.jaw.length)
    assert placement.arc_fraction_from_tip == pytest.approx(FRACTION, abs=0.02)
    assert placement.jaw_plane_angle_deg == pytest.approx(90.0, abs=3.0)
    assert placement.depth_in_jaws == pytest.approx(0.005, abs=1.5e-3)
    assert classify(True, placement, FRACTION, 0.05) is GraspOutcome.SUCCESS
    monitor = HoldMonitor(gt)
    monitor.start()
    for _ in range(100):
        fresh.tick()
        monitor.update()
    result = monitor.result()
    assert result.held
    assert result.drift_max < 1e-5


def test_grasp_5mm_off_the_needle_does_not_hold(fresh):
    T = grasp_pose_world(fresh, FRACTION)
    r = scripted_grasp(fresh, FRACTION, offset_world=0.005 * T[:3, 1], lift=LIFT, hold=HOLD)
    gt = fresh.ground_truth
    assert sum(gt.jaw_needle_contacts()) == 0
    assert r["needle_rise_m"] < -0.01  # released by the assistant, nothing holds it: it fell
    placement = grasp_placement(gt, fresh.params.jaw.length)
    assert classify(False, placement, FRACTION, 0.05) in (GraspOutcome.NO_GRASP, GraspOutcome.FAIL)


def test_release_by_the_assistant_drops_the_needle_and_retracts(fresh):
    gt = fresh.ground_truth
    z0 = gt.T_world_needle()[2, 3]
    g0 = fresh.grasper.T_world_grasper()
    fresh.grasper.release(fresh.time)
    fresh.run_for(0.6)
    assert gt.T_world_needle()[2, 3] < z0 - 0.02  # fell onto the /ws floor (45 mm below)
    assert gt.T_world_needle()[2, 3] > -0.001  # ... and rests on it, not through it
    moved = fresh.grasper.T_world_grasper()[:3, 3] - g0[:3, 3]
    assert np.linalg.norm(moved) == pytest.approx(fresh.cfg.grasper.retract_distance, abs=1e-6)
    with pytest.raises(SimStateError):
        fresh.grasper.release(fresh.time)


def test_assistant_moves_the_needle_and_holds_it_still(fresh):
    gt = fresh.ground_truth
    T_target = gt.T_world_needle().copy()
    T_target[:3, 3] += np.array([0.005, -0.003, 0.004])
    fresh.grasper.move_needle_to(T_target, fresh.time, 0.5)
    fresh.run_for(0.7)
    np.testing.assert_allclose(gt.T_world_needle()[:3, 3], T_target[:3, 3], atol=1e-4)
    fresh.grasper.wander(fresh.time, amplitude=0.004, angle_amplitude=0.1, max_frequency=0.5, seed=3)
    fresh.run_for(1.0)
    assert np.linalg.norm(gt.T_world_needle()[:3, 3] - T_target[:3, 3]) < 0.008
    fresh.grasper.hold_still()
    p = gt.T_world_needle()[:3, 3].copy()
    fresh.run_for(0.3)
    np.testing.assert_allclose(gt.T_world_needle()[:3, 3], p, atol=5e-5)
