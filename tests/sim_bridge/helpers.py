"""Test helpers: a damped-least-squares IK on `planner.kinematics.PSM` and a scripted grasp (tests only)."""

from __future__ import annotations

import math

import numpy as np

from experiments.render_sequences import grasp_pose_world
from planner.frames import inverse, rotation_angle
from planner.kinematics import PSM
from sim_bridge.world import SimWorld


def dls_ik(psm: PSM, T_rc_tip: np.ndarray, q0: np.ndarray, iters: int = 200) -> np.ndarray:
    """Tip pose -> joints, from `q0`; raises AssertionError if it does not converge to 1e-9 m / 1e-9 rad."""
    q = np.array(q0, dtype=float)
    for _ in range(iters):
        T = psm.fk(q)
        e = np.empty(6)
        e[:3] = T_rc_tip[:3, 3] - T[:3, 3]
        R = T_rc_tip[:3, :3] @ T[:3, :3].T
        ang = rotation_angle(R)
        w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        e[3:] = w * (0.5 if ang < 1e-9 else ang / (2 * math.sin(ang)))
        if np.abs(e).max() < 1e-10:
            break
        J = psm.jacobian(q)
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
        q = np.clip(q, psm.lower, psm.upper)
    assert np.abs(e).max() < 1e-9, f"IK did not converge: {e}"
    return q


def stream_line(world: SimWorld, psm: PSM, T_rc_ws0: np.ndarray, T_rc_ws1: np.ndarray, q_seed: np.ndarray,
                duration: float) -> np.ndarray:
    """Stream servo_jp along a straight tip line (rotation fixed to the end pose) over `duration` [s]."""
    n = max(1, round(duration / world.period))
    q = q_seed
    for k in range(1, n + 1):
        s = k / n
        s = s * s * s * (10 - 15 * s + 6 * s * s)
        T = T_rc_ws1.copy()
        T[:3, 3] = (1 - s) * T_rc_ws0[:3, 3] + s * T_rc_ws1[:3, 3]
        q = dls_ik(psm, T, q)
        world.arm.servo_jp(q)
        world.tick()
    return q


def approach_open(world: SimWorld, psm: PSM, T_rw: np.ndarray, T_grasp: np.ndarray,
                  open_deg: float = 60.0) -> np.ndarray:
    """To the pre-grasp 15 mm back along the grasp's z with the jaws open `open_deg`, then a straight line
    onto `T_grasp` (world) in 0.8 s and 0.1 s at rest; returns the joints there."""
    T_pre = T_grasp.copy()
    T_pre[:3, 3] = T_grasp[:3, 3] - 0.015 * T_grasp[:3, 2]
    q_pre = dls_ik(psm, T_rw @ T_pre, world.arm.measured_js().position)
    world.arm.move_jp(q_pre)
    world.arm.jaw.move_jp(math.radians(open_deg))
    while world.arm.is_busy() or world.arm.jaw.is_busy():
        world.tick()
    q = stream_line(world, psm, T_rw @ T_pre, T_rw @ T_grasp, q_pre, 0.8)
    world.run_for(0.1)
    return q


def scripted_grasp(world: SimWorld, fraction_from_tip: float, offset_world: np.ndarray | None = None,
                   lift: float = 0.010, hold: float = 1.0) -> dict[str, float]:
    """Approach, close, release, lift `lift` [m] along world z, hold `hold` [s]. Returns drift numbers."""
    psm = PSM.default()
    T_wr = world.ground_truth.T_world_rc()
    T_rw = inverse(T_wr)
    T_grasp = grasp_pose_world(world, fraction_from_tip, offset_world=offset_world)
    q = approach_open(world, psm, T_rw, T_grasp)
    world.arm.jaw.move_jp(math.radians(-20))
    while world.arm.jaw.is_busy():
        world.tick()
    world.run_for(0.2)
    world.grasper.release(world.time)
    world.run_for(0.6)
    gt = world.ground_truth
    T_tn0 = gt.T_tip_needle()
    T_lift = T_grasp.copy()
    T_lift[:3, 3] += np.array([0.0, 0.0, lift])
    stream_line(world, psm, T_rw @ T_grasp, T_rw @ T_lift, q, 1.0)
    drift_max = 0.0
    for _ in range(round(hold / world.period)):
        world.tick()
        drift_max = max(drift_max, float(np.linalg.norm(gt.T_tip_needle()[:3, 3] - T_tn0[:3, 3])))
    T_tn1 = gt.T_tip_needle()
    return {
        "drift_m": float(np.linalg.norm(T_tn1[:3, 3] - T_tn0[:3, 3])),
        "drift_max_m": drift_max,
        "drift_rad": rotation_angle(T_tn0[:3, :3].T @ T_tn1[:3, :3]),
        "needle_rise_m": float(gt.T_world_needle()[2, 3] - world.cfg.needle.T_world_needle[2, 3]),
        "contacts": float(sum(gt.jaw_needle_contacts())),
    }
