"""Typed, frozen value objects for the simulation bench, loaded from YAML with strict key checking.

`load_sim_config` reads ``configs/sim_default.yaml`` (or a file that names it as its ``base:`` and
overrides some keys). Every bad value raises `SimConfigError` naming the dotted key path, the value and
what is allowed. Unknown keys are errors too. SI units throughout: m, kg, s, rad (``*_deg`` keys are
degrees, converted here).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from planner.frames import frame_from_z_x, look_at, transform
from sim_bridge.errors import SimConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_SIM_CONFIG = CONFIG_DIR / "sim_default.yaml"
ARM_JOINT_COUNT = 6  # outer yaw, outer pitch, insertion, tool roll, wrist pitch, wrist yaw (psm.md)

Array = NDArray[np.float64]


# ------------------------------------------------------------------------------------------ value objects


@dataclass(frozen=True)
class PhysicsConfig:
    timestep: float  # [s] MuJoCo step
    control_rate: float  # [Hz] rate of servo_jp streaming = robosuite control_freq
    gravity: tuple[float, float, float]  # [m/s^2] in the world frame

    @property
    def substeps(self) -> int:
        """Physics steps per control tick."""
        return round(1.0 / (self.control_rate * self.timestep))


@dataclass(frozen=True)
class ContactConfig:
    friction: tuple[float, float, float]  # sliding [-], torsional [m], rolling [m]
    condim: int
    solref: tuple[float, float]  # (time constant [s], damping ratio [-])
    solimp: tuple[float, float, float]  # (dmin, dmax, width [m])
    cone: str  # "elliptic" | "pyramidal"
    impratio: float
    noslip_iterations: int  # MuJoCo's post-solve that removes friction creep


@dataclass(frozen=True)
class LinkDynamics:
    """Inertia of the moving link of one joint, the joint's passive terms and its position servo."""

    mass: float  # [kg]
    inertia: tuple[float, float, float]  # [kg m^2] principal moments at the link frame origin
    armature: float  # [kg m^2] (revolute) or [kg] (prismatic): reflected rotor inertia
    damping: float  # [N m s/rad] or [N s/m]: passive viscous friction
    frictionloss: float  # [N m] or [N]: dry friction
    kp: float  # [N m/rad] or [N/m]: position gain of the joint servo
    force_limit: float  # [N m] or [N]: actuator saturation


@dataclass(frozen=True)
class JawDynamics:
    """The two jaw blades of the Large Needle Driver: geometry, inertia and their torque-limited servo."""

    blade_width: float  # [m] across the blade (along the needle wire when grasping)
    blade_thickness: float  # [m] along the closing direction
    blade_mass: float  # [kg] per blade
    armature: float  # [kg m^2] per blade
    damping: float  # [N m s/rad]
    kp: float  # [N m/rad] per blade
    torque_limit: float  # [N m] per blade: sets the grip force (torque / lever)
    initial_angle: float  # [rad] jaw opening at reset (open, so no blade starts inside the wire)


@dataclass(frozen=True)
class ArmConfig:
    kinematics: Path  # the PSM kinematic config (the one source of truth, planner.psm_params)
    T_world_rc: Array  # [m] the RCM (port) in the world
    link_names: tuple[str, ...]  # must equal the kinematic config's joint names, in chain order
    links: tuple[LinkDynamics, ...]  # one per arm joint, in chain order
    dampratio: float  # damping ratio of every position servo [-] (MuJoCo computes kv from it)
    velocity_feedforward: bool  # add kv * (finite-difference command velocity) to the servo
    jaw: JawDynamics


@dataclass(frozen=True)
class MarkerConfig:
    arc_fractions_from_tip: tuple[float, ...]  # centre of each marker, 0 = tip, 1 = tail
    length: float  # [m] along the wire
    diameter: float  # [m]
    rgba: tuple[float, float, float, float]
    emission: float  # [-] MuJoCo material emission (painted markers look saturated)


