"""A minimal joint trajectory for the simulator's own `move_jp` (the dVRK has its own generator too).

Synchronised quintic rest-to-rest: ``q(s) = q0 + (q1 - q0) * (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / T``,
with the shortest duration T at which every joint stays within its max velocity (peak 1.875 |dq| / T)
and max acceleration (peak 5.7735 |dq| / T^2). The planner's Ruckig trajectories are streamed through
`servo_jp` instead; this exists so CRTK ``move_jp`` works on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

PEAK_VELOCITY = 1.875  # max of ds/dt for the quintic blend, times T
PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)  # max of d2s/dt2, times T^2 (= 5.7735)
MIN_DURATION = 1e-3  # [s]


@dataclass(frozen=True)
class QuinticMove:
    q0: NDArray[np.float64]
    q1: NDArray[np.float64]
    t0: float  # [s]
    duration: float  # [s]

    @classmethod
    def plan(cls, q0: NDArray[np.float64], q1: NDArray[np.float64], t0: float, max_velocity: NDArray[np.float64],
             max_acceleration: NDArray[np.float64]) -> QuinticMove:
        dq = np.abs(q1 - q0)
        T = max(MIN_DURATION, float(np.max(PEAK_VELOCITY * dq / max_velocity)),
                float(np.max(np.sqrt(PEAK_ACCELERATION * dq / max_acceleration))))
        return cls(q0.copy(), q1.copy(), t0, T)

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def sample(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position and velocity at time `t` [s] (held at the ends)."""
        s = min(1.0, max(0.0, (t - self.t0) / self.duration))
        blend = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        dblend = 30.0 * s * s * (1.0 - s) * (1.0 - s) / self.duration
        d = self.q1 - self.q0
        return self.q0 + blend * d, dblend * d
