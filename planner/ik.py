"""Inverse kinematics of the PSM: closed form (`analytic_ik`) and damped least squares (`dls_ik`).

Both take a tool-tip pose ``T_rc_tip`` (4x4, RCM frame, [m]) and honour the same rules: every joint
inside its limits, the insertion at least ``safety.min_insertion`` past the RCM (dVRK
SafeDistanceFromRCM, 45 mm), and no goal within ``safety.min_goal_distance_from_rcm`` (1 mm) of the RCM.
A target that breaks a rule raises a subclass of `Unreachable` naming the joint or the rule; nothing is
clamped silently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.checks import as_transform, as_vector
from planner.errors import ConfigError, InvalidInput, JointLimitError, RCMLimitError, Unreachable
from planner.kinematics import PSM
from planner.mdh import link_entries
from planner.psm_params import JointType, PSMParams

__all__ = [
    "DLSResult",
    "DLSStatus",
    "PoseError",
    "Unreachable",
    "analytic_ik",
    "dls_ik",
]

_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi


def _wrap(angle: float) -> float:
    """`angle` wrapped to (-pi, pi] [rad]."""
    return angle - _TWO_PI * math.ceil((angle - math.pi) / _TWO_PI)


def _check_rcm_goal(psm: PSM, p: list[float]) -> None:
    limit = psm.params.safety.min_goal_distance_from_rcm
    dist = math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
    if dist < limit:
        raise RCMLimitError("min_goal_distance_from_rcm", dist, limit, "the goal's distance from the RCM")


# ------------------------------------------------------------------------------------------ analytic


@dataclass(frozen=True)
class _ClosedFormConstants:
    """The numbers the closed form needs, read from `PSMParams` once per PSM."""

    shaft_offset: float  # [m] insertion minus RCM-to-wrist-pitch distance (0.0156 for the LND)
    wrist_link: float  # [m] wrist-pitch axis to tip (a_6 = 0.0091)
    offsets: tuple[float, ...]  # theta offsets of the revolute joints 4..6 [rad]
    r6x: tuple[float, float, float]  # x_6 axis in tip coordinates (row 0 of R_6_tip)
    r6z: tuple[float, float, float]  # z_6 (wrist-yaw) axis in tip coordinates (row 2 of R_6_tip)


# The link structure the closed form is written for: (type, alpha, a != 0 allowed, D != 0 allowed).
_PSM_STRUCTURE = (
    (JointType.REVOLUTE, _HALF_PI), (JointType.REVOLUTE, -_HALF_PI), (JointType.PRISMATIC, _HALF_PI),
    (JointType.REVOLUTE, 0.0), (JointType.REVOLUTE, -_HALF_PI), (JointType.REVOLUTE, -_HALF_PI),
)


def _closed_form_constants(params: PSMParams) -> _ClosedFormConstants:
    joints = params.joints
    if len(joints) != 6:
        raise ConfigError("joints", len(joints), "6 joints for the PSM closed-form IK")
    for i, ((jtype, alpha), spec) in enumerate(zip(_PSM_STRUCTURE, joints, strict=True)):
        if spec.type is not jtype or abs(spec.alpha - alpha) > 1e-12:
            raise ConfigError(f"joints[{i}]", f"{spec.type.value}, alpha={spec.alpha}",
                              f"{jtype.value}, alpha={alpha} (the PSM structure the closed form assumes)")
    # Only the insertion's D/offset, the roll's D and the wrist's a_6 may be non-zero; yaw/pitch offsets
    # must be +-pi/2 because the first-three-joint formulas below bake them in.
    fixed = {
        "joints[0].offset": (joints[0].offset, _HALF_PI), "joints[1].offset": (joints[1].offset, -_HALF_PI),
        "joints[0].D": (joints[0].D, 0.0), "joints[1].D": (joints[1].D, 0.0),
        "joints[0].a": (joints[0].a, 0.0), "joints[1].a": (joints[1].a, 0.0), "joints[2].a": (joints[2].a, 0.0),
        "joints[3].a": (joints[3].a, 0.0), "joints[4].a": (joints[4].a, 0.0), "joints[4].D": (joints[4].D, 0.0),
        "joints[5].D": (joints[5].D, 0.0),
    }
    for key, (value, want) in fixed.items():
        if abs(value - want) > 1e-12:
            raise ConfigError(key, value, f"{want} (the PSM structure the closed form assumes)")
    R = params.R_6_tip
    return _ClosedFormConstants(
        shaft_offset=-(joints[2].D + joints[2].offset + joints[3].D),
        wrist_link=joints[5].a,
        offsets=(joints[3].offset, joints[4].offset, joints[5].offset),
        r6x=(float(R[0, 0]), float(R[0, 1]), float(R[0, 2])),
        r6z=(float(R[2, 0]), float(R[2, 1]), float(R[2, 2])),
    )


_CONSTANTS: dict[int, tuple[PSMParams, _ClosedFormConstants]] = {}


def _constants_for(psm: PSM) -> _ClosedFormConstants:
    hit = _CONSTANTS.get(id(psm))
    if hit is None or hit[0] is not psm.params:
        hit = (psm.params, _closed_form_constants(psm.params))
        _CONSTANTS[id(psm)] = hit
    return hit[1]


def analytic_ik(psm: PSM, T: ArrayLike, q_ref: ArrayLike | None = None) -> NDArray[np.float64]:
    """Closed-form joint vector (6,) [rad, m] that puts the tool tip at ``T_rc_tip`` = `T`.

    The wrist-pitch point lies a_6 behind the tip, in the tip's plane normal to the wrist-yaw axis z_6,
    along the part of the tip position that is perpendicular to z_6 (the only choice with
    |wrist pitch| < 90 deg). From it come yaw, pitch and insertion (the paper's eq. (4)-(5), solution B;
    docs/psm.md), then roll, wrist pitch and wrist yaw from the axes of frames 4-6.

    The roll range exceeds 2 pi, so roll has aliases; the one nearest ``q_ref[3]`` (default 0) is chosen.

    Raises:
        InvalidInput: `T` is not a finite 4x4 rigid transform, or `q_ref` is malformed.
        RCMLimitError: the goal is within 1 mm of the RCM, or the insertion would be below 45 mm.
        JointLimitError: a joint would leave its range; names the joint, the value and the range.
    """
    M = as_transform(T, "T")
    roll_ref = 0.0 if q_ref is None else float(as_vector(q_ref, psm.n_joints, "q_ref")[3])
    c = _constants_for(psm)
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = M[:3].tolist()
    _check_rcm_goal(psm, [px, py, pz])
    # Axes of DH frame 6 in /rc: x6 = R @ r6x, z6 = R @ r6z (rows of R_6_tip are frame-6 axes in tip coords).
    ax, ay, az = c.r6z
    z6 = (r00 * ax + r01 * ay + r02 * az, r10 * ax + r11 * ay + r12 * az, r20 * ax + r21 * ay + r22 * az)
    bx, by, bz = c.r6x
    x6 = (r00 * bx + r01 * by + r02 * bz, r10 * bx + r11 * by + r12 * bz, r20 * bx + r21 * by + r22 * bz)

    # x5: unit part of p perpendicular to z6; the wrist-pitch point P5 = p - a6 x5.
    pz6 = px * z6[0] + py * z6[1] + pz * z6[2]
    ux, uy, uz = px - pz6 * z6[0], py - pz6 * z6[1], pz - pz6 * z6[2]
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    if n < 1e-9:
        raise Unreachable("the tip position lies on its own wrist-yaw axis: no wrist configuration exists")
    x5 = (ux / n, uy / n, uz / n)
    P5 = (px - c.wrist_link * x5[0], py - c.wrist_link * x5[1], pz - c.wrist_link * x5[2])
    L = math.sqrt(P5[0] ** 2 + P5[1] ** 2 + P5[2] ** 2)
    if L < 1e-9:
        raise RCMLimitError("min_insertion", c.shaft_offset, psm.params.safety.min_insertion,
                            "the insertion (wrist-pitch point at the RCM)")

    q1 = math.atan2(P5[0], -P5[2])
    q2 = -math.atan2(P5[1], math.hypot(P5[0], P5[2]))
    q3 = L + c.shaft_offset
    s = (P5[0] / L, P5[1] / L, P5[2] / L)  # shaft direction = z3 = z4

    # z5 = x5 x z6 (since y5 = z6); x4 = y4 x z4 = z5 x s.
    z5 = (x5[1] * z6[2] - x5[2] * z6[1], x5[2] * z6[0] - x5[0] * z6[2], x5[0] * z6[1] - x5[1] * z6[0])
    x4 = (z5[1] * s[2] - z5[2] * s[1], z5[2] * s[0] - z5[0] * s[2], z5[0] * s[1] - z5[1] * s[0])

    # Frame 3's x and y axes at (q1, q2): the rotation part of the first three links.
    R03 = _rotation_chain(psm.params, (q1, q2, q3))
    (x3x, y3x, _), (x3y, y3y, _), (x3z, y3z, _) = R03

    theta4 = math.atan2(-(z5[0] * x3x + z5[1] * x3y + z5[2] * x3z), z5[0] * y3x + z5[1] * y3y + z5[2] * y3z)
    theta5 = math.atan2(-(x5[0] * s[0] + x5[1] * s[1] + x5[2] * s[2]),
                        x5[0] * x4[0] + x5[1] * x4[1] + x5[2] * x4[2])
    theta6 = math.atan2(-(x6[0] * z5[0] + x6[1] * z5[1] + x6[2] * z5[2]),
                        x6[0] * x5[0] + x6[1] * x5[1] + x6[2] * x5[2])

    q4 = _wrap(theta4 - c.offsets[0])
    q5 = _wrap(theta5 - c.offsets[1])
    q6 = _wrap(theta6 - c.offsets[2])
    q4 = _nearest_alias_in_range(q4, roll_ref, float(psm.lower[3]), float(psm.upper[3]))

    q = [q1, q2, q3, q4, q5, q6]
    psm._check_limits(q, "analytic IK", cartesian=True)
    return np.array(q)


def _rotation_chain(params: PSMParams, q: tuple[float, ...]) -> list[list[float]]:
    """Rotation ``R_0_k`` of the first ``len(q)`` links, as rows of floats (scalar math: hot path)."""
    R: list[list[float]] | None = None
    for spec, qi in zip(params.joints, q, strict=False):
        B = link_entries(spec, qi, math.sin, math.cos)
        if R is None:
            R = [row[:3] for row in B[:3]]
        else:
            R = [[r[0] * B[0][j] + r[1] * B[1][j] + r[2] * B[2][j] for j in range(3)] for r in R]
    if R is None:
        raise InvalidInput("an empty joint chain has no rotation")
    return R


def _nearest_alias_in_range(angle: float, ref: float, lower: float, upper: float) -> float:
    """The ``angle + 2 pi k`` inside [lower, upper] nearest `ref`; `angle` itself if none is inside."""
    k0 = round((ref - angle) / _TWO_PI)
    best = angle
    best_dist = math.inf
    for k in (k0 - 1, k0, k0 + 1):
        cand = angle + _TWO_PI * k
        if lower <= cand <= upper and abs(cand - ref) < best_dist:
            best, best_dist = cand, abs(cand - ref)
    return best


# -------------------------------------------------------------------------------- damped least squares

# Damping lambda of eq. (2)-(3). The smallest singular value of the PSM's 6x6 Jacobian in its working
# range is of the order of the wrist link a_6 = 9.1e-3 m/rad, so lambda = 1e-3 leaves the step within
# about 1 % of Gauss-Newton there (fast convergence) while bounding it near singularities.
DEFAULT_DAMPING = 1e-3
DEFAULT_MAX_ITERATIONS = 100
# Per-iteration cap on |dq| [rad or m]: keeps the linearisation valid far from the solution.
DEFAULT_MAX_STEP = 0.2
DEFAULT_POSITION_TOLERANCE = 1e-9  # [m]
DEFAULT_ROTATION_TOLERANCE = 1e-9  # [rad]


class DLSStatus(StrEnum):
    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"  # iteration cap reached while still making progress
    STALLED = "stalled"  # no further progress (typically pinned at a joint or RCM limit)


class PoseError(NamedTuple):
    """Remaining pose error: tip position [m] and rotation angle [rad]."""

    position: float
    rotation: float


@dataclass(frozen=True)
class DLSResult:
    """Outcome of `dls_ik`: the last iterate (always inside the limits) and why the solver stopped."""

    q: NDArray[np.float64]
    status: DLSStatus
    iterations: int
    error: PoseError
    joints_at_limit: tuple[str, ...]

    @property
    def converged(self) -> bool:
        return self.status is DLSStatus.CONVERGED

    def raise_if_failed(self, psm: PSM) -> None:
        """Raise the `Unreachable` subclass that explains a failure; do nothing if converged."""
        if self.converged:
            return
        for name in self.joints_at_limit:
            i = psm.joint_names.index(name)
            rcm_bound = psm.lower[i] < psm.cartesian_lower[i]
            if i == psm.insertion_index and rcm_bound and self.q[i] <= psm.cartesian_lower[i]:
                raise RCMLimitError("min_insertion", float(self.q[i]), float(psm.cartesian_lower[i]),
                                    "the insertion DLS IK needed (pinned at the RCM rule)")
            raise JointLimitError(name, float(self.q[i]), float(psm.cartesian_lower[i]), float(psm.upper[i]),
                                  f"DLS IK stopped there ({self.status.value})")
        raise Unreachable(
            f"DLS IK {self.status.value} after {self.iterations} iterations with error "
            f"{self.error.position:.3g} m, {self.error.rotation:.3g} rad"
        )


def dls_ik(
    psm: PSM,
    T: ArrayLike,
    q0: ArrayLike,
    *,
    damping: float = DEFAULT_DAMPING,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    position_tolerance: float = DEFAULT_POSITION_TOLERANCE,
    rotation_tolerance: float = DEFAULT_ROTATION_TOLERANCE,
    max_step: float = DEFAULT_MAX_STEP,
) -> DLSResult:
    """Damped-least-squares IK (the paper's eq. (2)-(3)) on the Pinocchio model, from seed `q0`.

    Each step is ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with ``e`` the 6-D pose error in ``/rc``, capped
    at `max_step` and projected onto the joint limits (insertion >= min_insertion). The result reports
    the status, the iteration count and the remaining error; call `DLSResult.raise_if_failed` to turn a
    failure into the `Unreachable` that names the blocking limit.

    Raises:
        InvalidInput: malformed `T` or `q0`, a seed outside the limits, or non-positive settings.
        RCMLimitError: the goal is within 1 mm of the RCM.
    """
    import pinocchio as pin

    M = as_transform(T, "T")
    q = as_vector(q0, psm.n_joints, "q0").copy()
    for name, value, allowed in (
        ("damping", damping, "> 0"), ("max_step", max_step, "> 0"),
        ("position_tolerance", position_tolerance, "> 0"), ("rotation_tolerance", rotation_tolerance, "> 0"),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise InvalidInput(f"{name} = {value!r}: must be finite and {allowed}")
    if not isinstance(max_iterations, int) or max_iterations < 1:
        raise InvalidInput(f"max_iterations = {max_iterations!r}: must be an integer >= 1")
    lo, hi = psm.cartesian_lower, psm.upper
    for i, name in enumerate(psm.joint_names):
        if not lo[i] <= q[i] <= hi[i]:
            raise InvalidInput(f"seed q0[{i}] ({name}) = {q[i]:.6g} is outside [{lo[i]:.6g}, {hi[i]:.6g}]")
    _check_rcm_goal(psm, M[:3, 3].tolist())

    model, data, fid = psm.pinocchio.model, psm.pinocchio.data, psm.pinocchio.tip_frame_id
    p_goal, R_goal = M[:3, 3], M[:3, :3]
    lam2 = damping * damping
    eye6 = np.eye(6)
    e = np.empty(6)
    status = DLSStatus.MAX_ITERATIONS
    iterations = 0
    while True:
        pin.framesForwardKinematics(model, data, q)
        oMf = data.oMf[fid]
        e[:3] = p_goal - oMf.translation
        e[3:] = pin.log3(R_goal @ oMf.rotation.T)
        err = PoseError(float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])))
        if err.position <= position_tolerance and err.rotation <= rotation_tolerance:
            status = DLSStatus.CONVERGED
            break
        if iterations >= max_iterations:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        dq = J.T @ np.linalg.solve(J @ J.T + lam2 * eye6, e)
        step = float(np.abs(dq).max())
        if step > max_step:
            dq *= max_step / step
        q_next = np.clip(q + dq, lo, hi)
        iterations += 1
        if np.abs(q_next - q).max() < 1e-15:
            status = DLSStatus.STALLED
            break
        q = q_next

    at_limit = tuple(n for i, n in enumerate(psm.joint_names) if q[i] <= lo[i] or q[i] >= hi[i])
    return DLSResult(q=q, status=status, iterations=iterations, error=err, joints_at_limit=at_limit)
