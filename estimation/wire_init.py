"""Start the markerless track: find the needle's arc in the whole image, with nothing from ground truth
and no manual ROI (``features: wire``; docs/estimation.md, "Markerless").

1. The wire score of `estimation.wire.WireEvidence` over the whole left image, thresholded at
   `INIT_THRESHOLD`, split into 8-connected components; those smaller than a needle at
   ``tracker.depth_max`` could make (`MIN_AREA_FRACTION` of its arc x wire area) are noise, and those
   whose pixels do not hug their own ellipse (`_thin_arc`) are tools or glare.
2. An ellipse (`cv2.fitEllipse`) through the largest component's pixels (ideal pixels); the other
   components on that ellipse (within `ON_ELLIPSE_PX`) are the same wire cut by a tool and join it; a
   large one off it (>= `SECOND_ARC_AREA_RATIO` of the arc's area) is a second arc: AMBIGUOUS.
3. The circle of the needle's radius behind the ellipse (weak perspective): its depth from the major
   semi-axis (``Z = f r / a``), its tilt from the axis ratio (``cos tilt = b / a``) about the major axis,
   leaning toward either end of the minor one: two candidate planes (the Necker pair, `mirror_pose`). An
   ellipse thinner than ``cos(EDGE_ON_DEG)`` is an edge-on needle whose plane the image does not fix:
   EDGE_ON. Which half of the circle is wire sets the rotation about the normal (the arc's pixels back-
   projected onto the plane: their mean direction from the centre is the arc's middle).
4. Tip or tail: a plain half-circle is symmetric under the half-turn about the radius through its middle,
   which swaps its ends and reverses its normal, and nothing in the wire's image tells the sharp point from
   the swaged end at 5 px per mm. Convention (documented, not a guess of the data): the needle frame's z
   (tail -> tip turns positively about it) points toward the camera, as the needle is presented to the
   endoscope (the paper's assumption; configs/sim_default.yaml holds it so). The tracker then keeps the
   direction by continuity (`estimation.flips`).
5. Both candidates are refined on both images with the wire alone (`estimation.wire`, no band gaps, plus
   the wire's ends, `estimation.wire_ends`); the right image's disparity and perspective tell the Necker
   pair apart. If both settle on different poses whose costs differ by less than
   ``tracker.ambiguity_chi2_margin``: AMBIGUOUS, never a guess. A fit that finds the wire at fewer than
   `MIN_FOUND_FRACTION` of its samples in either image is not this needle: NO_ARC.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np
from numpy.typing import NDArray

from estimation.camera import CameraIntrinsics, StereoRig
from estimation.config import TrackerConfig, WireConfig
from estimation.errors import InvalidInput
from estimation.needle import NeedleModel
from estimation.reprojection import RefinedPose, fit_pose
from estimation.wire import WireEvidence, WireObservations, wire_observations
from estimation.wire_ends import WireEnds
from planner import frames

# A component below 30 % of the smallest needle's wire area (arc length x wire width at depth_max) is
# noise: a partly hidden far needle still shows more, a speck of steel-coloured glare less.
MIN_AREA_FRACTION = 0.3
# The initial search keeps pixels of score > 0.8, not the profiles' 0.5: on the MuJoCo renders
# (sim_gap.yaml, still needles 100-150 mm) the lit wire scores > 0.95 over ~90 % of its 0.5-mask pixels,
# while the grey tools' noisy blue - red (~0..5) makes a speckle of 0.3-0.7 that at 0.5 joins into
# tool-sized components (1700-2800 px) and at 0.8 breaks into specks of < 60 px.
INIT_THRESHOLD = 0.8
# A component is a thin arc if its pixels' median distance to their ellipse is below half the wire's
# projected width plus 1 px (the ellipse of a thick half arc, sampled on a pixel grid).
ARC_SLACK_PX = 1.0
# Pixels within 3 px of the main arc's ellipse belong to the same wire (the ellipse of a thick, partly
# cut arc is ~1 px off its centre line; a tool cutting the wire leaves pieces on it).
ON_ELLIPSE_PX = 3.0
# A second component off the ellipse with half the arc's area or more: a second needle-like arc.
SECOND_ARC_AREA_RATIO = 0.5
# Axis ratio b / a below cos(80 deg) = 0.17: the plane is within 10 deg of edge-on; the ellipse's minor
# axis (< 12 px at 120 mm, the wire itself 4 px thick) no longer fixes the tilt.
EDGE_ON_DEG = 80.0
# ... but an ellipse up to 86 deg still seeds the fit: a shallow arc's ellipse reads too thin (a 75 deg
# needle whose tail end is under the grasper measured 80.5 deg on the renders); the refined pose decides.
START_EDGE_ON_DEG = 86.0
# The two candidates' refined poses are one solution if within 3 deg and 1 mm (the fit's spread).
SAME_POSE_DEG = 3.0
SAME_POSE_M = 1e-3
# A fit must find the wire at >= half of its samples in each image.
MIN_FOUND_FRACTION = 0.5
# The depth search (`_depth_search`): 0.5 % steps (0.6 mm at 120 mm, ~0.3 px of arc size), 48 points.
DEPTH_STEP = 0.005
DEPTH_SAMPLES = 48
# Re-measure the frozen wire at most this often (as `wire_fit.MAX_REMEASURES`); the first pass searches
# twice as wide (the ellipse's pose is a few px off: ~5 % in depth is ~4 px at the arc's ends).
MAX_REMEASURES = 4
REMEASURE_TOLERANCE_M = 5e-6
REMEASURE_TOLERANCE_RAD = 5e-4


class WireInitStatus(StrEnum):
    """FOUND: a pose. NO_ARC: no needle-sized arc (or it did not fit). AMBIGUOUS: two arcs, or two poses
    that fit equally well. EDGE_ON: the arc is seen within `EDGE_ON_DEG` of edge-on."""

    FOUND = "found"
    NO_ARC = "no_arc"
    AMBIGUOUS = "ambiguous"
    EDGE_ON = "edge_on"


@dataclass(frozen=True, eq=False)
class WireInit:
    """The result of `WireInitialiser.initialise`: a pose and covariance iff `status` is FOUND."""

    status: WireInitStatus
    T_ee_needle: NDArray[np.float64] | None = None
    covariance: NDArray[np.float64] | None = None
    cost: float = math.nan
    detail: str = ""


@dataclass(frozen=True)
class _Arc:
    centre_px: NDArray[np.float64]  # ellipse centre, ideal [px]
    a_px: float  # semi-major axis [px]
    b_px: float
    minor_dir: NDArray[np.float64]  # unit image direction of the minor axis
    pixels: NDArray[np.float64]  # (N, 2) ideal pixels of the arc
    # The same from the half arc's ends and middle (`_half_ellipse`): centre, a, b, minor axis; or None.
    from_ends: tuple[NDArray[np.float64], float, float, NDArray[np.float64]] | None = None


class WireInitialiser:
    """The markerless initialisation (module docstring)."""

    def __init__(self, rig: StereoRig, model: NeedleModel, wire: WireConfig, tracker: TrackerConfig,
                 pixel_sigma: float, colour_order: str) -> None:
        self.rig = rig
        self.model = model
        self.wire = wire
        self.tracker = tracker
        self.pixel_sigma = pixel_sigma
        self.colour_order = colour_order

    # ------------------------------------------------------------------------------------- the image

    def find_arc(self, image: NDArray[np.uint8], camera: CameraIntrinsics) -> tuple[WireInitStatus, _Arc | None, str]:
        """The needle's arc in one whole image (steps 1-2), as an ellipse in ideal pixels."""
        h, w = image.shape[:2]
        score = WireEvidence(image, (0, 0, w, h), self.wire, self.colour_order).score
        mask = (score > INIT_THRESHOLD).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        f = camera.fx
        zmax = self.tracker.depth_max
        min_area = MIN_AREA_FRACTION * (f * self.model.radius * self.model.arc_span / zmax) * max(
            1.0, f * self.model.wire_diameter / zmax)
        big = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= min_area]
        if not big:
            return WireInitStatus.NO_ARC, None, "no wire-coloured component of a needle's size"
        big.sort(key=lambda k: -int(stats[k, cv2.CC_STAT_AREA]))
        pix = {k: self._ideal(camera, labels, k, stats[k]) for k in big}
        arcs = [k for k in big if pix[k].shape[0] >= 5 and self._thin_arc(pix[k])]
        if not arcs:
            return WireInitStatus.NO_ARC, None, "no component is a thin arc (tools, glare)"
        main_k = arcs[0]
        main = pix[main_k]
        ell = cv2.fitEllipse(main.astype(np.float32))
        arc_pts = [main]
        for k in big:
            if k == main_k:
                continue
            d = _ellipse_distance_px(ell, pix[k])
            if float(np.median(d)) <= ON_ELLIPSE_PX:
                arc_pts.append(pix[k])
            elif k in arcs and stats[k, cv2.CC_STAT_AREA] >= SECOND_ARC_AREA_RATIO * stats[main_k, cv2.CC_STAT_AREA]:
                return WireInitStatus.AMBIGUOUS, None, "a second needle-sized arc off the first one's ellipse"
        pts = np.vstack(arc_pts)
        if len(arc_pts) > 1:
            ell = cv2.fitEllipse(pts.astype(np.float32))
        (cx, cy), (d0, d1), ang = ell
        a, b = 0.5 * max(d0, d1), 0.5 * min(d0, d1)
        t = math.radians(ang)
        ax0 = np.array([math.cos(t), math.sin(t)])  # the direction of the first axis (length d0)
        minor = ax0 if d0 < d1 else np.array([-ax0[1], ax0[0]])
        if not (math.isfinite(a) and a > 0.0):
            return WireInitStatus.NO_ARC, None, "degenerate ellipse"
        return WireInitStatus.FOUND, _Arc(np.array([cx, cy]), a, b, minor, pts, _half_ellipse(main)), ""

    def _thin_arc(self, pts: NDArray[np.float64]) -> bool:
        """Whether the pixels `pts` lie along their ellipse like a wire of the needle's radius would: within
        half its projected width (``a * wire_diameter / radius`` at the depth the ellipse's size implies)
        plus `ARC_SLACK_PX`, at the median; a tool's shaft (a wide band) or a blob does not. An ellipse
        thinner than the edge-on limit passes (it is refused later as EDGE_ON, not taken for a tool)."""
        (_, _), (d0, d1), _ = ell = cv2.fitEllipse(pts.astype(np.float32))
        a = 0.5 * max(d0, d1)
        if not (math.isfinite(a) and a > 0.0):
            return False
        width = a * self.model.wire_diameter / self.model.radius
        return float(np.median(_ellipse_distance_px(ell, pts))) <= 0.5 * width + ARC_SLACK_PX

    @staticmethod
    def _ideal(camera: CameraIntrinsics, labels: NDArray[np.int32], k: int,
               st: NDArray[np.int32]) -> NDArray[np.float64]:
        x, y, w, h = (int(v) for v in st[:4])
        ys, xs = np.nonzero(labels[y:y + h, x:x + w] == k)
        uv = np.stack([xs + x, ys + y], axis=1).astype(np.float64)
        return camera.undistort(uv) if camera.is_distorted else uv

    # -------------------------------------------------------------------------------------- the pose

    def candidates(self, arc: _Arc) -> tuple[WireInitStatus, list[NDArray[np.float64]], str]:
        """The two poses of a circle of the needle's radius behind `arc` (steps 3-4), or EDGE_ON / NO_ARC."""
        cam = self.rig.left
        out: list[NDArray[np.float64]] = []
        status, why = WireInitStatus.NO_ARC, "the arc's pixels do not back-project onto its plane"
        hyps = [(arc.centre_px, arc.a_px, arc.b_px, arc.minor_dir)] + ([arc.from_ends] if arc.from_ends else [])
        for centre_px, a_px, b_px, minor_dir in hyps:
            ratio = b_px / a_px
            if ratio < math.cos(math.radians(START_EDGE_ON_DEG)):
                status, why = WireInitStatus.EDGE_ON, f"axis ratio {ratio:.2f}: within {START_EDGE_ON_DEG:g} deg"
                continue
            depth = cam.fx * self.model.radius / a_px
            if not self.tracker.depth_min <= depth <= self.tracker.depth_max:
                why = f"an arc of this size is {depth * 1e3:.0f} mm away, out of range"
                continue
            ray = np.append(cam.normalised(centre_px[None, :])[0], 1.0)
            c = ray * depth
            los = ray / np.linalg.norm(ray)
            m3 = np.array([minor_dir[0], minor_dir[1], 0.0])
            m3 -= (m3 @ los) * los
            m3 /= np.linalg.norm(m3)
            tilt = math.acos(min(1.0, ratio))
            for sgn in (1.0, -1.0):
                n = -los * math.cos(tilt) + sgn * m3 * math.sin(tilt)  # z toward the camera (module docstring, 4)
                T = self._with_arc_middle(n, c, arc.pixels)
                if T is not None:
                    out.append(T)
        if not out:
            return status, [], why
        return WireInitStatus.FOUND, out, ""

    def _with_arc_middle(self, n: NDArray[np.float64], c: NDArray[np.float64],
                         pixels: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The pose of normal `n`, centre `c` whose arc's middle lies where `pixels` put it on the plane."""
        d = np.column_stack([self.rig.left.normalised(pixels), np.ones(len(pixels))])
        den = d @ n
        ok = np.abs(den) > 1e-9
        if not np.any(ok):
            return None
        P = d[ok] * ((n @ c) / den[ok])[:, None]
        v = P - c
        v -= np.outer(v @ n, n)
        v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        u = v.mean(axis=0)
        if np.linalg.norm(u) < 1e-6:
            return None
        u /= np.linalg.norm(u)
        a = 0.5 * sum(self.model.end_angles)  # the arc's middle in the needle frame
        wv = np.cross(n, u)
        x = math.cos(a) * u - math.sin(a) * wv
        return frames.transform(np.column_stack([x, np.cross(n, x), n]), c)

    def _depth_search(self, T0: NDArray[np.float64], scores: tuple[WireEvidence, WireEvidence]) -> NDArray[np.float64]:
        """`T0` moved along its centre's line of sight to the depth where its projected arc collects the most
        wire score in both images (steps of `DEPTH_STEP`, over the tracker's depth range): the stereo
        disparity and the arc's size together, where the ellipse's size alone is biased by a hidden end."""
        c0 = T0[:3, 3]
        zs = np.exp(np.arange(math.log(self.tracker.depth_min), math.log(self.tracker.depth_max), DEPTH_STEP))
        q = self.model.arc_points(DEPTH_SAMPLES) @ T0[:3, :3].T  # (n, 3) about the centre
        ray = c0 / c0[2]
        p = zs[:, None, None] * ray[None, None, :] + q[None, :, :]  # (Z, n, 3)
        flat = p.reshape(-1, 3)
        if np.any(flat[:, 2] <= 0.0):
            return T0
        uvl, uvr = self.rig.project(flat)
        total = scores[0].sample(uvl).reshape(len(zs), -1).mean(axis=1) + \
            scores[1].sample(uvr).reshape(len(zs), -1).mean(axis=1)
        return frames.transform(T0[:3, :3], ray * zs[int(np.argmax(total))])

    def refine(self, images: tuple[NDArray[np.uint8], NDArray[np.uint8]],
               T0: NDArray[np.float64]) -> tuple[RefinedPose, WireObservations] | None:
        """The wire-only fit from `T0` (frozen wire and ends, re-measured, the first pass wider), and the
        wire's observations at its result; None if it fails."""
        T = T0
        ref: RefinedPose | None = None
        for k in range(MAX_REMEASURES):
            cfg = self.wire if k else dataclasses.replace(self.wire, search_px=2 * self.wire.search_px)
            obs = self.observations(images, T, cfg)
            try:
                obs.wire.freeze(T[:3, :3], T[:3, 3])
                obs.ends.freeze(T[:3, :3], T[:3, 3])
                ref = fit_pose(obs, T, sigma_px=self.pixel_sigma, max_iterations=self.tracker.max_iterations)
            except InvalidInput:
                return None
            dc = float(np.linalg.norm(ref.T_ee_needle[:3, 3] - T[:3, 3]))
            dr = float(np.linalg.norm(frames.so3_log(ref.T_ee_needle[:3, :3] @ T[:3, :3].T)))
            T = ref.T_ee_needle
            if k and dc < REMEASURE_TOLERANCE_M and dr < REMEASURE_TOLERANCE_RAD:
                break
        if ref is None:
            return None
        return ref, self.observations(images, ref.T_ee_needle, self.wire).wire

    def observations(self, images: tuple[NDArray[np.uint8], NDArray[np.uint8]], T: NDArray[np.float64],
                     cfg: WireConfig | None = None) -> WireOnly:
        """The wire's samples (no band gaps) and ends, their evidence windowed around the needle at `T`."""
        cfg = self.wire if cfg is None else cfg
        wire = wire_observations(self.rig, self.model, images, T, cfg, self.pixel_sigma, self.colour_order, False)
        return WireOnly(wire, WireEnds(self.rig, self.model, wire.evidence, cfg, self.pixel_sigma))

    def initialise(self, images: tuple[NDArray[np.uint8], NDArray[np.uint8]]) -> WireInit:
        """Find the needle in a stereo pair with no prior (module docstring)."""
        status, arc, why = self.find_arc(images[0], self.rig.left)
        if arc is None:
            return WireInit(status, detail=why)
        status, starts, why = self.candidates(arc)
        if not starts:
            return WireInit(status, detail=why)
        h, w = images[1].shape[:2]
        scores = (WireEvidence(images[0], (0, 0, w, h), self.wire, self.colour_order),
                  WireEvidence(images[1], (0, 0, w, h), self.wire, self.colour_order))
        fits: list[tuple[float, RefinedPose]] = []
        for T0 in starts:
            r = self.refine(images, self._depth_search(T0, scores))
            if r is None or not r[0].well_determined or r[0].covariance is None:
                continue
            ref, wire = r
            cost = wire.silhouette_cost(ref.T_ee_needle[:3, :3], ref.T_ee_needle[:3, 3])
            found = wire.measure(ref.T_ee_needle[:3, :3], ref.T_ee_needle[:3, 3])[1]
            m = wire.n_points
            if min(found[:m].mean(), found[m:].mean()) < MIN_FOUND_FRACTION:
                continue
            los = ref.T_ee_needle[:3, 3] / np.linalg.norm(ref.T_ee_needle[:3, 3])
            if float(ref.T_ee_needle[:3, 2] @ los) >= 0.0:  # turned through edge-on: off the convention
                continue
            fits.append((cost, ref))
        if not fits:
            return WireInit(WireInitStatus.NO_ARC, detail="no candidate fitted the wire in both images")
        fits.sort(key=lambda f: f[0])
        best = fits[0]
        rival = next((f for f in fits[1:] if not _same_pose(best[1].T_ee_needle, f[1].T_ee_needle)), None)
        if rival is not None and rival[0] - best[0] < self.tracker.ambiguity_chi2_margin:
            return WireInit(WireInitStatus.AMBIGUOUS, cost=best[0],
                            detail=f"two poses fit alike (cost {best[0]:.1f} vs {rival[0]:.1f})")
        T = best[1].T_ee_needle
        los = T[:3, 3] / np.linalg.norm(T[:3, 3])
        if abs(float(T[:3, 2] @ los)) < math.cos(math.radians(EDGE_ON_DEG)):
            return WireInit(WireInitStatus.EDGE_ON, detail="the fit settled within 10 deg of edge-on")
        return WireInit(WireInitStatus.FOUND, T, best[1].covariance, best[0])


class WireOnly:
    """The wire's samples and its ends as one observation set (`reprojection.fit_pose`'s and
    `kalman.NeedleKalmanFilter.update_pixels`' interface): no markers."""

    def __init__(self, wire: WireObservations, ends: WireEnds) -> None:
        self.wire = wire
        self.ends = ends

    @property
    def n_points(self) -> int:
        return self.wire.n_points + self.ends.n_points

    def evaluate(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                                 NDArray[np.float64]]:
        r1, J1 = self.wire.evaluate(R, c)
        r2, J2 = self.ends.evaluate(R, c)
        return np.concatenate([r1, r2], axis=0), np.concatenate([J1, J2], axis=0)

    def freeze(self, T: NDArray[np.float64]) -> None:
        self.wire.freeze(T[:3, :3], T[:3, 3])
        self.ends.freeze(T[:3, :3], T[:3, 3])


def _half_ellipse(pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, float,
                                                     NDArray[np.float64]] | None:
    """The ellipse of a half circle's image from its pixels `pts` (N, 2): the two ends (a double sweep of
    breadth-first searches over the 8-connected pixels finds the geodesically farthest pair) are the ends
    of a diameter, so (under weak perspective) their midpoint is the centre and half their difference a
    semi-diameter U; the pixel halfway along the arc is the centre plus the conjugate semi-diameter V. The
    axes are the singular values of [U V]. It holds where `cv2.fitEllipse` fails: a shallow arc near edge-on
    fits many ellipses, but its ends and middle fix this one. Returns (centre, a, b, minor axis) or None."""
    n = len(pts)
    if n < 5:
        return None
    ij = np.round(pts).astype(np.int64)
    ij -= ij.min(axis=0)
    w = int(ij[:, 0].max()) + 3
    key = (ij[:, 1] + 1) * w + ij[:, 0] + 1
    index = {int(k): i for i, k in enumerate(key)}
    rows, cols = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            nb = key + dy * w + dx
            for i, k in enumerate(nb.tolist()):
                j = index.get(k)
                if j is not None:
                    rows.append(i)
                    cols.append(j)
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import shortest_path

    g = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    d0 = shortest_path(g, unweighted=True, indices=0)
    e1 = int(np.argmax(np.where(np.isfinite(d0), d0, -1.0)))
    d1 = shortest_path(g, unweighted=True, indices=e1)
    d1 = np.where(np.isfinite(d1), d1, -1.0)
    e2 = int(np.argmax(d1))
    half = 0.5 * d1[e2]
    m = int(np.argmin(np.where(d1 >= 0.0, np.abs(d1 - half), np.inf)))
    o = 0.5 * (pts[e1] + pts[e2])
    M = np.column_stack([0.5 * (pts[e2] - pts[e1]), pts[m] - o])
    U, S, _ = np.linalg.svd(M)
    if S[0] <= 0.0:
        return None
    return o, float(S[0]), float(S[1]), U[:, 1]


def _ellipse_distance_px(ell: tuple[tuple[float, float], tuple[float, float], float],
                         pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Approximate distance [px] of `pts` (N, 2) from the ellipse `ell` (cv2.fitEllipse's form)."""
    (cx, cy), (d0, d1), ang = ell
    t = math.radians(ang)
    ct, st = math.cos(t), math.sin(t)
    x, y = pts[:, 0] - cx, pts[:, 1] - cy
    xe, ye = ct * x + st * y, -st * x + ct * y
    a, b = max(0.5 * d0, 1e-6), max(0.5 * d1, 1e-6)
    r = np.sqrt((xe / a) ** 2 + (ye / b) ** 2)
    return np.abs(r - 1.0) * min(a, b)


def _same_pose(T1: NDArray[np.float64], T2: NDArray[np.float64]) -> bool:
    dn = math.degrees(math.acos(max(-1.0, min(1.0, float(T1[:3, 2] @ T2[:3, 2])))))
    return dn < SAME_POSE_DEG and float(np.linalg.norm(T1[:3, 3] - T2[:3, 3])) < SAME_POSE_M
