"""`LumpedErrorFilter`: an error-state EKF on the lumped SE(3) error ``T_corr`` between nominal FK and the
cameras, from the tool's bands (issue 15; docs/estimation.md, "Tool feedback: the lumped-error filter").

Frames: ``p_true_ee = T_corr @ p_nominal_ee`` in the left camera frame ``ee``; the caller passes each
frame's nominal feature points ``p_nominal_ee = inv(T_rc_ee) @ FK_nominal(q_measured) @ p_link`` (and the
bands' axes for the band model), so estimation needs no kinematics.

Error state (6): a LEFT perturbation in ``ee`` axes about a pivot ``r`` (the centroid of the corrected
features), ``T_true = P(d, phi) o T_corr`` with ``P(d, phi) x = exp(phi) (x - r) + r + d``: ``d`` [m] moves
the features' centroid, ``phi`` [rad] turns them about it. About the features, not the camera origin
120 mm away, so position and rotation barely correlate and ``d`` is what the grasp feels; when the
pivot moves with the tool the covariance is carried over exactly to first order (`repivot`).

Model: a random walk, ``P += diag(q_p I, q_r I) dt`` (``tool.position_psd``, ``tool.rotation_psd``), plus
``diag(m_p I, m_r I) s`` for the ``s`` [m] the features' nominal centroid travelled since the last frame
(``tool.position_psd_per_m``, ``tool.rotation_psd_per_m``): backlash and deflection change with the motion,
not with the clock, so the filter forgets a configuration's error as fast as the arm leaves it and averages
at rest. The correction itself is kept, only its uncertainty grows.
Measurement: each seen view's centroid, ideal pixels,
``h = project_c(T_corr p_nominal) + o_c`` with ``o_c`` the band's visible-surface offset (`estimation.tool_bands`;
0 without band sizes), noise ``tool.pixel_sigma``; analytic Jacobian (`feature_model`; ``o_c`` is held
fixed in it: it turns with the band, ~10x more slowly than the centroid moves). Each feature is gated by its
Mahalanobis distance at the prior; the gated-in ones enter an iterated update (Gauss-Newton on prior +
reprojection, Bell & Cathey 1993). The step is bounded (``max_step_m``, ``max_step_rad``): a larger one
is scaled down by a factor ``s``, and the covariance is that of the update with the gain ``s K`` (Joseph
form), so the frames after it still see the rest of the error as likely and take it up. A correction beyond
the plausibility bound is refused (status IMPLAUSIBLE, state unchanged).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from estimation.camera import StereoRig, pinhole_jacobian
from estimation.checks import as_array, as_float, as_points, as_transform
from estimation.config import ToolConfig
from estimation.errors import InvalidInput, TimestampError
from estimation.tool_bands import ToolBands, band_images
from estimation.tool_correction import ToolCorrection, ToolCorrectionStatus, ToolCounters
from estimation.tool_features import ToolFeatureObservations, ToolFeaturePrediction
from planner import frames

Array = NDArray[np.float64]

# Iterated update: stop when an iteration moves the error state by < 1e-8 (m and rad: 1e-4 px at 120 mm;
# the exact-data test asks for 1e-6); 10 iterations are a cap, 2-4 are usual.
_ITER_TOLERANCE = 1e-8
_MAX_ITERATIONS = 10
# The band offsets are re-evaluated at an iterate that moved by more than 1e-6 (m and rad): below that they
# change by < 1e-4 px (~10-100 px per rad or m of motion, `estimation.tool_bands`).
_OFFSET_REFRESH = 1e-6


# ------------------------------------------------------------------------------------------ the chart


def compose(delta: ArrayLike, T: Array, pivot: Array) -> Array:
    """``P(delta) o T``: the left perturbation ``delta = [d, phi]`` about `pivot` applied to `T`."""
    dl = np.asarray(delta, dtype=np.float64)
    E = frames.so3_exp(dl[3:])
    return frames.transform(E @ T[:3, :3], E @ (T[:3, 3] - pivot) + pivot + dl[:3])


def chart(T: Array, T_ref: Array, pivot: Array) -> Array:
    """The perturbation ``delta`` with ``T = P(delta) o T_ref`` about `pivot` (inverse of `compose`)."""
    phi = frames.so3_log(T[:3, :3] @ T_ref[:3, :3].T)
    d = T[:3, 3] - frames.so3_exp(phi) @ (T_ref[:3, 3] - pivot) - pivot
    return np.concatenate([d, phi])


def repivot(P: Array, old: Array, new: Array) -> Array:
    """Covariance of the same perturbations expressed about pivot `new` instead of `old` (first order:
    ``d_new = d_old + phi x (new - old)``, ``phi`` unchanged)."""
    A = np.eye(6)
    A[:3, 3:] = -frames.skew(new - old)
    return A @ P @ A.T


def feature_model(rig: StereoRig, T_corr: Array, p_nominal_ee: Array, pivot: Array,
                  offsets_px: Array | None = None) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Predicted centroids and their Jacobian for n features.

    Returns ``uv`` (2, n, 2) ideal pixels [px] (``offsets_px`` (2, n, 2) added if given), ``H`` (2, n, 2, 6)
    [px/m, px/rad] = d uv / d [d, phi] of the left perturbation about `pivot`, and ``in_front`` (2, n).
    """
    q = frames.apply(T_corr, p_nominal_ee)
    G = np.zeros((q.shape[0], 3, 6))  # d q / d [d, phi]
    G[:, :, :3] = np.eye(3)
    v = q - pivot
    G[:, 0, 4], G[:, 0, 5], G[:, 1, 3] = v[:, 2], -v[:, 1], -v[:, 2]  # -[v]x, written out (hot path)
    G[:, 1, 5], G[:, 2, 3], G[:, 2, 4] = v[:, 0], v[:, 1], -v[:, 0]
    uv = np.zeros((2, q.shape[0], 2))
    H = np.zeros((2, q.shape[0], 2, 6))
    in_front = np.zeros((2, q.shape[0]), dtype=bool)
    for ci, (cam, T) in enumerate(((rig.left, None), (rig.right, rig.T_er_ee))):
        A = np.eye(3) if T is None else T[:3, :3]
        X = q if T is None else frames.apply(T, q)
        in_front[ci] = X[:, 2] > 0.0
        Xs = np.where(in_front[ci][:, None], X, np.array([0.0, 0.0, 1.0]))
        K = cam.K
        uv[ci] = np.stack([K[0, 0] * Xs[:, 0] / Xs[:, 2] + K[0, 1] * Xs[:, 1] / Xs[:, 2] + K[0, 2],
                           K[1, 1] * Xs[:, 1] / Xs[:, 2] + K[1, 2]], axis=1)
        H[ci] = pinhole_jacobian(K, Xs) @ A @ G
    if offsets_px is not None:
        uv = uv + offsets_px
    return uv, H, in_front


