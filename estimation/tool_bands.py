"""The image of a painted tool band: where the centroid of its visible part falls, its area and its extent.

A tool band (issue 15; configs/psm_lnd400006.yaml ``tool_features``) is a cylinder of length ``L`` and
diameter ``D`` around an axis ``a`` through its centre ``c``. A camera sees only the front half of its
surface, and the centroid of that region's image is not the projection of ``c``: seen at an angle
``alpha`` between the axis and the ray, the region is the near half of the end ellipse swept along the
projected axis, so its centroid moves along the axis by the half ellipse's mean bulge,
``(pi / 4) (D / 2) |cos alpha|``. For the 8.6 mm shaft at 60 deg that is 1.7 mm, ~11 px at 120 mm: far
beyond the 0.5 px centroid noise. The model integrates the front-facing surface instead (`band_images`):
each surface element ``dA`` with outward normal ``n`` at camera-frame point ``X`` covers
``fx fy |n . X| dA / z^3`` pixels (the perspective area of a tilted element), so the area-weighted mean of
the projected elements is the centroid of the band's image, perspective included. A uniformly painted,
diffusely lit band has a uniform saturation, so the detector's saturation-weighted centroid
(`estimation.markers`) measures the same point. Verified against a ray-cast rendering of the band
(tests/estimation/test_tool_bands.py).

A band stands ``rim_m`` proud of the part it is painted on (issue 15's design draws it 0.2 mm wider than the
shaft or clevis: a 0.1 mm sleeve), so the end face turned toward the camera shows too: the annulus between
the part's radius and the band's, minus what the part itself, continuing beyond the band, hides of it. That
sliver is ~5 % of the band's image, at its end, ~10 px from the centroid: leaving it out put the model's
centroid 0.5-0.7 px off MuJoCo's renders (measured: the side surface alone matches them to 0.01 px). The
model adds it (`_rim_images`), the part taken as a coaxial cylinder reaching past the band (the rays that
it hides enter it within sqrt(r_band^2 - r_part^2) cot(angle) ~ 1-2 mm of the face).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.camera import StereoRig
from estimation.checks import as_array, as_points
from estimation.errors import InvalidInput

# Surface samples: 48 around (7.5 deg, 0.56 mm on the 8.6 mm shaft) x 6 along (0.5 mm of a 3 mm band),
# midpoints of equal-area cells. The elements at the silhouette weigh ~0 (n . X ~ 0), so the midpoint
# rule's error is second order: < 0.05 px against the ray-cast rendering at 60-250 px blob sizes.
N_AROUND = 48
N_ALONG = 6

# The end face's annulus: 96 cells around (the visible arc's ends interpolated within a cell): the model stays
# within 0.02 px of the ray-cast rendering at 10-90 deg views, as without the face.
N_RIM_AROUND = 96

# Below this area [px^2] a band is not visible (seen exactly end-on only its rim shows).
MIN_VISIBLE_AREA_PX = 1.0

# Issue 15's design: each band is drawn 0.2 mm wider than the shaft (8.4 -> 8.6 mm) or clevis (4.0 -> 4.2 mm)
# it sits on (configs/psm_lnd400006.yaml `tool_features`; sim_bridge/psm_mjcf.py): a 0.1 mm sleeve [m].
SLEEVE_RIM_M = 0.0001


@dataclass(frozen=True, eq=False)
class ToolBands:
    """The bands' sizes, one row per feature in the feature order (planner's ``ToolFeature.length_m`` and
    ``diameter_m``): `length_m` (n,) along the axis and `diameter_m` (n,) across [m], and `rim_m` (n,) how
    far each stands proud of the part it is painted on [m] (its end faces' radial height; 0 = flush paint,
    no end face; a scalar applies to all; default `SLEEVE_RIM_M`, the design's), read-only."""

    length_m: NDArray[np.float64]
    diameter_m: NDArray[np.float64]
    rim_m: NDArray[np.float64] | float = SLEEVE_RIM_M

    def __post_init__(self) -> None:
        length = as_array(np.ravel(np.asarray(self.length_m, dtype=np.float64)), (None,), "length_m")
        diameter = as_array(np.ravel(np.asarray(self.diameter_m, dtype=np.float64)), (None,), "diameter_m")
        if length.shape != diameter.shape or length.size == 0:
            raise InvalidInput(f"length_m and diameter_m must be two (n,) arrays with n >= 1, got {length.shape} "
                               f"and {diameter.shape}")
        if np.any(length <= 0.0) or np.any(diameter <= 0.0):
            raise InvalidInput(f"band sizes must be > 0 m, got length_m {length.tolist()}, diameter_m "
                               f"{diameter.tolist()}")
        raw = np.ravel(np.asarray(self.rim_m, dtype=np.float64))
        rim = as_array(np.broadcast_to(raw, length.shape).copy() if raw.size == 1 else raw, length.shape, "rim_m")
        if np.any(rim < 0.0) or np.any(rim >= 0.5 * diameter):
            raise InvalidInput(f"rim_m must be >= 0 m and below each band's radius {(0.5 * diameter).tolist()}, got "
                               f"{rim.tolist()}")
        for name, a in (("length_m", length), ("diameter_m", diameter), ("rim_m", rim)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n(self) -> int:
        return int(self.length_m.shape[0])


@dataclass(frozen=True, eq=False)
class BandImages:
    """What each camera (index 0 = left, 1 = right) sees of each of n bands, in ideal pixels.

    Attributes:
        offset_px: (2, n, 2) centroid of the band's visible image minus the projection of its centre [px].
        area_px: (2, n) area of the band's visible image [px^2].
        extent_px: (2, n) largest distance of the band's image from that centroid [px].
        visible: (2, n) bool: the whole band is in front of the camera and shows some surface.
    """

    offset_px: NDArray[np.float64]
    area_px: NDArray[np.float64]
    extent_px: NDArray[np.float64]
    visible: NDArray[np.bool_]


# The samples' unit-circle directions and axial fractions (fixed), and the end-circle directions.
_COS = np.cos((np.arange(N_AROUND) + 0.5) * (2.0 * np.pi / N_AROUND))
_SIN = np.sin((np.arange(N_AROUND) + 0.5) * (2.0 * np.pi / N_AROUND))
_FRAC = (np.arange(N_ALONG) + 0.5) / N_ALONG - 0.5
_RIM_COS = np.cos((np.arange(N_RIM_AROUND) + 0.5) * (2.0 * np.pi / N_RIM_AROUND))
_RIM_SIN = np.sin((np.arange(N_RIM_AROUND) + 0.5) * (2.0 * np.pi / N_RIM_AROUND))
_RIM_EDGE_COS = np.cos(np.arange(N_RIM_AROUND) * (2.0 * np.pi / N_RIM_AROUND))  # the cells' ends
_RIM_EDGE_SIN = np.sin(np.arange(N_RIM_AROUND) * (2.0 * np.pi / N_RIM_AROUND))


def _unit_frames(axes: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Unit axes (n, 3) and two unit vectors (n, 3) completing right-handed orthonormal frames."""
    norm = np.sqrt(np.einsum("nk,nk->n", axes, axes))
    if np.any(norm < 1e-9):
        raise InvalidInput(f"axes_ee must be nonzero 3-vectors, got norms {norm.tolist()}")
    a = axes / norm[:, None]
    # u = a x hint, hint = x unless a is near x (then y): written out, np.cross is slow on small arrays.
    near_x = np.abs(a[:, 0]) >= 0.9
    u = np.where(near_x[:, None], np.stack([-a[:, 2], np.zeros_like(a[:, 0]), a[:, 0]], axis=1),
                 np.stack([np.zeros_like(a[:, 0]), a[:, 2], -a[:, 1]], axis=1))
    u /= np.sqrt(np.einsum("nk,nk->n", u, u))[:, None]
    v = np.stack([a[:, 1] * u[:, 2] - a[:, 2] * u[:, 1], a[:, 2] * u[:, 0] - a[:, 0] * u[:, 2],
                  a[:, 0] * u[:, 1] - a[:, 1] * u[:, 0]], axis=1)
    return a, u, v


def band_images(rig: StereoRig, centres_ee: ArrayLike, axes_ee: ArrayLike, bands: ToolBands) -> BandImages:
    """The visible image of each band (centre `centres_ee` (n, 3) [m], axis `axes_ee` (n, 3) in ``ee``,
    sizes `bands`) in both cameras: see the module docstring."""
    c = as_points(centres_ee, 3, "centres_ee")
    ax = as_points(axes_ee, 3, "axes_ee")
    n = c.shape[0]
    if ax.shape[0] != n or bands.n != n:
        raise InvalidInput(f"centres_ee, axes_ee and bands must describe the same features: {n}, {ax.shape[0]} "
                           f"and {bands.n} rows")
    a, u, v = _unit_frames(ax)
    radius = 0.5 * bands.diameter_m
    normal = _COS[None, :, None] * u[:, None, :] + _SIN[None, :, None] * v[:, None, :]  # (n, A, 3)
    rim = c[:, None, :] + radius[:, None, None] * normal  # (n, A, 3): the band's middle circle
    axial = bands.length_m[:, None, None] * a[:, None, :]  # (n, 1, 3)
    # Surface samples (n, A, L, 3), their normals, and the two end circles (n, 2, A, 3), in ee.
    pts = rim[:, :, None, :] + _FRAC[None, None, :, None] * axial[:, :, None, :]
    ends = rim[:, None, :, :] + np.array([-0.5, 0.5])[None, :, None, None] * axial[:, None, :, :]
    d_area = (2.0 * np.pi * radius / N_AROUND) * (bands.length_m / N_ALONG)  # (n,) [m^2]
    offset = np.zeros((2, n, 2))
    area = np.zeros((2, n))
    extent = np.zeros((2, n))
    visible = np.zeros((2, n), dtype=bool)
    for ci, (cam, T) in enumerate(((rig.left, None), (rig.right, rig.T_er_ee))):
        if T is None:
            P, N, E, C, A, U, V = pts, normal, ends, c, a, u, v
        else:
            R, t = T[:3, :3], T[:3, 3]
            P, N, E, C = pts @ R.T + t, normal @ R.T, ends @ R.T + t, c @ R.T + t
            A, U, V = a @ R.T, u @ R.T, v @ R.T
        K = cam.K
        zp = P[..., 2]
        in_front = np.all(zp > 0.0, axis=(1, 2)) & np.all(E[..., 2] > 0.0, axis=(1, 2))
        z = np.where(zp > 0.0, zp, 1.0)
        facing = np.maximum(-np.einsum("nak,nalk->nal", N, P), 0.0)  # |n . X| on the front half, else 0
        w = (K[0, 0] * K[1, 1] * d_area)[:, None, None] * facing / z**3  # (n, A, L) [px^2]
        uv = _pixels(K, P, z)
        w_rim, uv_rim = _rim_images(K, C, A, U, V, radius, bands)
        tot = w.sum(axis=(1, 2)) + w_rim.sum(axis=1)
        ok = in_front & (tot > MIN_VISIBLE_AREA_PX)
        safe = np.where(ok, tot, 1.0)
        centroid = (np.einsum("nal,nalk->nk", w, uv) + np.einsum("na,nak->nk", w_rim, uv_rim)) / safe[:, None]
        uv_c = _pixels(K, C, np.where(C[:, 2] > 0.0, C[:, 2], 1.0))
        far = np.linalg.norm(_pixels(K, E, np.where(E[..., 2] > 0.0, E[..., 2], 1.0)) - centroid[:, None, None, :],
                             axis=-1).max(axis=(1, 2))
        offset[ci] = np.where(ok[:, None], centroid - uv_c, 0.0)
        area[ci] = np.where(ok, tot, 0.0)
        extent[ci] = np.where(ok, far, 0.0)
        visible[ci] = ok
    return BandImages(offset, area, extent, visible)


def _rim_images(K: NDArray[np.float64], c: NDArray[np.float64], a: NDArray[np.float64], u: NDArray[np.float64],
                v: NDArray[np.float64], radius: NDArray[np.float64],
                bands: ToolBands) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Image areas (n, A) [px^2] and ideal pixels (n, A, 2) of the cells of each band's end face turned to the
    camera (centres `c`, unit axes `a` and the frames' `u`, `v` (n, 3), camera frame).

    The face at ``-sign(a . c) L / 2`` has the camera on its outer side when ``|a . c| > L / 2`` (else
    neither face does); all of it faces the camera by ``|n . X| = |a . c| - L / 2``. The rim is thin (0.1 mm
    on 2-4 mm): one ring of cells at its mid-radius ``rho``, of area ``rho rim dtheta``. A point is hidden when
    its ray to the camera passes through the part (a coaxial cylinder of radius ``r_part`` beyond the face,
    where the ray goes): across the axis, in (u, v) coordinates, the path from ``rho e(theta)`` to the
    camera's ``-(c . u, c . v)`` comes within ``r_part`` of the axis. That edge is sharp, so each cell takes
    the fraction of its arc on the visible side (the clearance, linear between the cell's two ends).
    """
    ac = np.einsum("nk,nk->n", a, c)
    half = 0.5 * bands.length_m
    facing = np.maximum(np.abs(ac) - half, 0.0)  # (n,) [m]
    face = c - (np.sign(ac) * half)[:, None] * a  # (n, 3): the centre of the face turned to the camera
    cx, cy = -np.einsum("nk,nk->n", c, u)[:, None], -np.einsum("nk,nk->n", c, v)[:, None]
    rho = (radius - 0.5 * bands.rim_m)[:, None]  # (n, 1) [m]
    # Clearance [m] at the cells' ends (n, A): the path's nearest approach to the axis, minus r_part.
    ex, ey = rho * _RIM_EDGE_COS, rho * _RIM_EDGE_SIN
    dx, dy = cx - ex, cy - ey
    s = np.clip(-(ex * dx + ey * dy) / np.maximum(dx * dx + dy * dy, 1e-30), 0.0, 1.0)
    c0 = np.hypot(ex + s * dx, ey + s * dy) - (radius - bands.rim_m)[:, None]
    c1 = np.roll(c0, -1, axis=1)  # cell k runs from end k to end k + 1
    frac = (np.maximum(c0, 0.0) + np.maximum(c1, 0.0)) / np.maximum(np.abs(c0) + np.abs(c1), 1e-30)
    P = face[:, None, :] + rho[:, :, None] * (_RIM_COS[None, :, None] * u[:, None, :]
                                              + _RIM_SIN[None, :, None] * v[:, None, :])  # (n, A, 3)
    z = np.where(P[..., 2] > 0.0, P[..., 2], 1.0)
    w = (K[0, 0] * K[1, 1] * 2.0 * np.pi / N_RIM_AROUND) * (rho[:, 0] * bands.rim_m * facing)[:, None] * frac / z**3
    return w, _pixels(K, P, z)


def _pixels(K: NDArray[np.float64], P: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ideal pixels (..., 2) of camera-frame points P (..., 3) at (safe) depths z (...)."""
    out = np.empty((*P.shape[:-1], 2))
    y = P[..., 1] / z
    out[..., 0] = K[0, 0] * (P[..., 0] / z) + K[0, 1] * y + K[0, 2]
    out[..., 1] = K[1, 1] * y + K[1, 2]
    return out
