"""The assistant's laparoscopic grasper: a position-driven (mocap) body that holds the needle near its tail.

It can move the needle along scripted or random paths, hold it still and release it. Its hold is a MuJoCo
weld (``ASSISTANT_WELD``); that weld is the assistant's hand, not the grasp under test, and `release`
switches it off for good so the PSM's grasp is judged on contacts and friction alone. After release the
grasper backs away along its shaft. ``grasper.hold`` chooses what the weld ties the needle to:

- ``weld`` (default): the mocap grasper itself. MuJoCo's weld is soft in a mass-scaled way: on this 0.2 g
  needle it measures ~1 kN/m and ~8 mN m/rad (docs/reality-gap.md), a compliance with no physical source.
- ``compliant``: a hand body (`HAND_BODY`) hung from the mocap grasper on six spring-damper joints (3
  slides, 3 hinges through the held point; `HandCompliance`, in N/m and N m/rad), welded RIGIDLY to the
  needle (`RIGID_WELD_SOLIMP`), so the hand's springs are the hold's only compliance. The PSM's closing jaws
  push needle and hand together against the springs.

The mocap pose is the hand's COMMAND (where the assistant means to hold it); `T_world_grasper` returns it.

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
from sim_bridge.config import MUJOCO_DEFAULT_SOLIMP, ContactConfig, GrasperConfig, NeedleConfig
from sim_bridge.errors import SimStateError
from sim_bridge.handles import MjHandles
from sim_bridge.needle import NEEDLE_BODY, NeedleGeometry
from sim_bridge.psm_mjcf import ASSISTANT_BITS, COLLISION_PROXY_SUFFIX, contact_attrs

GRASPER_BODY = "assistant_grasper"  # the mocap body: the assistant's commanded pose
HAND_BODY = "assistant_hand"  # hold: compliant, the grasper's jaws on the hand's springs
HAND_JOINTS = ("hand_x", "hand_y", "hand_z", "hand_rx", "hand_ry", "hand_rz")  # in the grasper frame
ASSISTANT_WELD = "assistant_hold"
# The compliant hold's weld between the hand and the needle, rigid next to the hand's springs: d = 0.9999
# (MuJoCo's largest impedance) and torquescale 10 (rotational stiffness x 100) measure ~5e5 N/m and ~380
# N m/rad on this needle (docs/reality-gap.md), so only the hand's springs give.
RIGID_WELD_SOLIMP = (0.9999, 0.9999, 0.001)
RIGID_WELD_TORQUESCALE = 10.0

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


def _hand(body: ET.Element, cfg: GrasperConfig) -> ET.Element:
    """The compliant hand: a child of the mocap body on 3 slide + 3 hinge spring-dampers (rest = the mocap
    pose), carrying the hand-and-instrument inertia; gravity-compensated (the assistant holds its weight)."""
    c = cfg.compliance
    hand = ET.SubElement(body, "body", name=HAND_BODY, pos="0 0 0", gravcomp="1")
    for k, name in enumerate(HAND_JOINTS):
        axis = _fmt(np.eye(3)[k % 3])
        kind, k_s, d_s = ("slide", c.stiffness, c.damping) if k < 3 else ("hinge", c.rot_stiffness, c.rot_damping)
        ET.SubElement(hand, "joint", name=name, type=kind, axis=axis, pos="0 0 0", stiffness=_fmt([k_s]),
                      springref="0", damping=_fmt([d_s]), limited="false")
    ET.SubElement(hand, "inertial", pos="0 0 0", mass=_fmt([c.mass]), diaginertia=_fmt([c.rot_inertia] * 3))
    return hand


def grasper_body(cfg: GrasperConfig, T_world_grasper: Array, contact: ContactConfig | None = None) -> ET.Element:
    """The grasper as a mocap body: a 5 mm shaft and two small jaws round the wire (visual geoms), on the
    compliant hand (`_hand`) if ``cfg.hold`` is compliant; with ``contact.tool_collisions``, collision proxies
    of them (group 0, invisible: `sim_bridge.psm_mjcf.hide_collision_proxies`)."""
    body = ET.Element("body", name=GRASPER_BODY, mocap="true", pos=_fmt(T_world_grasper[:3, 3]),
                      quat=_fmt(quat_wxyz(T_world_grasper[:3, :3])))
    holder = _hand(body, cfg) if cfg.hold == "compliant" else body
    vis = {"contype": "0", "conaffinity": "0", "group": "1", "material": "grasper_steel"}
    r = 0.5 * cfg.shaft_diameter
    shaft = {"fromto": _fmt([0.0, 0.0, 0.006, 0.0, 0.0, cfg.shaft_length])}
    jaws = [{"size": "0.0008 0.0007 0.0035", "pos": _fmt([0.0, side * 0.0012, 0.0025])} for side in (1.0, -1.0)]
    ET.SubElement(holder, "geom", name="grasper_shaft", type="cylinder", size=_fmt([r]), **shaft, **vis)
    for k, jaw in enumerate(jaws):
        ET.SubElement(holder, "geom", name=f"grasper_jaw_{k}", type="box", **jaw, **vis)
    if contact is not None and contact.tool_collisions:
        proxy = {"group": "0", "mass": "0", "rgba": "0 0 0 0", **contact_attrs(contact, ASSISTANT_BITS)}
        # A capsule inside the drawn cylinder (its caps end where the cylinder ends).
        ET.SubElement(holder, "geom", name="grasper_shaft" + COLLISION_PROXY_SUFFIX, type="capsule",
                      size=_fmt([r]), fromto=_fmt([0.0, 0.0, 0.006 + r, 0.0, 0.0, cfg.shaft_length - r]), **proxy)
        for k, jaw in enumerate(jaws):
            ET.SubElement(holder, "geom", name=f"grasper_jaw_{k}" + COLLISION_PROXY_SUFFIX, type="box", **jaw,
                          **proxy)
    return body


def grasper_weld(cfg: GrasperConfig, T_needle_grasper_: Array) -> ET.Element:
    """The assistant's hold: the needle's pose fixed in the grasper's (or the compliant hand's) frame
    (MuJoCo relpose of body2 in body1)."""
    T_grasper_needle = inverse(T_needle_grasper_)
    compliant = cfg.hold == "compliant"
    weld = ET.Element("weld", name=ASSISTANT_WELD, body1=HAND_BODY if compliant else GRASPER_BODY, body2=NEEDLE_BODY,
                      relpose=_fmt(np.r_[T_grasper_needle[:3, 3], quat_wxyz(T_grasper_needle[:3, :3])]),
                      solref=_fmt(cfg.weld_solref), active="true")
    solimp = RIGID_WELD_SOLIMP if compliant else tuple(cfg.weld_solimp)
    torquescale = RIGID_WELD_TORQUESCALE if compliant else cfg.weld_torquescale
    # MuJoCo's defaults are not written: the MJCF of today's bench stays as it was.
    if solimp != MUJOCO_DEFAULT_SOLIMP:
        weld.set("solimp", _fmt(solimp))
    if torquescale != 1.0:
        weld.set("torquescale", _fmt([torquescale]))
    return weld


class AssistantGrasper:
    """Runtime handle: drives the mocap body along a path and owns the hold/release of the weld."""

    def __init__(self, mj: MjHandles, cfg: GrasperConfig, T_needle_grasper_: Array, T_world_grasper0: Array) -> None:
        self._data = mj.data
        self._cfg = cfg
        self._mocap = int(mj.model.body(GRASPER_BODY).mocapid[0])
        self._weld = int(mj.model.equality(ASSISTANT_WELD).id)
        m = mj.model
        joints = [m.joint(n).id for n in HAND_JOINTS] if cfg.hold == "compliant" else []
        self._hand_qpos = np.array([m.jnt_qposadr[j] for j in joints], dtype=np.int64)
        self._hand_dof = np.array([m.jnt_dofadr[j] for j in joints], dtype=np.int64)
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
        self._data.qpos[self._hand_qpos] = 0.0  # the compliant hand at rest on its springs
        self._data.qvel[self._hand_dof] = 0.0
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
