"""Typed, frozen value objects for the simulation bench, loaded from YAML with strict key checking.

`load_sim_config` reads ``configs/sim_default.yaml`` (or a file that names it as its ``base:`` and
overrides some keys). Every bad value raises `planner.errors.ConfigError` naming the dotted key path, the
value and what is allowed (`planner.schema`). Unknown keys are errors too. SI units throughout: m, kg, s,
rad. ``*_deg`` keys are degrees, kept as written; the radian value is a property without the suffix. Poses
are written ``{position, z_axis, x_axis}`` (the camera: ``{position, look_at, up}``) and stored as 4x4.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BeforeValidator, Field, PlainValidator, TypeAdapter, model_validator

from planner.errors import ConfigError
from planner.schema import Bool, Float, Int, Str, config_dataclass, read_yaml_with_base, validate
from sim_bridge.config_types import (  # noqa: F401  (re-exported: the config's public names)
    ARM_JOINT_COUNT,
    CONFIG_DIR,
    DEFAULT_SIM_CONFIG,
    Array,
    CameraPose,
    Direction,
    Fraction,
    NonNegative,
    Pose,
    PoseAxes,
    Positive,
    Rgba,
    Vec3,
    pose_looking_at,
)
from sim_bridge.gap_config import RealityGap

# ------------------------------------------------------------------------------------------ value objects


@config_dataclass
class PhysicsConfig:
    # <= 1 ms: the needle grasp probe of docs/stack.md held at 1, 0.5 and 0.2 ms.
    timestep: Annotated[Float, Field(ge=1e-5, le=0.001)]  # [s] MuJoCo step
    control_rate: Annotated[Float, Field(ge=1.0, le=2000.0)]  # [Hz] servo_jp streaming = robosuite control_freq
    gravity: Vec3  # [m/s^2] in the world frame

    def __post_init__(self) -> None:
        ratio = 1.0 / (self.control_rate * self.timestep)
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigError("control_rate", self.control_rate,
                              f"a rate whose period is a whole number of timesteps ({self.timestep} s)")

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        return round(1.0 / (self.control_rate * self.timestep))


@config_dataclass
class ContactConfig:
    friction: tuple[NonNegative, NonNegative, NonNegative]  # sliding [-], torsional [m], rolling [m]
    condim: Int
    solref: tuple[Positive, Positive]  # (time constant [s], damping ratio [-])
    solimp: tuple[NonNegative, NonNegative, NonNegative]  # (dmin, dmax, width [m])
    cone: Literal["elliptic", "pyramidal"]
    impratio: Annotated[Float, Field(ge=1.0)]
    noslip_iterations: Annotated[Int, Field(ge=0, le=100)]  # MuJoCo's post-solve that removes friction creep
    # The PSM's shaft and wrist and the assistant's grasper collide with the needle, the boards and each
    # other (off: only the jaw blades, the needle and the boards collide; docs/stack.md).
    tool_collisions: Bool = False

    def __post_init__(self) -> None:
        if self.condim not in (1, 3, 4, 6):
            raise ConfigError("condim", self.condim, "one of [1, 3, 4, 6]")
        s = self.solimp
        if not (0.0 < s[0] <= s[1] < 1.0):
            raise ConfigError("solimp", list(s), "0 < dmin <= dmax < 1, width > 0")
        if s[2] <= 0.0:
            raise ConfigError("solimp[2]", s[2], "a width > 0 [m]")


@config_dataclass
class LinkDynamics:
    """Inertia of the moving link of one joint, the joint's passive terms and its position servo."""

    mass: Positive  # [kg]
    inertia: tuple[Positive, Positive, Positive]  # [kg m^2] principal moments at the link frame origin
    armature: NonNegative  # [kg m^2] (revolute) or [kg] (prismatic): reflected rotor inertia
    damping: NonNegative  # [N m s/rad] or [N s/m]: passive viscous friction
    frictionloss: NonNegative  # [N m] or [N]: dry friction
    kp: Positive  # [N m/rad] or [N/m]: position gain of the joint servo
    force_limit: Positive  # [N m] or [N]: actuator saturation


