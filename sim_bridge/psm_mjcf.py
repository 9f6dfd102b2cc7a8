"""MJCF of the dVRK PSM with the Large Needle Driver, GENERATED from `PSMParams` (no hand-copied numbers).

Each modified-DH link becomes a body whose fixed placement is the link transform at q = 0,
``Rx(alpha) Tx(a) Rz(offset) Tz(D)`` (revolute) or ``Rx(alpha) Tx(a) Tz(D + offset)`` (prismatic), taken from
the single MDH formula `planner.mdh.link_entries`, followed by a hinge or slide joint along the body's z
axis. ``Rz(offset) Tz(D) Rz(q) = Rz(offset + q) Tz(D)``, so the MuJoCo chain equals the MDH chain exactly.
The root body ``base`` sits at the RCM; the body ``right_hand`` is the tool-tip frame (rotation
``R_6_tip``), with the site ``tool_tip``. The jaws (two blades hinged on the tip frame's x axis, opening in
its y-z plane, ``jaw = q_blade_a + q_blade_b``) are a separate gripper MJCF, as robosuite wants.
Actuators: one MuJoCo position servo per arm joint and one for the jaw tendon (see `jaw_element`).

Tool bands (issue 15): with ``arm.tool_bands`` each of the kinematic config's `tool_features` is drawn as an
orange-yellow visual cylinder named `tool_band_geom` on its link's body (docs/psm.md, "Tool features").

Collision: the jaw blades collide (contype `JAW_BITS`), with the needle and the boards; every other arm geom
is visual (group 1, no contacts). With ``contact.tool_collisions`` the shaft, the wrist clevis and the jaw
pulley get collision proxies (group 0, named ``*_collision``, hidden in the images by
`hide_collision_proxies`) that collide with the needle, the boards and the assistant's grasper, and the
blades collide with the grasper too (`conaffinity`). The arm bodies have ``gravcomp="1"``: the dVRK PSM is
counterbalanced and its PID holds it, so gravity does not load the servos.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from planner.errors import ConfigError
from planner.frames import frame_from_z_x, quat_wxyz
from planner.mdh import link_entries
from planner.psm_params import JointType, PSMParams
from sim_bridge.config import ArmConfig, ContactConfig, JawDynamics

TIP_SITE = "tool_tip"
EEF_BODY = "right_hand"
JAW_JOINTS = ("jaw_blade_a", "jaw_blade_b")
JAW_GEOMS = ("jaw_blade_a_pad", "jaw_blade_b_pad")
JAW_TENDON = "jaw_angle"  # fixed tendon q_a + q_b = the jaw angle [rad]
JAW_SERVO = "servo_jaw"
GRIP_SITE = "grip_site"  # the middle of the jaws (robosuite's gripper site of that name)
# The blade-symmetry constraint: time constant 2 ms (>= 2 timesteps at 1 ms), critically damped.
JAW_SYMMETRY_SOLREF = (0.002, 1.0)

# Contact bit masks (contype/conaffinity): needle <-> jaws, needle <-> boards, jaws <-> boards; with tool
# collisions also the PSM's shaft/wrist (TOOL) and the assistant's grasper (ASSISTANT) with the needle, the
# boards and each other. TOOL and the blades never collide (the wrist holds the blades: no self-contacts).
NEEDLE_BITS = 1
JAW_BITS = 2
BOARD_BITS = 4
TOOL_BITS = 8
ASSISTANT_BITS = 16
_AFFINITY = {NEEDLE_BITS: JAW_BITS | BOARD_BITS, JAW_BITS: NEEDLE_BITS | BOARD_BITS, BOARD_BITS: NEEDLE_BITS | JAW_BITS,
             TOOL_BITS: 0, ASSISTANT_BITS: 0}
_TOOL_AFFINITY = {NEEDLE_BITS: TOOL_BITS | ASSISTANT_BITS, JAW_BITS: ASSISTANT_BITS,
                  BOARD_BITS: TOOL_BITS | ASSISTANT_BITS, TOOL_BITS: NEEDLE_BITS | BOARD_BITS | ASSISTANT_BITS,
                  ASSISTANT_BITS: NEEDLE_BITS | JAW_BITS | BOARD_BITS | TOOL_BITS}
COLLISION_PROXY_SUFFIX = "_collision"  # collision copies of visual geoms: invisible (hide_collision_proxies)

SHAFT_RADIUS = 0.0042  # [m] the 8.4 mm EndoWrist shaft (visual)
CANNULA_RADIUS = 0.0045  # [m] visual
CANNULA_PAST_RCM = 0.025  # [m] docs/psm.md: the cannula tip is about 25 mm past the RCM
CANNULA_BEHIND_RCM = 0.06  # [m] drawn length behind the RCM (visual)
WRIST_RADIUS = 0.002  # [m] visual clevis
ARM_RGBA = "0.25 0.27 0.30 1"
SHAFT_RGBA = "0.12 0.12 0.13 1"
JAW_RGBA = "0.72 0.72 0.74 1"
# Orange-yellow (OpenCV hue ~20): far from the needle's green and with blue - red < 0, so neither the marker
# nor the wire detector fires on it (issue 15's design; docs/psm.md "Tool features").
TOOL_BAND_RGBA = "0.95 0.65 0.05 1"
TOOL_BAND_PREFIX = "tool_band_"  # + the feature's name; robosuite adds its robot prefix in front


def link_body(joint: str) -> str:
    """The name of the body whose frame is the MDH frame after `joint` (before robosuite's prefix)."""
    return f"{joint}_link"


def tool_band_geom(feature: str) -> str:
    """The name of a tool feature's band geom (before robosuite's prefix)."""
    return TOOL_BAND_PREFIX + feature


def _fmt(values: object) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(values))


