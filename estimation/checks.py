"""Input checks shared by the public functions of `estimation`: shapes, dtypes, finiteness, ranges.

They raise `InvalidInput` (or `InvalidImage`) naming the argument and what is allowed, so that bad data
never reaches OpenCV (whose own errors name neither) and never turns into a NaN downstream.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.errors import InvalidImage, InvalidInput

# Tolerance on |R^T R - I| and |det R - 1| for a rotation handed in by a caller. Transforms composed from
# calibrations drift by ~1e-12; 1e-6 still rejects real mistakes (a scaled or sheared matrix).
ROTATION_TOLERANCE = 1e-6


def frozen_copy(a: ArrayLike) -> NDArray[np.float64]:
    """A read-only float64 copy of `a`: the arrays held by the frozen value objects."""
    b = np.array(a, dtype=np.float64, copy=True)
    b.setflags(write=False)
    return b


def as_array(x: ArrayLike, shape: tuple[int | None, ...], name: str) -> NDArray[np.float64]:
    """Return `x` as a finite float64 array of `shape` (``None`` = any length), or raise `InvalidInput`."""
    if isinstance(x, np.ndarray) and x.dtype.kind not in "biuf":
        raise InvalidInput(f"{name} must be a real numeric array, got dtype {x.dtype}")
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric, got {type(x).__name__}") from exc
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape, strict=True)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise InvalidInput(f"{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidInput(f"{name} must be finite (no NaN or inf)")
    return a


def as_points(x: ArrayLike, dim: int, name: str, min_count: int = 1) -> NDArray[np.float64]:
    """Return `x` as a finite (N, dim) float64 array with N >= `min_count`, or raise `InvalidInput`."""
    a = as_array(x, (None, dim), name)
    if a.shape[0] < min_count:
        raise InvalidInput(f"{name} must hold at least {min_count} points, got {a.shape[0]}")
    return a


def as_transform(T: ArrayLike, name: str) -> NDArray[np.float64]:
    """Return `T` as a finite 4x4 homogeneous transform with a proper rotation, or raise `InvalidInput`."""
    M = as_array(T, (4, 4), name)
    if not np.array_equal(M[3], [0.0, 0.0, 0.0, 1.0]):
        raise InvalidInput(f"{name} must have last row [0, 0, 0, 1], got {M[3].tolist()}")
    check_rotation(M[:3, :3], name + " rotation")
    return M


def as_rotation(R: ArrayLike, name: str) -> NDArray[np.float64]:
    """Return `R` as a finite proper 3x3 rotation, or raise `InvalidInput`."""
    M = as_array(R, (3, 3), name)
    check_rotation(M, name)
    return M


def check_rotation(R: NDArray[np.float64], name: str) -> None:
    """Raise `InvalidInput` unless `R` is orthonormal with determinant +1 (to `ROTATION_TOLERANCE`)."""
    orth = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if orth > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
        raise InvalidInput(
            f"{name} is not a proper rotation (|R^T R - I| = {orth:.2e}, det = {det:.6f}; "
            f"tolerance {ROTATION_TOLERANCE:g})"
        )


def as_float(x: object, name: str, lower: float = -math.inf, upper: float = math.inf, *,
             lower_open: bool = False) -> float:
    """Return `x` as a finite float in [lower, upper] (or (lower, upper] if `lower_open`), else raise."""
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
        raise InvalidInput(f"{name} must be a real number, got {type(x).__name__}")
    v = float(x)
    low_ok = v > lower if lower_open else v >= lower
    if not math.isfinite(v) or not low_ok or v > upper:
        bracket = "(" if lower_open else "["
        raise InvalidInput(f"{name} = {v!r} is outside {bracket}{lower:g}, {upper:g}]")
    return v


def as_image(image: object, name: str, size: tuple[int, int] | None = None) -> NDArray[np.uint8]:
    """Return `image` unchanged if it is an (H, W, 3) uint8 array of (width, height) `size`, else raise."""
    if not isinstance(image, np.ndarray):
        raise InvalidImage(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise InvalidImage(f"{name} must have dtype uint8, got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise InvalidImage(f"{name} must have shape (H, W, 3), got {image.shape}")
    if size is not None and (image.shape[1], image.shape[0]) != size:
        raise InvalidImage(
            f"{name} is {image.shape[1]}x{image.shape[0]} px, but the camera model is {size[0]}x{size[1]} px"
        )
    return image