@config_dataclass
class JawDynamics:
    """The two jaw blades of the Large Needle Driver: geometry, inertia and their torque-limited servo."""

    blade_width: Positive  # [m] across the blade (along the needle wire when grasping)
    blade_thickness: Positive  # [m] along the closing direction
    blade_mass: Positive  # [kg] per blade
    armature: NonNegative  # [kg m^2] per blade
    damping: NonNegative  # [N m s/rad]
    kp: Positive  # [N m/rad] per blade
    torque_limit: Positive  # [N m] per blade: sets the grip force (torque / lever)
    initial_angle_deg: Float  # jaw opening at reset (open, so no blade starts inside the wire)

    @property
    def initial_angle(self) -> float:
        """Jaw opening at reset [rad]."""
        return math.radians(self.initial_angle_deg)


def _psm_file(value: Any) -> Path:
    if isinstance(value, Path):  # resolved already (dataclasses.replace)
        return value
    if not isinstance(value, str):
        raise ValueError("a PSM config file name")
    path = Path(value) if Path(value).is_absolute() else CONFIG_DIR / value
    if not path.is_file():
        raise ValueError(f"an existing PSM config file (looked in {CONFIG_DIR})")
    return path


_LINKS = TypeAdapter(dict[str, LinkDynamics])


def _links_in_order(value: Any) -> Any:
    """The file's ``{joint name: dynamics}`` mapping as the dynamics in its order (errors name the joint)."""
    return tuple(_LINKS.validate_python(value).values()) if isinstance(value, dict) else value


@config_dataclass
class ArmConfig:
    kinematics: Annotated[Path, PlainValidator(_psm_file)]  # the PSM kinematic config (planner.psm_params)
    T_world_rc: Pose  # [m] the RCM (port) in the world
    link_names: tuple[Str, ...]  # the keys of the file's `links`: must equal the kinematic config's joint names
    links: Annotated[tuple[LinkDynamics, ...], BeforeValidator(_links_in_order)]  # one per arm joint, in order
    dampratio: Positive  # damping ratio of every position servo [-] (MuJoCo computes kv from it)
    velocity_feedforward: Bool  # add kv * (finite-difference command velocity) to the servo
    jaw: JawDynamics
    # Paint the kinematic config's `tool_features` (orange-yellow bands, issue 15) on the shaft and wrist.
    # Off by default: the renders, hence every trial record, stay as they were (docs/psm.md "Tool features").
    tool_bands: Bool = False

    @model_validator(mode="before")
    @classmethod
    def _names_from_links(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("links"), dict):  # the file's layout
            if "link_names" in data:
                raise ConfigError("link_names", data["link_names"], "no such key (the names are the keys of links)")
            return {**data, "link_names": tuple(data["links"])}
        return data

    def __post_init__(self) -> None:
        if len(self.links) != ARM_JOINT_COUNT or len(self.link_names) != ARM_JOINT_COUNT:
            raise ConfigError("links", list(self.link_names), f"one entry per arm joint ({ARM_JOINT_COUNT})")


@config_dataclass
class MarkerConfig:
    arc_fractions_from_tip: tuple[Fraction, Fraction, Fraction]  # centre of each marker, 0 = tip, 1 = tail
    length: Positive  # [m] along the wire
    diameter: Positive  # [m]
    rgba: Rgba
    emission: Fraction  # [-] MuJoCo material emission (painted markers look saturated)
    # False: the needle is plain steel wire, for the markerless estimator (issue 14, ``features: wire``).
    # The band geoms are still built (their names stay valid for the occlusion fault and the segmentation
    # counts) but in a geom group that is never drawn (`sim_bridge.needle.needle_body`).
    painted: Bool = True

    def __post_init__(self) -> None:
        fr = self.arc_fractions_from_tip
        if not (fr[0] < fr[1] < fr[2]):
            raise ConfigError("arc_fractions_from_tip", list(fr), "3 increasing fractions in [0, 1]")