@dataclass(frozen=True)
class NeedleConfig:
    radius: float  # [m] arc radius
    wire_diameter: float  # [m]
    segments: int  # capsules along the half circle
    density: float  # [kg/m^3]
    rgba: tuple[float, float, float, float]
    markers: MarkerConfig
    T_world_needle: Array  # initial pose: origin at the circle centre, z normal, x toward the tail marker


@dataclass(frozen=True)
class GrasperConfig:
    hold_arc_fraction_from_tip: float  # where the assistant holds the needle (near the tail)
    shaft_direction: tuple[float, float, float]  # world direction from the held point out along the shaft
    shaft_diameter: float  # [m]
    shaft_length: float  # [m] drawn length
    weld_solref: tuple[float, float]  # stiffness of the assistant's hold (not the scored grasp)
    retract_distance: float  # [m] how far the grasper backs off along its shaft after release
    retract_duration: float  # [s]


@dataclass(frozen=True)
class WorkspaceConfig:
    T_world_ws: Array  # [m] the corner of the three checkerboard planes
    square: float  # [m] checker square
    squares: int  # squares along each edge of each plane
    thickness: float  # [m] board thickness


@dataclass(frozen=True)
class CameraFaults:
    pixel_noise_sigma: float  # [intensity levels, 0..255] Gaussian noise added per pixel
    drop_probability: float  # [-] chance that a frame is lost
    latency: float  # [s] from capture to delivery
    # Per marker and frame, the chance that something (a tool, tissue) starts hiding it from both cameras,
    # for `marker_occlusion_frames` frames in a row.
    marker_occlusion_probability: float  # [-]
    marker_occlusion_frames: int  # [frames]
    seed: int


@dataclass(frozen=True)
class LightConfig:
    diffuse: float  # [-] endoscope light intensity (the paper: 30/100)
    specular: float
    ambient: float  # [-] headlight ambient term
    cutoff_deg: float  # spot cone half angle [deg]


@dataclass(frozen=True)
class CameraConfig:
    rate: float  # [Hz] frame rate (the paper streams at 25 fps)
    width: int  # [px]
    height: int  # [px]
    fovy: float  # [rad] vertical field of view of the TRUE camera
    baseline: float  # [m] left to right optical centre, along the left camera's x
    T_world_left: Array  # optical frame of the left camera: z forward, x right, y down
    msaa_samples: int  # multisample anti-aliasing of the offscreen renderer (0 = off)
    shadows: bool  # shadow and reflection passes of the renderer (off: ~1.4x faster on the CPU)
    light: LightConfig
    faults: CameraFaults


@dataclass(frozen=True)
class RealityGap:
    """How the TRUE robot differs from the nominal model. Zero gap: offsets 0, scale 1.

    ``q_true = q_measured + joint_offsets`` (insertion: ``q_true = insertion_scale * q_measured + offset``).
    """

    joint_offsets: tuple[float, ...]  # [rad, rad, m, rad, rad, rad]
    insertion_scale: float  # [-]

    @property
    def is_zero(self) -> bool:
        return all(o == 0.0 for o in self.joint_offsets) and self.insertion_scale == 1.0


@dataclass(frozen=True)
class BoardSpec:
    squares_x: int
    squares_y: int
    square: float  # [m]
    thickness: float  # [m]
    margin: float  # [m] white border around the squares (OpenCV needs one)

    @property
    def inner_corners(self) -> tuple[int, int]:
        """OpenCV ``patternSize`` (corners along x, along y)."""
        return self.squares_x - 1, self.squares_y - 1


@dataclass(frozen=True)
class CalibrationConfig:
    stereo_board: BoardSpec  # 3 mm squares (the paper's stereo calibration)
    extrinsic_board: BoardSpec  # 6x8 cm, 10 mm squares (the paper's extrinsic calibration)


@dataclass(frozen=True)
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
    source: str


