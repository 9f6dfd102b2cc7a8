"""A human operator at the console (issue 13, item 5; docs/reality-gap.md, "The operator"): touches board
corners and sweeps the floor under teleoperation, as a person would, for the touch registration and the
plane scan.

The model (`HumanOperator`), per tick at the control rate:
- the hand is a critically damped second-order reach (`reach_bandwidth_hz`) toward the person's current
  goal; teleoperation streams the hand's point (plus tremor) as a tip setpoint through nominal IK;
- physiological tremor (`Tremor`) adds 8-12 Hz motion of `tremor_rms_m` per axis at the tip;
- the person SEES the true jaw end (averaged over a tremor period) and the corner with a fixed visual
  pointing error per corner (`pointing_error_m`); every `submovement_s` they look and, if the tip seems
  more than `visual_tolerance_m` off, move the goal by what they see (corrective submovements, at most
  `max_submovements`), then stop: there is no integral loop on the true tip, and what is left is the
  pointing error, the tolerance and the tremor;
- they lower the tip until they see it stop on the board (the jaws' MuJoCo contact with the floor), press
  `press_depth_m` further (contact compliance: the joints deflect against the contact), hold for the settle
  time and say "touched": the point is recorded as NOMINAL FK of the MEASURED joints at that tick.

Ground truth plays the person (where the corner and the tip are, as they see them); the recorded point
comes only from the measured joints.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from planner.errors import NeedlePickupError
from planner.frames import inverse, transform
from planner.ik import analytic_ik
from planner.kinematics import PSM
from planner.schema import Float, Int, config_dataclass
from sim_bridge.world import SimWorld

Array = NDArray[np.float64]

# Sinusoids per axis in the tremor band: stratified over the band, so its spectrum fills 8-12 Hz.
TREMOR_COMPONENTS = 12
# The person judges positions averaged over this long [s]: 2.5 periods of a 10 Hz tremor.
LOOK_WINDOW_S = 0.25
# Contact is seen when, over the last 2 look windows, the tip came down less than this fraction of what
# the hand did (the tip stops on the board while the hand moves on).
CONTACT_STALL_FRACTION = 0.3
# The person gives up on a corner after lowering the hand this far below the start without seeing contact [m].
MAX_DESCENT_M = 0.008


class OperatorError(NeedlePickupError):
    """The human operator could not do what was asked (e.g. never saw the tip reach the board)."""


@config_dataclass
class HumanOperatorConfig:
    # Physiological tremor at the tool tip: about 0.1-0.5 mm at 8-12 Hz (docs/reality-gap.md; the 8-12 Hz
    # band: Elble & Koller 1990; in microsurgery: Riviere et al. 1997, Singh & Riviere 2002). [m] RMS per axis.
    tremor_rms_m: Float = Field(0.0002, ge=0.0, le=0.002)
    tremor_low_hz: Float = Field(8.0, ge=0.5, le=50.0)
    tremor_high_hz: Float = Field(12.0, ge=0.5, le=50.0)
    # Where the person thinks the corner is, off the true one [m] (sigma per board axis, one draw per corner):
    # about half a pixel of the endoscope image at the board (~0.2 mm/px at ~110 mm, 640x480, 45 deg fovy).
    pointing_error_m: Float = Field(0.0001, ge=0.0, le=0.005)
    # The person stops correcting when the tip looks this close to the corner [m] (about half a pixel).
    visual_tolerance_m: Float = Field(0.0001, ge=0.0, le=0.005)
    # The hand's reach: a critically damped second-order system at this natural frequency [Hz] (95 %
    # of a step in ~0.4 s, a human aiming submovement; the plane scan's operator_bandwidth_hz is 1 Hz).
    reach_bandwidth_hz: Float = Field(2.0, ge=0.1, le=20.0)
    # One look-and-correct cycle [s]: ~0.2 s visual reaction (Woodworth; Meyer et al. 1988's submovements)
    # plus the ~0.3 s movement.
    submovement_s: Float = Field(0.5, ge=0.05, le=5.0)
    max_submovements: Int = Field(6, ge=0, le=50)
    # The tip is brought this far above the corner before it is lowered [m], and lowered this fast [m/s].
    approach_height_m: Float = Field(0.002, ge=0.0005, le=0.02)
    descent_speed_m_s: Float = Field(0.002, ge=0.0002, le=0.05)
    # After contact the hand pushes on this far [m]: a light press, so the tip stays on the board.
    press_depth_m: Float = Field(0.0005, ge=0.0, le=0.005)
    seed_offset: Int = Field(0, ge=0, le=2**31 - 1)  # added to the job's seed for the person's draws


@dataclass(frozen=True)
class Tremor:
    """Band-limited tremor: per axis, a sum of sinusoids (frequencies [Hz], amplitudes [m], phases [rad])."""

    freqs_hz: Array  # (3, K)
    amps_m: Array  # (3, K)
    phases: Array  # (3, K)

    @classmethod
    def from_config(cls, cfg: HumanOperatorConfig, rng: np.random.Generator) -> Tremor:
        k = TREMOR_COMPONENTS
        lo, hi = cfg.tremor_low_hz, max(cfg.tremor_high_hz, cfg.tremor_low_hz)
        freqs = lo + (np.arange(k) + rng.uniform(size=(3, k))) / k * (hi - lo)
        amps = np.full((3, k), cfg.tremor_rms_m * math.sqrt(2.0 / k))  # RMS of the sum: tremor_rms_m
        return cls(freqs, amps, rng.uniform(0.0, 2.0 * math.pi, size=(3, k)))

    def at(self, t: float) -> Array:
        """The tremor displacement (3,) [m] at time `t` [s]."""
        return np.sum(self.amps_m * np.sin(2.0 * math.pi * self.freqs_hz * t + self.phases), axis=1)


@dataclass(frozen=True)
class Touch:
    """One "touched": the recorded point (NOMINAL FK of the MEASURED joints, rc [m]), the true jaw end (ws [m])
    and the corner the person aimed at (ws [m])."""

    recorded_rc: Array
    true_ws: Array
    target_ws: Array
    submovements: int


class HumanOperator:
    """The person at the console for one calibration session (module docstring). The jaws' end touches."""

    def __init__(self, world: SimWorld, psm: PSM, cfg: HumanOperatorConfig, seed: int) -> None:
        if cfg.tremor_high_hz < cfg.tremor_low_hz:
            from planner.errors import ConfigError

            raise ConfigError("human.tremor_high_hz", cfg.tremor_high_hz, f">= tremor_low_hz ({cfg.tremor_low_hz})")
        self.world, self.psm, self.cfg = world, psm, cfg
        self.rng = np.random.default_rng([seed + cfg.seed_offset, 13])
        self.tremor = Tremor.from_config(cfg, self.rng)
        gt = world.ground_truth
        self.T_rc_ws = gt.T_rc_ws()  # the person's eye-hand mapping: where the board is, which way is down
        self.R = self.T_rc_ws[:3, :3]
        self.jaw = world.params.jaw.length
        self.R_tip = psm.fk(psm.q_home)[:3, :3]  # the home orientation: the jaws point down to the floor
        self.dt = world.period
        self.w = 2.0 * math.pi * cfg.reach_bandwidth_hz
        self._x = np.zeros(3)  # the hand's point (what teleoperation sends, before tremor) in rc [m]
        self._v = np.zeros(3)
        self._q = world.arm.measured_js().position
        self._true_z: deque[float] = deque(maxlen=self._ticks(2 * LOOK_WINDOW_S))
        self._hand_z: deque[float] = deque(maxlen=self._ticks(2 * LOOK_WINDOW_S))
        self._true_xy: deque[Array] = deque(maxlen=self._ticks(LOOK_WINDOW_S))

    # ------------------------------------------------------------------------------------ the hand

    def _ticks(self, seconds: float) -> int:
        return max(1, round(seconds / self.world.period))

    def true_jaw_end_ws(self) -> Array:
        gt = self.world.ground_truth
        return (inverse(gt.T_world_ws) @ gt.T_world_tip() @ np.array([0.0, 0.0, self.jaw, 1.0]))[:3]

    def recorded_rc(self) -> Array:
        """What the dVRK reports: NOMINAL FK of the MEASURED joints, at the jaws' end (rc [m])."""
        return (self.world.arm.measured_cp().T_rc_tip @ np.array([0.0, 0.0, self.jaw, 1.0]))[:3]

    def _tick(self, goal_rc: Array) -> None:
        """The hand moves one tick toward `goal_rc`; the tremulous setpoint is streamed; the world ticks."""
        a = self.w**2 * (goal_rc - self._x) - 2.0 * self.w * self._v
        self._v = self._v + a * self.dt
        self._x = self._x + self._v * self.dt
        p = self._x + self.R @ self.tremor.at(self.world.time)
        self._q = analytic_ik(self.psm, transform(self.R_tip, p - self.jaw * self.R_tip[:, 2]), q_ref=self._q)
        self.world.arm.servo_jp(self._q)
        self.world.tick()
        tip = self.true_jaw_end_ws()
        self._true_z.append(float(tip[2]))
        self._true_xy.append(tip[:2])
        self._hand_z.append(float((inverse(self.T_rc_ws) @ np.append(self._x, 1.0))[2]))

    def _run(self, goal_rc: Array, seconds: float) -> None:
        for _ in range(self._ticks(seconds)):
            self._tick(goal_rc)

    def _seen_xy(self) -> Array:
        return np.mean(np.array(self._true_xy), axis=0)

    def _contact_seen(self) -> bool:
        if len(self._true_z) < self._true_z.maxlen:  # type: ignore[operator]
            return False
        n = self._ticks(LOOK_WINDOW_S)
        tz, hz = np.array(self._true_z), np.array(self._hand_z)
        d_true, d_hand = tz[:n].mean() - tz[-n:].mean(), hz[:n].mean() - hz[-n:].mean()
        return d_hand > 0.0 and d_true < CONTACT_STALL_FRACTION * d_hand

    def _aim_rc(self, p_ws: Array) -> Array:
        return (self.T_rc_ws @ np.append(p_ws, 1.0))[:3]

    def _correct(self, goal_rc: Array, seen_corner_ws: Array, budget: int) -> tuple[Array, int]:
        """Look-and-correct submovements in the board plane until the tip looks within tolerance."""
        used = 0
        while used < budget:
            self._run(goal_rc, self.cfg.submovement_s)
            err = seen_corner_ws[:2] - self._seen_xy()
            if float(np.linalg.norm(err)) <= self.cfg.visual_tolerance_m:
                break
            goal_rc = goal_rc + self.R @ np.array([err[0], err[1], 0.0])
            used += 1
        return goal_rc, used

    # ------------------------------------------------------------------------------------ tasks

    def bring_over(self, p_ws: Array, settle_s: float) -> None:
        """The coarse move: the tool over `p_ws` [m] at the approach height (a point-to-point move)."""
        arm = self.world.arm
        above = self._aim_rc(p_ws + np.array([0.0, 0.0, self.cfg.approach_height_m]))
        q = analytic_ik(self.psm, transform(self.R_tip, above - self.jaw * self.R_tip[:, 2]),
                        q_ref=arm.measured_js().position)
        arm.move_jp(q)
        while arm.is_busy():
            self.world.tick()
        self.world.run_for(settle_s)
        self._q, self._x, self._v = q, above, np.zeros(3)
        self._true_z.clear()
        self._hand_z.clear()
        self._true_xy.clear()

    def press_on(self, p_ws: Array, settle_s: float) -> tuple[Array, Array, int]:
        """Over the seen corner, lower the tip until it is seen on the board, press on, correct in contact;
        returns (the hand's goal in rc, the seen corner in ws, submovements used)."""
        cfg = self.cfg
        seen = p_ws + np.r_[self.rng.normal(0.0, cfg.pointing_error_m, 2), 0.0]
        goal = self._x.copy()
        goal, used = self._correct(goal, seen, cfg.max_submovements)
        down = -self.R[:, 2]
        step = cfg.descent_speed_m_s * self.dt
        descended = 0.0
        while not self._contact_seen():
            if descended > cfg.approach_height_m + MAX_DESCENT_M:
                raise OperatorError(f"no contact seen after lowering the tip {descended * 1e3:.1f} mm toward the "
                                    f"corner at ws {np.round(p_ws * 1e3, 2).tolist()} mm")
            goal = goal + step * down
            descended += step
            self._tick(goal)
        goal = self._x + cfg.press_depth_m * down  # press on from where the hand is
        goal, more = self._correct(goal, seen, cfg.max_submovements - used)  # slide onto it in contact
        self._run(goal, settle_s)  # hold still, then say "touched"
        return goal, seen, used + more

    def touch(self, p_ws: Array, settle_s: float) -> Touch:
        """Touch the board corner `p_ws` (ws [m], on the floor) with the jaws' end; lift off after."""
        self.bring_over(p_ws, settle_s)
        goal, _, used = self.press_on(p_ws, settle_s)
        out = Touch(self.recorded_rc(), self.true_jaw_end_ws(), p_ws.copy(), used)
        self._run(goal - self.cfg.approach_height_m * (-self.R[:, 2]), self.cfg.submovement_s)  # lift off
        return out

    def sweep(self, points_ws: Array, settle_s: float) -> tuple[Array, Array]:
        """Slide the jaws' end along `points_ws` (n, 2) [m] on the floor, one point per tick, pressed on the
        board after a touch at the first; returns (recorded rc points (n, 3), true jaw-end heights (n,))."""
        start = np.r_[points_ws[0], 0.0]
        self.bring_over(start, settle_s)
        goal0, _, _ = self.press_on(start, settle_s)
        recorded, true_z = np.empty((len(points_ws), 3)), np.empty(len(points_ws))
        for k, xy in enumerate(points_ws):
            # The hand moves by the path in the board plane from where it pressed: no look, no correction
            # (the board holds the tip on the plane).
            self._tick(goal0 + self.R @ np.r_[xy - points_ws[0], 0.0])
            recorded[k] = self.recorded_rc()
            true_z[k] = self._true_z[-1]
        self._run(goal0 + self.cfg.approach_height_m * self.R[:, 2], self.cfg.submovement_s)
        return recorded, true_z
