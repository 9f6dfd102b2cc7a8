"""The needle model (a circular arc with three green bands) and its 6-DoF pose from three 3-D markers.

Needle frame (docs/frames.md): origin at the circle centre, z along the plane normal, x toward the tail
marker. The arc runs from the tail end (swage, suture side) to the tip counter-clockwise about z, so the
normal's sign encodes the arc direction tail -> tip. A point at arc angle ``theta`` (measured in the
needle frame from the tail marker) is ``radius * (cos theta, sin theta, 0)``.

`estimate_pose` is the triangulate-then-fit estimate: the least-squares rigid fit of the model's three
marker points to the three triangulated markers (closed form), plus the exact circle through the three
points as a cross-check. `estimation.reprojection.refine_pose` then refines it on the images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from estimation.checks import as_array, as_float
from estimation.errors import DegenerateGeometry
from estimation.plane import Plane
from estimation.registration import absolute_orientation
from planner import frames
from planner.errors import ConfigError
from planner.schema import Float, Unit, config_dataclass, read_yaml, validate

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_NEEDLE_CONFIG = CONFIG_DIR / "needle.yaml"

# Default consistency threshold of `estimate_pose`: the RMS 3-D residual [m] of the model fit above
# which the three markers do not look like this needle. The depth of one triangulated marker has
# sigma ~ 1.5 mm at 120 mm (Z^2 sqrt(2) 0.3 px / (f b), f = 800 px, b = 5 mm), and about half of that
# noise shows in the 3-DoF residual of a 3-point fit; 3 mm is ~4 sigma.
FIT_RMS_THRESHOLD = 3e-3

# Three markers whose triangle has an inradius-to-circumradius ratio below this are called collinear: the
# plane normal is then set by noise. An arc of 180 deg with well-spread markers gives ~0.3.
MIN_TRIANGLE_ROUNDNESS = 1e-3


_ArcAngle = Annotated[Float, Unit("rad"), Field(ge=0.0, le=2.0 * math.pi)]


@config_dataclass
class NeedleModel:
    """Geometry of a circular suture needle with three marker bands (values: ``configs/needle.yaml``).

    Attributes:
        radius: arc radius, to the wire's centre line [m].
        wire_diameter: diameter of the wire [m].
        arc_span: angle the needle spans from tail end to tip end [rad] (pi for a half-circle).
        marker_arc: (tail, middle, tip) band centres as arc angles from the tail end [rad], increasing.
        band_length: arc length of each green band [m].
        band_diameter: outer diameter of each band [m]; 0 = bands painted on the wire (as thick as the
            wire, the paper's needle); sleeves over the wire (the simulator's) are thicker. It sets the
            predicted blob width, hence the area tests that flag a partly hidden or merged marker.
    """

    radius: Annotated[Float, Unit("m"), Field(gt=0.0, le=0.1)]
    wire_diameter: Annotated[Float, Unit("m"), Field(gt=0.0, le=0.01)]
    arc_span: Annotated[Float, Unit("rad"), Field(gt=0.0, le=2.0 * math.pi)]
    marker_arc: tuple[_ArcAngle, _ArcAngle, _ArcAngle]
    band_length: Annotated[Float, Unit("m"), Field(gt=0.0, le=0.05)]
    band_diameter: Annotated[Float, Unit("m"), Field(ge=0.0, le=0.01)] = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.wire_diameter < self.radius:
            raise ConfigError("wire_diameter", self.wire_diameter, f"in (0, radius = {self.radius:g}) m")
        if not 0.0 < self.band_length < self.radius * self.arc_span:
            raise ConfigError("band_length", self.band_length,
                              f"in (0, arc length = {self.radius * self.arc_span:.6g}) m")
        if self.band_diameter != 0.0 and not self.wire_diameter <= self.band_diameter < self.radius:
            raise ConfigError("band_diameter", self.band_diameter,
                              f"0 (painted on the wire) or in [wire_diameter = {self.wire_diameter:g}, "
                              f"radius = {self.radius:g}) m")
        a = self.marker_arc
        if not (0.0 <= a[0] < a[1] < a[2] <= self.arc_span):
            raise ConfigError("marker_arc", self.marker_arc,
                              f"three increasing arc angles in [0, arc_span = {self.arc_span:.6g}] rad")

    @classmethod
    def from_dict(cls, d: object, where: str = "needle") -> NeedleModel:
        """Build from a mapping with keys radius, wire_diameter, arc_span, marker_arc, band_length,
        band_diameter."""
        return validate(cls, d, where)

    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_NEEDLE_CONFIG) -> NeedleModel:
        """Load ``configs/needle.yaml`` (or another file with the same keys under ``needle:``)."""
        data = read_yaml(path, "needle config file")
        if "needle" not in data:
            raise ConfigError(f"{path}:needle", None, "a top-level 'needle' mapping")
        return cls.from_dict(data["needle"], where=f"{path}:needle")

    # ------------------------------------------------------------------------------------ geometry

    @property
    def band_width(self) -> float:
        """Diameter [m] of a band as the cameras see it: `band_diameter`, or the wire's if painted on it."""
        return self.band_diameter if self.band_diameter > 0.0 else self.wire_diameter

    @property
    def marker_angles(self) -> NDArray[np.float64]:
        """Arc angles (3,) [rad] of the markers in the needle frame (tail at 0)."""
        return np.asarray(self.marker_arc) - self.marker_arc[0]

    @property
    def marker_radius(self) -> float:
        """Distance [m] from the circle centre to the centroid of one band. A band painted on the wire,
        spanning the arc angle ``phi = band_length / radius``, has its centroid at
        ``radius * sin(phi / 2) / (phi / 2)``, inside the arc (0.03 mm, ~0.2 px at 120 mm, for a 3 mm band
        on a 12 mm needle). A sleeve (`band_diameter` > 0) is a straight tube centred on the arc (the
        simulator's, `sim_bridge.needle`): its centroid is on the arc. The image centroid of a band is the
        projection of this point, not of the arc point."""
        if self.band_diameter > 0.0:
            return self.radius
        half = 0.5 * self.band_length / self.radius
        return self.radius * math.sin(half) / half

    @property
    def marker_points(self) -> NDArray[np.float64]:
        """Marker band centroids (3, 3) [m] in the needle frame, rows tail, middle, tip (see `marker_radius`)."""
        t = self.marker_angles
        return self.marker_radius * np.stack([np.cos(t), np.sin(t), np.zeros(3)], axis=1)

    @property
    def end_angles(self) -> tuple[float, float]:
        """(tail end, tip end) arc angles [rad] in the needle frame."""
        return (-self.marker_arc[0], self.arc_span - self.marker_arc[0])

    def points_at(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Centre-line points (N, 3) [m] in the needle frame at needle-frame arc angles `theta` (N,) [rad]."""
        t = np.atleast_1d(np.asarray(theta, dtype=np.float64))
        return self.radius * np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)

    def arc_points(self, n: int = 100) -> NDArray[np.float64]:
        """`n` centre-line points (n, 3) [m] in the needle frame, from the tail end to the tip end."""
        a0, a1 = self.end_angles
        return self.points_at(np.linspace(a0, a1, n))

    def band_angles(self, marker: int) -> tuple[float, float]:
        """Needle-frame arc angles [rad] of the start and end of `marker`'s band (0 tail, 1 middle, 2 tip)."""
        half = 0.5 * self.band_length / self.radius
        c = float(self.marker_angles[marker])
        return (c - half, c + half)

    @property
    def chords(self) -> NDArray[np.float64]:
        """Chord lengths (3,) [m]: tail-middle, middle-tip, tail-tip."""
        a = self.marker_angles
        d = np.array([a[1] - a[0], a[2] - a[1], a[2] - a[0]])
        return 2.0 * self.marker_radius * np.sin(0.5 * d)

    @property
    def identity_margin(self) -> float:
        """How well the chords tell tail from tip [m]: |tail-middle chord - middle-tip chord|. Zero for a
        symmetric layout, where no geometric cue can tell the two ends apart."""
        c = self.chords
        return float(abs(c[0] - c[1]))


@dataclass(frozen=True, eq=False)
class NeedlePoseFit:
    """Result of `estimate_pose` (all in the frame of the input markers, normally ``ee``).

    Attributes:
        T_ee_needle: least-squares rigid fit of the model's markers to the measured markers.
        residuals: per-marker distance between measured and fitted marker (3,) [m].
        rms: RMS of `residuals` [m].
        consistent: ``rms <= threshold``: the three points look like this needle.
        circle_centre, circle_radius, circle_normal: the exact circle through the three points [m];
            the normal oriented so that tail -> middle -> tip turns positively about it.
    """

    T_ee_needle: NDArray[np.float64]
    residuals: NDArray[np.float64]
    rms: float
    consistent: bool
    circle_centre: NDArray[np.float64]
    circle_radius: float
    circle_normal: NDArray[np.float64]

    @property
    def centre(self) -> NDArray[np.float64]:
        """Circle centre of the fitted model [m]."""
        return self.T_ee_needle[:3, 3].copy()

    @property
    def normal(self) -> NDArray[np.float64]:
        """Plane normal of the fitted model (needle z)."""
        return self.T_ee_needle[:3, 2].copy()

    @property
    def x_axis(self) -> NDArray[np.float64]:
        """Needle x: from the centre toward the tail marker."""
        return self.T_ee_needle[:3, 0].copy()

    @property
    def plane(self) -> Plane:
        """The needle plane (for the planner's P_pl)."""
        return Plane.from_point_normal(self.T_ee_needle[:3, 3], self.T_ee_needle[:3, 2])


def circumcircle(a: NDArray[np.float64], b: NDArray[np.float64],
                 c: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
    """Centre, radius [m] and unit normal (a -> b -> c positive) of the circle through three 3-D points."""
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    nn = float(n @ n)
    # Roundness = inradius / circumradius = 4 * area^2 * 2 / (perimeter * |ab||ac||bc|) (scale-free).
    la, lb, lc = float(np.linalg.norm(c - b)), float(np.linalg.norm(ac)), float(np.linalg.norm(ab))
    if nn == 0.0 or (2.0 * nn) / ((la + lb + lc) * la * lb * lc) < MIN_TRIANGLE_ROUNDNESS:
        raise DegenerateGeometry(f"markers are (nearly) collinear: {a.tolist()}, {b.tolist()}, {c.tolist()}")
    centre = a + (float(ac @ ac) * np.cross(n, ab) + float(ab @ ab) * np.cross(ac, n)) / (2.0 * nn)
    return centre, float(np.linalg.norm(centre - a)), n / math.sqrt(nn)


def estimate_pose(markers_ee: ArrayLike, model: NeedleModel, *,
                  threshold: float = FIT_RMS_THRESHOLD) -> NeedlePoseFit:
    """Needle pose from its three triangulated markers (rows tail, middle, tip) [m] in ``ee``.

    The pose is the least-squares rigid fit (closed form, `absolute_orientation`) of the model's marker
    points to the measured ones; a fit RMS above `threshold` [m] flags the measurement as inconsistent.
    Raises `DegenerateGeometry` if the markers are collinear.
    """
    p = as_array(markers_ee, (3, 3), "markers_ee")
    thr = as_float(threshold, "threshold", 0.0, np.inf, lower_open=True)
    centre, radius, normal = circumcircle(p[0], p[1], p[2])
    T = absolute_orientation(model.marker_points, p)
    r = np.linalg.norm(p - frames.apply(T, model.marker_points), axis=1)
    rms = float(np.sqrt(np.mean(r * r)))
    return NeedlePoseFit(T, r, rms, rms <= thr, centre, radius, normal)
