"""Constant-velocity Kalman filter on the needle pose (filterpy), with gating, coasting and LOST.

State (12): ``[c (3), dtheta (3), v (3), w (3)]`` in ``ee``: circle centre [m], a small rotation [rad]
about the centre relative to a reference rotation ``R_ref`` (``R = exp(dtheta) R_ref``), centre velocity
[m/s] and angular velocity [rad/s]. After every step the rotation error is folded into ``R_ref`` and
reset to zero (a multiplicative / error-state filter), so the filter stays linear and exact for the
rotation as long as one frame's rotation is small.

Process model: white-noise acceleration (Bar-Shalom's "discretised continuous white noise acceleration"
model, `estimation.state.constant_velocity_model`, which `NeedleEstimate.predicted_to` shares), spectral
densities `accel_psd` [m^2/s^3] and `angular_accel_psd` [rad^2/s^3] from the config.
Two measurement updates:

- `update_pixels` (what the pipeline uses): the marker centroids themselves, by an iterated extended
  Kalman update (Gauss-Newton on prior + reprojection error, Bell & Cathey 1993). The prior keeps the
  weakly observed directions (the tilt of a needle facing the camera, its depth) where the images say
  little, so they average over frames instead of jumping to whichever local optimum one frame prefers;
  any number of points >= 2 can be fused (one marker in stereo, or a marker per camera).
- `update` : a 6-D pose ``[c, dtheta]`` with its covariance (e.g. a `PoseMeasurement`), linear.

Both are gated by the squared Mahalanobis distance of the innovation at the prior against the
chi-square quantile of `gate_probability` (6 dof for a pose, 2 n for n image points). `predict` uses
filterpy's `KalmanFilter`, the pose update filterpy's `update`; the iterated update sets the same
filterpy state.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray
from scipy.stats import chi2

from estimation.checks import as_array, as_float, as_transform
from estimation.config import FilterConfig
from estimation.errors import InvalidInput, TimestampError
from estimation.reprojection import PoseObservations
from estimation.state import ProcessNoise, TrackStatus, constant_velocity_model
from planner import frames

_H = np.hstack([np.eye(6), np.zeros((6, 6))])

# Iterated update: stop when an iteration changes the state by < 0.1 um / 1 urad (far below one frame's
# noise); 5 iterations are a cap, 2-3 are usual.
_IEKF_TOLERANCE = 1e-7
_IEKF_MAX_ITERATIONS = 5


class NeedleKalmanFilter:
    """The needle-pose filter. Call `predict` with each frame's timestamp, then `update` if there is a
    measurement; `status` says TRACKING / COASTING / LOST."""

    def __init__(self, config: FilterConfig) -> None:
        self.config = config
        self._kf = KalmanFilter(dim_x=12, dim_z=6)
        self._kf.H = _H.copy()
        self._R_ref = np.eye(3)
        self._t: float | None = None
        self._t_last_update: float | None = None
        self._updated_now = False
        self.gate_threshold = float(chi2.ppf(config.gate_probability, 6))
        self.process_noise = ProcessNoise(config.accel_psd, config.angular_accel_psd)
        self._gate_cache: dict[int, float] = {}

    # ------------------------------------------------------------------------------------------ state

    @property
    def initialised(self) -> bool:
        return self._t is not None

    @property
    def time(self) -> float | None:
        """Time [s] the state refers to (the last `predict` or `initialise`)."""
        return self._t

    @property
    def pose(self) -> NDArray[np.float64]:
        """``T_ee_needle`` of the current state."""
        self._require()
        x = self._kf.x[:, 0]
        return frames.transform(frames.so3_exp(x[3:6]) @ self._R_ref, x[:3])

    @property
    def last_update_time(self) -> float | None:
        """Time [s] of the last accepted update (or of `initialise`); None before initialisation."""
        return self._t_last_update

    @property
    def velocity(self) -> NDArray[np.float64]:
        """Centre velocity in ``ee`` [m/s]."""
        self._require()
        return self._kf.x[6:9, 0].copy()

    @property
    def angular_velocity(self) -> NDArray[np.float64]:
        """Angular velocity in ``ee`` [rad/s]."""
        self._require()
        return self._kf.x[9:12, 0].copy()

    @property
    def covariance(self) -> NDArray[np.float64]:
        """Full 12x12 state covariance (order c, dtheta, v, w) [SI]."""
        self._require()
        return self._kf.P.copy()

    @property
    def pose_covariance(self) -> NDArray[np.float64]:
        """6x6 covariance of ``[dc, dtheta]`` in ``ee`` [m^2, rad^2]."""
        self._require()
        return self._kf.P[:6, :6].copy()

    def status(self) -> TrackStatus:
        """TRACKING if the last `update` at the current time was accepted; COASTING while the last accepted
        update is less than `lost_timeout` old; LOST before initialisation and after the timeout."""
        if self._t is None or self._t_last_update is None:
            return TrackStatus.LOST
        if self._updated_now:
            return TrackStatus.TRACKING
        if self._t - self._t_last_update >= self.config.lost_timeout:
            return TrackStatus.LOST
        return TrackStatus.COASTING

    def _require(self) -> None:
        if self._t is None:
            raise InvalidInput("the needle filter is not initialised (status LOST): call initialise() first")

    # ------------------------------------------------------------------------------------------ steps

    def snapshot(self) -> tuple[object, ...]:
        """The filter's whole state, for `restore` (e.g. to undo an update that turned out inconsistent)."""
        return (self._kf.x.copy(), self._kf.P.copy(), self._R_ref.copy(), self._t, self._t_last_update,
                self._updated_now)

    def restore(self, snap: tuple[object, ...]) -> None:
        """Return to a `snapshot`."""
        x, P, R_ref, t, t_last, now = snap
        self._kf.x, self._kf.P = np.array(x), np.array(P)
        self._R_ref = np.array(R_ref)
        self._t, self._t_last_update, self._updated_now = t, t_last, bool(now)  # type: ignore[assignment]

    def initialise(self, t: float, T_ee_needle: NDArray[np.float64], covariance: NDArray[np.float64]) -> None:
        """Start at time `t` [s] at the measured pose, zero velocity with the configured uncertainty."""
        t = _check_time(t, "t")
        T = as_transform(T_ee_needle, "T_ee_needle")
        P6 = _check_covariance(covariance, 6, "covariance")
        self._R_ref = T[:3, :3].copy()
        x = np.zeros((12, 1))
        x[:3, 0] = T[:3, 3]
        P = np.zeros((12, 12))
        P[:6, :6] = P6
        P[6:9, 6:9] = np.eye(3) * self.config.initial_velocity_std**2
        P[9:12, 9:12] = np.eye(3) * self.config.initial_angular_velocity_std**2
        self._kf.x = x
        self._kf.P = P
        self._t = t
        self._t_last_update = t
        self._updated_now = True

    def reset(self) -> None:
        """Forget everything (status LOST)."""
        self._t = None
        self._t_last_update = None
        self._updated_now = False

    def predict(self, t: float) -> None:
        """Advance the state to time `t` [s] (>= the current time) with the constant-velocity model."""
        t0 = self._t
        if t0 is None:
            raise InvalidInput("the needle filter is not initialised (status LOST): call initialise() first")
        t = _check_time(t, "t")
        dt = t - t0
        if dt < 0.0:
            raise TimestampError(f"t = {t!r} s is before the filter's time {t0!r} s: timestamps must not go back")
        self._updated_now = False
        if dt == 0.0:
            return
        F, Q = constant_velocity_model(dt, self.process_noise)
        self._kf.predict(F=F, Q=Q)
        self._fold_rotation()
        self._t = t

    def innovation(self, T_meas: NDArray[np.float64],
                   R_meas: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Innovation y (6,), its covariance S (6x6) and squared Mahalanobis distance of a pose measurement."""
        self._require()
        T = as_transform(T_meas, "T_meas")
        Rm = _check_covariance(R_meas, 6, "R_meas")
        x = self._kf.x[:, 0]
        y = np.empty(6)
        y[:3] = T[:3, 3] - x[:3]
        y[3:] = frames.so3_log(T[:3, :3] @ (frames.so3_exp(x[3:6]) @ self._R_ref).T)
        S = self._kf.P[:6, :6] + Rm
        d2 = float(y @ np.linalg.solve(S, y))
        return y, S, d2

    def update(self, T_meas: NDArray[np.float64], R_meas: NDArray[np.float64]) -> tuple[bool, float]:
        """Fuse a pose measurement unless the gate rejects it. Returns (accepted, squared Mahalanobis)."""
        y, _, d2 = self.innovation(T_meas, R_meas)
        if d2 > self.gate_threshold:
            return False, d2
        z = (self._kf.x[:6, 0] + y).reshape(6, 1)
        self._kf.update(z, R=np.asarray(R_meas, dtype=np.float64))
        self._fold_rotation()
        self._t_last_update = self._t
        self._updated_now = True
        return True, d2

    def update_pixels(self, obs: PoseObservations, sigma_px: float,
                      tolerance: float = _IEKF_TOLERANCE) -> tuple[bool, float, float]:
        """Fuse image points (ideal pixels, isotropic noise `sigma_px` [px]) by an iterated EKF update,
        iterated until a step changes the pose by < `tolerance` [m, rad] (at most 5 iterations).

        Returns (accepted, squared Mahalanobis distance of the innovation at the prior, posterior
        reprojection chi-square). Rejected (state unchanged) if the Mahalanobis distance exceeds the
        chi-square quantile of `gate_probability` with 2 n degrees of freedom.
        """
        self._require()
        sigma = as_float(sigma_px, "sigma_px", 0.0, math.inf, lower_open=True)
        n = obs.n_points
        if n == 0:
            return False, 0.0, 0.0
        s2 = sigma * sigma
        x0 = self._kf.x[:, 0].copy()
        P = self._kf.P
        R_ref = self._R_ref
        r, J = obs.evaluate(R_ref, x0[:3])
        y0 = r.reshape(-1)
        PH = P[:, :6] @ J.T  # P H^T (12 x 2n), H = [J, 0]
        S = J @ PH[:6] + s2 * np.eye(2 * n)
        d2 = float(y0 @ np.linalg.solve(S, y0))
        if d2 > self._gate(2 * n):
            return False, d2, float(y0 @ y0) / s2
        x = x0
        for _ in range(_IEKF_MAX_ITERATIONS):
            # Linearised at x: h(x') ~ h(x) + H (x' - x), so the MAP step is x0 + K (r(x) + H (x - x0)).
            y = r.reshape(-1) + J @ (x[:6] - x0[:6])
            x_new = x0 + np.linalg.solve(S, PH.T).T @ y
            done = bool(np.max(np.abs(x_new[:6] - x[:6])) < tolerance)
            x = x_new
            try:
                r, J = obs.evaluate(frames.so3_exp(x[3:6]) @ R_ref, x[:3])
            except InvalidInput:
                return False, d2, float(y0 @ y0) / s2
            PH = P[:, :6] @ J.T
            S = J @ PH[:6] + s2 * np.eye(2 * n)
            if done:
                break
        Kt = np.linalg.solve(S, PH.T)
        K = Kt.T
        IKH = np.eye(12)
        IKH[:, :6] -= K @ J
        P_new = IKH @ P @ IKH.T + s2 * (K @ K.T)  # Joseph form: stays symmetric positive definite
        self._kf.x = x.reshape(12, 1)
        self._kf.P = 0.5 * (P_new + P_new.T)
        self._fold_rotation()
        self._t_last_update = self._t
        self._updated_now = True
        chi2_post = float(np.sum(r * r)) / s2
        return True, d2, chi2_post

    def _gate(self, dof: int) -> float:
        g = self._gate_cache.get(dof)
        if g is None:
            g = self._gate_cache[dof] = float(chi2.ppf(self.config.gate_probability, dof))
        return g

    def _fold_rotation(self) -> None:
        dth = self._kf.x[3:6, 0]
        if np.any(dth != 0.0):
            self._R_ref = frames.orthonormalise(frames.so3_exp(dth) @ self._R_ref)
            self._kf.x[3:6, 0] = 0.0


def _check_time(t: float, name: str) -> float:
    if isinstance(t, bool) or not isinstance(t, int | float | np.floating | np.integer) or not math.isfinite(t):
        raise TimestampError(f"{name} must be a finite number of seconds, got {t!r}")
    return float(t)


def _check_covariance(P: NDArray[np.float64], n: int, name: str) -> NDArray[np.float64]:
    M = as_array(P, (n, n), name)
    if not np.allclose(M, M.T, rtol=1e-9, atol=1e-18):
        raise InvalidInput(f"{name} must be symmetric")
    if np.linalg.eigvalsh(0.5 * (M + M.T))[0] <= 0.0:
        raise InvalidInput(f"{name} must be positive definite")
    return M
