"""Speed and accuracy of the pipeline on synthetic data (not tests; run by hand, numbers for the notes).

    taskset -c 0 .venv/bin/python -m estimation.benchmark              # speed, one core, 640x480 + 1280x1024
    .venv/bin/python -m estimation.benchmark --accuracy                # accuracy figures

Speed: renders a sequence first (a needle moving for 2 s, then held still for 2 s, 25 Hz), then times
`NeedlePipeline.process` per frame with OpenCV limited to one thread. Reports the median and 99th
percentile of tracking frames, of still frames (which add the batch fit), and the initialisation frame.

Accuracy: random needles facing the camera at 100-150 mm, 0.3 px centroid noise: per-axis errors of one
frame by triangulate-then-fit and by reprojection refinement (the gain), and of the pipeline after 1 s
of a still needle.
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import TrackStatus
from estimation.synthetic import render_stereo, tissue_background
from planner import frames

# The sequence: 25 Hz (the paper's stream), 2 s moving then 2 s still, 125 mm away (mid working range).
RATE_HZ = 25.0
MOVING_S = 2.0
STILL_S = 2.0
DEPTH_M = 0.125


def _pose(t: float) -> NDArray[np.float64]:
    s = min(t, MOVING_S)
    c = np.array([0.006 * math.sin(2 * math.pi * s / 2.0), 0.004 * math.sin(2 * math.pi * s / 3.0),
                  DEPTH_M + 0.008 * math.sin(2 * math.pi * s / 2.5)])
    w = np.array([math.pi + 0.3 * math.sin(2 * math.pi * s / 2.0), 0.25 * math.sin(2 * math.pi * s / 3.0), 0.4 * s])
    return frames.transform(frames.so3_exp(w), c)


def run(width: int, height: int, seed: int = 0) -> dict[str, float]:
    """Time the pipeline on a rendered sequence at `width` x `height` (f scales with the width)."""
    rig = StereoRig.parallel(width, height, 800.0 * width / 640.0, 0.005)
    model = NeedleModel.from_yaml()
    pipe = NeedlePipeline(rig, model, EstimationConfig.from_yaml())
    rng = np.random.default_rng(seed)
    bg = (tissue_background(width, height, rng), tissue_background(width, height, rng))
    n = round((MOVING_S + STILL_S) * RATE_HZ)
    seq = [render_stereo(rig, model, _pose(k / RATE_HZ), bg, rng=rng) for k in range(n)]
    times, kinds = [], []
    for k, (left, right) in enumerate(seq):
        t0 = time.perf_counter()
        est = pipe.process(left, right, k / RATE_HZ)
        times.append(time.perf_counter() - t0)
        kinds.append("init" if k == 0 else ("still" if est.still else
                                            ("track" if est.status is TrackStatus.TRACKING else "other")))
    t = np.asarray(times) * 1e3
    kinds_a = np.asarray(kinds)
    out = {"frames": float(n), "init_ms": float(t[0])}
    for kind in ("track", "still"):
        sel = t[kinds_a == kind]
        if sel.size:
            out[f"{kind}_median_ms"] = float(np.median(sel))
            out[f"{kind}_p99_ms"] = float(np.percentile(sel, 99))
            out[f"{kind}_frames"] = float(sel.size)
    steady = t[1:]
    out["all_median_ms"] = float(np.median(steady))
    out["all_p99_ms"] = float(np.percentile(steady, 99))
    out["all_median_hz"] = 1e3 / out["all_median_ms"]
    out["lost_events"] = float(pipe.counters.lost_events)
    return out


def _facing(rng: np.random.Generator) -> NDArray[np.float64]:
    R = frames.so3_exp(rng.normal(0.0, 0.3, 3)) @ frames.so3_exp(np.array([math.pi, 0.0, 0.0]))
    return frames.transform(R, np.array([rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), rng.uniform(0.1, 0.15)]))


def accuracy(trials: int = 300, seed: int = 0) -> dict[str, NDArray[np.float64] | float]:
    """Per-axis RMS errors [mm] and normal errors [deg]: one frame (triangulate-then-fit vs refined) and
    the pipeline after 1 s still, over `trials` random face-on needles with 0.3 px noise."""
    from estimation.measurement import alternative_starts
    from estimation.needle import estimate_pose
    from estimation.reprojection import refine_pose
    from estimation.synthetic import project_detections
    from estimation.triangulation import triangulate

    rig = StereoRig.parallel(640, 480, 800.0, 0.005)
    model = NeedleModel.from_yaml()
    cfg = EstimationConfig.from_yaml()
    rng = np.random.default_rng(seed)
    seen = np.ones(3, dtype=bool)
    e_fit, e_ref, a_fit, a_ref, e_pipe, a_pipe = [], [], [], [], [], []
    for _ in range(trials):
        T = _facing(rng)
        ul, ur = rig.project_ideal(frames.apply(T, model.marker_points))
        ul, ur = ul + rng.normal(0, 0.3, ul.shape), ur + rng.normal(0, 0.3, ur.shape)
        fit = estimate_pose(triangulate(rig.P_left, rig.P_right, ul, ur), model)
        ref = min((refine_pose(rig, model, T0, ul, ur, seen, seen, sigma_px=0.3)
                   for T0 in alternative_starts(fit.T_ee_needle, cfg.tracker.alternative_tilt)), key=lambda r: r.chi2)
        for e, a, X in ((e_fit, a_fit, fit.T_ee_needle), (e_ref, a_ref, ref.T_ee_needle)):
            e.append(X[:3, 3] - T[:3, 3])
            a.append(frames.angle_between(X[:3, 2], T[:3, 2]))
        pipe = NeedlePipeline(rig, model, cfg)
        for k in range(round(RATE_HZ) + 1):
            est = pipe.process_detections(*project_detections(rig, model, T, rng=rng), k / RATE_HZ)
        if est.T_ee_needle is not None:
            e_pipe.append(est.T_ee_needle[:3, 3] - T[:3, 3])
            a_pipe.append(frames.angle_between(est.T_ee_needle[:3, 2], T[:3, 2]))

    def rms(x: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        return np.sqrt(np.mean(np.square(x), axis=0))

    return {
        "frame_fit_xyz_mm": rms(e_fit) * 1e3, "frame_refined_xyz_mm": rms(e_ref) * 1e3,
        "frame_fit_normal_deg_rms": float(np.degrees(rms(a_fit))),
        "frame_refined_normal_deg_rms": float(np.degrees(rms(a_ref))),
        "frame_fit_normal_deg_median": float(np.degrees(np.median(a_fit))),
        "frame_refined_normal_deg_median": float(np.degrees(np.median(a_ref))),
        "still_1s_xyz_mm": rms(e_pipe) * 1e3,
        "still_1s_3d_mm": float(np.sqrt(np.mean(np.sum(np.square(e_pipe), axis=1))) * 1e3),
        "still_1s_normal_deg_rms": float(np.degrees(rms(a_pipe))),
        "still_1s_normal_deg_p95": float(np.degrees(np.percentile(a_pipe, 95))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="640x480,1280x1024")
    parser.add_argument("--repeat", type=int, default=3, help="runs per size; the best median is reported")
    parser.add_argument("--accuracy", action="store_true", help="report the accuracy figures instead")
    args = parser.parse_args()
    if args.accuracy:
        for k, v in accuracy().items():
            print(f"{k}: {np.round(v, 3)}")
        return
    cv2.setNumThreads(1)
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        runs = [run(w, h, seed) for seed in range(args.repeat)]
        best = min(runs, key=lambda r: r["all_median_ms"])
        print(f"{w}x{h}: " + ", ".join(f"{k}={v:.3g}" for k, v in best.items()))


if __name__ == "__main__":
    main()