# ------------------------------------------------------------------------------------------ strict reader


class _Node:
    """A mapping being read; every access names its dotted path; `close` rejects unread keys."""

    def __init__(self, node: Any, path: str) -> None:
        if not isinstance(node, dict):
            raise SimConfigError(path or "<root>", node, "a mapping")
        self._m = node
        self._path = path
        self._read: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def raw(self, key: str) -> Any:
        if key not in self._m:
            raise SimConfigError(self._key(key), None, "a value (key is required)")
        self._read.add(key)
        return self._m[key]

    def has(self, key: str) -> bool:
        return key in self._m

    def sub(self, key: str) -> _Node:
        return _Node(self.raw(key), self._key(key))

    def number(self, key: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> float:
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise SimConfigError(self._key(key), v, "a finite number")
        _check_range(self._key(key), float(v), lo, hi, lo_open)
        return float(v)

    def positive(self, key: str) -> float:
        return self.number(key, lo=0.0, lo_open=True)

    def integer(self, key: str, lo: int | None = None, hi: int | None = None) -> int:
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise SimConfigError(self._key(key), v, "an integer")
        _check_range(self._key(key), float(v), lo, hi, False)
        return int(v)

    def boolean(self, key: str) -> bool:
        v = self.raw(key)
        if not isinstance(v, bool):
            raise SimConfigError(self._key(key), v, "true or false")
        return v

    def string(self, key: str, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key)
        if not isinstance(v, str) or (choices is not None and v not in choices):
            raise SimConfigError(self._key(key), v, f"one of {list(choices)}" if choices else "a string")
        return v

    def vector(self, key: str, size: int, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False) -> tuple[float, ...]:
        v = self.raw(key)
        ok = isinstance(v, list) and len(v) == size and all(
            not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x) for x in v)
        if not ok:
            raise SimConfigError(self._key(key), v, f"a list of {size} finite numbers")
        for i, x in enumerate(v):
            _check_range(f"{self._key(key)}[{i}]", float(x), lo, hi, lo_open)
        return tuple(float(x) for x in v)

    def nonzero_vector3(self, key: str) -> tuple[float, float, float]:
        v = self.vector(key, 3)
        if math.hypot(*v) < 1e-9:
            raise SimConfigError(self._key(key), list(v), "a non-zero 3-vector")
        return v  # type: ignore[return-value]

    def close(self) -> None:
        unknown = sorted(set(self._m) - self._read)
        if unknown:
            raise SimConfigError(self._key(unknown[0]), self._m[unknown[0]], "no such key (unknown key)")


def _check_range(path: str, v: float, lo: float | None, hi: float | None, lo_open: bool) -> None:
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise SimConfigError(path, v, f"a number {'>' if lo_open else '>='} {lo}")
    if hi is not None and v > hi:
        raise SimConfigError(path, v, f"a number <= {hi}")


def _read(node: _Node, key: str, reader: Callable[[_Node], Any]) -> Any:
    sub = node.sub(key)
    value = reader(sub)
    sub.close()
    return value


def _pose_axes(n: _Node) -> Array:
    """``{position, z_axis, x_axis}`` -> 4x4; x_axis is made orthogonal to z_axis."""
    p = np.array(n.vector("position", 3))
    z = n.nonzero_vector3("z_axis")
    x = n.nonzero_vector3("x_axis")
    R = frame_from_z_x(np.array(z), np.array(x))
    if R is None:
        raise SimConfigError(f"{n._path}.x_axis", list(x), f"a direction not parallel to z_axis {list(z)}")
    return transform(R, p)


def _physics(n: _Node) -> PhysicsConfig:
    # <= 1 ms: the needle grasp probe of stack.md held at 1, 0.5 and 0.2 ms.
    cfg = PhysicsConfig(
        timestep=n.number("timestep", lo=1e-5, hi=0.001),
        control_rate=n.number("control_rate", lo=1.0, hi=2000.0),
        gravity=n.vector("gravity", 3),  # type: ignore[arg-type]
    )
    ratio = 1.0 / (cfg.control_rate * cfg.timestep)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise SimConfigError("physics.control_rate", cfg.control_rate,
                             f"a rate whose period is a whole number of timesteps ({cfg.timestep} s)")
    return cfg