def _placement(spec: object) -> np.ndarray:
    """The fixed placement of a link (its MDH transform at q = 0)."""
    return np.array(link_entries(spec, 0.0, math.sin, math.cos))  # type: ignore[arg-type]


def conaffinity(bits: int, tool_collisions: bool) -> int:
    """What a geom of class `bits` collides with (MuJoCo pairs geoms when contype & conaffinity overlap)."""
    return _AFFINITY[bits] | (_TOOL_AFFINITY[bits] if tool_collisions else 0)


def contact_attrs(contact: ContactConfig, bits: int) -> dict[str, str]:
    """The MJCF contact attributes of a geom of class `bits`: the tuned grasp settings (docs/stack.md)."""
    return {
        "contype": str(bits), "conaffinity": str(conaffinity(bits, contact.tool_collisions)),
        "condim": str(contact.condim), "friction": _fmt(contact.friction), "solref": _fmt(contact.solref),
        "solimp": _fmt(contact.solimp),
    }


def hide_collision_proxies(model: object) -> None:
    """Make the ``*_collision`` proxies invisible (alpha 0: MuJoCo does not draw them). robosuite repaints
    group-0 geoms in its debug colours; the images must show only the visual geoms, as without proxies."""
    m = model  # mujoco.MjModel
    for g in range(m.ngeom):  # type: ignore[attr-defined]
        if m.geom(g).name.endswith(COLLISION_PROXY_SUFFIX):  # type: ignore[attr-defined]
            m.geom_rgba[g, 3] = 0.0  # type: ignore[attr-defined]


def check_arm_config(params: PSMParams, arm: ArmConfig) -> None:
    """The dynamics config must name exactly the kinematic config's joints, in chain order; painted tool bands
    need tool features to paint."""
    names = tuple(j.name for j in params.joints)
    if arm.link_names != names:
        raise ConfigError("arm.links", list(arm.link_names), f"one entry per joint, in chain order: {list(names)}")
    if arm.tool_bands and not params.tool_features:
        raise ConfigError("arm.tool_bands", True, f"false: the kinematic config {params.name!r} has no tool_features")


