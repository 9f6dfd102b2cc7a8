"""The assistant's laparoscopic grasper: a position-driven (mocap) body that holds the needle near its tail.

It can move the needle along scripted or random paths, hold it still and release it. Its hold is a MuJoCo
weld between the grasper and the needle (``ASSISTANT_WELD``); that weld is the assistant's hand, not the
grasp under test, and `release` switches it off for good so the PSM's grasp is judged on contacts and
friction alone. After release the grasper backs away along its shaft.

Paths are plain objects with ``T_world_grasper(t) -> (4, 4)`` in sim time [s]; `AssistantGrasper.update`
evaluates the active path once per control tick (never per physics substep).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from planner.frames import frame_from_z_x, inverse, quat_wxyz, rot_axis_angle, transform
from sim_bridge.config import GrasperConfig, NeedleConfig
from sim_bridge.errors import SimStateError
from sim_bridge.handles import MjHandles
from sim_bridge.needle import NEEDLE_BODY, NeedleGeometry

GRASPER_BODY = "assistant_grasper"
ASSISTANT_WELD = "assistant_hold"

Array = NDArray[np.float64]


class GrasperPath(Protocol):
    def T_world_grasper(self, t: float) -> Array:
        """Grasper pose in the world at sim time `t` [s]."""
        ...


@dataclass(frozen=True)
class HoldStill:
    T: Array

    def T_world_grasper(self, t: float) -> Array:
        return self.T


def _smooth(s: float) -> float:
    """Quintic rest-to-rest blend on [0, 1]."""
    s = min(1.0, max(0.0, s))
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class LinearMove:
    """Rest-to-rest move from `T_start` to `T_end` over `duration` [s] starting at `t_start` [s].

    Position follows a quintic blend; rotation turns about one fixed axis with the same blend.
    """

    T_start: Array
    T_end: Array
    t_start: float
    duration: float

    def T_world_grasper(self, t: float) -> Array:
        s = _smooth((t - self.t_start) / self.duration) if self.duration > 0 else 1.0
        R0, R1 = self.T_start[:3, :3], self.T_end[:3, :3]
        dR = R0.T @ R1
        angle = math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(dR) - 1.0))))
        if angle < 1e-9:
            R = R0
        else:
            axis = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
            n = np.linalg.norm(axis)
            R = R0 @ rot_axis_angle(axis / n, s * angle) if n > 1e-12 else R0
        p = (1.0 - s) * self.T_start[:3, 3] + s * self.T_end[:3, 3]
        return transform(R, p)


@dataclass(frozen=True)
class RandomWander:
    """A smooth bounded random motion about `T_center`: three sinusoids per axis with random phases.

    Translation stays within `amplitude` [m] per axis, rotation within `angle_amplitude` [rad] per axis,
    frequencies up to `max_frequency` [Hz] (the assistant's hand: slow, a few mm).
    """

    T_center: Array
    amplitude: float
    angle_amplitude: float
    max_frequency: float
    seed: int
    t_start: float = 0.0
    _freq: Array = field(init=False, repr=False)
    _phase: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        object.__setattr__(self, "_freq", rng.uniform(0.2, 1.0, size=(6, 3)) * self.max_frequency)
        object.__setattr__(self, "_phase", rng.uniform(0.0, 2.0 * math.pi, size=(6, 3)))

    def T_world_grasper(self, t: float) -> Array:
        tau = t - self.t_start
        ramp = _smooth(tau / 0.5)  # start from rest at T_center
        w = np.sin(2.0 * math.pi * self._freq * tau + self._phase) - np.sin(self._phase)
        v = ramp * w.sum(axis=1) / 6.0  # each component within +-1
        R = rot_axis_angle(np.array([1.0, 0.0, 0.0]), self.angle_amplitude * v[3])
        R = R @ rot_axis_angle(np.array([0.0, 1.0, 0.0]), self.angle_amplitude * v[4])
        R = R @ rot_axis_angle(np.array([0.0, 0.0, 1.0]), self.angle_amplitude * v[5])
        return transform(self.T_center[:3, :3] @ R, self.T_center[:3, 3] + self.amplitude * v[:3])


def T_needle_grasper(cfg: GrasperConfig, needle: NeedleConfig, geometry: NeedleGeometry) -> Array:
    """Where the grasper holds the needle, in the needle frame: origin on the wire at the hold fraction,
    z along the shaft (out toward the assistant), x along the wire's tangent made orthogonal to z."""
    p = geometry.point(cfg.hold_arc_fraction_from_tip)
    R_world_needle = needle.T_world_needle[:3, :3]
    z = R_world_needle.T @ np.asarray(cfg.shaft_direction, dtype=np.float64)
    t = geometry.tangent_toward_tip(cfg.hold_arc_fraction_from_tip)
    R = frame_from_z_x(z, t)
    if R is None:
        R = frame_from_z_x(z, np.array([0.0, 0.0, 1.0]))
    assert R is not None
    return transform(R, p)


def _fmt(values: object) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(values))


