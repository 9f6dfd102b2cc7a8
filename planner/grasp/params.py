"""Grasp parameterisation: where and how the jaws hold the needle, as a tool-tip pose in the needle frame.

The needle (what `estimation` delivers; the servo adapts it to `NeedleGeometry` + ``T_rc_needle``)
---------------------------------------------------------------------------------------------------
Needle frame (docs/frames.md): origin at the circle centre, z along the plane normal, x toward the tail
marker. The arc runs counter-clockwise about z from the tail end (swage) to the tip, as in
`estimation.needle` and `sim_bridge.needle`, so the sign of z encodes the arc direction. The tail end sits
at the polar angle ``tail_end_angle`` (not 0 when x points at a tail *marker* away from the end)::

        needle frame, seen from +z                      arc fraction from the tip, s
                                                         s = 0 at the tip, s = 1 at the tail end
              .-~~~~~~~-.                                phi(s) = tail_end_angle + arc_angle (1 - s)
      tip   /             \
     s=0 --*               *  s = 2/3 (Fig. 1(c): surgeons grasp here)
                  c ------>x---* s = 1, tail end (swage), held by the assistant's grasper
                (centre)      (tail_end_angle = 0 drawn here)

The tool-tip frame at the grasp (docs/psm.md, checked against the DH chain)
----------------------------------------------------------------------
- The tip origin lies on the wrist-yaw axis, which is the jaw hinge (frame 6's origin, R_6_tip has no
  translation); z6 = -x_tip. The jaws (10 mm, `psm.params.jaw.length`) extend from the hinge along +z_tip
  and open about x_tip, i.e. in the tip's y-z plane; they close along +-y_tip, and each jaw face is the
  x_tip-z_tip plane.
- "Needle perpendicular to the jaws" (Fig. 1(c); Staub et al. [17]): the wire's tangent at the grasp
  point is perpendicular to the jaws (z_tip) *and* lies in the jaw faces (perpendicular to the closing
  direction y_tip), so it runs along +-x_tip, parallel to the hinge. A wire crossing the faces at an
  angle cannot be clamped, so that third angle ("twist") is not a parameter; demonstrations that show
  one are rejected (`grasp_params_from_pose`).

Wire frame at the grasp point P(phi) = r (cos phi, sin phi, 0): x_w = t, the tangent toward the tail;
y_w = u, radially outward; z_w = n, the needle's z. The canonical grasp (roll = tilt = 0, no flip) is
x_tip = t, y_tip = -u, z_tip = -n, with the wire's centre line crossing the jaws' mid-plane at depth d::

      side view, the needle plane edge-on (t into the page)       the tip frame, looking along -y_tip
                                                                  (into the jaw face)
          +n                                                            ^ z_tip (jaws, approach)
           ^    hinge = tip origin                                      |
           |       o   <- the tool comes down from +n (roll = 0)        |    wire, along x_tip
           |       |                                              ======+======  at z = d
      -----+-------|------ needle plane                                 |
                  (o) wire cross-section at depth d along z_tip  -------o-------> x_tip
                   v z_tip = -n                                      hinge (tip origin)

Parameters (`GraspParams`), all relative to the needle frame:
- ``s`` [-]: arc fraction from the tip of the grasp point.
- ``roll`` [rad]: rotation of the jaws about the needle tangent t: ``R_wire_tip = Rx(roll) Rx(pi) Ry(tilt)
  Rz(pi flip)``. roll = 0: jaws perpendicular to the needle plane, approaching from its +z side; roll =
  pi: from the -z side; roll = -pi/2: jaws in the plane, pointing at the centre. The *approach angle
  against the needle plane* (the angle between the jaws and the plane, which `sim_bridge` reports) is
  ``asin(|cos roll cos tilt|)``: `GraspParams.jaw_plane_angle`.
- ``tilt`` [rad]: how far the needle is from perpendicular to the jaws, within the jaw faces (a rotation
  about the closing axis y_tip). 0 = perpendicular.
- ``depth`` [m]: distance along the jaws from the hinge to the wire's centre line.
- ``flip``: a half turn about the jaw axis z_tip (the two jaws swap). The same contact, another wrist
  configuration; it is a discrete branch, not a continuous parameter.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.checks import as_transform
from planner.errors import InvalidInput
from planner.frames import inverse, transform

__all__ = [
    "GraspFit",
    "GraspParams",
    "NeedleGeometry",
    "T_needle_from_rc",
    "T_needle_tip",
    "T_needle_tip_batch",
    "T_rc_grasp",
    "T_rc_pregrasp",
    "grasp_params_from_pose",
    "grasp_pose_terms",
    "wrap_angle",
]

_TWO_PI = 2.0 * math.pi
# Largest needle radius accepted [m]: 10x a common suture needle (10-13 mm, docs/estimation.md); beyond it a number is
# almost certainly in mm, not m.
MAX_NEEDLE_RADIUS = 0.1


def wrap_angle(angle: float) -> float:
    """`angle` wrapped to (-pi, pi] [rad]."""
    return angle - _TWO_PI * math.ceil((angle - math.pi) / _TWO_PI)


@dataclass(frozen=True)
class NeedleGeometry:
    """The needle's arc in its own frame (see the module docstring).

    Attributes:
        radius: arc radius to the wire's centre line [m].
        arc_angle: the angle the needle spans from the tail end to the tip [rad] (pi: a 1/2 circle).
        tail_end_angle: polar angle of the tail end in the needle frame [rad]. 0 if x points at the tail
            end; ``estimation.needle.NeedleModel.end_angles[0]`` (= -marker_arc[0]) when x points at the
            tail marker.
    """

    radius: float
    arc_angle: float = math.pi
    tail_end_angle: float = 0.0

    def __post_init__(self) -> None:
        for name in ("radius", "arc_angle", "tail_end_angle"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise InvalidInput(f"NeedleGeometry.{name} = {value!r}: must be a finite number")
            object.__setattr__(self, name, float(value))
        if not 0.0 < self.radius <= MAX_NEEDLE_RADIUS:
            raise InvalidInput(f"NeedleGeometry.radius = {self.radius!r} m: must be in (0, {MAX_NEEDLE_RADIUS}] m")
        if not 0.0 < self.arc_angle <= _TWO_PI:
            raise InvalidInput(f"NeedleGeometry.arc_angle = {self.arc_angle!r} rad: must be in (0, 2 pi]")

    @property
    def length(self) -> float:
        """Arc length of the needle [m]."""
        return self.radius * self.arc_angle

    def phi(self, s: float) -> float:
        """Polar angle [rad] in the needle frame of the point at arc fraction `s` from the tip."""
        return self.tail_end_angle + self.arc_angle * (1.0 - s)

    def point(self, s: float) -> NDArray[np.float64]:
        """The wire's centre line at arc fraction `s` from the tip, in the needle frame [m]."""
        a = self.phi(s)
        return np.array([self.radius * math.cos(a), self.radius * math.sin(a), 0.0])

    def fraction_from_tip(self, arc_length_from_tip: float) -> float:
        """Arc fraction s of the point `arc_length_from_tip` [m] along the wire from the tip."""
        return arc_length_from_tip / self.length


