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
                 supersample: int = 4) -> np.ndarray:
    """A grey image with the bands ray-cast in orange, anti-aliased by `supersample`^2 rays per pixel: each
    ray hits a band where its first intersection with the band's (infinite) cylinder lies within the band's
    length, which is the band's visible surface (a convex cylinder hides nothing of itself)."""
    img = blank(rig).astype(np.float64)
    cam = (rig.left, rig.right)[camera]
    T = np.eye(4) if camera == 0 else rig.T_er_ee
    K = cam.K
    for c_ee, a_ee, length, diameter in zip(centres_ee, axes_ee, bands.length_m, bands.diameter_m, strict=True):
        c = frames.apply(T, c_ee)
        a = T[:3, :3] @ (a_ee / np.linalg.norm(a_ee))
        rho = 0.5 * diameter
        # Bounding box from the projected end circles.
        u0 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        u0 /= np.linalg.norm(u0)
        v0 = np.cross(a, u0)
        th = np.linspace(0.0, 2.0 * np.pi, 180)
        rim = np.array([c + s * 0.5 * length * a + rho * (np.cos(t) * u0 + np.sin(t) * v0)
                        for s in (-1, 1) for t in th])
        uv = np.stack([K[0, 0] * rim[:, 0] / rim[:, 2] + K[0, 2], K[1, 1] * rim[:, 1] / rim[:, 2] + K[1, 2]], axis=1)
        x0, y0 = (np.floor(uv.min(axis=0)) - 2).astype(int)
        x1, y1 = (np.ceil(uv.max(axis=0)) + 3).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, img.shape[1]), min(y1, img.shape[0])
        sub = (np.arange(supersample) + 0.5) / supersample - 0.5
        U, V = np.meshgrid(np.arange(x0, x1)[:, None] + sub[None, :], np.arange(y0, y1)[:, None] + sub[None, :])
        shape = (y1 - y0, supersample, x1 - x0, supersample)
        U, V = U.reshape(shape), V.reshape(shape)
        d = np.stack([(U - K[0, 2]) / K[0, 0], (V - K[1, 2]) / K[1, 1], np.ones_like(U)], axis=-1)
        dxa, cxa = np.cross(d, a), np.cross(c, a)
        qa = np.einsum("...k,...k->...", dxa, dxa)
        qb = -2.0 * np.einsum("...k,k->...", dxa, cxa)
        qc = float(cxa @ cxa) - rho**2
        disc = qb * qb - 4.0 * qa * qc
        s = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa)
        axial = np.einsum("...k,k->...", s[..., None] * d - c, a)
        hit = (disc >= 0.0) & (s > 0.0) & (np.abs(axial) <= 0.5 * length)
        cover = hit.mean(axis=(1, 3))  # (rows, cols) fraction of the pixel's rays on the band
        patch = img[y0:y1, x0:x1]
        img[y0:y1, x0:x1] = patch * (1.0 - cover[..., None]) + np.array(ORANGE_BGR) * cover[..., None]
    return np.round(img).astype(np.uint8)
