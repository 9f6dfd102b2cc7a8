"""A synthetic tool for the tool-feedback tests (imported as `tests.estimation.tool_scene`).

The three bands of configs/psm_lnd400006.yaml as nominal FK puts them in ``ee`` for a tool ~115 mm in front
of the endoscope, its shaft pointing into the scene at ~65 deg to the view axis, the wrist pitched 0.5 rad:
``shaft_distal`` at the shaft's end, ``shaft_proximal`` 20 mm back along it, ``clevis`` 4.5 mm beyond the
distal band plus half the 9.1 mm clevis along the pitched clevis direction (so 2.2 mm off the shaft axis).
"""

from __future__ import annotations

import cv2
import numpy as np

from estimation.camera import StereoRig
from estimation.lumped_error import feature_model
from estimation.tool_bands import ToolBands, band_images
from estimation.tool_features import ToolFeatureObservations
from planner import frames

# rgba (0.95, 0.65, 0.05) in BGR, the shared design's band colour; the background grey has no saturation.
ORANGE_BGR = (13, 166, 242)
GREY_BGR = (128, 128, 128)
# The part a band is painted on (the shaft, the clevis): dark grey, as the sim's shaft; and how far it
# reaches beyond each end of the band in the renders [m] (the sim's shaft: 3.5 mm beyond shaft_distal, its
# clevis 3 mm beyond the clevis band).
PART_BGR = (33, 31, 31)
PART_M = 0.003

# The design's bands: 0.1 mm sleeves (ToolBands' default rim) on the 8.4 mm shaft and the 4.0 mm clevis.
BANDS = ToolBands(np.array([0.003, 0.003, 0.003]), np.array([0.0086, 0.0086, 0.0042]))