@config_dataclass
class NeedleConfig:
    radius: Annotated[Float, Field(ge=0.002, le=0.05)]  # [m] arc radius
    wire_diameter: Positive  # [m]
    segments: Annotated[Int, Field(ge=4, le=200)]  # capsules along the half circle
    density: Positive  # [kg/m^3]
    rgba: Rgba
    markers: MarkerConfig
    T_world_needle: Pose  # initial pose: origin at the circle centre, z normal, x toward the tail marker

    def __post_init__(self) -> None:
        if self.wire_diameter >= 0.2 * self.radius:
            raise ConfigError("wire_diameter", self.wire_diameter,
                              f"a diameter < 0.2 x radius ({0.2 * self.radius:.4g} m): a suture needle is a thin wire")
        if self.markers.diameter <= self.wire_diameter:
            raise ConfigError("markers.diameter", self.markers.diameter,
                              f"a diameter > the wire's ({self.wire_diameter} m): markers are sleeves on the wire")
        arc_length = math.pi * self.radius
        if self.markers.length >= arc_length / 4.0:
            raise ConfigError("markers.length", self.markers.length,
                              f"a length < a quarter of the arc ({arc_length / 4.0:.4g} m)")


@config_dataclass
class HandCompliance:
    """The assistant's hand on a ~30 cm laparoscopic grasper as the needle feels it at the held point: a
    6-DoF spring-damper on an inertia, in the grasper's frame (docs/reality-gap.md, "A compliant assistant",
    gives the sources of the defaults)."""

    stiffness: Positive  # [N/m] along each axis of the grasper frame
    damping: NonNegative  # [N s/m]
    mass: Positive  # [kg] hand and instrument, referred to the jaws
    rot_stiffness: Positive  # [N m/rad] about each axis through the held point
    rot_damping: NonNegative  # [N m s/rad]
    rot_inertia: Positive  # [kg m^2] about each axis through the held point


# docs/reality-gap.md "A compliant assistant": Tsuji et al. 1995 and Mussa-Ivaldi et al. 1985 (hand
# endpoint impedance), Formica et al. 2012 (wrist), referred through a fulcrum at mid-instrument.
DEFAULT_HAND = HandCompliance(stiffness=300.0, damping=15.0, mass=1.0, rot_stiffness=1.0, rot_damping=0.055,
                              rot_inertia=3.0e-3)
# MuJoCo's default solimp of an equality (docs/reality-gap.md: the weld's measured compliance).
MUJOCO_DEFAULT_SOLIMP = (0.9, 0.95, 0.001)


@config_dataclass
class GrasperConfig:
    hold_arc_fraction_from_tip: Fraction  # where the assistant holds the needle (near the tail)
    shaft_direction: Direction  # world direction from the held point out along the shaft
    shaft_diameter: Positive  # [m]
    shaft_length: Positive  # [m] drawn length
    weld_solref: tuple[Positive, Positive]  # stiffness of the assistant's hold (not the scored grasp)
    retract_distance: NonNegative  # [m] how far the grasper backs off along its shaft after release
    retract_duration: Positive  # [s]
    # weld: the needle welded to the mocap grasper (soft in MuJoCo's mass-scaled sense: docs/reality-gap.md);
    # compliant: welded rigidly to a hand body on `compliance`'s springs, which the mocap pose drags.
    hold: Literal["weld", "compliant"] = "weld"
    # (dmin, dmax, width [m]) of the `weld` hold; MuJoCo's default is today's weld.
    weld_solimp: tuple[Fraction, Fraction, Positive] = MUJOCO_DEFAULT_SOLIMP
    # MuJoCo's weld torquescale [m] of the `weld` hold: its rotational stiffness grows with its square.
    weld_torquescale: Annotated[Float, Field(gt=0.0, le=1000.0)] = 1.0
    compliance: HandCompliance = DEFAULT_HAND

    def __post_init__(self) -> None:
        s = self.weld_solimp
        if not (0.0 < s[0] <= s[1] < 1.0):
            raise ConfigError("weld_solimp", list(s), "0 < dmin <= dmax < 1, width > 0 [m]")


@config_dataclass
class WorkspaceConfig:
    T_world_ws: Pose  # [m] the corner of the three checkerboard planes
    square: Positive  # [m] checker square
    squares: Annotated[Int, Field(ge=2, le=100)]  # squares along each edge of each plane
    thickness: Positive  # [m] board thickness