@dataclass(frozen=True)
class GraspParams:
    """One grasp, relative to the needle (module docstring): s [-], roll [rad], tilt [rad], depth [m], flip."""

    s: float
    roll: float
    tilt: float
    depth: float
    flip: bool = False

    def __post_init__(self) -> None:
        for name in ("s", "roll", "tilt", "depth"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating) or not math.isfinite(value):
                raise InvalidInput(f"GraspParams.{name} = {value!r}: must be a finite number")
            object.__setattr__(self, name, float(value))
        object.__setattr__(self, "flip", bool(self.flip))

    @property
    def flip_sign(self) -> float:
        """+1 without the half turn about the jaw axis, -1 with it."""
        return -1.0 if self.flip else 1.0

    @property
    def jaw_plane_angle(self) -> float:
        """Angle between the jaws (z_tip) and the needle plane [rad]: pi/2 when the jaws are normal to it."""
        return math.asin(min(1.0, abs(math.cos(self.roll) * math.cos(self.tilt))))

    def as_vector(self) -> NDArray[np.float64]:
        """The continuous parameters (4,): s [-], roll [rad], tilt [rad], depth [m]."""
        return np.array([self.s, self.roll, self.tilt, self.depth])

    @classmethod
    def from_vector(cls, theta: ArrayLike, flip: bool = False) -> GraspParams:
        v = np.asarray(theta, dtype=np.float64).reshape(-1)
        if v.shape != (4,):
            raise InvalidInput(f"grasp parameter vector must have 4 entries (s, roll, tilt, depth), got {v.shape}")
        return cls(float(v[0]), float(v[1]), float(v[2]), float(v[3]), flip)


# -------------------------------------------------------------------------------- the map, any backend


