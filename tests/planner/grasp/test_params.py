"""Grasp parameterisation: the pose map against the DH chain's jaw geometry, and its inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import InvalidInput
from planner.frames import inverse
from planner.grasp.params import (
    GraspParams,
    NeedleGeometry,
    T_needle_from_rc,
    T_needle_tip,
    T_needle_tip_batch,
    T_rc_grasp,
    T_rc_pregrasp,
    grasp_params_from_pose,
    wrap_angle,
)
from planner.kinematics import PSM

# A needle whose x axis points at a tail marker 20 deg from the tail end (configs/needle.yaml), so the
# tail-end angle is not 0 and the tests see it.
NEEDLE = NeedleGeometry(0.012, math.pi, -math.radians(20.0))


def random_params(rng: np.random.Generator, n: int) -> list[GraspParams]:
    return [GraspParams(rng.uniform(0.0, 1.0), rng.uniform(-math.pi, math.pi), rng.uniform(-0.4, 0.4),
                        rng.uniform(0.001, 0.009), bool(rng.integers(2))) for _ in range(n)]


def tangent_toward_tail(needle: NeedleGeometry, s: float, h: float = 1e-6) -> np.ndarray:
    """Finite-difference tangent of the arc at s, pointing toward the tail (increasing s)."""
    d = needle.point(s + h) - needle.point(s - h)
    return d / np.linalg.norm(d)


def test_arc_fraction_runs_from_tip_to_tail() -> None:
    """s = 0 is the tip at tail_end_angle + arc_angle, s = 1 the tail end; counter-clockwise about z."""
    n = NEEDLE
    tail = n.tail_end_angle
    np.testing.assert_allclose(n.point(1.0), 0.012 * np.array([math.cos(tail), math.sin(tail), 0.0]), atol=1e-15)
    tip = n.tail_end_angle + n.arc_angle
    np.testing.assert_allclose(n.point(0.0), 0.012 * np.array([math.cos(tip), math.sin(tip), 0.0]), atol=1e-15)
    # Counter-clockwise from tail to tip: (p_tail x p_mid) . z > 0.
    assert np.cross(n.point(1.0), n.point(0.5))[2] > 0.0
    assert n.length == pytest.approx(0.012 * math.pi)
    assert n.fraction_from_tip(n.length / 3.0) == pytest.approx(1.0 / 3.0)


def test_wire_sits_between_the_jaws_at_depth(psm: PSM) -> None:
    """In the tip frame the wire's centre is at (0, 0, depth): on the jaw axis, `depth` from the hinge."""
    for g in random_params(np.random.default_rng(0), 200):
        T = T_needle_tip(g, NEEDLE)
        p_tip = inverse(T) @ np.r_[NEEDLE.point(g.s), 1.0]
        np.testing.assert_allclose(p_tip[:3], [0.0, 0.0, g.depth], atol=1e-15)


def test_perpendicular_grasp_matches_the_jaw_geometry_of_the_dh_chain(psm: PSM) -> None:
    """tilt = 0: the wire tangent is along the hinge axis, i.e. the wrist-yaw axis z6 of the DH chain
    (which is -x_tip); it is perpendicular to the jaws (z_tip) and lies in the jaw faces (normal y_tip)."""
    rng = np.random.default_rng(1)
    for g in random_params(rng, 50):
        g = GraspParams(g.s, g.roll, 0.0, g.depth, g.flip)
        q = rng.uniform(psm.cartesian_lower, psm.upper)
        T_rc_tip = psm.fk(q)
        # Put the needle where this grasp puts it, then look at the wire from the robot.
        T_rc_needle = T_rc_tip @ inverse(T_needle_tip(g, NEEDLE))
        t_rc = T_rc_needle[:3, :3] @ tangent_toward_tail(NEEDLE, g.s)
        z6 = psm.link_frames(q)[5][:3, 2]
        assert abs(abs(t_rc @ z6) - 1.0) < 1e-9  # parallel to the wrist-yaw (jaw hinge) axis
        assert abs(t_rc @ T_rc_tip[:3, 2]) < 1e-9  # perpendicular to the jaws
        assert abs(t_rc @ T_rc_tip[:3, 1]) < 1e-9  # in the jaw faces
        # Unflipped, x_tip points toward the tail; flipped, toward the tip.
        assert t_rc @ T_rc_tip[:3, 0] == pytest.approx(-1.0 if g.flip else 1.0, abs=1e-9)


