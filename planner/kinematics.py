"""`PSM`: forward kinematics and the geometric Jacobian of the dVRK PSM, in numpy.

All poses are of the tool-tip frame in the RCM base frame ``/rc`` (the dVRK's ``local/measured_cp``),
``T_rc_tip`` [m]. The Jacobian maps joint velocities to ``[v_tip; omega]``, the tip point's linear
velocity [m/s] and the tool's angular velocity [rad/s], both in ``/rc``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.checks import as_vector, readonly_array
from planner.errors import JointLimitError, RCMLimitError
from planner.mdh import link_entries
from planner.pinocchio_model import PinocchioPSM
from planner.psm_params import DEFAULT_PSM_CONFIG, JointType, PSMParams, load_psm_params


class PSM:
    """One PSM with its tool, built from `PSMParams` (the kinematic config file)."""

    def __init__(self, params: PSMParams) -> None:
        self.params = params
        self.n_joints = params.n_joints
        self.joint_names: tuple[str, ...] = tuple(j.name for j in params.joints)
        self.lower = readonly_array([j.lower for j in params.joints])
        self.upper = readonly_array([j.upper for j in params.joints])
        self.max_velocity = readonly_array([j.max_velocity for j in params.joints])
        self.max_acceleration = readonly_array([j.max_acceleration for j in params.joints])
        self.max_jerk = readonly_array([j.max_jerk for j in params.joints])
        self.q_home = params.q_home
        self.R_6_tip = params.R_6_tip
        self._prismatic = np.array([j.type is JointType.PRISMATIC for j in params.joints])
        self.insertion_index = self._find_insertion()
        # Range allowed for any Cartesian (IK) target: the joint limits tightened by the RCM rule.
        lower = self.lower.copy()
        lower[self.insertion_index] = max(lower[self.insertion_index], params.safety.min_insertion)
        self.cartesian_lower = readonly_array(lower)
        self._pinocchio: PinocchioPSM | None = None
        self._lower_list: list[float] = self.lower.tolist()
        self._upper_list: list[float] = self.upper.tolist()
        # Tool features (issue 15): the link index of each and its centre and axis in that link's frame.
        self.tool_feature_names: tuple[str, ...] = tuple(f.name for f in params.tool_features)
        self._feature_link = np.array([self.joint_names.index(f.link) for f in params.tool_features], dtype=int)
        self._feature_centre = np.array([f.centre_m for f in params.tool_features]).reshape(-1, 3)
        self._feature_axis = np.array([f.axis for f in params.tool_features]).reshape(-1, 3)

    @classmethod
    def default(cls) -> PSM:
        """The dVRK Classic PSM with the Large Needle Driver 400006 (`configs/psm_lnd400006.yaml`)."""
        return cls(load_psm_params(DEFAULT_PSM_CONFIG))

    @classmethod
    def from_config(cls, path: str | Path) -> PSM:
        return cls(load_psm_params(path))

    def _find_insertion(self) -> int:
        prismatic = np.flatnonzero(self._prismatic)
        if prismatic.size != 1:
            from planner.errors import ConfigError

            raise ConfigError("joints[].type", [j.type.value for j in self.params.joints],
                              "exactly one prismatic (insertion) joint")
        return int(prismatic[0])

    # ------------------------------------------------------------------------------------ kinematics

    def link_frames(self, q: ArrayLike) -> NDArray[np.float64]:
        """``T_rc_i`` for i = 1..n (the MDH frame after each joint), shape (n, 4, 4)."""
        qv = as_vector(q, self.n_joints, "q")
        return self._link_frames(qv)

    def _link_frames(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        frames = np.empty((self.n_joints, 4, 4))
        T = np.eye(4)
        for i, spec in enumerate(self.params.joints):
            T = T @ np.array(link_entries(spec, float(q[i]), math.sin, math.cos))
            frames[i] = T
        return frames

    def fk(self, q: ArrayLike) -> NDArray[np.float64]:
        """Tool-tip pose ``T_rc_tip`` (4x4) at joint vector `q` (n,) [rad, m]."""
        qv = as_vector(q, self.n_joints, "q")
        T = self._link_frames(qv)[-1].copy()
        T[:3, :3] = T[:3, :3] @ self.R_6_tip
        return T

    def tool_feature_points(self, q: ArrayLike) -> NDArray[np.float64]:
        """Nominal centres of the tool features (`PSMParams.tool_features`) in ``/rc`` at `q`, shape (m, 3) [m],
        in the config's order ((0, 3) when it has none)."""
        frames = self._link_frames(as_vector(q, self.n_joints, "q"))[self._feature_link]
        return np.einsum("kij,kj->ki", frames[:, :3, :3], self._feature_centre) + frames[:, :3, 3]

    def tool_feature_axes(self, q: ArrayLike) -> NDArray[np.float64]:
        """Unit axes of the tool features' bands in ``/rc`` at `q`, shape (m, 3)."""
        frames = self._link_frames(as_vector(q, self.n_joints, "q"))[self._feature_link]
        return np.einsum("kij,kj->ki", frames[:, :3, :3], self._feature_axis)

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """Geometric Jacobian (6, n): rows ``[v_tip; omega]`` in ``/rc``, per unit joint velocity."""
        qv = as_vector(q, self.n_joints, "q")
        frames = self._link_frames(qv)
        z = frames[:, :3, 2]
        lever = frames[-1, :3, 3] - frames[:, :3, 3]
        J = np.empty((6, self.n_joints))
        # Revolute: v = z x (p_tip - o_i), omega = z. Prismatic: v = z, omega = 0.
        J[:3] = np.where(self._prismatic, z.T, np.cross(z, lever).T)
        J[3:] = np.where(self._prismatic, 0.0, z.T)
        return J

    # ---------------------------------------------------------------------------------------- limits

    def check_joint_limits(self, q: ArrayLike, context: str = "", cartesian: bool = False) -> None:
        """Raise `JointLimitError` (or `RCMLimitError` for the insertion rule) if `q` is out of range.

        With ``cartesian=True`` the insertion must also satisfy the RCM rule ``min_insertion``.
        """
        self._check_limits(as_vector(q, self.n_joints, "q").tolist(), context, cartesian)

    def _check_limits(self, q: list[float], context: str, cartesian: bool) -> None:
        # Plain floats: this runs inside analytic IK, where numpy's per-call cost would dominate.
        for i, (value, lo, hi) in enumerate(zip(q, self._lower_list, self._upper_list, strict=True)):
            if not lo <= value <= hi:
                raise JointLimitError(self.joint_names[i], value, lo, hi, context)
        if cartesian:
            k = self.insertion_index
            if q[k] < self.params.safety.min_insertion:
                raise RCMLimitError("min_insertion", q[k], self.params.safety.min_insertion,
                                    "the insertion (shaft end past the RCM)")

    @property
    def pinocchio(self) -> PinocchioPSM:
        """The Pinocchio model of this PSM, built on first use from the same parameters."""
        if self._pinocchio is None:
            from planner.pinocchio_model import build_model

            self._pinocchio = build_model(self.params)
        return self._pinocchio

    def within_limits(self, q: ArrayLike) -> bool:
        qv = as_vector(q, self.n_joints, "q")
        return bool(np.all(qv >= self.lower) and np.all(qv <= self.upper))