def _contact(n: _Node) -> ContactConfig:
    return ContactConfig(
        friction=n.vector("friction", 3, lo=0.0),  # type: ignore[arg-type]
        condim=_condim(n),
        solref=n.vector("solref", 2, lo=0.0, lo_open=True),  # type: ignore[arg-type]
        solimp=_solimp(n),
        cone=n.string("cone", ("elliptic", "pyramidal")),
        impratio=n.number("impratio", lo=1.0),
        noslip_iterations=n.integer("noslip_iterations", lo=0, hi=100),
    )


def _condim(n: _Node) -> int:
    c = n.integer("condim")
    if c not in (1, 3, 4, 6):
        raise SimConfigError(f"{n._path}.condim", c, "one of [1, 3, 4, 6]")
    return c


def _solimp(n: _Node) -> tuple[float, float, float]:
    s = n.vector("solimp", 3, lo=0.0)
    if not (0.0 < s[0] <= s[1] < 1.0):
        raise SimConfigError(f"{n._path}.solimp", list(s), "0 < dmin <= dmax < 1, width > 0")
    if s[2] <= 0.0:
        raise SimConfigError(f"{n._path}.solimp[2]", s[2], "a width > 0 [m]")
    return s  # type: ignore[return-value]


def _link(n: _Node) -> LinkDynamics:
    return LinkDynamics(
        mass=n.positive("mass"),
        inertia=n.vector("inertia", 3, lo=0.0, lo_open=True),  # type: ignore[arg-type]
        armature=n.number("armature", lo=0.0),
        damping=n.number("damping", lo=0.0),
        frictionloss=n.number("frictionloss", lo=0.0),
        kp=n.positive("kp"),
        force_limit=n.positive("force_limit"),
    )


def _jaw(n: _Node) -> JawDynamics:
    return JawDynamics(
        blade_width=n.positive("blade_width"),
        blade_thickness=n.positive("blade_thickness"),
        blade_mass=n.positive("blade_mass"),
        armature=n.number("armature", lo=0.0),
        damping=n.number("damping", lo=0.0),
        kp=n.positive("kp"),
        torque_limit=n.positive("torque_limit"),
        initial_angle=math.radians(n.number("initial_angle_deg")),
    )


def _arm(n: _Node) -> ArmConfig:
    kin = n.string("kinematics")
    path = (CONFIG_DIR / kin) if not Path(kin).is_absolute() else Path(kin)
    if not path.is_file():
        raise SimConfigError(f"{n._path}.kinematics", kin, f"an existing PSM config file (looked in {CONFIG_DIR})")
    T_world_rc = _read(n, "T_world_rc", _pose_axes)
    links_node = n.sub("links")
    names = tuple(str(k) for k in n.raw("links"))
    if len(names) != ARM_JOINT_COUNT:
        raise SimConfigError(f"{n._path}.links", list(names), f"one entry per arm joint ({ARM_JOINT_COUNT})")
    links = tuple(_read(links_node, name, _link) for name in names)
    links_node.close()
    return ArmConfig(
        kinematics=path,
        T_world_rc=T_world_rc,
        link_names=names,
        links=links,
        dampratio=n.positive("dampratio"),
        velocity_feedforward=n.boolean("velocity_feedforward"),
        jaw=_read(n, "jaw", _jaw),
    )