def test_roll_tilt_and_jaw_plane_angle_have_their_meaning() -> None:
    for g in random_params(np.random.default_rng(2), 200):
        T = T_needle_tip(g, NEEDLE)
        t = tangent_toward_tail(NEEDLE, g.s)
        x, y, z = T[:3, 0], T[:3, 1], T[:3, 2]
        # tilt: the tangent leaves x_tip by |tilt| within the jaw face (no y component).
        assert abs(t @ y) < 1e-9
        assert math.acos(min(1.0, abs(t @ x))) == pytest.approx(abs(g.tilt), abs=1e-7)
        # jaw-plane angle: between the jaws and the needle plane (normal = needle z).
        assert g.jaw_plane_angle == pytest.approx(math.asin(abs(z[2])), abs=1e-9)
    # roll 0: jaws along -z of the needle (approach from +z); pi: along +z; -pi/2: at the centre.
    for roll, want in ((0.0, [0, 0, -1]), (math.pi, [0, 0, 1])):
        np.testing.assert_allclose(T_needle_tip(GraspParams(0.5, roll, 0.0, 0.005), NEEDLE)[:3, 2], want, atol=1e-15)
    g = GraspParams(0.3, -0.5 * math.pi, 0.0, 0.005)
    T = T_needle_tip(g, NEEDLE)
    radial = NEEDLE.point(0.3) / NEEDLE.radius
    np.testing.assert_allclose(T[:3, 2], -radial, atol=1e-15)


def test_flip_is_a_half_turn_about_the_jaws() -> None:
    g = GraspParams(0.6, 0.4, 0.1, 0.006, False)
    T0 = T_needle_tip(g, NEEDLE)
    T1 = T_needle_tip(GraspParams(g.s, g.roll, g.tilt, g.depth, True), NEEDLE)
    np.testing.assert_allclose(T1, T0 @ np.diag([-1.0, -1.0, 1.0, 1.0]), atol=1e-15)


def test_inverse_map_recovers_the_parameters() -> None:
    worst = np.zeros(6)
    for g in random_params(np.random.default_rng(3), 500):
        fit = grasp_params_from_pose(T_needle_tip(g, NEEDLE), NEEDLE)
        assert fit.params.flip == g.flip
        err = [fit.params.s - g.s, wrap_angle(fit.params.roll - g.roll), fit.params.tilt - g.tilt,
               fit.params.depth - g.depth, fit.distance, fit.twist]
        worst = np.maximum(worst, np.abs(err))
    assert worst[:4].max() < 1e-12
    assert worst[4] < 1e-12  # [m]
    assert worst[5] < 1e-12  # [rad]


def test_inverse_map_reports_what_is_not_a_grasp() -> None:
    g = GraspParams(0.6, 0.2, 0.0, 0.006)
    T = T_needle_tip(g, NEEDLE)
    off = T.copy()
    off[:3, 3] += 0.002 * T[:3, 1]  # 2 mm along the closing direction: the wire is beside the jaws
    assert grasp_params_from_pose(off, NEEDLE).distance == pytest.approx(0.002, abs=1e-9)
    twisted = T.copy()
    c, s = math.cos(0.3), math.sin(0.3)
    twisted[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert grasp_params_from_pose(twisted, NEEDLE).twist == pytest.approx(0.3, abs=1e-9)
    beyond = T_needle_tip(GraspParams(-0.1, 0.2, 0.0, 0.006), NEEDLE)
    assert grasp_params_from_pose(beyond, NEEDLE).params.s == pytest.approx(-0.1, abs=1e-12)


def test_batch_single_rc_and_pregrasp_agree() -> None:
    params = random_params(np.random.default_rng(4), 20)
    B = T_needle_tip_batch([g.as_vector() for g in params], [g.flip_sign for g in params], NEEDLE)
    for g, Tb in zip(params, B, strict=True):
        np.testing.assert_allclose(Tb, T_needle_tip(g, NEEDLE), atol=1e-15)
    T_rc_needle = np.eye(4)
    T_rc_needle[:3, 3] = [0.01, -0.02, -0.15]
    T = T_rc_grasp(T_rc_needle, params[0], NEEDLE)
    np.testing.assert_allclose(T_needle_from_rc(T_rc_needle, T), T_needle_tip(params[0], NEEDLE), atol=1e-15)
    P = T_rc_pregrasp(T, 0.01)
    np.testing.assert_allclose(P[:3, :3], T[:3, :3], atol=0)
    np.testing.assert_allclose(P[:3, 3], T[:3, 3] - 0.01 * T[:3, 2], atol=1e-15)


@pytest.mark.parametrize(("kwargs", "word"), [
    ({"radius": 0.0}, "radius"), ({"radius": 12.0}, "radius"), ({"radius": float("nan")}, "radius"),
    ({"radius": 0.012, "arc_angle": 0.0}, "arc_angle"), ({"radius": 0.012, "arc_angle": 7.0}, "arc_angle"),
])
def test_bad_needle_geometry_is_refused(kwargs: dict, word: str) -> None:
    with pytest.raises(InvalidInput, match=word):
        NeedleGeometry(**kwargs)


def test_bad_grasp_params_are_refused() -> None:
    with pytest.raises(InvalidInput, match="depth"):
        GraspParams(0.5, 0.0, 0.0, float("inf"))
    with pytest.raises(InvalidInput, match="4 entries"):
        GraspParams.from_vector([1.0, 2.0])
