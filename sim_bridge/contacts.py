"""Contacts between the needle and the PSM's jaw blades (ground truth: scoring and the env's reward)."""

from __future__ import annotations

import mujoco

from sim_bridge.handles import BenchIds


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