def arm_element(params: PSMParams, arm: ArmConfig, contact: ContactConfig | None = None) -> ET.Element:
    """The robosuite robot MJCF (``<mujoco>``) of the arm, without the jaws; with ``contact.tool_collisions``
    the shaft and wrist get collision proxies."""
    check_arm_config(params, arm)
    root = ET.Element("mujoco", model="dvrk_psm")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")  # robosuite's base.xml says the same
    actuators = ET.SubElement(root, "actuator")
    world = ET.SubElement(root, "worldbody")
    parent = ET.SubElement(world, "body", name="base", pos="0 0 0")
    ET.SubElement(parent, "site", name="rcm", pos="0 0 0", size="0.001", rgba="1 0 0 0.5", group="3")
    prismatic = [j.type is JointType.PRISMATIC for j in params.joints]
    placements = [_placement(j) for j in params.joints]
    for i, (spec, dyn) in enumerate(zip(params.joints, arm.links, strict=True)):
        T = placements[i]
        body = ET.SubElement(parent, "body", name=link_body(spec.name), pos=_fmt(T[:3, 3]),
                             quat=_fmt(quat_wxyz(T[:3, :3])), gravcomp="1")
        ET.SubElement(body, "joint", name=spec.name, type="slide" if prismatic[i] else "hinge", axis="0 0 1",
                      pos="0 0 0", range=_fmt((spec.lower, spec.upper)), limited="true",
                      damping=_fmt(dyn.damping), armature=_fmt(dyn.armature), frictionloss=_fmt(dyn.frictionloss))
        ET.SubElement(body, "inertial", pos="0 0 0", mass=_fmt(dyn.mass), diaginertia=_fmt(dyn.inertia))
        ET.SubElement(actuators, "position", name=f"servo_{spec.name}", joint=spec.name, kp=_fmt(dyn.kp),
                      dampratio=_fmt(arm.dampratio), ctrllimited="false",
                      forcelimited="true", forcerange=_fmt((-dyn.force_limit, dyn.force_limit)))
        _link_visuals(body, params, i, placements, contact if contact is not None and contact.tool_collisions
                      else None)
        if arm.tool_bands:
            _tool_bands(body, params, spec.name)
        parent = body
    tip = ET.SubElement(parent, "body", name=EEF_BODY, pos="0 0 0", quat=_fmt(quat_wxyz(params.R_6_tip)))
    ET.SubElement(tip, "site", name="right_center", pos="0 0 0", size="0.0005", rgba="0 1 0 0", group="3")
    ET.SubElement(tip, "site", name=TIP_SITE, pos="0 0 0", size="0.0005", rgba="1 0 0 0", group="3")
    return root


def _proxy(body: ET.Element, contact: ContactConfig | None, name: str, **shape: str) -> None:
    """A collision copy of a visual geom (group 0, `TOOL_BITS`, the tuned contact settings), if enabled."""
    if contact is not None:
        ET.SubElement(body, "geom", name=name + COLLISION_PROXY_SUFFIX, group="0", mass="0", rgba="0 0 0 0",
                      **shape, **contact_attrs(contact, TOOL_BITS))


