"""The wire's image evidence and its residuals, for the pose fit next to the markers' (docs/estimation.md).

Three marker centroids fix the needle's centre well but its plane tilt poorly (their depth comes from a
5 mm baseline at 100-150 mm) and leave the face-on mirror ambiguity (`measurement.mirror_pose`). The
wire itself, a known-radius arc, shows the whole ellipse: its perspective foreshortening and its stereo
disparity along ~40 mm of wire set the tilt and its sign. The joint fit is `estimation.wire_fit`.

- `WireEvidence`: a soft wire score (0..1) per pixel of a window of one image around the predicted
  needle (blue-minus-red and value ramps of `config.WireConfig`, after a 3x3 box blur).
- `WireObservations`: `config.samples` points along the arc's centre line (not within the bands or at the
  wire's ends), in both images. Each is measured across the projected arc: the score profile along the
  projected normal, within +- `search_px`, is cut to the wire run nearest the sample, and the run's
  score-weighted centroid is the measured offset [px] (signed, sub-pixel; a plain distance transform of
  the mask would be flat across the ~4 px wide wire). A sample with no run, a cut run, or a run of
  implausible width (the wire under a jaw, merged with a tool) is dropped (residual and Jacobian zero:
  the truncation). Huber weights beyond `huber_k` sigma. `freeze` measures once and then holds each
  sample as a point-to-line constraint, so that iterated updates converge as on fixed points.

Frames and Jacobian conventions as in `reprojection.PoseObservations`: the pose is ``[dc, dtheta]`` in
``ee``, the residual is measured minus predicted, the Jacobian that of the prediction.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
from numpy.typing import NDArray

from estimation.camera import CameraIntrinsics, StereoRig
from estimation.config import WireConfig
from estimation.errors import InvalidInput
from estimation.needle import NeedleModel
from planner import frames

# A profile's taps above this score belong to a wire run (the ramps' midpoint).
RUN_THRESHOLD = 0.5
# A measured run narrower than 0.4x or wider than 2x the projected wire (+ 2 px for the blur and the
# anti-aliased edges) is not the free wire: a sliver beside an occluder, or the wire merged with a jaw.
MIN_WIDTH_RATIO = 0.4
MAX_WIDTH_RATIO = 2.0
WIDTH_SLACK_PX = 2.0
# Extra border of the evidence window beyond the projected arc and the search half-width [px].
WINDOW_MARGIN_PX = 4


# Blue - red is stored as uint8 with this offset (-128..127): ramps beyond that range saturate.
_D_OFFSET = 128


@functools.lru_cache(maxsize=16)
def _ramp_lut(lo: float, hi: float, offset: int) -> NDArray[np.float32]:
    """256-entry table of the 0..1 ramp from `lo` to `hi` over the values ``i - offset``."""
    x = np.arange(256, dtype=np.float64) - offset
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)


class WireEvidence:
    """The soft wire score of one image in the window ``(x0, y0, x1, y1)`` (half-open) [raw px]."""

    def __init__(self, image: NDArray[np.uint8], roi: tuple[int, int, int, int], config: WireConfig,
                 colour_order: str = "bgr") -> None:
        h, w = image.shape[:2]
        x0, y0 = max(0, int(roi[0])), max(0, int(roi[1]))
        x1, y1 = min(w, int(roi[2])), min(h, int(roi[3]))
        self.x0, self.y0 = x0, y0
        if x1 - x0 < 2 or y1 - y0 < 2:
            self.score = np.zeros((1, 1), dtype=np.float32)
            return
        # The blur averages the sensor noise (9 pixels: /3) before the ramps; being symmetric, it moves no
        # profile centroid.
        win = cv2.blur(np.ascontiguousarray(image[y0:y1, x0:x1]), (3, 3))
        c0, c1, c2 = cv2.split(win)
        b, r = (c0, c2) if colour_order == "bgr" else (c2, c0)
        value = cv2.max(cv2.max(c0, c1), c2)
        d = cv2.addWeighted(b, 1.0, r, -1.0, float(_D_OFFSET))  # blue - red + 128, saturated to 0..255
        self.score = cv2.multiply(cv2.LUT(d, _ramp_lut(config.blue_minus_red_min, config.blue_minus_red_full,
                                                       _D_OFFSET)),
                                  cv2.LUT(value, _ramp_lut(config.value_min, config.value_full, 0)))

    def sample(self, uv_raw: NDArray[np.float64]) -> NDArray[np.float32]:
        """Bilinear score at raw pixels (..., 2); 0 outside the window."""
        shape = uv_raw.shape[:-1]
        flat = uv_raw.reshape(-1, 2)
        mx = (flat[:, 0] - self.x0).astype(np.float32).reshape(1, -1)
        my = (flat[:, 1] - self.y0).astype(np.float32).reshape(1, -1)
        out = cv2.remap(self.score, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        return out.reshape(shape)


def evidence_window(camera: CameraIntrinsics, uv_ideal: NDArray[np.float64],
                    search_px: int) -> tuple[int, int, int, int]:
    """The raw-pixel window around ideal pixels `uv_ideal` (N, 2), grown by `search_px` + a margin."""
    uv = _to_raw(camera, uv_ideal)
    m = search_px + WINDOW_MARGIN_PX
    lo, hi = np.floor(uv.min(axis=0)) - m, np.ceil(uv.max(axis=0)) + m + 1
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def _to_raw(camera: CameraIntrinsics, uv_ideal: NDArray[np.float64]) -> NDArray[np.float64]:
    if not camera.is_distorted:
        return uv_ideal
    shape = uv_ideal.shape
    # distort_normalised returns raw pixels (K applied): applying K again put a calibrated (distorted)
    # camera's wire search ~fx times off, so the wire evidence was lost on every calibrated rig.
    return camera.distort_normalised(camera.normalised(uv_ideal.reshape(-1, 2))).reshape(shape)


@functools.lru_cache(maxsize=8)
def sample_angles(model: NeedleModel, n: int, margin: float, bands: bool = True) -> NDArray[np.float64]:
    """Needle-frame arc angles [rad] of the usable centre-line samples: `n` evenly spread from end to end,
    less those within `margin` [m] of an end of the wire or (if `bands`: a needle with painted markers)
    of a band."""
    a0, a1 = model.end_angles
    theta = np.linspace(a0, a1, n)
    dm = margin / model.radius
    keep = (theta >= a0 + dm) & (theta <= a1 - dm)
    for k in range(3 if bands else 0):
        b0, b1 = model.band_angles(k)
        keep &= (theta < b0 - dm) | (theta > b1 + dm)
    out = theta[keep]
    out.setflags(write=False)  # cached: shared by every frame's observations
    return out


class WireObservations:
    """The wire's centre-line samples in both images of one frame (see the module docstring).

    `evaluate` returns ``n_points = n_samples`` rows of two scalar residuals (left samples, then right),
    scaled by ``scale = pixel_sigma / sigma_px`` and the Huber weights, so that they read as image points
    of noise ``pixel_sigma``.
    """

    def __init__(self, rig: StereoRig, model: NeedleModel, evidence: tuple[WireEvidence, WireEvidence],
                 config: WireConfig, pixel_sigma: float, bands: bool = True) -> None:
        self.rig = rig
        self.config = config
        self.evidence = evidence
        self.theta = sample_angles(model, config.samples, config.band_margin, bands)  # bands: False = markerless
        t = self.theta
        self.Q = model.points_at(t)  # centre-line points in the needle frame (m, 3)
        self.D = np.stack([-np.sin(t), np.cos(t), np.zeros_like(t)], axis=1)  # unit tangents
        self.scale = pixel_sigma / config.sigma_px
        self.wire_diameter = model.wire_diameter
        self._s = np.arange(-config.search_px, config.search_px + 1, dtype=np.float64)
        self.last_used = 0  # samples measured at the last `evaluate` (both images)
        self._distorted = (rig.left.is_distorted, rig.right.is_distorted)
        self._frozen: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]] | None = None
        self._R_rl = rig.T_er_ee[:3, :3]
        self._t_rl = rig.T_er_ee[:3, 3]
        Kl, Kr = rig.left.K, rig.right.K
        m = self.n_points
        # Camera matrix entries of each row (left samples, then right): fx, skew, cx, fy, cy.
        self._f = np.vstack([np.tile([Kl[0, 0], Kl[0, 1], Kl[0, 2], Kl[1, 1], Kl[1, 2]], (m, 1)),
                             np.tile([Kr[0, 0], Kr[0, 1], Kr[0, 2], Kr[1, 1], Kr[1, 2]], (m, 1))])

    @property
    def n_points(self) -> int:
        return int(self.theta.size)

    def predict(self, R: NDArray[np.float64], c: NDArray[np.float64],
                normals: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], ...]:
        """The samples' ideal pixels (2m, 2), unit image normals (2m, 2) (`normals` if given), projected
        wire widths (2m,) [px], validity (2m,) (a tangent seen end-on has no normal) and the Jacobian
        (2m, 6) of ``n . uv`` (the normal held fixed) at the pose (R, c); left samples first, then right."""
        m = self.n_points
        q = self.Q @ R.T
        d = self.D @ R.T
        pe = q + c
        Rr, tr = self._R_rl, self._t_rl
        p = np.concatenate([pe, pe @ Rr.T + tr])
        dc = np.concatenate([d, d @ Rr.T])  # the tangent in each camera's frame
        if np.any(p[:, 2] <= 0.0):
            raise InvalidInput("pose puts the wire behind a camera: start the fit from a valid pose")
        f = self._f
        fx, sk, cx, fy, cy = f[:, 0], f[:, 1], f[:, 2], f[:, 3], f[:, 4]
        iz = 1.0 / p[:, 2]
        x, y = p[:, 0] * iz, p[:, 1] * iz
        uv = np.stack([fx * x + sk * y + cx, fy * y + cy], axis=1)
        # Image tangent d uv = Jp d p, with Jp = [[fx, s, -(fx x + s y)], [0, fy, -fy y]] / z.
        ex, ey = (dc[:, 0] - x * dc[:, 2]) * iz, (dc[:, 1] - y * dc[:, 2]) * iz
        tu, tv = fx * ex + sk * ey, fy * ey
        tn = np.hypot(tu, tv)
        good = tn > 1e-9
        inv = 1.0 / np.where(good, tn, 1.0)
        n0, n1 = (-tv * inv, tu * inv) if normals is None else (normals[:, 0], normals[:, 1])
        # d (n . uv) / d p_cam, then to ee (right rows through R_rl).
        Jn = np.stack([n0 * fx * iz, (n0 * sk + n1 * fy) * iz, -(n0 * (fx * x + sk * y) + n1 * fy * y) * iz], axis=1)
        Jn[m:] = Jn[m:] @ Rr
        J = np.empty((2 * m, 6))
        J[:, :3] = Jn
        qq = np.concatenate([q, q])
        # d p / d dtheta = -[q]x: a row a maps to q x a.
        J[:, 3] = qq[:, 1] * Jn[:, 2] - qq[:, 2] * Jn[:, 1]
        J[:, 4] = qq[:, 2] * Jn[:, 0] - qq[:, 0] * Jn[:, 2]
        J[:, 5] = qq[:, 0] * Jn[:, 1] - qq[:, 1] * Jn[:, 0]
        return uv, np.stack([n0, n1], axis=1), fx * self.wire_diameter * iz, good, J

    def freeze(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> None:
        """Measure the wire once at the pose (R, c) and keep it: later `measure` / `evaluate` calls give
        the distance of each projected sample to the line through its measured wire point along the
        frozen normal (point-to-line, as edge trackers do), smooth in the pose, so that an iterated
        update converges as on fixed points. `thaw` returns to measuring at every pose."""
        uv, nrm, width_px, good, _ = self.predict(R, c)
        off, meas = self._profile(uv, nrm, width_px)
        self._frozen = (uv + off[:, None] * nrm, nrm, meas & good)

    def thaw(self) -> None:
        self._frozen = None

    def measure(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                              NDArray[np.bool_],
                                                                              NDArray[np.float64]]:
        """Offsets (2m,) [px] (measured minus predicted, along the projected normal), which samples were
        measured (2m,), and the Jacobian (2m, 6) of the prediction (zero rows where not measured), at the
        pose (R, c); left samples first, then right. Against the frozen measurement if `freeze`d."""
        if self._frozen is not None:
            w, nrm, meas = self._frozen
            uv, _, _, _, J = self.predict(R, c, nrm)
            J[~meas] = 0.0
            return np.where(meas, np.sum(nrm * (w - uv), axis=1), 0.0), meas, J
        uv, nrm, width_px, good, J = self.predict(R, c)
        off, meas = self._profile(uv, nrm, width_px)
        meas &= good
        J[~meas] = 0.0
        return np.where(meas, off, 0.0), meas, J

    def _profile(self, uv: NDArray[np.float64], nrm: NDArray[np.float64],
                 width_px: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Offset [px] along `nrm` of the wire run nearest each ideal pixel `uv` (2m, 2; left rows, then
        right), and whether one was found (see the module docstring)."""
        s = self._s
        m = self.n_points
        pts = uv[:, None, :] + s[None, :, None] * nrm[:, None, :]  # (2m, K, 2) ideal
        P = np.empty(pts.shape[:2])
        left, right = self.rig.left, self.rig.right
        P[:m] = self.evidence[0].sample(_to_raw(left, pts[:m]) if self._distorted[0] else pts[:m])
        P[m:] = self.evidence[1].sample(_to_raw(right, pts[m:]) if self._distorted[1] else pts[m:])
        B = P > RUN_THRESHOLD
        K = s.size
        start = B.copy()
        start[:, 1:] &= ~B[:, :-1]
        rid = np.cumsum(start, axis=1)
        dist = np.where(B, np.abs(s)[None, :], np.inf)
        i0 = np.argmin(dist, axis=1)
        found = np.isfinite(dist[np.arange(uv.shape[0]), i0])
        sel = B & (rid == rid[np.arange(uv.shape[0]), i0][:, None])
        cut = sel[:, 0] | sel[:, K - 1]
        ext = sel.copy()
        ext[:, 1:] |= sel[:, :-1]
        ext[:, :-1] |= sel[:, 1:]
        w = P * ext
        width = w.sum(axis=1)
        off = (w * s[None, :]).sum(axis=1) / np.where(width > 0.0, width, 1.0)
        lo = MIN_WIDTH_RATIO * width_px
        hi = MAX_WIDTH_RATIO * width_px + WIDTH_SLACK_PX
        ok = found & ~cut & (width >= lo) & (width <= hi)
        return off, ok

    def evaluate(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                                 NDArray[np.float64]]:
        """Scaled, Huber-weighted residuals (m, 2) and their Jacobian (2m, 6) (zero for dropped samples)."""
        res, ok, J = self.measure(R, c)
        self.last_used = int(ok.sum())
        sig = self.config.sigma_px
        a = np.abs(res) / sig
        kh = self.config.huber_k
        w = np.where(a > kh, np.sqrt(kh / np.maximum(a, kh)), 1.0) * self.scale
        return (res * w).reshape(-1, 2), J * w[:, None]

    def silhouette_cost(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> float:
        """The wire's robust cost at the pose, in units of sigma^2: the Huber loss of each measured sample
        (``a^2`` up to `huber_k`, then ``2 k a - k^2``) and ``k^2`` for each sample that found no wire, so
        that two poses compare by how well their whole projected wire lies on the image's wire."""
        frozen, self._frozen = self._frozen, None
        try:
            res, ok, _ = self.measure(R, c)
        finally:
            self._frozen = frozen
        k = self.config.huber_k
        a = np.abs(res) / self.config.sigma_px
        loss = np.where(a <= k, a * a, 2.0 * k * a - k * k)
        return float(np.sum(np.where(ok, loss, k * k)))


def wire_observations(rig: StereoRig, model: NeedleModel, images: tuple[NDArray[np.uint8], NDArray[np.uint8]],
                      T_ee_needle: NDArray[np.float64], config: WireConfig, pixel_sigma: float,
                      colour_order: str = "bgr", bands: bool = True) -> WireObservations:
    """The wire's observations of one stereo pair, with its evidence computed only in a window around
    the needle's projection at `T_ee_needle` (the prediction or the starting pose)."""
    arc = frames.apply(T_ee_needle, model.arc_points(24))
    uvl, uvr = rig.project_ideal(arc)
    ev = []
    for img, cam, uv in ((images[0], rig.left, uvl), (images[1], rig.right, uvr)):
        ev.append(WireEvidence(img, evidence_window(cam, uv, config.search_px), config, colour_order))
    return WireObservations(rig, model, (ev[0], ev[1]), config, pixel_sigma, bands)
