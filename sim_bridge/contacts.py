"""Contacts of the bench (ground truth: scoring, the env's reward and the trial record).

- `jaw_needle_contacts`: the grasp's contacts, needle against each jaw blade.
- `ContactLog`: every UNPLANNED contact, fed once per control tick (`SimWorld.tick`). Planned are the grasp
  (the needle against a blade's inner face, the face toward the other blade, or against either blade while
  the jaws are commanded closed) and the assistant's hold (the needle against the assistant's grasper while
  it holds). Everything else is logged per pair of bodies: when, how many separate events, the peak net
  force. The boards and other world geoms are named by geom.

  Why "commanded closed" too: a held grasp squeezes the 0.8 mm wire 0.2 mm deep into the blades, often
  near a blade's corner, where MuJoCo's box-capsule contact normal may be a side or end face's. Measured on
  the dVRK bench's 40 grasps, the inner-face test alone logged the whole hold (> 1 s) of 13 as unplanned.

The log samples ``data.contact`` after each control tick's physics (the contacts of its last substep), so a
contact shorter than one tick (2 ms at 500 Hz) can be missed; the peak force is the peak over ticks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from sim_bridge.grasper import GRASPER_BODY, HAND_BODY
from sim_bridge.handles import BenchIds, MjHandles

# A blade-needle contact is the grasp when the needle lies on the blade's inner side: the normal from the
# blade to the needle within 45 deg of the direction to the other blade (the inner face's normal is within
# 40 deg of it up to the jaws' 80 deg opening; a tip, side or outer face is further off).
INNER_FACE_COS = math.cos(math.radians(45.0))
# Below this jaw set-point the jaws are closing on what lies between them [rad]: the blades meet the 0.8 mm
# wire at an opening of 2 atan(0.4 / d), 11.4 deg at d = 4 mm from the hinge and less further out, where
# grasps sit (7-9 mm on the bench); the approach holds the jaws wide open (>= 40 deg).
JAWS_CLOSING_BELOW_RAD = math.radians(15.0)


def jaw_needle_contacts(data: mujoco.MjData, ids: BenchIds) -> tuple[int, int]:
    """Number of active contacts between the needle and (blade a, blade b)."""
    a_id, b_id = ids.jaw_geoms
    needle = ids.needle_geoms
    n_a = n_b = 0
    for k in range(data.ncon):
        c = data.contact[k]
        g1, g2 = int(c.geom1), int(c.geom2)
        other = g2 if g1 in needle else (g1 if g2 in needle else -1)
        if other == a_id:
            n_a += 1
        elif other == b_id:
            n_b += 1
    return n_a, n_b


@dataclass(frozen=True)
class ContactPair:
    """The unplanned contacts of one pair of bodies over an episode."""

    bodies: tuple[str, str]  # body names, sorted (world geoms, e.g. the boards, by geom name)
    events: int  # separate contacts: a new one starts after at least one tick without contact
    ticks: int  # control ticks in contact
    first_s: float  # [s] sim time of the first tick in contact
    last_s: float  # [s] of the last
    peak_force_n: float  # [N] largest net contact force between the two, over the ticks
    peak_at_s: float  # [s]


@dataclass(frozen=True)
class ContactSummary:
    """Every unplanned contact of an episode (the trial record's ``unplanned_contacts``)."""

    n_events: int
    peak_force_n: float  # [N] over all pairs (0 without contacts)
    pairs: tuple[ContactPair, ...]  # in order of first contact

    def to_json(self) -> dict[str, Any]:
        return {"n_events": self.n_events, "peak_force_n": self.peak_force_n,
                "pairs": [{"bodies": list(p.bodies), "events": p.events, "ticks": p.ticks, "first_s": p.first_s,
                           "last_s": p.last_s, "peak_force_n": p.peak_force_n, "peak_at_s": p.peak_at_s}
                          for p in self.pairs]}


@dataclass
class _Tally:
    first_s: float
    last_s: float
    events: int = 1
    ticks: int = 0
    peak_force_n: float = 0.0
    peak_at_s: float = 0.0
    active: bool = field(default=False)


class ContactLog:
    """Counts the unplanned contacts, tick by tick; `holding()` says whether the assistant holds the needle,
    `jaw_setpoint()` is the PSM jaw's commanded angle [rad]."""

    def __init__(self, mj: MjHandles, ids: BenchIds, holding: Callable[[], bool],
                 jaw_setpoint: Callable[[], float]) -> None:
        m = mj.model
        self._m, self._d = m, mj.data
        self._holding = holding
        self._jaw_setpoint = jaw_setpoint
        self._needle = ids.needle_geoms
        a, b = ids.jaw_geoms
        self._other_blade = {a: b, b: a}
        bodies = {int(m.body(n).id) for n in (GRASPER_BODY, HAND_BODY) if _has_body(m, n)}
        self._assistant = frozenset(g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies)
        self._names = [m.geom(g).name if int(m.geom_bodyid[g]) == 0 else m.body(int(m.geom_bodyid[g])).name
                       for g in range(m.ngeom)]
        self._f6 = np.zeros(6)
        self._tally: dict[tuple[str, str], _Tally] = {}

    def reset(self) -> None:
        self._tally = {}

    def _planned(self, g1: int, g2: int, normal: np.ndarray) -> bool:
        """The grasp (inner blade face on the needle) or the assistant's hold (while it holds)."""
        if g1 in self._needle or g2 in self._needle:
            other = g2 if g1 in self._needle else g1
            if other in self._other_blade:
                if self._jaw_setpoint() < JAWS_CLOSING_BELOW_RAD:
                    return True
                d = self._d
                inward = d.geom_xpos[self._other_blade[other]] - d.geom_xpos[other]
                n = np.linalg.norm(inward)
                to_needle = normal if other == g1 else -normal  # MuJoCo's normal points from geom1 to geom2
                return bool(n > 0.0 and float(to_needle @ inward) / n > INNER_FACE_COS)
            if other in self._assistant:
                return bool(self._holding())
        return False

    def update(self, t: float) -> None:
        """Add this tick's contacts (sim time `t` [s]): the net force per pair of bodies, events, peaks."""
        d = self._d
        forces: dict[tuple[str, str], np.ndarray] = {}
        for k in range(d.ncon):
            c = d.contact[k]
            g1, g2 = int(c.geom1), int(c.geom2)
            frame = c.frame.reshape(3, 3)
            if self._planned(g1, g2, frame[0]):
                continue
            mujoco.mj_contactForce(self._m, d, k, self._f6)
            f_world = frame.T @ self._f6[:3]  # on geom2, from geom1
            n1, n2 = self._names[g1], self._names[g2]
            key, f = ((n1, n2), f_world) if n1 <= n2 else ((n2, n1), -f_world)
            forces[key] = forces.get(key, np.zeros(3)) + f
        for key, tally in self._tally.items():
            if key not in forces:
                tally.active = False
        for key, f in forces.items():
            tally = self._tally.get(key)
            if tally is None:
                tally = self._tally[key] = _Tally(first_s=t, last_s=t)
            elif not tally.active:
                tally.events += 1
            tally.active = True
            tally.ticks += 1
            tally.last_s = t
            mag = float(np.linalg.norm(f))
            if mag > tally.peak_force_n:
                tally.peak_force_n, tally.peak_at_s = mag, t

    def summary(self) -> ContactSummary:
        pairs = tuple(ContactPair(k, v.events, v.ticks, v.first_s, v.last_s, v.peak_force_n, v.peak_at_s)
                      for k, v in sorted(self._tally.items(), key=lambda kv: (kv[1].first_s, kv[0])))
        return ContactSummary(sum(p.events for p in pairs), max((p.peak_force_n for p in pairs), default=0.0), pairs)


def _has_body(m: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name) >= 0