def _markers(n: _Node) -> MarkerConfig:
    raw = n.raw("arc_fractions_from_tip")
    if not isinstance(raw, list) or len(raw) != 3:
        raise SimConfigError(f"{n._path}.arc_fractions_from_tip", raw, "a list of 3 fractions (three markers)")
    fr = n.vector("arc_fractions_from_tip", 3, lo=0.0, hi=1.0)
    if not (fr[0] < fr[1] < fr[2]):
        raise SimConfigError(f"{n._path}.arc_fractions_from_tip", list(fr), "3 increasing fractions in [0, 1]")
    rgba = n.vector("rgba", 4, lo=0.0, hi=1.0)
    return MarkerConfig(
        arc_fractions_from_tip=fr,
        length=n.positive("length"),
        diameter=n.positive("diameter"),
        rgba=rgba,  # type: ignore[arg-type]
        emission=n.number("emission", lo=0.0, hi=1.0),
    )


def _needle(n: _Node) -> NeedleConfig:
    cfg = NeedleConfig(
        radius=n.number("radius", lo=0.002, hi=0.05),
        wire_diameter=n.positive("wire_diameter"),
        segments=n.integer("segments", lo=4, hi=200),
        density=n.positive("density"),
        rgba=n.vector("rgba", 4, lo=0.0, hi=1.0),  # type: ignore[arg-type]
        markers=_read(n, "markers", _markers),
        T_world_needle=_read(n, "T_world_needle", _pose_axes),
    )
    if cfg.wire_diameter >= 0.2 * cfg.radius:
        raise SimConfigError(f"{n._path}.wire_diameter", cfg.wire_diameter,
                             f"a diameter < 0.2 x radius ({0.2 * cfg.radius:.4g} m): a suture needle is a thin wire")
    if cfg.markers.diameter <= cfg.wire_diameter:
        raise SimConfigError(f"{n._path}.markers.diameter", cfg.markers.diameter,
                             f"a diameter > the wire's ({cfg.wire_diameter} m): markers are sleeves on the wire")
    arc_length = math.pi * cfg.radius
    if cfg.markers.length >= arc_length / 4.0:
        raise SimConfigError(f"{n._path}.markers.length", cfg.markers.length,
                             f"a length < a quarter of the arc ({arc_length / 4.0:.4g} m)")
    return cfg


def _grasper(n: _Node) -> GrasperConfig:
    return GrasperConfig(
        hold_arc_fraction_from_tip=n.number("hold_arc_fraction_from_tip", lo=0.0, hi=1.0),
        shaft_direction=n.nonzero_vector3("shaft_direction"),
        shaft_diameter=n.positive("shaft_diameter"),
        shaft_length=n.positive("shaft_length"),
        weld_solref=n.vector("weld_solref", 2, lo=0.0, lo_open=True),  # type: ignore[arg-type]
        retract_distance=n.number("retract_distance", lo=0.0),
        retract_duration=n.positive("retract_duration"),
    )


def _workspace(n: _Node) -> WorkspaceConfig:
    return WorkspaceConfig(
        T_world_ws=_read(n, "T_world_ws", _pose_axes),
        square=n.positive("square"),
        squares=n.integer("squares", lo=2, hi=100),
        thickness=n.positive("thickness"),
    )