def _link_visuals(body: ET.Element, params: PSMParams, i: int, placements: list[np.ndarray],
                  contact: ContactConfig | None) -> None:
    """Visual geoms (group 1, no contacts), placed from the kinematics: cannula, shaft, wrist clevis; with
    `contact`, collision proxies of the shaft (a capsule inside the drawn cylinder), clevis and pulley."""
    visual = {"contype": "0", "conaffinity": "0", "group": "1"}
    n = params.n_joints
    # The insertion axis is z of the insertion link's frame; in the pitch link's frame it is the z column
    # of the insertion link's placement, through the origin (the RCM).
    insertion = next(k for k, j in enumerate(params.joints) if j.type is JointType.PRISMATIC)
    if i == insertion - 1:
        axis = placements[insertion][:3, 2]
        ET.SubElement(body, "geom", name="cannula", type="capsule", size=_fmt([CANNULA_RADIUS]),
                      fromto=_fmt(np.r_[-CANNULA_BEHIND_RCM * axis, CANNULA_PAST_RCM * axis]),
                      rgba=ARM_RGBA, **visual)
    if i == insertion + 1 and i + 1 < n:
        # Roll link: the shaft runs from the insertion frame's origin (the tool's back end) to the wrist.
        back = -placements[i][:3, :3].T @ placements[i][:3, 3]
        ET.SubElement(body, "geom", name="shaft", type="cylinder", size=_fmt([SHAFT_RADIUS]),
                      fromto=_fmt(np.r_[back, 0.0, 0.0, -0.003]), rgba=SHAFT_RGBA, **visual)
        # A capsule (cheap, robust contacts) whose distal cap ends where the drawn shaft ends.
        _proxy(body, contact, "shaft", type="capsule", size=_fmt([SHAFT_RADIUS]),
               fromto=_fmt(np.r_[back, 0.0, 0.0, -0.003 - SHAFT_RADIUS]))
    if insertion + 1 < i < n - 1:
        # Wrist pitch link: the clevis from the pitch axis to the yaw axis (the next link's origin).
        nxt = placements[i + 1][:3, 3]
        ET.SubElement(body, "geom", name="wrist_clevis", type="capsule", size=_fmt([WRIST_RADIUS]),
                      fromto=_fmt(np.r_[0.0, 0.0, 0.0, nxt]), rgba=JAW_RGBA, **visual)
        _proxy(body, contact, "wrist_clevis", type="capsule", size=_fmt([WRIST_RADIUS]),
               fromto=_fmt(np.r_[0.0, 0.0, 0.0, nxt]))
    if i == n - 1:
        ET.SubElement(body, "geom", name="jaw_pulley", type="cylinder", size=_fmt([0.0018, 0.0012]),
                      rgba=JAW_RGBA, **visual)
        _proxy(body, contact, "jaw_pulley", type="cylinder", size=_fmt([0.0018, 0.0012]))


def _tool_bands(body: ET.Element, params: PSMParams, joint: str) -> None:
    """The bands of the tool features held by `joint`'s frame: visual cylinders (group 1, no contacts) of the
    feature's diameter and length, along its axis, centred on its centre."""
    for f in params.tool_features:
        if f.link == joint:
            # pos + quat, not fromto: the geom's z axis is then the feature's axis itself, sign included.
            R = frame_from_z_x(f.axis, np.eye(3)[int(np.argmin(np.abs(f.axis)))])
            if R is None:  # cannot happen for a unit axis (ToolFeature checks) and the basis vector least along it
                raise ConfigError(f"tool_features.{f.name}.axis", f.axis.tolist(), "a unit vector")
            ET.SubElement(body, "geom", name=tool_band_geom(f.name), type="cylinder",
                          size=_fmt([0.5 * f.diameter_m, 0.5 * f.length_m]), pos=_fmt(f.centre_m),
                          quat=_fmt(quat_wxyz(R)), rgba=TOOL_BAND_RGBA, contype="0", conaffinity="0", group="1",
                          mass="0")


