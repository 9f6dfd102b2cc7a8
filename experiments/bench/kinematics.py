"""Bench items of the planner's kinematics: FK and Jacobians (numpy, CasADi, Pinocchio), IK, Ruckig paths.

Inputs are random joint states inside the Cartesian-control limits (insertion >= 5 cm), one per call in
turn, so no call repeats its predecessor's input.
"""

from __future__ import annotations

import numpy as np

from experiments.bench.item import Item, no_call
from planner.casadi_fk import fk_function
from planner.ik import analytic_ik, dls_ik
from planner.kinematics import PSM
from planner.trajectory import JointState, MotionLimits, TrajectoryPlanner

MIN_INSERTION_M = 0.05  # [m] keeps the tip clear of the RCM, where IK is singular
SEED_NOISE_RAD = 0.2  # [rad] distance of the DLS seed from the answer (a tenth of it on the insertion [m])


def kinematics_items(psm: PSM, n_inputs: int, seed: int) -> list[Item]:
    """FK, Jacobian, analytic and DLS IK, and Ruckig segments, on `n_inputs` random states from `seed`.

    Count of `dls_ik`: iterations to converge; -1 marks a seed it did not converge from.
    """
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    lo = psm.cartesian_lower.copy()
    lo[psm.insertion_index] = MIN_INSERTION_M
    Q = rng.uniform(lo, psm.upper, size=(n_inputs, psm.n_joints))
    Ts = [psm.fk(q) for q in Q]
    noise = rng.uniform(-SEED_NOISE_RAD, SEED_NOISE_RAD, size=Q.shape)
    noise[:, psm.insertion_index] *= 0.1
    seeds = np.clip(Q + noise, psm.cartesian_lower, psm.upper)
    model, data, fid = psm.pinocchio.model, psm.pinocchio.data, psm.pinocchio.tip_frame_id
    fk_ca = fk_function(psm.params)
    planner = TrajectoryPlanner(MotionLimits.for_psm(psm))
    jaw = psm.params.jaw
    W = np.column_stack([Q, rng.uniform(jaw.lower, jaw.upper, n_inputs)])
    z7 = np.zeros(7)
    starts = [JointState(w, z7, z7) for w in W]
    n = n_inputs

    def pin_fk(i: int) -> None:
        pin.framesForwardKinematics(model, data, Q[i % n])

    def pin_jac(i: int) -> None:
        pin.computeFrameJacobian(model, data, Q[i % n], fid, pin.LOCAL_WORLD_ALIGNED)

    dls_item = Item("dls_ik", "DLS IK (Pinocchio) to 1e-9 m / 1e-9 rad from a seed within 0.2 rad", no_call,
                    count_name="iterations")

    def dls(i: int) -> None:
        r = dls_ik(psm, Ts[i % n], seeds[i % n])
        dls_item.counts.append(r.iterations if r.converged else -1)

    dls_item.call = dls
    return [
        Item("fk_numpy", "numpy FK, T_rc_tip", lambda i: psm.fk(Q[i % n])),
        Item("fk_casadi", "CasADi FK (compiled Function call)", lambda i: fk_ca(Q[i % n])),
        Item("fk_pinocchio", "Pinocchio framesForwardKinematics", pin_fk),
        Item("jacobian_numpy", "numpy geometric Jacobian", lambda i: psm.jacobian(Q[i % n])),
        Item("jacobian_pinocchio", "Pinocchio computeFrameJacobian (LOCAL_WORLD_ALIGNED)", pin_jac),
        Item("analytic_ik", "closed-form IK incl. input and limit checks", lambda i: analytic_ik(psm, Ts[i % n])),
        dls_item,
        Item("ruckig_7dof", "Ruckig rest-to-rest segment, 6 joints + jaw, incl. checks",
             lambda i: planner.segment(starts[i % n], W[(i + 1) % n])),
        Item("ruckig_path_3step", "home, pre-grasp, grasp, home: 3 chained 7-DoF segments",
             lambda i: planner.through_waypoints([W[i % n], W[(i + 1) % n], W[(i + 2) % n], W[i % n]])),
    ]
