"""The suture needle: a 1/2-circle steel wire of capsules with three green marker sleeves.

Needle frame (docs/frames.md): origin at the circle centre, z along the plane normal, x toward the TAIL MARKER.
A point of the arc is named by its arc fraction from the tip, ``f`` (0 = tip, 1 = tail). The arc angle in
the needle frame is ``phi(f) = (f_tail_marker - f) * pi``: the tail marker lies on +x, the arc bulges
through +y, and the tip sits at ``phi = f_tail_marker * pi``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_bridge.config import ContactConfig, NeedleConfig
from sim_bridge.psm_mjcf import NEEDLE_BITS, contact_attrs

NEEDLE_BODY = "needle"
NEEDLE_JOINT = "needle_free"
MARKER_GEOMS = ("needle_marker_0", "needle_marker_1", "needle_marker_2")

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NeedleGeometry:
    """Arc geometry in the needle frame [m]."""

    radius: float
    wire_radius: float
    marker_fractions: tuple[float, ...]  # from the tip, increasing

    @classmethod
    def from_config(cls, cfg: NeedleConfig) -> NeedleGeometry:
        return cls(cfg.radius, 0.5 * cfg.wire_diameter, cfg.markers.arc_fractions_from_tip)

    @property
    def tail_marker_fraction(self) -> float:
        return self.marker_fractions[-1]

    @property
    def arc_length(self) -> float:
        return math.pi * self.radius

    def phi(self, fraction_from_tip: float) -> float:
        """Arc angle [rad] in the needle's x-y plane of the point at `fraction_from_tip`."""
        return (self.tail_marker_fraction - fraction_from_tip) * math.pi

    def point(self, fraction_from_tip: float) -> Array:
        """The wire's centre line at `fraction_from_tip`, in the needle frame [m]."""
        a = self.phi(fraction_from_tip)
        return np.array([self.radius * math.cos(a), self.radius * math.sin(a), 0.0])

    def tangent_toward_tip(self, fraction_from_tip: float) -> Array:
        """Unit tangent at `fraction_from_tip`, pointing toward the tip (increasing phi)."""
        a = self.phi(fraction_from_tip)
        return np.array([-math.sin(a), math.cos(a), 0.0])

    def marker_points(self) -> Array:
        """(3, 3) marker centres in the needle frame, tip-side first."""
        return np.array([self.point(f) for f in self.marker_fractions])

    def fraction_of(self, p_needle: Array) -> float:
        """Arc fraction from the tip of the arc point nearest to `p_needle` (clipped to the arc)."""
        a = math.atan2(float(p_needle[1]), float(p_needle[0]))
        lo, hi = self.phi(1.0), self.phi(0.0)
        # Bring the angle into the arc's window [lo, hi] (which may extend below 0).
        while a < lo - math.pi * 0.5:
            a += 2.0 * math.pi
        while a > hi + math.pi * 0.5:
            a -= 2.0 * math.pi
        f = self.tail_marker_fraction - a / math.pi
        return min(1.0, max(0.0, f))

    def distance_to_wire(self, p_needle: Array) -> float:
        """Distance [m] from `p_needle` to the wire's centre line."""
        f = self.fraction_of(p_needle)
        return float(np.linalg.norm(np.asarray(p_needle) - self.point(f)))


def _fmt(values: object) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(values))


def needle_body(cfg: NeedleConfig, contact: ContactConfig, geometry: NeedleGeometry) -> ET.Element:
    """The needle as a free body: `cfg.segments` capsules along the half circle and three marker sleeves."""
    from planner.frames import quat_wxyz

    T = cfg.T_world_needle
    body = ET.Element("body", name=NEEDLE_BODY, pos=_fmt(T[:3, 3]), quat=_fmt(quat_wxyz(T[:3, :3])))
    ET.SubElement(body, "freejoint", name=NEEDLE_JOINT)
    ET.SubElement(body, "site", name="needle_center", pos="0 0 0", size="0.0005", rgba="1 0 1 0", group="3")
    fractions = np.linspace(0.0, 1.0, cfg.segments + 1)
    wire_contact = contact_attrs(contact, NEEDLE_BITS)  # with the jaws and boards (and tools, if enabled)
    for k in range(cfg.segments):
        a, b = geometry.point(fractions[k]), geometry.point(fractions[k + 1])
        ET.SubElement(body, "geom", name=f"needle_wire_{k}", type="capsule", size=_fmt([geometry.wire_radius]),
                      fromto=_fmt(np.r_[a, b]), density=_fmt([cfg.density]), material="needle_steel",
                      group="0", **wire_contact)
    half = 0.5 * cfg.markers.length / cfg.radius  # half the marker's arc angle [rad]
    # Unpainted (`MarkerConfig.painted` false): group 3 is never rendered (`rendering.VISIBLE_GEOM_GROUPS`),
    # so the wire is plain steel, while the geoms' names stay for the occlusion fault and segmentation.
    look = ({"material": "needle_marker", "group": "1"} if cfg.markers.painted
            else {"group": "3", "rgba": "0 0 0 0"})
    for name, f in zip(MARKER_GEOMS, cfg.markers.arc_fractions_from_tip, strict=True):
        # A short straight sleeve, tangent to the arc at the marker point (its midpoint lies exactly on the
        # wire's centre line, so `NeedleGeometry.marker_points` is the true centre): visual only.
        a0 = geometry.phi(f)
        r = cfg.radius / math.cos(half)
        p0 = r * np.array([math.cos(a0 - half), math.sin(a0 - half), 0.0])
        p1 = r * np.array([math.cos(a0 + half), math.sin(a0 + half), 0.0])
        ET.SubElement(body, "geom", name=name, type="cylinder", size=_fmt([0.5 * cfg.markers.diameter]),
                      fromto=_fmt(np.r_[p0, p1]), contype="0", conaffinity="0", mass="0", **look)
    return body


def needle_assets(cfg: NeedleConfig) -> list[ET.Element]:
    return [
        ET.Element("material", name="needle_steel", rgba=_fmt(cfg.rgba), specular="0.6", shininess="0.6",
                   reflectance="0"),
        ET.Element("material", name="needle_marker", rgba=_fmt(cfg.markers.rgba), specular="0.1",
                   shininess="0.1", emission=_fmt([cfg.markers.emission])),
    ]
