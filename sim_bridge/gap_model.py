"""The non-rigid reality gap of one arm: a servo that stops short, backlash, grip deflection, shaft sag and
per-episode random offsets (docs/reality-gap.md, "Presets").

The chain from the pipeline's command ``c`` (nominal joint coordinates) to the TRUE joints:

1. motor ``m = play(m, c, w)``: the joint servo stops short of the set-point by up to ``w`` (friction and
   stiction), on the side it came from. ``w`` is drawn in ``[0, servo_stop_short]`` from the episode's
   seed, and again at each reversal of the commanded direction;
2. link ``l = play(l, m, backlash / 2)``: the cable and gear dead band between motor and joint;
3. ``q_true = scale * l + offsets + sag(l) + load * grip_deflection``: the static offsets (plus this
   episode's random ones), the shaft's sag as a pivot of joints 1-2 about the RCM, and the wrist's cable
   stretch under the jaws' closing torque (``load`` in [0, 1]).

``measured_js`` reads the motor side, ``m``: the inverse of step 3 applied to the simulated joints, plus
the dead band's state ``m - l``. So FK of the measured joints differs from both the command and the true
tip. ``play(y, x, h) = clip(y, x - h, x + h)``: the output stays put until the input drags it (hysteresis
that reverses with the motion). With every part zero this is the rigid `JointGap` map.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.kinematics import PSM
from planner.psm_params import JointType
from sim_bridge.config import RealityGap
from sim_bridge.reality_gap import JointGap

Array = NDArray[np.float64]
RANDOM_OFFSET_JOINTS = 3  # the SRC's hidden error acts on joints 1-3 (yaw, pitch, insertion)
PIVOT_JOINTS = slice(0, 2)  # outer yaw and pitch swing the shaft about the RCM (docs/psm.md)


def play(y: Array, x: Array, half_width: Array) -> Array:
    """The play (backlash) operator: `y` follows `x` only once `x` leaves the band ``y +- half_width``."""
    return np.clip(y, x - half_width, x + half_width)


@dataclass(frozen=True)
class GapState:
    """One arm's reality gap at time `t` [s], every joint vector in the joint order [rad, rad, m, rad,
    rad, rad]. Logged per trial so an error can be split into its parts."""

    t: float
    q_command: Array  # the last set-point the pipeline sent
    q_motor: Array  # where the servo holds the motor: the command less the stop-short
    q_link: Array  # the joints behind the dead band, in nominal coordinates
    q_measured: Array  # what `measured_js` reports now
    q_true: Array  # the simulated (TRUE) joints now
    offsets: Array  # the static offsets plus this episode's random ones
    stop_short: Array  # command - motor
    backlash: Array  # motor - link: the dead band's state, in +-backlash / 2
    sag: Array  # the true-joint pivot that makes the shaft's sag
    grip_deflection: Array  # the true-joint deflection under the grip
    grip_load: float  # the jaws' closing torque over its limit [0, 1]

    def to_json(self) -> dict[str, Any]:
        """Plain lists (joint units rad and m, as the joints), for the trial record."""
        return {f.name: (v.tolist() if isinstance(v := getattr(self, f.name), np.ndarray) else v)
                for f in dataclasses.fields(self)}


class GapDynamics:
    """The stateful gap of one arm (see the module doc). `psm` is the nominal model; `g_rc` is gravity in
    the RCM frame [m/s^2] (the sag's direction)."""

    def __init__(self, gap: RealityGap, static: JointGap, psm: PSM, g_rc: Array) -> None:
        self.config = gap
        self._static = static
        self._psm = psm
        n = len(static.offsets)
        self._ins = [j.type for j in psm.params.joints].index(JointType.PRISMATIC)
        self._half_backlash = np.array(gap.backlash) / 2.0
        self._stop_max = np.array(gap.servo_stop_short)
        self._grip = np.array(gap.grip_deflection)
        self._random_max = np.r_[np.array(gap.random_offsets), np.zeros(n - RANDOM_OFFSET_JOINTS)]
        g = np.asarray(g_rc, dtype=np.float64)
        self._g_unit = g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.zeros(3)
        self._rng = np.random.default_rng([gap.seed])
        self.offsets = static.offsets.copy()
        self._stop_half = np.zeros(n)
        self._dir = np.zeros(n)
        self._c = np.zeros(n)
        self._m = np.zeros(n)
        self._l = np.zeros(n)
        self._sag_key, self._sag_value = b"", np.zeros(n)

    # ------------------------------------------------------------------------- state

    def reset(self, q_command: Array, episode_seed: int | None) -> None:
        """Start an episode at rest on `q_command`: the random parts are drawn from (seed, episode seed)."""
        seed = [self.config.seed] if episode_seed is None else [self.config.seed, episode_seed]
        self._rng = np.random.default_rng(seed)
        n = len(self._stop_max)
        # SRC: `2 * random() - 1` times the max per joint (utils/joint_errors_model.py).
        self.offsets = self._static.offsets + self._rng.uniform(-1.0, 1.0, n) * self._random_max
        self._stop_half = self._rng.uniform(0.0, 1.0, n) * self._stop_max
        self._dir = np.zeros(n)
        self._c = np.array(q_command, dtype=np.float64)
        self._m = self._c.copy()
        self._l = self._c.copy()

    def command(self, q_command: Array) -> None:
        """A new set-point: the motor and then the link follow it through their dead bands."""
        c = np.asarray(q_command, dtype=np.float64)
        step = np.sign(c - self._c)
        reversed_ = (step != 0.0) & (self._dir != 0.0) & (step != self._dir)
        draw = self._rng.uniform(0.0, 1.0, len(c)) * self._stop_max if reversed_.any() else None
        if draw is not None:
            self._stop_half = np.where(reversed_, draw, self._stop_half)
        self._dir = np.where(step != 0.0, step, self._dir)
        self._c = c.copy()
        self._m = play(self._m, c, self._stop_half)
        self._l = play(self._l, self._m, self._half_backlash)

    def approach(self, q_command: Array, direction: Array) -> None:
        """Arrive at `q_command` moving along the sign of `direction` per joint (for studies and tests)."""
        far = 2.0 * (self._stop_max + self._half_backlash) + 1e-3
        c = np.asarray(q_command, dtype=np.float64)
        self.command(c - np.sign(direction) * far)
        self.command(c)

    # ------------------------------------------------------------------------- maps

    def sag(self, q_link: Array) -> Array:
        """True-joint pivot [rad] of joints 1-2 that moves the tip by the shaft's sag along gravity."""
        out = np.zeros(len(q_link))
        cfg = self.config
        if cfg.shaft_sag_m == 0.0:
            return out
        key = np.asarray(q_link, dtype=np.float64).tobytes()
        if key == self._sag_key:  # the arm at rest asks every tick
            return self._sag_value.copy()
        J = self._psm.jacobian(q_link)
        shaft = J[:3, self._ins]  # the insertion column is the shaft's axis
        g_perp = self._g_unit - (self._g_unit @ shaft) * shaft  # only gravity across the shaft bends it
        depth = max(float(q_link[self._ins]), 0.0)
        delta = cfg.shaft_sag_m * (depth / cfg.shaft_sag_insertion_m) ** 2 * g_perp
        out[PIVOT_JOINTS] = np.linalg.lstsq(J[:3, PIVOT_JOINTS], delta, rcond=None)[0]
        self._sag_key, self._sag_value = key, out.copy()
        return out

    def true_joints(self, grip_load: float) -> Array:
        """The TRUE joints the servos hold at rest now [rad, m] (their targets, before feed-forward)."""
        return self._static.scales * self._l + self.offsets + self.sag(self._l) + grip_load * self._grip

    def measured(self, q_true: Array, grip_load: float) -> Array:
        """The motor-side reading of the simulated joints `q_true`: the inverse of `true_joints`, plus the
        dead band's state. The sag depends on the link itself: two fixed-point steps leave ~1e-8 rad."""
        base = np.asarray(q_true, dtype=np.float64) - grip_load * self._grip - self.offsets
        link = base / self._static.scales
        if self.config.shaft_sag_m != 0.0:
            for _ in range(2):
                link = (base - self.sag(link)) / self._static.scales
        return link + (self._m - self._l)

    def state(self, t: float, q_measured: Array, q_true: Array, grip_load: float) -> GapState:
        return GapState(t, self._c.copy(), self._m.copy(), self._l.copy(), np.array(q_measured, dtype=np.float64),
                        np.array(q_true, dtype=np.float64), self.offsets.copy(), self._c - self._m,
                        self._m - self._l, self.sag(self._l), grip_load * self._grip, float(grip_load))


def grip_load(jaw_force: float, torque_limit: float) -> float:
    """The jaws' closing torque over its limit, in [0, 1] (closing is a negative jaw torque)."""
    return 0.0 if torque_limit <= 0.0 or not math.isfinite(jaw_force) else min(max(-jaw_force / torque_limit, 0.0), 1.0)