def jaw_element(params: PSMParams, jaw: JawDynamics, contact: ContactConfig) -> ET.Element:
    """The robosuite gripper MJCF of the two jaw blades, hinged on the tip frame's x axis.

    Blade a turns about -x (it opens toward +y), blade b about +x; each joint is half the jaw angle, so the
    tip frame's y-z plane bisects the jaws, as in the dVRK, where the wrist-yaw servo holds the blades'
    mean and the grip is the blades' difference. Here: a joint equality ``q_b = q_a`` (stiff) keeps the
    blades symmetric, and ONE torque-limited position servo acts on the fixed tendon ``jaw = q_a + q_b``,
    so the grip force is limited while the blades' common mode stays locked. (Two independent saturated
    blade servos have no stiffness in the common mode: the needle's weight then swings jaws and needle
    sideways, a creep of ~0.2 mm/s found while tuning.)
    """
    length = params.jaw.length
    root = ET.Element("mujoco", model="psm_large_needle_driver_jaws")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    actuators = ET.SubElement(root, "actuator")
    world = ET.SubElement(root, "worldbody")
    body = ET.SubElement(world, "body", name="jaws", pos="0 0 0")
    ET.SubElement(body, "site", name="ft_frame", pos="0 0 0", size="0.0005", rgba="1 0 0 0", group="3")
    eef = ET.SubElement(body, "body", name="eef", pos=_fmt([0.0, 0.0, 0.5 * length]))
    ET.SubElement(eef, "site", name=GRIP_SITE, pos="0 0 0", size="0.0005", rgba="1 0 0 0", group="3")
    ET.SubElement(eef, "site", name="grip_site_cylinder", pos="0 0 0", size="0.0002 0.01", type="cylinder",
                  rgba="0 1 0 0", group="3")
    lo, hi = 0.5 * params.jaw.lower, 0.5 * params.jaw.upper
    w, t = jaw.blade_width, jaw.blade_thickness
    m = jaw.blade_mass
    inertia = (m / 12.0 * (t * t + length * length), m / 12.0 * (w * w + length * length), m / 12.0 * (w * w + t * t))
    for name, geom, axis, side in zip(JAW_JOINTS, JAW_GEOMS, ("-1 0 0", "1 0 0"), (1.0, -1.0), strict=True):
        blade = ET.SubElement(body, "body", name=name, pos="0 0 0", gravcomp="1")
        ET.SubElement(blade, "joint", name=name, type="hinge", axis=axis, pos="0 0 0", range=_fmt((lo, hi)),
                      limited="true", damping=_fmt(jaw.damping), armature=_fmt(jaw.armature), frictionloss="0")
        center = [0.0, side * 0.5 * t, 0.5 * length]
        ET.SubElement(blade, "inertial", pos=_fmt(center), mass=_fmt(m), diaginertia=_fmt(inertia))
        ET.SubElement(blade, "geom", name=geom, type="box", size=_fmt([0.5 * w, 0.5 * t, 0.5 * length]),
                      pos=_fmt(center), rgba=JAW_RGBA, group="0", mass="0",
                      **contact_attrs(contact, JAW_BITS))
    tendons = ET.SubElement(root, "tendon")
    fixed = ET.SubElement(tendons, "fixed", name=JAW_TENDON)
    for name in JAW_JOINTS:
        ET.SubElement(fixed, "joint", joint=name, coef="1")
    equality = ET.SubElement(root, "equality")
    ET.SubElement(equality, "joint", name="jaw_symmetry", joint1=JAW_JOINTS[1], joint2=JAW_JOINTS[0],
                  polycoef="0 1 0 0 0", solref=_fmt(JAW_SYMMETRY_SOLREF))
    ET.SubElement(actuators, "position", name=JAW_SERVO, tendon=JAW_TENDON, kp=_fmt(jaw.kp),
                  dampratio="1", ctrllimited="false", forcelimited="true",
                  forcerange=_fmt((-jaw.torque_limit, jaw.torque_limit)))
    sensors = ET.SubElement(root, "sensor")
    ET.SubElement(sensors, "force", name="force_ee", site="ft_frame")
    ET.SubElement(sensors, "torque", name="torque_ee", site="ft_frame")
    return root


def to_string(root: ET.Element) -> str:
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def standalone_xml(params: PSMParams, arm: ArmConfig, contact: ContactConfig, timestep: float = 0.001) -> str:
    """Arm + jaws in one MJCF, without robosuite (for checks and probes): the jaws merged into ``right_hand``."""
    root = arm_element(params, arm, contact)
    jaws = jaw_element(params, arm.jaw, contact)
    ET.SubElement(root, "option", timestep=_fmt([timestep]), cone=contact.cone, impratio=_fmt([contact.impratio]),
                  integrator="implicitfast", noslip_iterations=str(contact.noslip_iterations))
    hand = root.find(f".//body[@name='{EEF_BODY}']")
    assert hand is not None
    for b in jaws.find("worldbody") or []:
        hand.append(b)
    root.find("actuator").extend(list(jaws.find("actuator")))  # type: ignore[union-attr]
    for section in ("tendon", "equality", "sensor"):
        root.append(jaws.find(section))  # type: ignore[arg-type]
    return to_string(root)