@config_dataclass
class CameraFaults:
    pixel_noise_sigma: Annotated[Float, Field(ge=0.0, le=100.0)]  # [levels, 0..255] Gaussian noise per pixel
    drop_probability: Annotated[Float, Field(ge=0.0, le=0.9)]  # [-] chance that a frame is lost
    latency: Annotated[Float, Field(ge=0.0, le=1.0)]  # [s] from capture to delivery
    # Per marker and frame, the chance that something (a tool, tissue) starts hiding it from both cameras,
    # for `marker_occlusion_frames` frames in a row.
    marker_occlusion_probability: Annotated[Float, Field(ge=0.0, le=0.5)]  # [-]
    marker_occlusion_frames: Annotated[Int, Field(ge=1, le=1000)]  # [frames]
    seed: Annotated[Int, Field(ge=0)]
    # The same for each painted tool band (arm.tool_bands; issue 15's tool-feature occlusion), for
    # `marker_occlusion_frames` frames: the band is made transparent, so the grey tool under it shows.
    tool_occlusion_probability: Annotated[Float, Field(ge=0.0, le=0.5)] = 0.0  # [-]


@config_dataclass
class LightConfig:
    diffuse: Fraction  # [-] endoscope light intensity (the paper: 30/100)
    specular: Fraction
    ambient: Fraction  # [-] headlight ambient term
    cutoff_deg: Annotated[Float, Field(ge=1.0, le=90.0)]  # spot cone half angle [deg]


@config_dataclass
class CameraConfig:
    rate: Annotated[Float, Field(ge=0.1, le=1000.0)]  # [Hz] frame rate (the paper streams at 25 fps)
    width: Annotated[Int, Field(ge=16, le=4096)]  # [px]
    height: Annotated[Int, Field(ge=16, le=4096)]  # [px]
    fovy_deg: Annotated[Float, Field(ge=1.0, le=170.0)]  # vertical field of view of the TRUE camera
    baseline: Annotated[Float, Field(ge=0.0005, le=0.05)]  # [m] left to right optical centre, along left x
    # Optical frame of the left camera (z forward, x right, y down), from the file's `pose`.
    T_world_left: Annotated[np.ndarray, PlainValidator(pose_looking_at), Field(validation_alias="pose")]
    msaa_samples: Annotated[Int, Field(ge=0, le=16)]  # multisample anti-aliasing of the renderer (0 = off)
    shadows: Bool  # shadow and reflection passes of the renderer (off: ~1.4x faster on the CPU)
    light: LightConfig
    faults: CameraFaults

    @property
    def fovy(self) -> float:
        """Vertical field of view of the TRUE camera [rad]."""
        return math.radians(self.fovy_deg)


@config_dataclass
class BoardSpec:
    squares_x: Annotated[Int, Field(ge=3, le=50)]
    squares_y: Annotated[Int, Field(ge=3, le=50)]
    square: Positive  # [m]
    thickness: Positive  # [m]
    margin: Positive  # [m] white border around the squares (OpenCV needs one)

    @property
    def inner_corners(self) -> tuple[int, int]:
        """OpenCV ``patternSize`` (corners along x, along y)."""
        return self.squares_x - 1, self.squares_y - 1


@config_dataclass
class CalibrationConfig:
    stereo_board: BoardSpec  # 3 mm squares (the paper's stereo calibration)
    extrinsic_board: BoardSpec  # 6x8 cm, 10 mm squares (the paper's extrinsic calibration)


@config_dataclass
class SimConfig:
    physics: PhysicsConfig
    contact: ContactConfig
    arm: ArmConfig
    needle: NeedleConfig
    grasper: GrasperConfig
    workspace: WorkspaceConfig
    camera: CameraConfig
    reality_gap: RealityGap
    calibration: CalibrationConfig
    source: Str = "<dict>"  # the file it was read from (set by the loader, not a key of the file)


def config_from_dict(doc: Any, source: str = "<dict>") -> SimConfig:
    """Build and validate a `SimConfig` from a parsed YAML mapping; errors name the key path."""
    if isinstance(doc, dict):
        if "source" in doc:
            raise ConfigError("source", doc["source"], "no such key (the loader sets it)")
        doc = {**doc, "source": source}
    return validate(SimConfig, doc)


def load_sim_config(path: str | Path = DEFAULT_SIM_CONFIG) -> SimConfig:
    """Load and validate a sim config file (default ``configs/sim_default.yaml``), resolving ``base:``."""
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = CONFIG_DIR / p
    return config_from_dict(read_yaml_with_base(p, "sim config file"), source=str(p))