def _matmul3(A: list[list[Any]], B: list[list[Any]]) -> list[list[Any]]:
    return [[A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j] for j in range(3)] for i in range(3)]


def grasp_pose_terms(
    s: Any, roll: Any, tilt: Any, depth: Any, flip_sign: Any,
    radius: Any, arc_angle: Any, tail_end_angle: Any,
    sin: Callable[[Any], Any], cos: Callable[[Any], Any],
) -> tuple[list[list[Any]], list[Any]]:
    """``(R_needle_tip rows, p_needle_tip)`` of the grasp, written once for floats, numpy arrays and CasADi.

    `flip_sign` is +1 or -1 (`GraspParams.flip_sign`); the angles are [rad], `depth` and `radius` [m].
    """
    phi = tail_end_angle + arc_angle * (1.0 - s)
    sp, cp = sin(phi), cos(phi)
    # Columns t (toward the tail), u (outward), n: R_needle_wire.
    R_needle_wire = [[sp, cp, 0.0], [-cp, sp, 0.0], [0.0, 0.0, 1.0]]
    sr, cr, sg, cg = sin(roll), cos(roll), sin(tilt), cos(tilt)
    # R_wire_tip = Rx(roll) Rx(pi) Ry(tilt) Rz(pi flip), multiplied out; the flip negates columns x and y.
    R_wire_tip = [
        [flip_sign * cg, 0.0, sg],
        [-flip_sign * sr * sg, -flip_sign * cr, sr * cg],
        [flip_sign * cr * sg, -flip_sign * sr, -cr * cg],
    ]
    R = _matmul3(R_needle_wire, R_wire_tip)
    # The wire's centre is at (0, 0, depth) in the tip frame, so the tip sits depth behind it along z_tip.
    p = [radius * cp - depth * R[0][2], radius * sp - depth * R[1][2], -depth * R[2][2]]
    return R, p


def T_needle_tip(params: GraspParams, needle: NeedleGeometry) -> NDArray[np.float64]:
    """Tool-tip pose at the grasp in the needle frame, ``T_needle_tip`` (4x4) [m]."""
    R, p = grasp_pose_terms(params.s, params.roll, params.tilt, params.depth, params.flip_sign,
                            needle.radius, needle.arc_angle, needle.tail_end_angle, math.sin, math.cos)
    return transform(np.array(R), np.array(p))


def T_needle_tip_batch(theta: ArrayLike, flip_sign: ArrayLike, needle: NeedleGeometry) -> NDArray[np.float64]:
    """``T_needle_tip`` for many grasps: `theta` (N, 4) rows (s, roll, tilt, depth), `flip_sign` (N,) or scalar.

    Returns (N, 4, 4).
    """
    th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    n = th.shape[0]
    sign = np.broadcast_to(np.asarray(flip_sign, dtype=np.float64), (n,))
    R, p = grasp_pose_terms(th[:, 0], th[:, 1], th[:, 2], th[:, 3], sign,
                            needle.radius, needle.arc_angle, needle.tail_end_angle, np.sin, np.cos)
    out = np.zeros((n, 4, 4))
    for i in range(3):
        for j in range(3):
            out[:, i, j] = R[i][j]
        out[:, i, 3] = p[i]
    out[:, 3, 3] = 1.0
    return out


def T_rc_grasp(T_rc_needle: ArrayLike, params: GraspParams, needle: NeedleGeometry) -> NDArray[np.float64]:
    """Tool-tip pose at the grasp in the RCM frame: ``T_rc_needle @ T_needle_tip`` (4x4) [m]."""
    return as_transform(T_rc_needle, "T_rc_needle") @ T_needle_tip(params, needle)


def T_rc_pregrasp(T_rc_grasp_: ArrayLike, backoff: float) -> NDArray[np.float64]:
    """The pre-grasp: the grasp pose backed off by `backoff` [m] against the approach direction (-z_tip)."""
    T = as_transform(T_rc_grasp_, "T_rc_grasp").copy()
    T[:3, 3] -= backoff * T[:3, 2]
    return T


# ------------------------------------------------------------------------------------- the inverse map


class GraspFit(NamedTuple):
    """A tool-tip pose read back as grasp parameters, with what the parameterisation cannot express.

    ``distance`` [m]: from the jaws' centre line (the tip's z axis) to the needle's centre line, where they
    pass closest; 0 for a pose that `T_needle_tip` produced. ``twist`` [rad]: how far the wire crosses
    the jaw faces (rotation about z_tip beyond the flip); 0 for a clampable grasp.
    """

    params: GraspParams
    distance: float
    twist: float


