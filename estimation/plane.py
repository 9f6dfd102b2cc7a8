"""A plane in 3-D, ``n . p + d = 0`` with unit normal n, and its total-least-squares fit to points.

Used for the paper's plane-scan check of the registration (eq. (6)) and for the needle plane on which
the planner picks its target point P_pl.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimation.checks import as_array, as_points
from estimation.errors import DegenerateGeometry, InvalidInput

# Relative size of the second singular value of centred points below which they are called collinear
# (no unique plane): 1e-9 of the spread is far below any measurement noise of interest (1e-9 * 20 mm).
COLLINEAR_RATIO = 1e-9


@dataclass(frozen=True, eq=False)
class Plane:
    """The plane ``normal . p + offset = 0``: `normal` unit (3,), `offset` [m]; in the frame of its points."""

    normal: NDArray[np.float64]
    offset: float

    def __post_init__(self) -> None:
        n = as_array(self.normal, (3,), "normal")
        norm = float(np.linalg.norm(n))
        if abs(norm - 1.0) > 1e-9:
            raise InvalidInput(f"plane normal must have unit length, got |n| = {norm:.12g}")
        n = n.copy()
        n.setflags(write=False)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "offset", float(self.offset))

    @classmethod
    def from_point_normal(cls, point: ArrayLike, normal: ArrayLike) -> Plane:
        """The plane through `point` [m] with the (not necessarily unit) `normal`."""
        p = as_array(point, (3,), "point")
        n = as_array(normal, (3,), "normal")
        norm = float(np.linalg.norm(n))
        if norm == 0.0:
            raise InvalidInput("normal must be nonzero")
        n = n / norm
        return cls(n, -float(n @ p))

    @property
    def point(self) -> NDArray[np.float64]:
        """The point of the plane closest to the origin [m]."""
        return -self.offset * self.normal

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distances (N,) [m] of `points` (N, 3), positive on the side the normal points to."""
        p = as_points(points, 3, "points")
        return p @ self.normal + self.offset

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """Orthogonal projections (N, 3) [m] of `points` (N, 3) onto the plane."""
        p = as_points(points, 3, "points")
        return p - np.outer(p @ self.normal + self.offset, self.normal)

    def transformed(self, T_a_b: NDArray[np.float64]) -> Plane:
        """This plane (given in frame b) expressed in frame a."""
        n_a = T_a_b[:3, :3] @ self.normal
        return Plane.from_point_normal(T_a_b[:3, :3] @ self.point + T_a_b[:3, 3], n_a)


def fit_plane(points: ArrayLike) -> Plane:
    """Total-least-squares plane of `points` (N >= 3, 3) [m]: through the centroid, normal along the
    direction of least spread. The normal's sign is chosen so that ``normal[argmax |normal|] > 0``."""
    p = as_points(points, 3, "points", min_count=3)
    c = p.mean(axis=0)
    _, s, Vt = np.linalg.svd(p - c, full_matrices=False)
    if s[1] <= COLLINEAR_RATIO * max(s[0], np.finfo(float).tiny):
        raise DegenerateGeometry(f"points are collinear (singular values {s.tolist()}): no unique plane")
    n = Vt[2]
    if n[int(np.argmax(np.abs(n)))] < 0.0:
        n = -n
    return Plane(n / np.linalg.norm(n), -float(n @ c) / float(np.linalg.norm(n)))
