"""The command rules: one definition of what a joint command may be, for every path (docs/psm.md, "Command rules").

A command is a joint vector q, with its velocity qd and acceleration qdd when they are known. It is inside
the rules when, checked in this order (the first one broken is reported):

1. ``joint_limit``: every DoF inside its range from the PSM config (NaN is outside);
   ``min_insertion``: the insertion also >= the RCM rule ``safety.min_insertion`` (the dVRK's 45 mm
   SafeDistanceFromRCM; together with 1 this is ``PSM.cartesian_lower``);
2. ``rcm_cone``: the shaft within ``cone_half_angle_rad`` of the port axis (-z of /rc);
3. ``workspace``: the tool tip inside the box ``workspace_lower_rc .. workspace_upper_rc`` in /rc;
4. ``velocity``: ``|qd| <= max_velocity``; 5. ``acceleration``: ``|qdd| <= max_acceleration``.

The numbers are passed in from config: ranges and the insertion rule from the PSM config, the cone and the
box from the servo's ``SafetyConfig``, the velocity and acceleration bounds from the caller (the servo laws
use ``velocity_scale`` x the dVRK limits; planned paths the dVRK's ``move_jp`` limits, which Ruckig plans
to). A rule without its numbers (None) is not checked. The users: `servo.safety.SafetyFilter` (streamed
commands), `planner.trajectory.check_path` (every planned sample, before the path starts) and
`sim_bridge.sim_arm.SimArm` (every received command, the second line of defence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from planner.checks import readonly_array
from planner.errors import InvalidInput
from planner.kinematics import PSM
from planner.mdh import link_entries

RULES = ("joint_limit", "min_insertion", "rcm_cone", "workspace", "velocity", "acceleration")
JOINT_RULES = ("joint_limit", "min_insertion")
# Velocity and acceleration may exceed their bound by this share: Ruckig's profiles and the filter's
# clamps reach the bound exactly, up to rounding. Positions, cone and box have no slack.
RELATIVE_SLACK = 1e-9
# The batch pre-test flags samples this close to the cone or box too, then decides them with the exact
# one-sample test: np.cos may differ from math.cos by an ulp (~1e-16), and the batch FK from Pinocchio's by
# ~1e-16 m, so these margins are orders of magnitude above any disagreement.
_CONE_MARGIN = 1e-12
_WORKSPACE_MARGIN_M = 1e-9
_AXES = "xyz"



@dataclass(frozen=True)
class RuleViolation:
    """The first rule a command breaks: `quantity` = `value` outside ``[lower, upper]``; `limit` is the bound
    it crossed. `index` is the DoF (joint, velocity and acceleration rules) or the axis (workspace)."""

    rule: str
    quantity: str
    value: float
    lower: float
    upper: float
    index: int = -1

    @property
    def limit(self) -> float:
        return self.lower if not self.value >= self.lower else self.upper

    @property
    def allowed(self) -> str:
        return f"[{self.lower:.6g}, {self.upper:.6g}]"

    def __str__(self) -> str:
        return f"{self.rule}: {self.quantity} = {self.value:.6g} is beyond its limit {self.limit:.6g} " \
               f"(allowed {self.allowed})"


@dataclass(frozen=True)
class CommandLimits:
    """The rules' numbers. The first `n_arm` DoFs are the arm's joints (FK, cone and box use them); any
    further DoF (the jaw) has a range and motion limits only. Units: [rad, m, s]."""

    names: tuple[str, ...]
    lower: NDArray[np.float64]  # the DoFs' ranges from the PSM config
    upper: NDArray[np.float64]
    n_arm: int
    insertion_index: int
    min_insertion: float  # [m]
    max_velocity: NDArray[np.float64] | None = None
    max_acceleration: NDArray[np.float64] | None = None
    cone_half_angle_rad: float | None = None
    workspace_lower_rc: NDArray[np.float64] | None = None
    workspace_upper_rc: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        n = len(self.names)
        for name in ("lower", "upper", "max_velocity", "max_acceleration"):
            v = getattr(self, name)
            if v is not None and np.shape(v) != (n,):
                raise InvalidInput(f"CommandLimits.{name} must have {n} values, got shape {np.shape(v)}")
        if not (0 < self.n_arm <= n and 0 <= self.insertion_index < self.n_arm):
            raise InvalidInput(f"CommandLimits: n_arm = {self.n_arm}, insertion_index = {self.insertion_index} "
                               f"must satisfy 0 <= insertion_index < n_arm <= {n}")
        c = self.cone_half_angle_rad
        if c is not None and not 0.0 < c < math.pi / 2:
            raise InvalidInput(f"cone_half_angle_rad = {c!r}: must be in (0, pi/2)")
        lo, hi = self.workspace_lower_rc, self.workspace_upper_rc
        if (lo is None) != (hi is None):
            raise InvalidInput("workspace_lower_rc and workspace_upper_rc are given together or not at all")
        if lo is not None and hi is not None and (np.shape(lo) != (3,) or np.shape(hi) != (3,)
                                                  or not bool(np.all(np.asarray(lo) < np.asarray(hi)))):
            raise InvalidInput(f"workspace box {np.asarray(lo).tolist()} .. {np.asarray(hi).tolist()}: "
                               "two 3-vectors [m] with lower < upper on every axis")

    @classmethod
    def for_psm(cls, psm: PSM, *, include_jaw: bool = False, velocity_scale: float | None = 1.0,
                cone_half_angle_rad: float | None = None, workspace_lower_rc: ArrayLike | None = None,
                workspace_upper_rc: ArrayLike | None = None) -> CommandLimits:
        """The PSM's joints (and its jaw when `include_jaw`), with ``velocity_scale`` x its velocity limits
        (None: no velocity or acceleration rule) and the cone and box if given."""
        names, lower, upper = list(psm.joint_names), list(psm.lower), list(psm.upper)
        v, a = list(psm.max_velocity), list(psm.max_acceleration)
        if include_jaw:
            jaw = psm.params.jaw
            names.append("jaw")
            lower.append(jaw.lower)
            upper.append(jaw.upper)
            v.append(jaw.max_velocity)
            a.append(jaw.max_acceleration)
        motion = velocity_scale is not None
        return cls(
            names=tuple(names), lower=readonly_array(lower), upper=readonly_array(upper), n_arm=psm.n_joints,
            insertion_index=psm.insertion_index, min_insertion=psm.params.safety.min_insertion,
            max_velocity=readonly_array(np.array(v) * velocity_scale) if motion else None,
            max_acceleration=readonly_array(a) if motion else None, cone_half_angle_rad=cone_half_angle_rad,
            workspace_lower_rc=None if workspace_lower_rc is None else readonly_array(workspace_lower_rc),
            workspace_upper_rc=None if workspace_upper_rc is None else readonly_array(workspace_upper_rc))


def shaft_cos(q: NDArray[np.float64]) -> float:
    """Cosine of the angle between the shaft and the port axis (-z of /rc).

    For the PSM's yaw/pitch structure the shaft direction is (sin q1 cos q2, -sin q2, -cos q1 cos q2)
    (tests check it against the FK's frame-3 z axis), so the cosine is cos q1 cos q2.
    """
    return math.cos(q[0]) * math.cos(q[1])


class CommandRules:
    """Checks commands against `CommandLimits` (module docstring): one sample, or many at once."""

    def __init__(self, psm: PSM, limits: CommandLimits) -> None:
        if len(limits.names) < psm.n_joints or limits.n_arm != psm.n_joints:
            raise InvalidInput(f"CommandLimits for {limits.n_arm} arm joints; the PSM has {psm.n_joints}")
        self.psm = psm
        self.limits = limits
        lo = np.array(limits.lower)
        k = limits.insertion_index
        lo[k] = max(lo[k], limits.min_insertion)  # the same expression as PSM.cartesian_lower
        self.lower = readonly_array(lo)  # every DoF's range with the insertion rule
        self.upper = readonly_array(limits.upper)
        self.cos_cone = None if limits.cone_half_angle_rad is None else math.cos(limits.cone_half_angle_rad)
        self._ws = limits.workspace_lower_rc is not None
        self.ws_lower = limits.workspace_lower_rc
        self.ws_upper = limits.workspace_upper_rc
        self._n_arm = limits.n_arm
        pm = psm.pinocchio
        self._model, self._data, self._tip_id = pm.model, pm.data, pm.tip_frame_id

    # ------------------------------------------------------------------------------- one sample

    def tip_rc(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The tool tip's position in /rc [m] (Pinocchio FK of the arm joints)."""
        pin.framesForwardKinematics(self._model, self._data, q if q.size == self._n_arm else q[:self._n_arm])
        return self._data.oMf[self._tip_id].translation

    def position_violation(self, q: NDArray[np.float64]) -> RuleViolation | None:
        """The first position rule (1-3) that `q` breaks, or None. Hot path: one vector test when inside."""
        outside = (q < self.lower) | (q > self.upper) | np.isnan(q)
        if outside.any():
            i = int(np.argmax(outside))
            lo, hi = float(self.limits.lower[i]), float(self.upper[i])
            if lo <= q[i] < self.lower[i]:
                return RuleViolation("min_insertion", self.limits.names[i], float(q[i]), float(self.lower[i]), hi, i)
            return RuleViolation("joint_limit", self.limits.names[i], float(q[i]), lo, hi, i)
        if self.cos_cone is not None and math.cos(q[0]) * math.cos(q[1]) < self.cos_cone:  # shaft_cos, inline
            return RuleViolation("rcm_cone", "shaft angle from the port axis [rad]", math.acos(shaft_cos(q)),
                                 0.0, float(self.limits.cone_half_angle_rad or 0.0))
        if self._ws:
            p = self.tip_rc(q)
            out = (p < self.ws_lower) | (p > self.ws_upper)
            if out.any():
                k = int(np.argmax(out))
                return RuleViolation("workspace", f"tool tip {_AXES[k]} in /rc [m]", float(p[k]),
                                     float(self.ws_lower[k]), float(self.ws_upper[k]), k)  # type: ignore[index]
        return None

    def _motion_violation(self, x: NDArray[np.float64], bound: NDArray[np.float64] | None,
                          rule: str) -> RuleViolation | None:
        if bound is None:
            return None
        bad = np.flatnonzero(~(np.abs(x) <= bound * (1 + RELATIVE_SLACK)))
        if not bad.size:
            return None
        i = int(bad[0])
        return RuleViolation(rule, f"{self.limits.names[i]} {rule}", float(x[i]), -float(bound[i]), float(bound[i]), i)

    def first_violation(self, q: ArrayLike, qd: ArrayLike | None = None,
                        qdd: ArrayLike | None = None) -> RuleViolation | None:
        """The first rule the command (q, and qd, qdd when given) breaks, in the module's order; or None."""
        n = len(self.limits.names)
        qv = self._vector(q, n, "q")
        v = self.position_violation(qv)
        if v is None and qd is not None:
            v = self._motion_violation(self._vector(qd, n, "qd"), self.limits.max_velocity, "velocity")
        if v is None and qdd is not None:
            v = self._motion_violation(self._vector(qdd, n, "qdd"), self.limits.max_acceleration, "acceleration")
        return v

    @staticmethod
    def _vector(x: ArrayLike, n: int, what: str) -> NDArray[np.float64]:
        v = np.asarray(x, dtype=np.float64)
        if v.shape != (n,):
            raise InvalidInput(f"{what} must have shape ({n},), got {v.shape}")
        return v

    # ----------------------------------------------------------------------------- many samples

    def first_violation_batch(self, Q: ArrayLike, QD: ArrayLike | None = None,
                              QDD: ArrayLike | None = None) -> tuple[int, RuleViolation] | None:
        """The first row (in order) of (k, n) samples that breaks a rule, and which; or None.

        A vectorised pre-test flags every row that breaks or nearly breaks a rule; the flagged rows are then
        decided in order by `first_violation`, so the answer is exactly the one-sample test's.
        """
        Qa = np.asarray(Q, dtype=np.float64)
        n = len(self.limits.names)
        if Qa.ndim != 2 or Qa.shape[1] != n:
            raise InvalidInput(f"Q must have shape (k, {n}), got {Qa.shape}")
        flag = ((Qa < self.lower) | (Qa > self.upper) | np.isnan(Qa)).any(axis=1)
        if self.cos_cone is not None:
            flag |= ~(np.cos(Qa[:, 0]) * np.cos(Qa[:, 1]) >= self.cos_cone + _CONE_MARGIN)
        if self._ws:
            P = tip_positions_rc(self.psm, Qa[:, :self._n_arm])
            inside = (P >= self.ws_lower + _WORKSPACE_MARGIN_M) & (P <= self.ws_upper - _WORKSPACE_MARGIN_M)
            flag |= ~inside.all(axis=1)
        QDa = None if QD is None else np.asarray(QD, dtype=np.float64)
        QDDa = None if QDD is None else np.asarray(QDD, dtype=np.float64)
        for X, bound in ((QDa, self.limits.max_velocity), (QDDa, self.limits.max_acceleration)):
            if X is not None and bound is not None:
                if X.shape != Qa.shape:
                    raise InvalidInput(f"derivative samples must have shape {Qa.shape}, got {X.shape}")
                flag |= (~(np.abs(X) <= bound * (1 + RELATIVE_SLACK))).any(axis=1)
        for i in np.flatnonzero(flag).tolist():
            v = self.first_violation(Qa[i], None if QDa is None else QDa[i], None if QDDa is None else QDDa[i])
            if v is not None:
                return i, v
        return None


def tip_positions_rc(psm: PSM, Q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tool-tip positions in /rc (k, 3) [m] for joint rows `Q` (k, n): the PSM's MDH chain, vectorised.

    The tip frame has no translation from the last DH frame (``tool_tip_rotation`` is a rotation), so the
    position is the chain's. Only the batch pre-test uses it; decisions use Pinocchio (`CommandRules.tip_rc`).
    """
    k = Q.shape[0]
    T = np.broadcast_to(np.eye(4), (k, 4, 4))
    link = np.empty((k, 4, 4))
    for i, spec in enumerate(psm.params.joints):
        for r, row in enumerate(link_entries(spec, Q[:, i], np.sin, np.cos)):
            for c, e in enumerate(row):
                link[:, r, c] = e
        T = T @ link
    return T[:, :3, 3]
