"""Pose-error maths of the estimation-accuracy job (docs/estimation.md, "Accuracy on MuJoCo renders").

Every error is of an estimate against the TRUE pose in the same frame (the left camera's ``ee``):

- centre error ``c_est - c_true`` [m], per axis (x right, y down, z = depth) and its norm;
- normal error: the angle between the estimated and true needle-plane normals (needle z) [deg], in
  [0, 180]: a mirror flip of the plane's side shows as ~180, a tilt flip about the line of sight as twice
  the tilt; a normal error > 90 deg counts as a flipped normal (`FLIP_NORMAL_DEG`);
- tip/tail reversed: the needle's tail-to-tip chord points the other way (dot product < 0);
- in-plane rotation error: the signed angle about the true normal from the true x axis to the estimated x
  axis projected on the true plane [deg];
- NEES (Bar-Shalom et al., §5.4): ``e^T P^-1 e`` of the centre (3 dof, the position block) and of the pose
  (6 dof, ``[dc, dtheta]`` with ``R_true = exp(dtheta) R_est``, the filter's convention in
  `estimation.kalman`) against chi-square bounds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from planner.frames import rotation_angle, so3_log

Array = NDArray[np.float64]

FLIP_NORMAL_DEG = 90.0  # a normal more than this from the truth points to the plane's other side
# Two-sided 95 % chi-square interval of a consistent filter's NEES (Bar-Shalom's test).
NEES_INTERVAL = (0.025, 0.975)


@dataclass(frozen=True)
class PoseError:
    """One estimate's error against the truth (module docstring); lengths [m], angles [deg]."""

    centre_ee: Array  # (3,) c_est - c_true [m]
    normal_deg: float
    rotation_deg: float  # the whole rotation error's angle
    in_plane_deg: float  # NaN when the estimated x lies along the true normal
    tip_tail_reversed: bool
    nees_centre: float  # NaN without a covariance (or a singular one)
    nees_pose: float

    @property
    def normal_flipped(self) -> bool:
        return self.normal_deg > FLIP_NORMAL_DEG


def _nees(e: Array, P: Array) -> float:
    try:
        return float(e @ np.linalg.solve(P, e))
    except np.linalg.LinAlgError:
        return math.nan


def in_plane_deg(R_est: Array, R_true: Array) -> float:
    """The estimate's rotation about the true plane normal [deg], signed: the angle from the true x (toward
    the tail band) to the estimated x projected on the true plane; NaN when the estimated x lies along the
    true normal. It decides where along the arc a grasp lands (180 deg = the whole half circle)."""
    n_t = R_true[:, 2]
    x_proj = R_est[:, 0] - (R_est[:, 0] @ n_t) * n_t
    if np.linalg.norm(x_proj) < 1e-9:
        return math.nan
    return math.degrees(math.atan2(float(np.cross(R_true[:, 0], x_proj) @ n_t), float(R_true[:, 0] @ x_proj)))


def pose_error(T_est: Array, T_true: Array, covariance: Array | None, chord_needle: Array) -> PoseError:
    """The error of `T_est` against `T_true` (4x4, same frame); `covariance` is the estimate's 6x6 of
    ``[dc, dtheta]`` or None; `chord_needle` the needle's tail-to-tip chord in the needle frame."""
    R_e, R_t = T_est[:3, :3], T_true[:3, :3]
    dc = T_est[:3, 3] - T_true[:3, 3]
    n_e, n_t = R_e[:, 2], R_t[:, 2]
    normal = math.degrees(math.acos(max(-1.0, min(1.0, float(n_e @ n_t)))))
    in_plane = in_plane_deg(R_e, R_t)
    reversed_ = float((R_e @ chord_needle) @ (R_t @ chord_needle)) < 0.0
    if covariance is None:
        nees_c = nees_p = math.nan
    else:
        e = np.concatenate([-dc, so3_log(R_t @ R_e.T)])  # truth minus estimate, as the filter's innovation
        nees_c, nees_p = _nees(e[:3], covariance[:3, :3]), _nees(e, covariance)
    return PoseError(dc, normal, math.degrees(rotation_angle(R_e.T @ R_t)), in_plane, reversed_, nees_c, nees_p)


def _dist(values: Sequence[float]) -> dict[str, float | None]:
    """Mean, median, p99 and max of the finite `values` (None for each when there are none: JSON has no NaN)."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "median": None, "p99": None, "max": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


def _events(flags: Sequence[bool]) -> int:
    """Number of runs of True in `flags` (a flip that persists for 10 frames is one flip)."""
    return sum(1 for k, f in enumerate(flags) if f and (k == 0 or not flags[k - 1]))


def nees_summary(values: Sequence[float], dof: int) -> dict[str, Any]:
    """Mean NEES of the finite `values` against the 95 % bounds of an N-frame average (chi2(N dof) / N, frames
    taken as independent), and the fraction of frames above the one-frame upper bound."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    lo, hi = NEES_INTERVAL
    if v.size == 0:
        return {"frames": 0, "dof": dof, "mean": None, "median": None, "mean_bounds": None,
                "frame_upper_bound": float(chi2.ppf(hi, dof)), "fraction_above": None, "consistent": None}
    n = v.size
    bounds = [float(chi2.ppf(lo, n * dof) / n), float(chi2.ppf(hi, n * dof) / n)]
    mean = float(v.mean())
    return {"frames": int(n), "dof": dof, "mean": mean, "median": float(np.median(v)), "mean_bounds": bounds,
            "frame_upper_bound": float(chi2.ppf(hi, dof)),
            "fraction_above": float(np.mean(v > chi2.ppf(hi, dof))), "consistent": bounds[0] <= mean <= bounds[1]}


def summarise_errors(errors: Sequence[PoseError | None], statuses: Sequence[str]) -> dict[str, Any]:
    """The statistics of one window of frames: `errors` has None where the estimate had no pose;
    `statuses` are the frames' `estimation.state.TrackStatus` values (tracking / coasting / lost)."""
    posed = [e for e in errors if e is not None]
    n = len(errors)
    out: dict[str, Any] = {"frames": n, "frames_with_pose": len(posed)}
    for status, key in (("tracking", "measured"), ("coasting", "coasted"), ("lost", "lost")):
        out[f"fraction_{key}"] = (sum(s == status for s in statuses) / n) if n else None
    if not posed:
        return out
    dc = np.array([e.centre_ee for e in posed]) * 1e3
    out["centre_mm"] = _dist(list(np.linalg.norm(dc, axis=1)))
    for k, axis in enumerate("xyz"):
        out[f"centre_{axis}_mm"] = {**_dist(list(np.abs(dc[:, k]))), "bias": float(dc[:, k].mean()),
                                     "rms": float(np.sqrt(np.mean(dc[:, k] ** 2)))}
    out["normal_deg"] = _dist([e.normal_deg for e in posed])
    out["rotation_deg"] = _dist([e.rotation_deg for e in posed])
    out["in_plane_deg"] = _dist([abs(e.in_plane_deg) for e in posed])
    flipped = [e.normal_flipped for e in posed]
    reversed_ = [e.tip_tail_reversed for e in posed]
    out["flip_frames"], out["flip_events"] = int(sum(flipped)), _events(flipped)
    out["flip_rate"] = sum(flipped) / len(posed)
    out["reversed_frames"], out["reversed_events"] = int(sum(reversed_)), _events(reversed_)
    out["reversed_rate"] = sum(reversed_) / len(posed)
    out["nees_centre"] = nees_summary([e.nees_centre for e in posed], 3)
    out["nees_pose"] = nees_summary([e.nees_pose for e in posed], 6)
    return out