# Samples over the arc for the closest-point search of `grasp_params_from_pose` (1 deg per step on a
# half circle), refined by golden-section search to machine precision.
_CLOSEST_POINT_SAMPLES = 181
_GOLDEN_ITERATIONS = 80
_NEWTON_ITERATIONS = 4
# The search also looks this far [rad] beyond each end of the arc, so a grasp just past an end is
# reported with s outside [0, 1] (and rejected by the caller) rather than clamped silently.
_ARC_OVERSHOOT = 0.5


def grasp_params_from_pose(T_needle_tip_: ArrayLike, needle: NeedleGeometry) -> GraspFit:
    """Read a tool-tip pose in the needle frame as `GraspParams` (the inverse of `T_needle_tip`).

    The grasp point is where the jaws' centre line (through the tip origin along z_tip) passes closest to
    the needle's circle; `depth` is the distance along z_tip to that point; roll, tilt and flip come from
    the rotation relative to the wire frame there. s may fall outside [0, 1] if the pose grasps beyond an
    end; the caller decides (`fit_prior` rejects it).
    """
    T = as_transform(T_needle_tip_, "T_needle_tip")
    p, z = T[:3, 3], T[:3, 2]
    r = needle.radius

    def dist2(phi: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
        P = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros_like(phi)], axis=-1) - p
        along = P @ z
        return np.sum(P * P, axis=-1) - along * along

    lo = needle.tail_end_angle - _ARC_OVERSHOOT
    hi = needle.tail_end_angle + needle.arc_angle + _ARC_OVERSHOOT
    grid = np.linspace(lo, hi, _CLOSEST_POINT_SAMPLES)
    k = int(np.argmin(dist2(grid)))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = float(dist2(c)), float(dist2(d))
    for _ in range(_GOLDEN_ITERATIONS):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = float(dist2(c))
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = float(dist2(d))
    phi = 0.5 * (a + b)
    # Golden section on a quadratic minimum stops at ~sqrt(eps) in phi; a few Newton steps on the
    # stationarity condition f'(phi) = 0 take it to machine precision.
    for _ in range(_NEWTON_ITERATIONS):
        P = np.array([r * math.cos(phi), r * math.sin(phi), 0.0])
        dP = np.array([-P[1], P[0], 0.0])
        e = P - p
        ez, dz = float(e @ z), float(dP @ z)
        f1 = float(e @ dP) - ez * dz
        f2 = float(dP @ dP) - float(e @ P) - dz * dz + ez * float(P @ z)
        if f2 <= 0.0:
            break
        phi -= f1 / f2
    P = np.array([r * math.cos(phi), r * math.sin(phi), 0.0])
    depth = float((P - p) @ z)
    e = P - p
    distance = float(np.linalg.norm(e - (e @ z) * z))
    s = 1.0 - (phi - needle.tail_end_angle) / needle.arc_angle

    sp, cp = math.sin(phi), math.cos(phi)
    R_needle_wire = np.array([[sp, cp, 0.0], [-cp, sp, 0.0], [0.0, 0.0, 1.0]])
    M = R_needle_wire.T @ T[:3, :3]  # R_wire_tip
    tilt = math.asin(max(-1.0, min(1.0, float(M[0, 2]))))
    roll = math.atan2(float(M[1, 2]), float(-M[2, 2]))
    R_family, _ = grasp_pose_terms(s, roll, tilt, depth, 1.0, r, needle.arc_angle, needle.tail_end_angle,
                                   math.sin, math.cos)
    Q = np.array(R_family).T @ T[:3, :3]  # = Rz(c): the turn about z_tip left over
    c_angle = math.atan2(float(Q[1, 0]), float(Q[0, 0]))
    flip = abs(c_angle) > 0.5 * math.pi
    twist = wrap_angle(c_angle - (math.pi if flip else 0.0))
    return GraspFit(GraspParams(s, roll, tilt, depth, flip), distance, abs(twist))


def T_needle_from_rc(T_rc_needle: ArrayLike, T_rc_tip: ArrayLike) -> NDArray[np.float64]:
    """``T_needle_tip = inverse(T_rc_needle) @ T_rc_tip``: a tool-tip pose seen from the needle."""
    return inverse(as_transform(T_rc_needle, "T_rc_needle")) @ as_transform(T_rc_tip, "T_rc_tip")
