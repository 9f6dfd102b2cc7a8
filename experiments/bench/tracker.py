"""Comparison: our marker tracker against OpenCV's MIL tracker on the same rendered sequence.

The sequence is the one `perception_640x480` times (estimation.synthetic, 25 Hz, the needle moving for
2 s, then still). Truth: the projections of the model's marker points at the true pose, per image.

- **ours**: `NeedlePipeline.process` per stereo pair (tracking-by-detection in predicted windows, plus
  the pose filter it needs for the predictions); the centroid of every marker view it reports SEEN.
- **MIL**: ``cv2.TrackerMIL`` (Babenko et al.; the tracking-by-detection family of the paper's STRUCK),
  one tracker per marker per image (6), initialised on frame 0 with the true marker boxes; the centre
  of each returned box. It tracks a box, not a centroid, and does not know the marker model.

Both are timed per stereo frame (ours: one `process`; MIL: its 6 `update` calls) from frame 1 on
(frame 0 initialises both, untimed). Centroid errors [px] are distances to the true centres over all
marker views each reports as found; `lost` counts the views it did not report.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from estimation.config import EstimationConfig
from experiments.bench.estimation import RATE_HZ, RenderedSequence, rendered_sequence
from experiments.bench.item import stats, timed
from planner import frames

# Context around each true marker box for MIL [px]: MIL learns the box's appearance against its
# surroundings; a box cut tight to a 5 px wide band holds almost no texture. Of 4, 10 and 20 px tried on
# the first 30 frames, 10 gave MIL its smallest errors (median 3.8 px, p95 20 px; 4 px: 11 / 50 px).
BOX_MARGIN_PX = 10


def _truth(seq: RenderedSequence, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return seq.rig.project(frames.apply(seq.T_ee_needle[k], seq.model.marker_points))


def _true_boxes(seq: RenderedSequence, k: int) -> list[list[tuple[int, int, int, int]]]:
    """Per image (left, right), per marker: (x, y, w, h) [px] around the projected band, plus the margin."""
    out: list[list[tuple[int, int, int, int]]] = [[], []]
    T = seq.T_ee_needle[k]
    for m in range(3):
        a0, a1 = seq.model.band_angles(m)
        p = frames.apply(T, seq.model.points_at(np.linspace(a0, a1, 24)))
        for ci, uv in enumerate(seq.rig.project(p)):
            x0, y0 = np.floor(uv.min(axis=0)).astype(int) - BOX_MARGIN_PX
            x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + BOX_MARGIN_PX
            out[ci].append((int(x0), int(y0), int(x1 - x0 + 1), int(y1 - y0 + 1)))  # pixels x0..x1
    return out


def _summary(times_ms: list[float], errors_px: list[float], lost: int, views: int) -> dict[str, Any]:
    return {"frame_ms": stats(times_ms, maximum=False),
            "centroid_error_px": stats(errors_px, p99=False, p95=True),
            "lost_views": lost, "views": views}


def _update_all(trackers: list[tuple[int, int, Any]], images: tuple[NDArray[np.uint8], NDArray[np.uint8]]
                ) -> list[tuple[Any, ...]]:
    """One MIL `update` per (camera, marker) tracker: (camera, marker, found, box)."""
    return [(ci, m, *tr.update(images[ci])) for ci, m, tr in trackers]


def tracker_comparison(seed: int, n_frames: int, n_compared: int) -> dict[str, Any]:
    """The `comparisons.marker_tracker` block of bench.json (see the module docstring), on the first
    `n_compared` frames of the `n_frames`-frame sequence (MIL takes ~0.05-0.1 s per box and frame)."""
    import cv2

    from estimation.pipeline import NeedlePipeline
    from estimation.state import ViewStatus

    seq = rendered_sequence(640, 480, seed, n_frames)
    n = min(n_compared, len(seq.frames))
    out: dict[str, Any] = {"sequence": f"estimation.synthetic 640x480, {n} frames at {RATE_HZ:g} Hz",
                           "timed_frames": n - 1}
    # ours
    pipe = NeedlePipeline(seq.rig, seq.model, EstimationConfig.from_yaml())
    times: list[float] = []
    errors: list[float] = []
    lost = 0
    for k, (left, right) in enumerate(seq.frames[:n]):
        est, dt_ms = timed(pipe.process, left, right, k / RATE_HZ)
        if k == 0:
            continue
        times.append(dt_ms)
        truth = _truth(seq, k)
        for m, obs in enumerate(est.observations):
            for ci, (det, status) in enumerate(((obs.left, obs.left_status), (obs.right, obs.right_status))):
                if status is ViewStatus.SEEN and det is not None:
                    errors.append(float(np.hypot(det.u - truth[ci][m, 0], det.v - truth[ci][m, 1])))
                else:
                    lost += 1
        lost += 6 - 2 * len(est.observations)
    out["ours"] = _summary(times, errors, lost, 6 * (n - 1))
    # OpenCV MIL
    create = getattr(cv2, "TrackerMIL_create", None) or getattr(getattr(cv2, "TrackerMIL", None), "create", None)
    if create is None:
        out["mil"] = {"available": False, "reason": f"cv2 {cv2.__version__} has no TrackerMIL"}
        return out
    boxes = _true_boxes(seq, 0)
    trackers = []
    for ci in range(2):
        for m in range(3):
            tr = create()
            tr.init(seq.frames[0][ci], boxes[ci][m])
            trackers.append((ci, m, tr))
    times, errors, lost = [], [], 0
    for k in range(1, n):
        images = seq.frames[k]
        results, dt_ms = timed(_update_all, trackers, images)
        times.append(dt_ms)
        truth = _truth(seq, k)
        for ci, m, ok, (x, y, w, h) in results:
            if ok:
                errors.append(float(np.hypot(x + 0.5 * w - 0.5 - truth[ci][m, 0], y + 0.5 * h - 0.5 - truth[ci][m, 1])))
            else:
                lost += 1
    out["mil"] = {"available": True, "api": "cv2.TrackerMIL.create()", "opencv": cv2.__version__,
                  "box_margin_px": BOX_MARGIN_PX, **_summary(times, errors, lost, 6 * (n - 1))}
    return out