def grasper_body(cfg: GrasperConfig, T_world_grasper: Array) -> ET.Element:
    """The grasper as a mocap body with visual geoms only: a 5 mm shaft and two small jaws round the wire."""
    body = ET.Element("body", name=GRASPER_BODY, mocap="true", pos=_fmt(T_world_grasper[:3, 3]),
                      quat=_fmt(quat_wxyz(T_world_grasper[:3, :3])))
    vis = {"contype": "0", "conaffinity": "0", "group": "1", "material": "grasper_steel"}
    r = 0.5 * cfg.shaft_diameter
    ET.SubElement(body, "geom", name="grasper_shaft", type="cylinder", size=_fmt([r]),
                  fromto=_fmt([0.0, 0.0, 0.006, 0.0, 0.0, cfg.shaft_length]), **vis)
    for k, side in enumerate((1.0, -1.0)):
        ET.SubElement(body, "geom", name=f"grasper_jaw_{k}", type="box", size="0.0008 0.0007 0.0035",
                      pos=_fmt([0.0, side * 0.0012, 0.0025]), **vis)
    return body


def grasper_weld(cfg: GrasperConfig, T_needle_grasper_: Array) -> ET.Element:
    """The assistant's hold: the needle's pose fixed in the grasper's frame (MuJoCo relpose of body2 in body1)."""
    T_grasper_needle = inverse(T_needle_grasper_)
    return ET.Element("weld", name=ASSISTANT_WELD, body1=GRASPER_BODY, body2=NEEDLE_BODY,
                      relpose=_fmt(np.r_[T_grasper_needle[:3, 3], quat_wxyz(T_grasper_needle[:3, :3])]),
                      solref=_fmt(cfg.weld_solref), active="true")


class AssistantGrasper:
    """Runtime handle: drives the mocap body along a path and owns the hold/release of the weld."""

    def __init__(self, mj: MjHandles, cfg: GrasperConfig, T_needle_grasper_: Array, T_world_grasper0: Array) -> None:
        self._data = mj.data
        self._cfg = cfg
        self._mocap = int(mj.model.body(GRASPER_BODY).mocapid[0])
        self._weld = int(mj.model.equality(ASSISTANT_WELD).id)
        self.T_needle_grasper = T_needle_grasper_
        self._T_home = T_world_grasper0
        self._path: GrasperPath = HoldStill(T_world_grasper0)
        self._holding = True

    # ---------------------------------------------------------------------------------- state

    @property
    def is_holding(self) -> bool:
        return self._holding

    def T_world_grasper(self) -> Array:
        from planner.frames import rot_from_quat

        return transform(rot_from_quat(self._data.mocap_quat[self._mocap]), self._data.mocap_pos[self._mocap].copy())

    def reset(self) -> None:
        self._holding = True
        self._data.eq_active[self._weld] = 1
        self._path = HoldStill(self._T_home)
        self._apply(self._T_home)

    # ---------------------------------------------------------------------------------- commands

    def follow(self, path: GrasperPath) -> None:
        """Move along `path` from now on (sim time). Allowed while holding or after release."""
        self._path = path

    def hold_still(self) -> None:
        """Stop where the grasper is now."""
        self._path = HoldStill(self.T_world_grasper())

    def move_needle_to(self, T_world_needle: Array, t_now: float, duration: float) -> None:
        """Carry the needle to `T_world_needle` [m] in `duration` [s] (rest to rest)."""
        if not self._holding:
            raise SimStateError("the assistant has released the needle; it cannot carry it any more")
        self._path = LinearMove(self.T_world_grasper(), T_world_needle @ self.T_needle_grasper, t_now, duration)

    def wander(self, t_now: float, amplitude: float, angle_amplitude: float, max_frequency: float,
               seed: int) -> None:
        """Random smooth motion about the current pose (the paper's operator moving the needle)."""
        self._path = RandomWander(self.T_world_grasper(), amplitude, angle_amplitude, max_frequency, seed, t_now)

    def release(self, t_now: float) -> None:
        """Open the assistant's hand (the weld goes off) and back away along the shaft."""
        if not self._holding:
            raise SimStateError("the assistant has already released the needle")
        self._holding = False
        self._data.eq_active[self._weld] = 0
        T0 = self.T_world_grasper()
        T1 = T0.copy()
        T1[:3, 3] = T0[:3, 3] + self._cfg.retract_distance * T0[:3, 2]
        self._path = LinearMove(T0, T1, t_now, self._cfg.retract_duration)

    # ---------------------------------------------------------------------------------- per tick

    def update(self, t: float) -> None:
        self._apply(self._path.T_world_grasper(t))

    def _apply(self, T: Array) -> None:
        self._data.mocap_pos[self._mocap] = T[:3, 3]
        self._data.mocap_quat[self._mocap] = quat_wxyz(T[:3, :3])