# ----------------------------------------------------------------------------------------- the filter


class LumpedErrorFilter:
    """The lumped-error filter (see the module docstring). Per camera frame: `predict_features` (where to
    search), the detector, then `update` (or `coast` when there is no image); `correction` at any time."""

    def __init__(self, rig: StereoRig, config: ToolConfig, bands: ToolBands | None = None) -> None:
        self.rig = rig
        self.config = config
        self.bands = bands
        self._T = np.eye(4)
        self._P0 = np.diag([config.initial_position_std**2] * 3 + [config.initial_rotation_std**2] * 3)
        self._P = self._P0.copy()
        self._Q = np.diag([config.position_psd] * 3 + [config.rotation_psd] * 3)
        self._Q_per_m = np.diag([config.position_psd_per_m] * 3 + [config.rotation_psd_per_m] * 3)
        self._pivot: Array | None = None
        self._centroid_nominal: Array | None = None  # the last frame's nominal feature centroid [m]
        self._bands_cache: tuple[tuple[bytes, bytes, bytes], tuple[Array | None, Array, Array,
                                                                   NDArray[np.bool_]]] | None = None
        self._t: float | None = None
        self._t_update: float | None = None
        self._lost = False
        self._counters = ToolCounters()
        self._gate2 = {dof: float(chi2.ppf(config.gate_probability, dof)) for dof in (2, 4)}
        self._last = self._correction(ToolCorrectionStatus.INITIAL, "no feature used yet")

    # ------------------------------------------------------------------------------------------ state

    @property
    def T_corr(self) -> Array:
        return self._T.copy()

    @property
    def covariance(self) -> Array:
        return self._P.copy()

    @property
    def pivot_ee(self) -> Array | None:
        return None if self._pivot is None else self._pivot.copy()

    @property
    def time(self) -> float | None:
        return self._t

    @property
    def counters(self) -> ToolCounters:
        return self._counters

    @property
    def correction(self) -> ToolCorrection:
        """The last frame's `ToolCorrection` (after `update` / `coast`; INITIAL before any)."""
        return self._last

    def T_rc_ee_corrected(self, T_rc_ee: ArrayLike) -> Array:
        """The corrected calibration ``T_rc_ee @ inv(T_corr)`` at the current correction."""
        return as_transform(T_rc_ee, "T_rc_ee") @ frames.inverse(self._T)

    # ---------------------------------------------------------------------------------------- predict

    def predict(self, t: float) -> None:
        """Move to time `t` [s] (>= the last one): the covariance grows by ``Q dt``; LOST once no update was
        accepted for ``lost_timeout`` (then the covariance is widened by the initial one, counted)."""
        t = self._check_time(t)
        if self._t is not None:
            self._P = self._P + self._Q * (t - self._t)
        self._t = t
        if self._t_update is not None and not self._lost and t - self._t_update > self.config.lost_timeout:
            self._lost = True
            self._P = self._P + self._P0
            self._counters = _add(self._counters, lost_events=1)

    def predict_features(self, t: float, p_nominal_ee: ArrayLike,
                         axes_nominal_ee: ArrayLike | None = None) -> ToolFeaturePrediction:
        """Where the n features (nominal points (n, 3) [m], and axes (n, 3) with band sizes) should appear
        at time `t`, with association gates from the innovation covariance (``tool.gate_*``)."""
        self.predict(t)
        p, axes = self._check_points(p_nominal_ee, axes_nominal_ee)
        self._set_pivot(p)
        assert self._pivot is not None
        offsets, area, extent, visible = self._bands_at(self._T, p, axes)
        uv, H, in_front = feature_model(self.rig, self._T, p, self._pivot, offsets)
        S = H @ self._P @ np.swapaxes(H, 2, 3) + self.config.pixel_sigma**2 * np.eye(2)
        lam = np.linalg.eigvalsh(S)[..., -1]
        gate = np.clip(np.sqrt(self._gate2[2] * lam), self.config.gate_min_px, self.config.gate_max_px)
        w, h = self.rig.size
        inside = (uv[..., 0] >= 0.0) & (uv[..., 0] <= w - 1) & (uv[..., 1] >= 0.0) & (uv[..., 1] <= h - 1)
        return ToolFeaturePrediction(uv, gate, extent, area, in_front & inside & visible)

    # ----------------------------------------------------------------------------------------- update

    def coast(self, t: float, reason: str = "no image") -> ToolCorrection:
        """A frame at `t` with nothing to measure: the correction coasts (counted)."""
        self.predict(t)
        return self._no_update(reason)

    def update(self, t: float, observations: ToolFeatureObservations, p_nominal_ee: ArrayLike,
               axes_nominal_ee: ArrayLike | None = None) -> ToolCorrection:
        """Fuse one frame's feature views (`observations`, ideal pixels) captured at `t` [s], for the nominal
        feature points `p_nominal_ee` (n, 3) in ``ee`` [m] (and their axes (n, 3), required with band sizes)."""
        self.predict(t)
        p, axes = self._check_points(p_nominal_ee, axes_nominal_ee)
        if observations.n != p.shape[0]:
            raise InvalidInput(f"observations hold {observations.n} features, p_nominal_ee {p.shape[0]}: they must "
                               "be the same features in the same order")
        self._set_pivot(p)
        if observations.n_views == 0:
            return self._no_update("no feature seen")
        offsets = self._bands_at(self._T, p, axes)[0]
        rows, n_gated, nis = self._gate(observations, p, offsets)
        if not rows:
            return self._no_update(f"all {n_gated} seen features gated", features_gated=n_gated)
        delta, K, H, iterations = self._iterate(observations, p, axes, rows, offsets)
        cfg = self.config
        d_norm, phi_norm = float(np.linalg.norm(delta[:3])), float(np.linalg.norm(delta[3:]))
        scale = min(1.0, cfg.max_step_m / d_norm if d_norm > 0.0 else 1.0,
                    cfg.max_step_rad / phi_norm if phi_norm > 0.0 else 1.0)
        assert self._pivot is not None
        T_new = compose(scale * delta, self._T, self._pivot)
        shift = float(np.linalg.norm(frames.apply(T_new, p.mean(axis=0)) - p.mean(axis=0)))
        angle = frames.rotation_angle(T_new[:3, :3])
        views = sum(len(cams) for _, cams in rows)
        one_cam = sum(len(cams) == 1 for _, cams in rows)
        if shift > cfg.plausible_position_m or angle > cfg.plausible_rotation_rad:
            reason = (f"correction of {shift * 1e3:.2f} mm / {math.degrees(angle):.2f} deg beyond the plausibility "
                      f"bound {cfg.plausible_position_m * 1e3:.2f} mm / {math.degrees(cfg.plausible_rotation_rad):.2f} "
                      "deg: refused, correction unchanged")
            self._counters = _add(self._counters, frames=1, implausible_refusals=1, coasting_frames=1,
                                  features_gated=n_gated)
            self._last = self._correction(ToolCorrectionStatus.IMPLAUSIBLE, reason, features_gated=n_gated, nis=nis,
                                          iterations=iterations)
            return self._last
        # The covariance of the estimate that took `scale` of the step: the Joseph form with the scaled gain
        # (exact for the linearised update with any gain), between the posterior (1) and the prior (0).
        IKH = np.eye(6) - scale * K @ H
        Rm = cfg.pixel_sigma**2 * np.eye(H.shape[0])
        self._T = T_new
        self._P = _symmetric(IKH @ self._P @ IKH.T + scale**2 * K @ Rm @ K.T)
        self._t_update = self._t
        self._lost = False
        self._counters = _add(self._counters, frames=1, updates=1, features_used=len(rows), views_used=views,
                              features_one_camera=one_cam, features_gated=n_gated, steps_limited=int(scale < 1.0))
        self._last = self._correction(ToolCorrectionStatus.UPDATED, "", features_used=len(rows), views_used=views,
                                      features_gated=n_gated, step_scale=scale, iterations=iterations, nis=nis)
        return self._last

    # -------------------------------------------------------------------------------------- internals

    def _gate(self, obs: ToolFeatureObservations, p: Array,
              offsets: Array | None) -> tuple[list[tuple[int, list[int]]], int, float]:
        """Seen features that pass the per-feature Mahalanobis gate at the prior: [(feature, cameras)]."""
        assert self._pivot is not None
        uv, H, in_front = feature_model(self.rig, self._T, p, self._pivot, offsets)
        rows: list[tuple[int, list[int]]] = []
        gated, nis = 0, 0.0
        r2 = self.config.pixel_sigma**2
        for i in range(obs.n):
            cams = [c for c in range(2) if obs.seen[c, i]]
            if not cams:
                continue
            if not all(in_front[c, i] for c in cams):
                gated += 1
                continue
            Hi = np.concatenate([H[c, i] for c in cams])
            ri = np.concatenate([obs.uv[c, i] - uv[c, i] for c in cams])
            S = Hi @ self._P @ Hi.T + r2 * np.eye(Hi.shape[0])
            m2 = float(ri @ np.linalg.solve(S, ri))
            if m2 > self._gate2[Hi.shape[0]]:
                gated += 1
            else:
                rows.append((i, cams))
                nis += m2
        return rows, gated, nis

    def _iterate(self, obs: ToolFeatureObservations, p: Array, axes: Array | None, rows: list[tuple[int, list[int]]],
                 offsets: Array | None) -> tuple[Array, Array, Array, int]:
        """Iterated EKF update on the gated-in views: the full step (prior's chart), the gain and Jacobian of
        the last iteration, and the iterations.

        Each iteration linearises at the iterate ``T_i`` with the exact Jacobian there, the prior's mean
        carried into ``T_i``'s chart (``e_p = chart(T_prior, T_i)``): Gauss-Newton on prior + reprojection,
        ``eps = e_p + K (z - h(T_i) - H e_p)``, ``T_i+1 = P(eps) o T_i``. The band offsets (`offsets`, at the
        prior) are re-evaluated while an iteration moves by more than `_OFFSET_REFRESH`.
        """
        assert self._pivot is not None
        z = np.concatenate([obs.uv[c, i] for i, cams in rows for c in cams])
        Rm = self.config.pixel_sigma**2 * np.eye(z.shape[0])
        P = self._P
        T_i = self._T
        K = H = np.zeros((z.shape[0], 6))
        iterations = 0
        moved = 0.0
        for iterations in range(1, _MAX_ITERATIONS + 1):  # noqa: B007 (the count is reported)
            if moved > _OFFSET_REFRESH:
                offsets = self._bands_at(T_i, p, axes)[0]
            uv, Hall, _ = feature_model(self.rig, T_i, p, self._pivot, offsets)
            h = np.concatenate([uv[c, i] for i, cams in rows for c in cams])
            H = np.concatenate([Hall[c, i] for i, cams in rows for c in cams])
            S = H @ P @ H.T + Rm
            K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S, P symmetric)
            e_p = chart(self._T, T_i, self._pivot)
            eps = e_p + K @ (z - h - H @ e_p)
            T_i = compose(eps, T_i, self._pivot)
            moved = float(np.linalg.norm(eps))
            if moved < _ITER_TOLERANCE:
                break
        return chart(T_i, self._T, self._pivot), K, H, iterations

    def _bands_at(self, T: Array, p: Array, axes: Array | None) -> tuple[Array | None, Array, Array,
                                                                          NDArray[np.bool_]]:
        """Band offsets (2, n, 2) (None without band sizes), areas, extents and visibility at correction `T`.

        The last answer is kept: `update` asks again for the very inputs `predict_features` asked for (the
        band model is ~1 ms a call, most of a frame's cost)."""
        n = p.shape[0]
        if self.bands is None or axes is None:
            return None, np.full((2, n), np.nan), np.zeros((2, n)), np.ones((2, n), dtype=bool)
        key = (T.tobytes(), p.tobytes(), axes.tobytes())
        if self._bands_cache is not None and self._bands_cache[0] == key:
            return self._bands_cache[1]
        img = band_images(self.rig, frames.apply(T, p), axes @ T[:3, :3].T, self.bands)
        out = (img.offset_px, img.area_px, img.extent_px, img.visible)
        self._bands_cache = (key, out)
        return out

    def _set_pivot(self, p: Array) -> None:
        """Grow the covariance with the features' travel since the last call, then re-express the error about
        the corrected features' centroid."""
        centroid = p.mean(axis=0)
        if self._centroid_nominal is not None:
            self._P = self._P + self._Q_per_m * float(np.linalg.norm(centroid - self._centroid_nominal))
        self._centroid_nominal = centroid
        new = frames.apply(self._T, p).mean(axis=0)
        if self._pivot is not None:
            self._P = _symmetric(repivot(self._P, self._pivot, new))
        self._pivot = new

    def _no_update(self, reason: str, features_gated: int = 0) -> ToolCorrection:
        self._counters = _add(self._counters, frames=1, coasting_frames=1, features_gated=features_gated)
        if self._t_update is None:
            status = ToolCorrectionStatus.INITIAL
        elif self._lost:
            status = ToolCorrectionStatus.LOST
            since = (self._t or 0.0) - self._t_update
            reason = f"{reason}; no accepted update for {since:.3f} s > lost_timeout {self.config.lost_timeout:g} s"
        else:
            status = ToolCorrectionStatus.COASTING
        self._last = self._correction(status, reason, features_gated=features_gated)
        return self._last

    def _correction(self, status: ToolCorrectionStatus, reason: str, *, features_used: int = 0, views_used: int = 0,
                    features_gated: int = 0, step_scale: float = 0.0, iterations: int = 0,
                    nis: float = 0.0) -> ToolCorrection:
        pivot = np.zeros(3) if self._pivot is None else self._pivot
        return ToolCorrection(0.0 if self._t is None else self._t, self._T, self._P, pivot, status, features_used,
                              views_used, features_gated, step_scale, iterations, nis, reason, self._counters)

    def _check_time(self, t: object) -> float:
        try:
            v = as_float(t, "t")
        except InvalidInput as exc:
            raise TimestampError(f"t must be a finite number of seconds, got {t!r}") from exc
        if self._t is not None and v < self._t:
            raise TimestampError(f"t = {v!r} s is before the filter's time {self._t!r} s: time must not go backwards")
        return v

    def _check_points(self, p_nominal_ee: ArrayLike, axes_nominal_ee: ArrayLike | None) -> tuple[Array, Array | None]:
        p = as_points(p_nominal_ee, 3, "p_nominal_ee")
        if self.bands is not None and p.shape[0] != self.bands.n:
            raise InvalidInput(f"p_nominal_ee holds {p.shape[0]} features, the band sizes {self.bands.n}")
        if axes_nominal_ee is None:
            if self.bands is not None:
                raise InvalidInput("axes_nominal_ee is required with band sizes (the band model needs each axis)")
            return p, None
        axes = as_array(axes_nominal_ee, (p.shape[0], 3), "axes_nominal_ee")
        return p, axes


def _add(c: ToolCounters, **inc: int) -> ToolCounters:
    return ToolCounters(**{k: v + inc.get(k, 0) for k, v in c.as_dict().items()})


def _symmetric(P: Array) -> Array:
    return 0.5 * (P + P.T)
