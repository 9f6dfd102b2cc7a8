"""Rendered stereo sequences of named scenes, with the TRUE needle pose of every frame (issue 14, item 1).

A `Scenario` stages the bench the way a trial does (`experiments.trial.pickup`): from a reset world the
assistant's grasper carries the needle to the scene's pose (`AssistantGrasper.move_needle_to`, as the
trial's present phase), holds it still (`hold_still`), and the camera streams with the sim config's
faults (noise, drops, latency). Then, per kind:

- ``still``: the needle rests `duration_s` at `depth_m` along the left camera's optical axis, its plane
  turned `tilt_deg` from face-on (0) to edge-on (90) about the needle's own x (toward the tail marker, the
  image's horizontal at face-on) or y axis;
- ``follow``: the assistant's slow random wander (`AssistantGrasper.wander`, the trial's FOLLOW phase);
- ``grasp``: the PSM opens its jaws, moves to a pre-grasp 15 mm back along the approach, then over the
  wire at `grasp_fraction_from_tip` and closes (by IK on the TRUE needle and RCM: ground truth plays
  the task here), so the jaws come in front of the needle.

`hold_fraction_from_tip` moves where the grasper holds the needle, e.g. onto the tail marker (0.889) so
its jaws cover part of a band.

It lives in experiments/ because it drives the whole world (sim_bridge parts take narrow handles, never
the world: tests/sim_bridge/test_handles.py), and it imports nothing from estimation/: the sequences do
not depend on the estimator they test.

Ground truth only stages the scene and labels the frames (the TRUE pose in the left camera's optical frame,
which is the estimator's ``ee``, docs/frames.md). Everything is a function of the world's configs, the
scenario and `episode_seed` (the camera's fault stream and the wander), never of earlier sequences.
Rendering costs ~0.1-0.15 s per stereo pair (docs/estimation.md, "Accuracy on MuJoCo renders").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from planner.frames import frame_from_z_x, inverse, rot_axis_angle, transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from planner.schema import Float, Int, Str, config_dataclass
from sim_bridge.config import SimConfig
from sim_bridge.errors import InvalidEnvArgument
from sim_bridge.needle import MARKER_GEOMS
from sim_bridge.rendering import VISIBLE_GEOM_GROUPS
from sim_bridge.scene import LEFT_CAMERA, RIGHT_CAMERA
from sim_bridge.world import SimWorld

Array = NDArray[np.float64]

# The carry to the scene's pose: 1 s rest to rest, as approach_grasp_40.yaml's assistant presents the needle.
PRESENT_S = 1.0
# Then 0.5 s of rest before the first frame: the weld's needle oscillation (~1 kN/m on 0.15 g, ~400 Hz,
# docs/reality-gap.md) has long decayed, and the assistant's hand is still as in the trial's still phase.
SETTLE_S = 0.5
# The grasp's pre-grasp stand-off along the approach [m], and the wire's depth in the jaws from the jaw
# pivot [m] (as tests/sim_bridge/helpers.py's scripted grasp); jaws open 60 deg, then squeeze to -20 deg.
PREGRASP_STANDOFF_M = 0.015
GRASP_DEPTH_M = 0.005
JAW_OPEN_RAD = math.radians(60.0)
JAW_CLOSED_RAD = math.radians(-20.0)


@config_dataclass
class Scenario:
    """One rendered scene (module docstring); lengths [m], angles [deg], times [s]."""

    name: Str
    kind: Literal["still", "follow", "grasp"] = "still"
    # Needle centre on the left camera's optical axis, this far from it [m]: the 100-150 mm (and a
    # margin each side; the sim's nominal is 120 mm).
    depth_m: Float = Field(0.120, ge=0.08, le=0.2)
    # The needle-plane normal's angle from the line of sight [deg]: 0 face-on, 90 edge-on.
    tilt_deg: Float = Field(0.0, ge=0.0, le=90.0)
    tilt_axis: Literal["x", "y"] = "x"
    duration_s: Float = Field(3.0, gt=0.0, le=60.0)
    # Where the assistant holds the needle (arc fraction from the tip); None = the sim config's (0.95).
    hold_fraction_from_tip: Float | None = Field(None, ge=0.0, le=1.0)
    # follow: the wander of configs/approach_grasp_40.yaml (5 mm, 0.05 rad, up to 0.5 Hz).
    wander_amplitude_m: Float = Field(0.005, ge=0.0, le=0.03)
    wander_angle_rad: Float = Field(0.05, ge=0.0, le=0.5)
    wander_max_frequency_hz: Float = Field(0.5, ge=0.0, le=5.0)
    # grasp: the paper's 2/3 of the needle from the tip.
    grasp_fraction_from_tip: Float = Field(2.0 / 3.0, ge=0.0, le=1.0)
    seed: Int = Field(0, ge=0, le=2**31 - 1)  # the wander's own seed (with the episode seed)


@dataclass(frozen=True)
class RenderedFrame:
    """One streamed stereo pair and its truth.

    Attributes:
        left, right: RGB uint8 images (H, W, 3), with the camera's faults applied.
        t: capture time [s] on the sim clock (the frame reached the consumer `latency` later).
        index: the camera's frame counter (a gap is a dropped frame).
        T_ee_needle: the TRUE needle pose in the left camera's optical frame at `t` [m].
        hidden_markers: markers the camera's occlusion fault hid in this frame (indices into
            `sim_bridge.needle.MARKER_GEOMS`, tip-side first); occlusion by the tools is not listed.
        marker_pixels: with ``visibility``, (2, 3) pixels of each band seen (rows left, right; columns as
            `hidden_markers` indexes them) in a segmentation render of the capture's state, so a band under
            a tool has fewer (the occlusion fault's hidden bands are not removed from it); else None.
    """

    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    t: float
    index: int
    T_ee_needle: Array
    hidden_markers: tuple[int, ...]
    marker_pixels: NDArray[np.int64] | None = None


class MarkerVisibility:
    """Pixels of each band in a segmentation render of both cameras (MuJoCo's geom-id image, the same
    geom groups as the endoscope's images); ~2 extra renders per frame, so opt-in. Close it after use."""

    def __init__(self, world: SimWorld) -> None:
        import mujoco  # here: sim_bridge (imported above) has set MUJOCO_GL before mujoco loads

        mj = world.env.mj
        assert mj is not None  # SimWorld checked the handles when it built the env
        self._data = mj.data
        c = world.cfg.camera
        self._renderer = mujoco.Renderer(mj.model, height=c.height, width=c.width)
        self._renderer.enable_segmentation_rendering()
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = VISIBLE_GEOM_GROUPS
        self._geoms = [mujoco.mj_name2id(mj.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in MARKER_GEOMS]
        self._geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)

    def count(self) -> NDArray[np.int64]:
        out = np.zeros((2, len(self._geoms)), np.int64)
        for row, camera in enumerate((LEFT_CAMERA, RIGHT_CAMERA)):
            self._renderer.update_scene(self._data, camera=camera, scene_option=self._option)
            seg = self._renderer.render()
            is_geom = seg[:, :, 1] == self._geom_type
            for k, g in enumerate(self._geoms):
                out[row, k] = int(np.count_nonzero(is_geom & (seg[:, :, 0] == g)))
        return out

    def close(self) -> None:
        self._renderer.close()


def scene_pose(world: SimWorld, scenario: Scenario) -> Array:
    """The needle's pose in the world for `scenario`: centre `depth_m` along the TRUE left camera's optical
    axis, plane face-on to it (the sim config's needle turned so its normal points at the camera) and then
    tilted by `tilt_deg` about its own x or y axis."""
    T_wc = world.ground_truth.T_world_camera("left")
    z_cam = T_wc[:3, 2]
    R0 = world.cfg.needle.T_world_needle[:3, :3]
    # Face-on: normal = -z_cam, the needle's x kept as near the config's as possible.
    R_face = frame_from_z_x(-z_cam, R0[:, 0])
    if R_face is None:  # the config's x along the optical axis: any perpendicular x will do
        R_face = frame_from_z_x(-z_cam, T_wc[:3, 0])
    assert R_face is not None
    axis = R_face[:, 0] if scenario.tilt_axis == "x" else R_face[:, 1]
    R = rot_axis_angle(axis, math.radians(scenario.tilt_deg)) @ R_face
    return transform(R, T_wc[:3, 3] + scenario.depth_m * z_cam)


def scenario_sim_config(cfg: SimConfig, scenario: Scenario) -> SimConfig:
    """`cfg` with the scenario's grasper hold (a scene change needs its own world: the hold is in the MJCF)."""
    if scenario.hold_fraction_from_tip is None:
        return cfg
    return dataclasses.replace(cfg, grasper=dataclasses.replace(
        cfg.grasper, hold_arc_fraction_from_tip=scenario.hold_fraction_from_tip))


def grasp_pose_world(world: SimWorld, fraction_from_tip: float, depth: float = GRASP_DEPTH_M,
                     offset_world: Array | None = None, flip: bool = False) -> Array:
    """Tip pose straddling the TRUE wire at `fraction_from_tip` (a scripted grasp on ground truth, for
    staging scenes and tests): jaws along -normal (toward the needle from the camera's side, where the port
    is: sim_default.yaml arm.T_world_rc), the wire along tip x (reversed if `flip`), `depth` [m] from the
    jaw pivot along the jaws, moved by `offset_world` [m] if given."""
    gt = world.ground_truth
    geo = gt.needle_geometry
    T_wn = gt.T_world_needle()
    p = T_wn[:3, :3] @ geo.point(fraction_from_tip) + T_wn[:3, 3]
    t = T_wn[:3, :3] @ geo.tangent_toward_tip(fraction_from_tip)
    n = T_wn[:3, 2]
    R = frame_from_z_x(-n, -t if flip else t)
    if R is None:
        raise InvalidEnvArgument("fraction_from_tip", fraction_from_tip, "a point of the arc (its tangent "
                                 "is then perpendicular to the needle's normal)")
    origin = p + depth * n
    if offset_world is not None:
        origin = origin + offset_world
    return transform(R, origin)


class _GraspScript:
    """The PSM's part of a ``grasp`` scene: open and go to the pre-grasp, then over the wire, then close."""

    def __init__(self, world: SimWorld, fraction_from_tip: float) -> None:
        self._arm = world.arm
        psm = PSM(world.params)
        T_rw = inverse(world.ground_truth.T_world_rc())
        T_grasp = grasp_pose_world(world, fraction_from_tip)
        T_pre = T_grasp.copy()
        T_pre[:3, 3] -= PREGRASP_STANDOFF_M * T_grasp[:3, 2]
        q0 = self._arm.measured_js().position
        self._q_pre = analytic_ik(psm, T_rw @ T_pre, q_ref=q0)
        self._q_grasp = analytic_ik(psm, T_rw @ T_grasp, q_ref=self._q_pre)
        self._phase = 0

    def update(self) -> None:
        arm = self._arm
        if arm.is_busy() or arm.jaw.is_busy():
            return
        if self._phase == 0:
            arm.move_jp(self._q_pre)
            arm.jaw.move_jp(JAW_OPEN_RAD)
        elif self._phase == 1:
            arm.move_jp(self._q_grasp)
        elif self._phase == 2:
            arm.jaw.move_jp(JAW_CLOSED_RAD)
        self._phase += 1


def render_sequence(world: SimWorld, scenario: Scenario, episode_seed: int,
                    visibility: MarkerVisibility | None = None) -> Iterator[RenderedFrame]:
    """The frames of `scenario` in `world` (whose config must already hold `scenario_sim_config`'s hold),
    from a reset with `episode_seed`; each frame as soon as the camera delivers it (after its latency).
    With `visibility` (built on `world`), each frame also counts its bands' visible pixels.

    Raises `InvalidEnvArgument` if the world's grasper hold is not the scenario's, and
    `planner.errors.Unreachable` if a ``grasp`` scene's pre-grasp or grasp is out of the PSM's reach.
    """
    want = scenario.hold_fraction_from_tip
    if want is not None and not math.isclose(world.cfg.grasper.hold_arc_fraction_from_tip, want):
        raise InvalidEnvArgument("scenario.hold_fraction_from_tip", want,
                                 f"a world built from scenario_sim_config (its hold is "
                                 f"{world.cfg.grasper.hold_arc_fraction_from_tip})")
    world.reset(episode_seed=episode_seed)
    camera, grasper, gt = world.camera, world.grasper, world.ground_truth
    camera.set_streaming(False)  # nobody looks while the scene is staged
    grasper.move_needle_to(scene_pose(world, scenario), world.time, PRESENT_S)
    world.run_for(PRESENT_S)
    grasper.hold_still()
    world.run_for(SETTLE_S)

    script: _GraspScript | None = None
    if scenario.kind == "follow":
        wander_seed = int(np.random.default_rng([scenario.seed, episode_seed]).integers(2**31))
        grasper.wander(world.time, scenario.wander_amplitude_m, scenario.wander_angle_rad,
                       scenario.wander_max_frequency_hz, wander_seed)
    elif scenario.kind == "grasp":
        script = _GraspScript(world, scenario.grasp_fraction_from_tip)
    camera.set_streaming(True)
    # The truth at every tick since the recording began (a frame is delivered `latency` after its capture).
    truth: dict[int, tuple[Array, tuple[int, ...], NDArray[np.int64] | None]] = {}
    rate = world.cfg.camera.rate
    T_left_world = inverse(gt.T_world_camera("left"))
    last_index = -1
    t_end = world.time + scenario.duration_s
    while world.time < t_end - 1e-9:
        if script is not None:
            script.update()
        world.tick()
        tick = world.tick_index
        T_now = T_left_world @ gt.T_world_needle()  # (reading the truth refreshes the kinematics)
        # The segmentation only where a capture may have happened (frames are due at k / rate).
        due = abs(world.time * rate - round(world.time * rate)) < 1e-6
        pixels = visibility.count() if visibility is not None and due else None
        truth[tick] = (T_now, camera.occluded_markers, pixels)  # the occlusion fault as of the last capture
        frame = camera.latest()
        if frame is None or frame.index == last_index:
            continue
        last_index = frame.index
        T, hidden, pixels = truth.pop(round(frame.t / world.period))
        for k in [k for k in truth if k * world.period < frame.t - 1e-9]:
            del truth[k]  # older than the frame just delivered: no later frame can need them
        yield RenderedFrame(frame.left, frame.right, frame.t, frame.index, T, hidden, pixels)
