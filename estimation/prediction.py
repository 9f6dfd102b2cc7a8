"""What the filter's prediction says the tracker should see: markers projected into both cameras with
their covariance (`predict_markers`), and the per-frame observations the tracker hands back.

Split from `estimation.tracking` (the tracker itself) so each reads in one sitting.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig, pinhole_jacobian
from estimation.config import TrackerConfig
from estimation.needle import NeedleModel, NeedlePoseFit
from estimation.state import (
    MarkerObservation,
    StereoPoints,
)
from planner import frames

# The band-length range the area tests and the search windows allow spans +/- 2 sigma of the predicted
# orientation (95 % per axis) ...
ORIENTATION_SIGMAS = 2.0
# ... unless that exceeds 90 deg about some axis: then any orientation, from end-on to side-on, is possible.
MAX_ORIENTATION_SPREAD = 0.5 * math.pi


@dataclass(frozen=True, eq=False)
class CameraPrediction:
    """The predicted markers in one image.

    Attributes:
        uv: (3, 2) predicted centroids in the captured (distorted) image [px].
        cov: (3, 2, 2) covariance of the centroid innovations (prediction + measurement noise) [px^2].
        area: (3,) predicted blob areas at the predicted pose [px].
        extent: (3,) largest half-length of each blob over the orientation uncertainty [px].
        in_view: (3,) bool, predicted inside the image.
        area_lo, area_hi: (3,) smallest and largest blob area over the orientation uncertainty [px] (the
            area tests use them: a band's foreshortening follows its orientation, which two markers, or a
            fast turn, leave uncertain).
    """

    uv: NDArray[np.float64]
    cov: NDArray[np.float64]
    area: NDArray[np.float64]
    extent: NDArray[np.float64]
    in_view: NDArray[np.bool_]
    area_lo: NDArray[np.float64]
    area_hi: NDArray[np.float64]
    # (3, 2, 2) each band's two end points on the centre line at the predicted pose, captured image [px]
    # (`estimation.partial` fits a partly covered band's centre to them); None if not predicted.
    ends: NDArray[np.float64] | None = None
    # (3, 2) shortest and longest projected band length over the orientation uncertainty [px].
    length_range: NDArray[np.float64] | None = None


@dataclass(frozen=True, eq=False)
class FrameObservations:
    """What the tracker made of one stereo frame.

    Attributes:
        observations: per marker (tail, middle, tip), detections and view statuses.
        points: the SEEN centroids in ideal pixels, for the pose fit.
        init_fit: in initialisation mode, the triangulate-then-fit pose of the chosen triple (else None).
        events: counts of the cases handled in this frame (keys of `TrackerCounters`).
    """

    observations: tuple[MarkerObservation, MarkerObservation, MarkerObservation]
    points: StereoPoints
    init_fit: NeedlePoseFit | None
    events: Counter[str]


def orientation_samples(pose_cov: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Rotations (k, 3, 3), applied as ``exp(w) R``, spanning +/- `ORIENTATION_SIGMAS` sigma of the pose
    covariance's rotation block along its principal axes (the identity first); None if one of them would
    exceed `MAX_ORIENTATION_SPREAD`: then any band orientation is possible."""
    lam, vec = np.linalg.eigh(0.5 * (pose_cov[3:, 3:] + pose_cov[3:, 3:].T))
    half = ORIENTATION_SIGMAS * np.sqrt(np.maximum(lam, 0.0))
    if float(half.max()) > MAX_ORIENTATION_SPREAD:
        return None
    out = [np.eye(3)]
    for j in range(3):
        for sign in (1.0, -1.0):
            out.append(frames.so3_exp(sign * half[j] * vec[:, j]))
    return np.stack(out)


def predict_markers(rig: StereoRig, model: NeedleModel, T_ee_needle: NDArray[np.float64],
                    pose_cov: NDArray[np.float64], config: TrackerConfig) -> tuple[CameraPrediction, CameraPrediction]:
    """Project the model's markers at a predicted pose (with its 6x6 covariance) into both images.

    Besides the centroids and their covariance, each band's blob length (hence its area and half-length)
    is predicted at the pose and over the orientation spread of its covariance (`orientation_samples`),
    about the needle centre: the range the area tests and the search windows must allow.
    """
    R, c = T_ee_needle[:3, :3], T_ee_needle[:3, 3]
    q = model.marker_points @ R.T
    p_ee = q + c
    # Band end points (needle frame), for the predicted blob length at the pose and at the orientation samples.
    ends_n = model.points_at(np.array([model.band_angles(i) for i in range(3)]).ravel())
    rots = orientation_samples(pose_cov)
    Rs = (np.eye(3)[None] if rots is None else rots) @ R  # (k, 3, 3)
    e_ee_k = np.einsum("kij,nj->kni", Rs, ends_n) + c  # (k, 6, 3)
    floor = config.pixel_sigma**2 + (config.gate_min_px / config.gate_sigma) ** 2
    out = []
    for cam, T_cam_ee in ((rig.left, None), (rig.right, rig.T_er_ee)):
        if T_cam_ee is None:
            p, ek, A = p_ee, e_ee_k, np.eye(3)
        else:
            A = T_cam_ee[:3, :3]
            p, ek = frames.apply(T_cam_ee, p_ee), e_ee_k @ A.T + T_cam_ee[:3, 3]
        e = ek[0]
        in_front = (p[:, 2] > 0.0) & np.all(e.reshape(3, 2, 3)[:, :, 2] > 0.0, axis=1)
        pz = np.where(in_front, p[:, 2], 1.0)  # placeholder depth for markers behind: never in view
        p_safe = np.column_stack([p[:, :2], pz])
        uv = cam.distort_normalised(p_safe[:, :2] / p_safe[:, 2:3])
        ez = np.where(ek[..., 2] > 0.0, ek[..., 2], 1.0)
        uve = cam.distort_normalised((ek[..., :2] / ez[..., None]).reshape(-1, 2)).reshape(-1, 3, 2, 2)
        lengths = np.linalg.norm(uve[:, :, 1] - uve[:, :, 0], axis=2)  # (k, 3) [px]
        width = cam.fx * model.band_width / pz
        # Side-on, a band is at most its chord long (perspective aside): the bound when any orientation is possible.
        side_on = cam.fx * model.band_length / pz
        if rots is None:
            l_lo, l_hi = np.zeros(3), np.maximum(side_on, lengths[0])
        else:
            l_lo, l_hi = lengths.min(axis=0), lengths.max(axis=0)
        area = np.maximum(lengths[0], width) * width
        J = pinhole_jacobian(cam.K, p_safe) @ A  # (3, 2, 3): d uv / d p_ee
        Jx = np.concatenate([J, np.cross(q[:, None, :], J)], axis=2)  # (3, 2, 6) w.r.t. [dc, dtheta]
        cov = Jx @ pose_cov @ Jx.transpose(0, 2, 1) + floor * np.eye(2)
        in_view = in_front & (uv[:, 0] >= 0.0) & (uv[:, 0] <= cam.width - 1) & (uv[:, 1] >= 0.0) \
            & (uv[:, 1] <= cam.height - 1)
        out.append(CameraPrediction(uv, cov, area, 0.5 * l_hi + width, in_view,
                                    np.maximum(l_lo, width) * width, np.maximum(l_hi, width) * width,
                                    uve[0], np.stack([l_lo, l_hi], axis=1)))
    return out[0], out[1]
