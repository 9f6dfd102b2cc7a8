"""Known answers of the suture-ready measurements in sim_bridge.grasp_eval, on synthetic poses (no world).

The jaw-plane angle against poses built by rotating a perpendicular grasp by a known angle, and against
the planner's own ``jaw_plane_angle``; the tip side against the planner's grasp poses with and without
the flip, on the simulator's needle and on the planner's description of the same needle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.frames import transform
from planner.grasp.params import GraspParams, T_needle_tip
from planner.grasp.params import NeedleGeometry as PlannedNeedle
from sim_bridge.grasp_eval import jaw_plane_angle_deg, planned_tip_side, tip_side
from sim_bridge.needle import NeedleGeometry

SIM_NEEDLE = NeedleGeometry(radius=0.012, wire_radius=0.0004, marker_fractions=(0.1, 0.5, 0.9))
# The same arc as the planner sees it: x toward the tail marker, the tail end at the sim's phi(1).
PLANNED_NEEDLE = PlannedNeedle(SIM_NEEDLE.radius, math.pi, SIM_NEEDLE.phi(1.0))


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# The canonical needle-driver grasp in the needle frame: jaws down the normal (z_tip = -z_needle), the
# wire along the hinge axis x_tip, closing along y_tip.
R_PERPENDICULAR = np.diag([1.0, -1.0, -1.0])


@pytest.mark.parametrize("off_deg", [0.0, 10.0, 60.0, 90.0])
@pytest.mark.parametrize("axis", ["roll about the wire (x_tip)", "tilt within the jaw faces (y_tip)"])
def test_the_jaw_plane_angle_is_90_minus_the_tilt_of_the_jaws_from_the_normal(off_deg: float, axis: str) -> None:
    turn = _rot_x if axis.startswith("roll") else _rot_y
    T = transform(R_PERPENDICULAR @ turn(math.radians(off_deg)), np.array([0.01, 0.002, 0.005]))
    assert jaw_plane_angle_deg(T) == pytest.approx(90.0 - off_deg, abs=1e-6)


def test_the_jaws_from_below_the_plane_are_as_perpendicular_as_from_above() -> None:
    T_below = transform(np.eye(3), np.zeros(3))  # z_tip = +z_needle
    assert jaw_plane_angle_deg(T_below) == pytest.approx(90.0)
    assert jaw_plane_angle_deg(transform(_rot_x(math.radians(10.0)), np.zeros(3))) == pytest.approx(80.0)


@pytest.mark.parametrize(("roll", "tilt"), [(0.0, 0.0), (0.3, -0.2), (-1.2, 0.4), (math.pi - 0.1, 0.1)])
def test_the_measured_angle_agrees_with_the_planners(roll: float, tilt: float) -> None:
    params = GraspParams(0.6, roll, tilt, 0.005)
    T = T_needle_tip(params, PLANNED_NEEDLE)
    assert jaw_plane_angle_deg(T) == pytest.approx(math.degrees(params.jaw_plane_angle), abs=1e-9)


@pytest.mark.parametrize("s", [0.3, 2.0 / 3.0, 0.9])
@pytest.mark.parametrize("roll", [0.0, 0.5, math.pi])
def test_the_flip_puts_the_tip_on_the_other_side_of_the_jaws(s: float, roll: float) -> None:
    sides = {}
    for flip in (False, True):
        params = GraspParams(s, roll, 0.2, 0.005, flip)
        T = T_needle_tip(params, PLANNED_NEEDLE)
        measured = tip_side(T, SIM_NEEDLE.tangent_toward_tip(s))  # on the sim's needle
        assert planned_tip_side(T, PLANNED_NEEDLE.phi(s)) == measured  # the planner's needle: the same answer
        sides[flip] = measured
    # No flip: x_tip is the tangent toward the tail (planner.grasp.params), so the tip lies along -x_tip.
    assert sides == {False: -1, True: 1}


def test_the_tip_side_is_the_sign_of_the_tangent_along_the_hinge_axis() -> None:
    t = np.array([0.0, 1.0, 0.0])
    T = transform(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), np.zeros(3))  # x_tip = +y_needle
    assert tip_side(T, t) == 1
    assert tip_side(T, -t) == -1
