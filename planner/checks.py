"""Input checks shared by every public planner function: shapes, finiteness, proper rotations.

They raise `InvalidInput` naming the argument, so bad data never reaches a solver or the robot.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.errors import InvalidInput

# Tolerance on |R^T R - I| and |det R - 1| for a rotation handed in by a caller. Poses composed from
# measured transforms drift by ~1e-12; 1e-6 rejects real mistakes (a scaled or sheared matrix).
ROTATION_TOLERANCE = 1e-6


def as_vector(x: ArrayLike, size: int, name: str) -> NDArray[np.float64]:
    """Return `x` as a finite float64 vector of length `size`, or raise `InvalidInput`."""
    try:
        v = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric, got {type(x).__name__}") from exc
    if v.shape != (size,):
        raise InvalidInput(f"{name} must have shape ({size},), got {v.shape}")
    if not np.isfinite(v).all():
        raise InvalidInput(f"{name} must be finite, got {v.tolist()}")
    return v


def as_transform(T: ArrayLike, name: str) -> NDArray[np.float64]:
    """Return `T` as a finite 4x4 homogeneous transform with a proper rotation, or raise `InvalidInput`."""
    try:
        M = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be numeric, got {type(T).__name__}") from exc
    if M.shape != (4, 4):
        raise InvalidInput(f"{name} must have shape (4, 4), got {M.shape}")
    if not np.isfinite(M).all():
        raise InvalidInput(f"{name} must be finite")
    if M[3, 0] != 0.0 or M[3, 1] != 0.0 or M[3, 2] != 0.0 or M[3, 3] != 1.0:
        raise InvalidInput(f"{name} must have last row [0, 0, 0, 1], got {M[3].tolist()}")
    # Scalar arithmetic: this check sits on the IK hot path, where numpy's per-call cost dominates.
    (a, b, c, _), (d, e, f, _), (g, h, i, _) = M[:3].tolist()
    orth = max(
        abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0), abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h), abs(a * c + d * f + g * i), abs(b * c + e * f + h * i),
    )
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if orth > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
        raise InvalidInput(
            f"{name} rotation is not proper (|R^T R - I| = {orth:.2e}, det = {det:.6f}; "
            f"tolerance {ROTATION_TOLERANCE:g})"
        )
    return M


def readonly_array(x: ArrayLike) -> NDArray[np.float64]:
    """A float64 copy of `x` that cannot be written: the arrays frozen value objects hand out."""
    a = np.array(x, dtype=np.float64)
    a.setflags(write=False)
    return a
