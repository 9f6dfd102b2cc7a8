"""Scoring a PSM grasp of the needle from the ground truth (experiments only).

Held: the assistant has released the needle and it stays in the jaws (contacts on both blades, the needle
pose in the tip frame drifting less than `HOLD_DRIFT_TOLERANCE`) through a 10 mm lift held for 1 s.
Where it landed: the arc fraction from the tip of the wire between the blades, the angle between the
jaws (tip z) and the needle plane (90 deg: jaws perpendicular to the plane, the needle-driver grasp), and
on which side of the jaws the needle's tip lies (`tip_side`). The suture-ready score compares these with
the grasp plan (docs/scoring.md).
Classes (the paper, §IV): success = held at the desired place; miss = not held, the jaws ended within
4 mm of the wire; fail = not held, more than 20 mm away. Not held in between: `NO_GRASP`; held but away
from the desired place: `HELD_ELSEWHERE`. A trial whose loop raised is `ERROR`, whatever the world shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from planner.frames import inverse, rotation_angle
from sim_bridge.errors import SimStateError
from sim_bridge.ground_truth import GroundTruth

MISS_DISTANCE = 0.004  # [m] the paper: "the tip was within 4 mm of the needle"
FAIL_DISTANCE = 0.020  # [m] the paper: "the tip ended more than 20 mm away"
HOLD_DRIFT_TOLERANCE = 0.001  # [m] needle motion in the tip frame that still counts as held
JAW_SAMPLES = 11  # points along the jaws for the jaw-to-wire distance


class GraspOutcome(StrEnum):
    SUCCESS = "success"
    HELD_ELSEWHERE = "held_elsewhere"
    MISS = "miss"
    NO_GRASP = "no_grasp"
    FAIL = "fail"
    ERROR = "error"  # the trial's loop raised: never scored from the world (docs/scoring.md); not from `classify`


@dataclass(frozen=True)
class GraspPlacement:
    arc_fraction_from_tip: float  # [-] of the wire point between the jaws (nearest to the jaw midpoint)
    jaw_plane_angle_deg: float  # [deg] between the jaw axis (tip z) and the needle plane (`jaw_plane_angle_deg`)
    depth_in_jaws: float  # [m] from the jaw pivot along the jaws to that wire point
    jaws_to_wire: float  # [m] smallest distance from the jaw centre line to the wire's centre line
    tip_side: int  # +1 / -1: the needle's tip leaves the jaws along +x_tip / -x_tip (`tip_side`)


def jaw_plane_angle_deg(T_needle_tip: np.ndarray) -> float:
    """The angle [deg] between the jaws' axis and the needle plane, in [0, 90]; 90 = the jaws perpendicular
    to the plane, the needle-driver grasp (the SRC's "gripper orthogonal to the plane of the needle").

    The LND's jaws extend from the hinge along +z_tip and close along +-y_tip (docs/frames.md, `tip`), so
    "perpendicular to the needle plane" means z_tip along the plane's normal z_needle (either sign): the
    angle is asin|z_tip . z_needle|. Its complement, ``90 - angle`` = acos|z_tip . z_needle|, is how far the
    jaws are from perpendicular; it takes both the roll about the wire and the tilt within the jaw faces
    (planner.grasp.params: ``asin(|cos roll cos tilt|)``). `T_needle_tip`: the tool tip in the needle frame.
    """
    return math.degrees(math.asin(min(1.0, abs(float(T_needle_tip[2, 2])))))


def tip_side(T_needle_tip: np.ndarray, tangent_toward_tip_needle: np.ndarray) -> int:
    """Which way the wire leaves the jaws toward the needle's tip: +1 along +x_tip, -1 along -x_tip.

    A clamped wire crosses the jaws along the hinge axis x_tip (planner.grasp.params), one half of the
    needle on each side; this says which half holds the tip. The grasp plan's flip branch (a half turn
    about z_tip) is what changes it. `tangent_toward_tip_needle`: the wire's unit tangent at the grasp
    point, toward the tip, in the needle frame.
    """
    return 1 if float(T_needle_tip[:3, 0] @ np.asarray(tangent_toward_tip_needle, dtype=float)) >= 0.0 else -1


def planned_tip_side(T_needle_grasp: np.ndarray, phi_rad: float) -> int:
    """`tip_side` of a grasp plan: its tool-tip pose in the planner's needle frame, at the polar angle of
    its grasp point (``planner.grasp.params.NeedleGeometry.phi(s)``; the angle grows toward the tip)."""
    return tip_side(T_needle_grasp, np.array([-math.sin(phi_rad), math.cos(phi_rad), 0.0]))


def grasp_placement(gt: GroundTruth, jaw_length: float) -> GraspPlacement:
    geo = gt.needle_geometry
    T_needle_tip = inverse(gt.T_tip_needle())
    zs = np.linspace(0.0, jaw_length, JAW_SAMPLES)
    pts = (T_needle_tip[:3, :3] @ np.vstack([np.zeros_like(zs), np.zeros_like(zs), zs])).T + T_needle_tip[:3, 3]
    dists = [geo.distance_to_wire(p) for p in pts]
    k = int(np.argmin(dists))
    f = geo.fraction_of(pts[k])
    return GraspPlacement(f, jaw_plane_angle_deg(T_needle_tip), float(zs[k]), float(dists[k]),
                          tip_side(T_needle_tip, geo.tangent_toward_tip(f)))


def in_both_jaws(assistant_holding: bool, contacts_a: int, contacts_b: int) -> bool:
    """The PSM alone holds the needle now: the assistant has let go and both blades touch the wire."""
    return not assistant_holding and contacts_a > 0 and contacts_b > 0


@dataclass(frozen=True)
class HoldResult:
    held: bool
    drift_max: float  # [m] of the needle origin in the tip frame
    rotation_drift_max: float  # [rad]
    contacts_a: int
    contacts_b: int


class HoldMonitor:
    """Call `start` after the assistant released, `update` every tick of the lift and hold, then `result`."""

    def __init__(self, gt: GroundTruth, tolerance: float = HOLD_DRIFT_TOLERANCE) -> None:
        self._gt = gt
        self._tol = tolerance
        self._T0: np.ndarray | None = None
        self._drift = 0.0
        self._rot = 0.0

    def start(self) -> None:
        self._T0 = self._gt.T_tip_needle()
        self._drift = self._rot = 0.0

    def update(self) -> None:
        if self._T0 is None:
            raise SimStateError("HoldMonitor.update before start()")
        T = self._gt.T_tip_needle()
        self._drift = max(self._drift, float(np.linalg.norm(T[:3, 3] - self._T0[:3, 3])))
        self._rot = max(self._rot, rotation_angle(self._T0[:3, :3].T @ T[:3, :3]))

    def result(self) -> HoldResult:
        a, b = self._gt.jaw_needle_contacts()
        held = in_both_jaws(self._gt.assistant_holding(), a, b) and self._drift < self._tol
        return HoldResult(held, self._drift, self._rot, a, b)


def classify(held: bool, placement: GraspPlacement, desired_fraction: float, fraction_tolerance: float) -> GraspOutcome:
    """The paper's classes for one trial."""
    if held:
        ok = abs(placement.arc_fraction_from_tip - desired_fraction) <= fraction_tolerance
        return GraspOutcome.SUCCESS if ok else GraspOutcome.HELD_ELSEWHERE
    if placement.jaws_to_wire <= MISS_DISTANCE:
        return GraspOutcome.MISS
    if placement.jaws_to_wire > FAIL_DISTANCE:
        return GraspOutcome.FAIL
    return GraspOutcome.NO_GRASP
