"""Pure geometry of the calibration job (§IV-B): point errors, back-projection onto a board plane, the
plane-scan raster and path, subsampling, error statistics and the homography inlier test.

No simulator here: `experiments.calibration_experiment` drives the world and calls these.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from estimation.registration import register_points
from planner.errors import ConfigError
from planner.frames import inverse
from sim_bridge.gap_study import GapGrid

Array = NDArray[np.float64]


def _spread_mm(errors_m: Array) -> dict[str, float]:
    v = np.asarray(errors_m, dtype=float) * 1e3
    return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def gap_grid_report(grid: GapGrid) -> dict[str, dict[str, dict[str, float]]]:
    """The kinematic gap over a workspace grid [mm]: the TRUE tip against nominal FK of the command (the
    tracking error Hwang et al. 2020 measured) and of the measured joints (what a touch registration
    records), raw and after the best rigid fit of the true tips onto them (docs/reality-gap.md, "Presets")."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name, tips in (("fk_of_command", grid.tip_command), ("fk_of_measured", grid.tip_measured)):
        fit = register_points(tips, grid.tip_true)
        out[name] = {"raw": _spread_mm(np.linalg.norm(grid.tip_true - tips, axis=1)),
                     "after_best_rigid_fit": _spread_mm(fit.residuals)}
    out["measured_vs_command"] = {"raw": _spread_mm(np.linalg.norm(grid.tip_measured - grid.tip_command, axis=1))}
    return out



def point_errors(T_rc_ws: Array, points_ws: Array, points_rc: Array) -> Array:
    """The paper's registration metric [m]: |p_ws - T_rc_ws^-1 p_rc| per point pair (N,)."""
    T = inverse(T_rc_ws)
    mapped = (T[:3, :3] @ np.asarray(points_rc).T).T + T[:3, 3]
    return np.linalg.norm(np.asarray(points_ws) - mapped, axis=1)


def backproject_to_plane(uv_ideal: Array, K: Array, T_ws_ee: Array, plane_z_ws: float) -> Array:
    """Points (N, 3) [m] in ws where the left camera's rays through ideal pixels `uv_ideal` (N, 2) [px]
    meet the plane z_ws = `plane_z_ws` [m]."""
    uv = np.asarray(uv_ideal, dtype=float)
    rays_ee = np.linalg.solve(K, np.c_[uv, np.ones(len(uv))].T).T
    d = (T_ws_ee[:3, :3] @ rays_ee.T).T
    o = T_ws_ee[:3, 3]
    if np.any(np.abs(d[:, 2]) < 1e-12):
        raise ConfigError("ws_ee_board", None, "a board plane the camera's rays cross (not edge-on)")
    s = (plane_z_ws - o[2]) / d[:, 2]
    return o + s[:, None] * d


def raster_ws(centre_xy: Array, patch: float, spacing: float) -> Array:
    """Serpentine raster vertices (k, 2) [m]: lines along x, `spacing` apart in y, over a `patch` square."""
    n_lines = math.floor(patch / spacing + 1e-9) + 1
    x0, x1 = centre_xy[0] - patch / 2, centre_xy[0] + patch / 2
    out = []
    for k in range(n_lines):
        y = centre_xy[1] - patch / 2 + k * spacing
        out += [(x0, y), (x1, y)] if k % 2 == 0 else [(x1, y), (x0, y)]
    return np.array(out)


def polyline_at(vertices: Array, s: float) -> Array:
    """The point at arc length `s` [m] along the polyline `vertices` (k, d), clamped to its ends."""
    seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    cum = np.concatenate(([0.0], np.cumsum(seg)))
    s = min(max(s, 0.0), float(cum[-1]))
    i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
    f = (s - cum[i]) / seg[i] if seg[i] > 0 else 0.0
    return vertices[i] + f * (vertices[i + 1] - vertices[i])


def subsample(points: Array, m: int) -> Array:
    """`m` rows of `points` evenly spread over its length (all of them if there are fewer)."""
    if len(points) <= m:
        return points
    return points[np.round(np.linspace(0, len(points) - 1, m)).astype(int)]


def err_stats(errors_m: Array) -> dict[str, float | None]:
    """Mean and max [mm] of errors [m]; None for both when there are none."""
    v = np.asarray(errors_m, dtype=float) * 1e3
    return {"mean": float(v.mean()) if v.size else None, "max": float(v.max()) if v.size else None}


def homography_inliers(board_xy: Array, uv: Array, threshold_px: float) -> NDArray[np.bool_]:
    """Which image points (N, 2) [px] of planar board points (N, 2) [m] fit one homography within
    `threshold_px`: the worst point is dropped and the homography refitted until all the rest fit (a
    corner the detector refined onto the wrong spot stands out by pixels). Deterministic."""
    xy, uv = np.asarray(board_xy, dtype=np.float64), np.asarray(uv, dtype=np.float64)
    keep = np.ones(len(xy), dtype=bool)
    while keep.sum() >= 4:  # a homography needs 4 points
        H, _ = cv2.findHomography(xy[keep], uv[keep], 0)
        if H is None:
            raise ConfigError("ws_ee_board_position_m", None, "a board view with a well-defined homography")
        p = (H @ np.c_[xy, np.ones(len(xy))].T).T
        r = np.linalg.norm(p[:, :2] / p[:, 2:3] - uv, axis=1)
        worst = int(np.argmax(np.where(keep, r, -1.0)))
        if r[worst] <= threshold_px:
            return keep
        keep[worst] = False
    return keep


# ------------------------------------------------------------------------------------------ stages