def _camera(n: _Node) -> CameraConfig:
    pose = n.sub("pose")
    position = pose.vector("position", 3)
    target = pose.vector("look_at", 3)
    up = pose.nonzero_vector3("up")
    pose.close()
    T = look_at(np.array(position), np.array(target), np.array(up))
    if T is None:
        raise SimConfigError(f"{n._path}.pose.look_at", list(target),
                             "a point away from the camera position, not straight along `up`")
    light = n.sub("light")
    lc = LightConfig(
        diffuse=light.number("diffuse", lo=0.0, hi=1.0),
        specular=light.number("specular", lo=0.0, hi=1.0),
        ambient=light.number("ambient", lo=0.0, hi=1.0),
        cutoff_deg=light.number("cutoff_deg", lo=1.0, hi=90.0),
    )
    light.close()
    f = n.sub("faults")
    faults = CameraFaults(
        pixel_noise_sigma=f.number("pixel_noise_sigma", lo=0.0, hi=100.0),
        drop_probability=f.number("drop_probability", lo=0.0, hi=0.9),
        latency=f.number("latency", lo=0.0, hi=1.0),
        marker_occlusion_probability=f.number("marker_occlusion_probability", lo=0.0, hi=0.5),
        marker_occlusion_frames=f.integer("marker_occlusion_frames", lo=1, hi=1000),
        seed=f.integer("seed", lo=0),
    )
    f.close()
    return CameraConfig(
        rate=n.number("rate", lo=0.1, hi=1000.0),
        width=n.integer("width", lo=16, hi=4096),
        height=n.integer("height", lo=16, hi=4096),
        fovy=math.radians(n.number("fovy_deg", lo=1.0, hi=170.0)),
        baseline=n.number("baseline", lo=0.0005, hi=0.05),
        T_world_left=T,
        msaa_samples=n.integer("msaa_samples", lo=0, hi=16),
        shadows=n.boolean("shadows"),
        light=lc,
        faults=faults,
    )


def _gap(n: _Node) -> RealityGap:
    return RealityGap(
        joint_offsets=n.vector("joint_offsets", ARM_JOINT_COUNT),
        insertion_scale=n.number("insertion_scale", lo=0.5, hi=1.5),
    )


def _board(n: _Node) -> BoardSpec:
    return BoardSpec(
        squares_x=n.integer("squares_x", lo=3, hi=50),
        squares_y=n.integer("squares_y", lo=3, hi=50),
        square=n.positive("square"),
        thickness=n.positive("thickness"),
        margin=n.positive("margin"),
    )


def _calibration(n: _Node) -> CalibrationConfig:
    return CalibrationConfig(stereo_board=_read(n, "stereo_board", _board),
                             extrinsic_board=_read(n, "extrinsic_board", _board))


def _deep_merge(base: Any, over: Any, path: str) -> Any:
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            if k not in base:
                raise SimConfigError(f"{path}.{k}" if path else k, v, "no such key in the base config (unknown key)")
            out[k] = _deep_merge(base[k], v, f"{path}.{k}" if path else k)
        return out
    return over


def _load_doc(path: Path, depth: int = 0) -> dict[str, Any]:
    try:
        with path.open() as fh:
            doc = yaml.safe_load(fh)
    except FileNotFoundError:
        raise SimConfigError(str(path), None, "an existing sim config file") from None
    if not isinstance(doc, dict):
        raise SimConfigError(str(path), doc, "a YAML mapping")
    if "base" in doc:
        if depth > 4:
            raise SimConfigError("base", doc["base"], "a chain of at most 4 base configs")
        base_name = doc.pop("base")
        if not isinstance(base_name, str):
            raise SimConfigError("base", base_name, "a config file name")
        doc = _deep_merge(_load_doc(path.parent / base_name, depth + 1), doc, "")
    return doc


def config_from_dict(doc: Any, source: str = "<dict>") -> SimConfig:
    """Build and validate a `SimConfig` from a parsed YAML mapping; errors name the key path."""
    root = _Node(doc, "")
    cfg = SimConfig(
        physics=_read(root, "physics", _physics),
        contact=_read(root, "contact", _contact),
        arm=_read(root, "arm", _arm),
        needle=_read(root, "needle", _needle),
        grasper=_read(root, "grasper", _grasper),
        workspace=_read(root, "workspace", _workspace),
        camera=_read(root, "camera", _camera),
        reality_gap=_read(root, "reality_gap", _gap),
        calibration=_read(root, "calibration", _calibration),
        source=source,
    )
    root.close()
    return cfg


def load_sim_config(path: str | Path = DEFAULT_SIM_CONFIG) -> SimConfig:
    """Load and validate a sim config file (default ``configs/sim_default.yaml``)."""
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = CONFIG_DIR / p
    return config_from_dict(_load_doc(p), source=str(p))