def tool_points(pitch: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Nominal band centres (3, 3) [m] and axes (3, 3) in ``ee``."""
    a = np.array([0.7, 0.3, 0.35])
    a /= np.linalg.norm(a)
    b = np.cross(a, [0.0, 0.0, 1.0])
    b /= np.linalg.norm(b)
    c0 = np.array([0.004, 0.002, 0.115])
    clevis = np.cos(pitch) * a + np.sin(pitch) * b
    p = np.array([c0, c0 - 0.02 * a, c0 + 0.0045 * a + 0.00455 * clevis])
    return p, np.array([a, a, clevis])


def correction(d_m: tuple[float, float, float], phi_rad: tuple[float, float, float]) -> np.ndarray:
    """A T_corr of rotation vector `phi_rad` and translation `d_m` (about the ee origin)."""
    return frames.transform(frames.so3_exp(np.array(phi_rad)), np.array(d_m))


def true_pixels(rig: StereoRig, T_corr: np.ndarray, p: np.ndarray, axes: np.ndarray | None = None,
                bands: ToolBands | None = None) -> np.ndarray:
    """Exact ideal-pixel centroids (2, n, 2) of the features under `T_corr` (with the band model if given)."""
    offsets = None
    if bands is not None and axes is not None:
        offsets = band_images(rig, frames.apply(T_corr, p), axes @ T_corr[:3, :3].T, bands).offset_px
    return feature_model(rig, T_corr, p, np.zeros(3), offsets)[0]


def observe(rig: StereoRig, T_corr: np.ndarray, p: np.ndarray, noise_px: float = 0.0,
            rng: np.random.Generator | None = None, seen: np.ndarray | None = None,
            axes: np.ndarray | None = None, bands: ToolBands | None = None) -> ToolFeatureObservations:
    """Observations of the features under `T_corr`, with Gaussian pixel noise, `seen` (2, n) views only."""
    uv = true_pixels(rig, T_corr, p, axes, bands)
    if noise_px > 0.0:
        assert rng is not None
        uv = uv + rng.normal(0.0, noise_px, uv.shape)
    s = np.ones((2, p.shape[0]), dtype=bool) if seen is None else seen
    return ToolFeatureObservations.from_pixels(uv[0], uv[1], s[0], s[1])


def draw(image: np.ndarray, uv: np.ndarray, axes_px: tuple[float, float] = (9.0, 5.0), angle_deg: float = 30.0,
         colour: tuple[int, int, int] = ORANGE_BGR) -> None:
    """Draw a filled, anti-aliased ellipse centred at `uv` [px] (sub-pixel: OpenCV's shift of 4 bits)."""
    cv2.ellipse(image, (round(uv[0] * 16), round(uv[1] * 16)), (round(axes_px[0] * 16), round(axes_px[1] * 16)),
                angle_deg, 0, 360, colour, -1, cv2.LINE_AA, 4)


def blank(rig: StereoRig) -> np.ndarray:
    w, h = rig.size
    return np.full((h, w, 3), GREY_BGR, dtype=np.uint8)


def render_bands(rig: StereoRig, camera: int, centres_ee: np.ndarray, axes_ee: np.ndarray, bands: ToolBands,
                 supersample: int = 4, part_m: float = PART_M) -> np.ndarray:
    """A grey image with the bands ray-cast in orange on their parts (dark grey), anti-aliased by
    `supersample`^2 rays per pixel: each ray takes the colour of the nearest surface it meets (`band_hits`)."""
    img = blank(rig).astype(np.float64)
    hits = band_hits(rig, camera, centres_ee, axes_ee, bands, supersample, part_m)
    if not hits:
        return img.astype(np.uint8)
    x0, y0 = min(h[0][0] for h in hits), min(h[0][1] for h in hits)
    x1, y1 = max(h[0][2] for h in hits), max(h[0][3] for h in hits)
    n = supersample
    depth = np.full(((y1 - y0) * n, (x1 - x0) * n), np.inf)
    colour = np.zeros(depth.shape, dtype=int)  # 0 background, 1 band, 2 part
    for (bx0, by0, bx1, by1), s_band, s_part in hits:
        win = np.s_[(by0 - y0) * n:(by1 - y0) * n, (bx0 - x0) * n:(bx1 - x0) * n]
        for s, label in ((s_band, 1), (s_part, 2)):
            nearer = s < depth[win]
            depth[win] = np.where(nearer, s, depth[win])
            colour[win] = np.where(nearer, label, colour[win])
    shape = (y1 - y0, n, x1 - x0, n)
    band = (colour == 1).reshape(shape).mean(axis=(1, 3))[..., None]
    part = (colour == 2).reshape(shape).mean(axis=(1, 3))[..., None]
    patch = img[y0:y1, x0:x1]
    img[y0:y1, x0:x1] = patch * (1.0 - band - part) + np.array(ORANGE_BGR) * band + np.array(PART_BGR) * part
    return np.round(img).astype(np.uint8)


def band_coverage(rig: StereoRig, camera: int, centres_ee: np.ndarray, axes_ee: np.ndarray, bands: ToolBands,
                  supersample: int = 4, part_m: float = PART_M) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per band, alone in the scene: the fraction (H, W) of each pixel's `supersample`^2 rays whose first hit
    is the band, and the fraction whose first hit is its part (`band_hits`)."""
    w, h = rig.size
    out = []
    for (x0, y0, x1, y1), s_band, s_part in band_hits(rig, camera, centres_ee, axes_ee, bands, supersample, part_m):
        shape = (y1 - y0, supersample, x1 - x0, supersample)
        band, part = np.zeros((h, w)), np.zeros((h, w))
        band[y0:y1, x0:x1] = (np.isfinite(s_band) & (s_band <= s_part)).reshape(shape).mean(axis=(1, 3))
        part[y0:y1, x0:x1] = (np.isfinite(s_part) & (s_part < s_band)).reshape(shape).mean(axis=(1, 3))
        out.append((band, part))
    return out


def band_hits(rig: StereoRig, camera: int, centres_ee: np.ndarray, axes_ee: np.ndarray, bands: ToolBands,
              supersample: int = 4, part_m: float = PART_M) -> list[tuple[tuple[int, int, int, int], np.ndarray,
                                                                           np.ndarray]]:
    """Per band, its window (x0, y0, x1, y1) [px] and, for the `supersample`^2 rays of each of its pixels
    (rows, cols at ray resolution), the ray parameter of the first hit on the band and on its part (inf:
    none), ray-cast independently of the model: the band is a sleeve (its side at radius rho, |axial| <=
    L/2, and its two end faces, rho - rim <= r <= rho) on a coaxial cylinder of radius rho - rim reaching
    `part_m` beyond each end (with its end discs)."""
    w, h = rig.size
    cam = (rig.left, rig.right)[camera]
    T = np.eye(4) if camera == 0 else rig.T_er_ee
    K = cam.K
    out = []
    for c_ee, a_ee, length, diameter, rim in zip(centres_ee, axes_ee, bands.length_m, bands.diameter_m, bands.rim_m,
                                                 strict=True):
        c = frames.apply(T, c_ee)
        a = T[:3, :3] @ (a_ee / np.linalg.norm(a_ee))
        rho, r_part, half = 0.5 * diameter, 0.5 * diameter - rim, 0.5 * length
        # Window from the projected ends of the band and of its part.
        u0 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        u0 /= np.linalg.norm(u0)
        v0 = np.cross(a, u0)
        th = np.linspace(0.0, 2.0 * np.pi, 180)
        ring = np.array([c + s * a + rho * (np.cos(t) * u0 + np.sin(t) * v0)
                         for s in (-half - part_m, -half, half, half + part_m) for t in th])
        ring = ring[ring[:, 2] > 1e-3]
        uv = np.stack([K[0, 0] * ring[:, 0] / ring[:, 2] + K[0, 2], K[1, 1] * ring[:, 1] / ring[:, 2] + K[1, 2]],
                      axis=1)
        x0, y0 = (np.floor(uv.min(axis=0)) - 2).astype(int)
        x1, y1 = (np.ceil(uv.max(axis=0)) + 3).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        sub = (np.arange(supersample) + 0.5) / supersample - 0.5
        us = (np.arange(x0, x1)[:, None] + sub[None, :]).ravel()
        vs = (np.arange(y0, y1)[:, None] + sub[None, :]).ravel()
        U, V = np.meshgrid(us, vs)
        d = np.stack([(U - K[0, 2]) / K[0, 0], (V - K[1, 2]) / K[1, 1], np.ones_like(U)], axis=-1)
        s_band, s_part = _sleeve_hits(d, c, a, rho, r_part, half, part_m)
        out.append(((int(x0), int(y0), int(x1), int(y1)), s_band, s_part))
    return out


def _sleeve_hits(d: np.ndarray, c: np.ndarray, a: np.ndarray, rho: float, r_part: float, half: float,
                 part_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameters (inf: none) of the first hits of the rays ``s d`` (..., 3) from the camera on a sleeve of
    radius `rho` and half-length `half` centred at `c` along the unit axis `a`, and on its part (radius
    `r_part`, `part_m` beyond each end, with its end discs)."""
    d_ax, c_ax = d @ a, float(c @ a)
    dxa, cxa = np.cross(d, a), np.cross(c, a)
    qa = np.einsum("...k,...k->...", dxa, dxa)
    qb = -2.0 * np.einsum("...k,k->...", dxa, cxa)

    def cylinder(radius: float) -> np.ndarray:  # the first crossing of the infinite cylinder of `radius`
        disc = qb * qb - 4.0 * qa * (float(cxa @ cxa) - radius**2)
        s = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa)
        return np.where((disc >= 0.0) & (s > 0.0), s, np.inf)

    def disc_hit(axial: float, r_lo: float, r_hi: float) -> np.ndarray:  # the plane at `axial`, r_lo..r_hi
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (axial + c_ax) / d_ax
        x = s[..., None] * d - c
        r2 = np.einsum("...k,...k->...", x, x) - axial**2
        return np.where(np.isfinite(s) & (s > 0.0) & (r2 >= r_lo**2) & (r2 <= r_hi**2), s, np.inf)

    s_side = cylinder(rho)
    s_side = np.where(np.abs(s_side * d_ax - c_ax) <= half, s_side, np.inf)
    s_band = np.minimum(s_side, np.minimum(disc_hit(-half, r_part, rho), disc_hit(half, r_part, rho)))
    s_part = cylinder(r_part)
    ax_part = np.abs(s_part * d_ax - c_ax)
    s_part = np.where((ax_part > half) & (ax_part <= half + part_m), s_part, np.inf)
    s_part = np.minimum(s_part, np.minimum(disc_hit(-half - part_m, 0.0, r_part), disc_hit(half + part_m, 0.0, r_part)))
    return s_band, s_part
