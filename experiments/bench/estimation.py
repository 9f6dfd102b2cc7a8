"""Bench items of the estimator: the whole perception pipeline, marker detection, triangulation, KF step.

All run on the synthetic renderer of `estimation.synthetic` (no simulator): a parallel stereo rig with
f = 800 px at 640x480 (scaled with the width), 5 mm baseline, the needle 125 mm away over a tissue
background, 25 Hz (the paper's stream). The rendered sequence is shared with `experiments.bench.tracker`.
(The former ``python -m estimation.benchmark`` is folded in here: its speed run is `perception_items`,
``needle-pickup bench --only perception_640x480,perception_1280x1024``; its accuracy figures are
asserted by tests/estimation/test_pipeline.py.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from experiments.bench.item import Item, no_call
from planner import frames

RATE_HZ = 25.0  # the paper's endoscope stream
MOVING_S = 2.0  # the rendered sequence: the needle moves for 2 s, then rests
FOCAL_640_PX = 800.0  # [px] at 640x480: a ~44 deg horizontal field of view, like the sim's endoscope
BASELINE_M = 0.005  # [m] ~5 mm for a 12 mm stereo scope, as the sim's endoscope (docs/reality-gap.md)
PIXEL_NOISE_PX = 0.3  # [px] centroid noise of the non-image items: configs/estimation.yaml tracker.pixel_sigma
# The KF's initial covariance: 1 mm and 0.05 rad standard deviations, about one frame's triangulate-then-fit error.
KF_INITIAL_COVARIANCE = np.diag([1e-3**2] * 3 + [0.05**2] * 3)


def sequence_pose(t: float) -> NDArray[np.float64]:
    """T_ee_needle at time t [s] of the rendered sequence: moving for `MOVING_S`, then still."""
    s = min(t, MOVING_S)
    return wander_pose(s)


def wander_pose(t: float) -> NDArray[np.float64]:
    """T_ee_needle [m] of a needle facing the camera 125 mm away, wandering +-6 mm / +-0.3 rad (no rest)."""
    c = np.array([0.006 * math.sin(math.pi * t), 0.004 * math.sin(2 * math.pi * t / 3.0), 0.125])
    w = np.array([math.pi + 0.3 * math.sin(math.pi * t), 0.25 * math.sin(2 * math.pi * t / 3.0), 0.4 * t])
    return frames.transform(frames.so3_exp(w), c)


@dataclass(frozen=True, eq=False)
class RenderedSequence:
    """Stereo frames (BGR uint8) of `sequence_pose` at k / RATE_HZ, with the rig and the true poses."""

    rig: StereoRig
    model: NeedleModel
    frames: tuple[tuple[NDArray[np.uint8], NDArray[np.uint8]], ...]
    T_ee_needle: tuple[NDArray[np.float64], ...]


@lru_cache(maxsize=4)
def rendered_sequence(width: int, height: int, seed: int, n_frames: int) -> RenderedSequence:
    """The sequence the perception items and the tracker comparison share (rendered once per size)."""
    from estimation.synthetic import render_stereo, tissue_background

    rig = StereoRig.parallel(width, height, FOCAL_640_PX * width / 640.0, BASELINE_M)
    model = NeedleModel.from_yaml()
    rng = np.random.default_rng(seed)
    bg = (tissue_background(width, height, rng), tissue_background(width, height, rng))
    poses = tuple(sequence_pose(k / RATE_HZ) for k in range(n_frames))
    seq = tuple(render_stereo(rig, model, T, bg, rng=rng) for T in poses)
    return RenderedSequence(rig, model, seq, poses)


def perception_items(seed: int, n_frames: int = 100) -> list[Item]:
    """Stereo pair -> filtered needle estimate (`NeedlePipeline.process`), frame by frame, 25 Hz sequence.

    The needle moves for 2 s, then rests for 2 s. Timed per frame from the first (full-image
    initialisation) frame on, so the p99 includes initialisation and the still-pose batch fit; no warm-up.
    """
    from estimation.pipeline import NeedlePipeline

    items = []
    for width, height in ((640, 480), (1280, 1024)):
        seq = rendered_sequence(width, height, seed, n_frames)
        pipe = NeedlePipeline(seq.rig, seq.model, EstimationConfig.from_yaml())

        def call(i: int, seq: RenderedSequence = seq, pipe: NeedlePipeline = pipe) -> None:
            left, right = seq.frames[i % len(seq.frames)]
            pipe.process(left, right, i / RATE_HZ)

        items.append(Item(f"perception_{width}x{height}", f"stereo pair -> filtered needle estimate, {width}x{height}",
                          call, unit="ms", max_n=n_frames, warmup_n=0))
    return items


def detection_item(seed: int, n_frames: int) -> Item:
    """`MarkerDetector.detect` on the whole left 640x480 image of each frame of the rendered sequence.

    The whole-image search is the detector's worst case (start-up and after LOST; while tracking the
    pipeline searches only windows around the predicted markers). Count: blobs found; -1 marks a frame
    where it did not find exactly the 3 markers.
    """
    from estimation.markers import MarkerDetector

    seq = rendered_sequence(640, 480, seed, n_frames)
    detector = MarkerDetector(EstimationConfig.from_yaml().detector)
    item = Item("marker_detection_640x480", "green-marker detection, whole 640x480 image (HSV, components, "
                "weighted centroids)", no_call, unit="ms", count_name="blobs")

    def call(i: int) -> None:
        n = len(detector.detect(seq.frames[i % len(seq.frames)][0]))
        item.counts.append(n if n == 3 else -1)

    item.call = call
    return item


def _noisy_projections(rig: StereoRig, model: NeedleModel, poses: list[NDArray[np.float64]],
                       rng: np.random.Generator) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    out = []
    for T in poses:
        ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
        out.append((ul + rng.normal(0.0, PIXEL_NOISE_PX, ul.shape), ur + rng.normal(0.0, PIXEL_NOISE_PX, ur.shape)))
    return out


def triangulation_item(seed: int, n_inputs: int) -> Item:
    """`triangulate` (optimal: Hartley-Sturm correction, then DLT) of the 3 markers from one stereo pair.

    Inputs: the ideal-pixel projections of the markers of `wander_pose` at random times, with 0.3 px
    noise; the rig's fundamental matrix is passed in, as the tracker does.
    """
    from estimation.triangulation import triangulate

    rig = StereoRig.parallel(640, 480, FOCAL_640_PX, BASELINE_M)
    model = NeedleModel.from_yaml()
    rng = np.random.default_rng(seed)
    uv = _noisy_projections(rig, model, [wander_pose(t) for t in rng.uniform(0.0, 6.0, n_inputs)], rng)
    P_l, P_r, F = rig.P_left, rig.P_right, rig.fundamental

    def call(i: int) -> None:
        ul, ur = uv[i % n_inputs]
        triangulate(P_l, P_r, ul, ur, F=F)

    return Item("triangulation_3pts", "optimal two-view triangulation of the 3 markers (incl. input checks)", call)


def kf_item(seed: int, n_inputs: int) -> Item:
    """One filter step as the pipeline runs it per tracked frame: `predict` to the frame time, then the
    iterated-EKF `update_pixels` with the 6 marker centroids (3 markers x 2 cameras, 0.3 px noise).

    A stateful 25 Hz sequence along `wander_pose` (never still), the filter initialised at the true
    first pose; each call is the next frame. Count: image points fused; -1 marks a gated frame.
    """
    from estimation.kalman import NeedleKalmanFilter
    from estimation.reprojection import PoseObservations
    from estimation.state import StereoPoints

    rig = StereoRig.parallel(640, 480, FOCAL_640_PX, BASELINE_M)
    model = NeedleModel.from_yaml()
    config = EstimationConfig.from_yaml()
    rng = np.random.default_rng(seed)
    n = n_inputs + 1
    uv = _noisy_projections(rig, model, [wander_pose(k / RATE_HZ) for k in range(n)], rng)
    seen = np.ones(3, dtype=bool)
    points = [StereoPoints(ul, ur, seen, seen) for ul, ur in uv]
    kf = NeedleKalmanFilter(config.filter)
    kf.initialise(0.0, wander_pose(0.0), KF_INITIAL_COVARIANCE)
    sigma = config.tracker.pixel_sigma
    item = Item("kf_step", "Kalman filter predict + iterated-EKF update with 6 image points", no_call,
                count_name="points_fused", warmup_n=0)
    frame = [0]

    def call(i: int) -> None:
        frame[0] += 1
        k = 1 + (frame[0] - 1) % (n - 1)
        if k == 1:  # wrapped around: restart the sequence from the true first pose
            kf.initialise(0.0, wander_pose(0.0), KF_INITIAL_COVARIANCE)
        kf.predict(k / RATE_HZ)
        accepted, _, _ = kf.update_pixels(PoseObservations.from_points(rig, model, points[k]), sigma)
        item.counts.append(points[k].n_points if accepted else -1)

    item.call = call
    return item


# The rendered scene of `rendered_perception_items`: estimation_accuracy.yaml's `follow_wander` (FOLLOW: the
# assistant's 5 mm / 0.05 rad wander at up to 0.5 Hz, 120 mm away, 20 deg from face-on) on sim_gap.yaml.
RENDER_SIM_CONFIG = "sim_gap.yaml"
RENDER_EPISODE_SEED = 0


@lru_cache(maxsize=4)
def mujoco_sequence(n_frames: int, painted: bool = True) -> tuple[StereoRig, tuple[tuple[NDArray[np.uint8],
                                                                                       NDArray[np.uint8], float], ...]]:
    """`n_frames` streamed MuJoCo stereo pairs (RGB) of the FOLLOW scene and the sim's true rig (a shortcut
    for timing: the calibrated rig costs the same per frame); the bands unpainted unless `painted`."""
    from experiments.estimation_accuracy import true_rig
    from experiments.render_sequences import Scenario, render_sequence
    from experiments.trial.sim import painted_for
    from sim_bridge.config import load_sim_config
    from sim_bridge.world import SimWorld

    sim_cfg = painted_for(load_sim_config(RENDER_SIM_CONFIG), "markers" if painted else "wire")
    sc = Scenario(name="follow_wander", kind="follow", depth_m=0.12, tilt_deg=20.0,
                  duration_s=(n_frames + 2) / RATE_HZ)
    with SimWorld(sim_cfg) as world:
        seq = tuple((f.left, f.right, f.t) for f in render_sequence(world, sc, RENDER_EPISODE_SEED))
    return true_rig(sim_cfg), seq[:n_frames]


def rendered_perception_items(n_frames: int) -> list[Item]:
    """Stereo pair -> filtered needle estimate on MuJoCo renders (640x480, sim_gap.yaml's noise, drops and
    latency), with ``features: markers``, ``markers+wire`` and ``wire`` (issue 14: markers+wire <= 5 ms
    median, 15 ms p99; the markerless ``wire``, on renders without bands, <= 10 / 25 ms). Like
    `perception_items`, frame by frame from the first (full-image initialisation) frame on, no warm-up.
    Count: 1 per frame with a pose (TRACKING or COASTING), -1 if LOST."""
    from estimation.pipeline import NeedlePipeline
    from estimation.state import TrackStatus

    base = EstimationConfig.from_yaml()
    items = []
    for features, name in (("markers", "perception_markers_640x480"),
                           ("markers+wire", "perception_markers_wire_640x480"),
                           ("wire", "perception_wire_640x480")):
        rig, seq = mujoco_sequence(n_frames, painted=features != "wire")  # markerless: no bands drawn
        config = replace(base, features=features, detector=replace(base.detector, colour_order="rgb"))
        pipe = NeedlePipeline(rig, NeedleModel.from_yaml(), config)
        item = Item(name, f"MuJoCo stereo pair -> filtered needle estimate, 640x480, features: {features}", no_call,
                    unit="ms", count_name="frames_with_pose", max_n=len(seq), warmup_n=0)

        def call(i: int, pipe: NeedlePipeline = pipe, item: Item = item, seq: tuple = seq) -> None:
            left, right, t = seq[i % len(seq)]
            est = pipe.process(left, right, t)
            item.counts.append(-1 if est.status is TrackStatus.LOST else 1)

        item.call = call
        items.append(item)
    return items
