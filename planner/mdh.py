"""The modified-DH (Craig) link transform, written once for every numeric backend.

``T = Rx(alpha) Tx(a) Rz(theta) Tz(d)``. `link_entries` returns the 4x4 as nested rows of scalars, so
numpy (floats) and CasADi (SX/MX symbols) build their matrices from the same expression.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import Any, TypeVar

from planner.psm_params import JointSpec, JointType

S = TypeVar("S")  # a scalar type: float, casadi.SX, casadi.MX


def joint_theta_d(spec: JointSpec, q: S) -> tuple[Any, Any]:
    """``(theta, d)`` of a link for joint value `q` [rad or m]."""
    if spec.type is JointType.REVOLUTE:
        return spec.offset + q, spec.D
    return 0.0, spec.D + spec.offset + q


def link_entries(
    spec: JointSpec, q: S, sin: Callable[[Any], Any], cos: Callable[[Any], Any]
) -> list[list[Any]]:
    """Rows of the link transform ``T_{i-1}_{i}(q)`` built with the backend's `sin` and `cos`."""
    theta, d = joint_theta_d(spec, q)
    ct, st = cos(theta), sin(theta)
    # alpha is a constant of the link: use exact 0/±1 for the quarter turns so no 6e-17 noise creeps in.
    ca, sa = _cos_sin_const(spec.alpha)
    return [
        [ct, -st, 0.0, spec.a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ]


@lru_cache(maxsize=64)
def _cos_sin_const(angle: float) -> tuple[float, float]:
    quarter = angle / (math.pi / 2.0)
    k = round(quarter)
    if abs(quarter - k) < 1e-12:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[k % 4]
    return math.cos(angle), math.sin(angle)
