"""Needle pose by minimising the reprojection error of the model's markers in both images.

This is the refinement that the paper's future work asks for ("incorporate information about the 3D
geometry of the needle"). Triangulating each marker first and fitting the model after treats the three
3-D points as equally certain in every direction, although their depth is ~Z/b = 25x less certain than
their lateral position; fitting the 6-DoF pose directly to the image points weighs every direction by
what the images actually say, and it also uses markers seen in one camera only.

Pose parameterisation: ``[dc, dtheta]`` in ``ee``: ``c <- c + dc`` moves the circle centre and
``R <- exp(dtheta) R`` rotates the needle about its centre. The returned covariance is in these
coordinates, ``sigma^2 (J^T J)^-1`` at the optimum (Gauss-Newton / Laplace approximation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.checks import as_array, as_float, as_transform
from estimation.errors import InvalidInput
from estimation.needle import NeedleModel
from estimation.state import StereoPoints
from planner import frames

# Convergence: stop when a step moves the centre by < 0.1 um and turns the needle by < 1 urad, 100-1000x
# below the ~10-100 um / ~1-10 mrad noise of one frame (Gauss-Newton then gains nothing more).
STEP_TOLERANCE_M = 1e-7
STEP_TOLERANCE_RAD = 1e-6

# Levenberg-Marquardt damping (relative to diag(J^T J)): none while Gauss-Newton descends (it converges
# in 2-4 steps from a close start); after a rejected step start at 1e-2 and multiply by 10 per rejection,
# so that two rejections reach a gradient-like step; divide by 10 after each accepted step.
LM_LAMBDA0 = 1e-2
LM_FACTOR = 10.0
# Rejected steps do not count as iterations, but at most this many evaluations per allowed iteration.
LM_EVALUATIONS_PER_ITERATION = 3

# The observations determine the 6-DoF pose iff the normal matrix, scaled to unit diagonal, has a
# smallest eigenvalue above this: two markers seen in stereo leave the rotation about their chord free,
# which shows as an eigenvalue ~1e-16; a weak but real constraint (three markers in one image) ~1e-4.
MIN_SCALED_EIGENVALUE = 1e-9


@dataclass(frozen=True, eq=False)
class RefinedPose:
    """Result of `refine_pose`.

    Attributes:
        T_ee_needle: the pose minimising the reprojection error.
        covariance: 6x6 covariance of ``[dc, dtheta]`` in ``ee`` [m^2, rad^2]; None if not
            `well_determined` (it would be infinite along the free directions).
        residuals: per used image point, measured minus projected ideal pixel (n, 2) [px], left points
            first, then right, each in marker order.
        chi2: sum of squared residuals over ``sigma_px^2``; dof = 2 n - 6.
        dof: degrees of freedom of `chi2`.
        rms_px: RMS residual per image point [px].
        iterations: accepted Levenberg-Marquardt steps.
        converged: the last step was below the tolerances.
        well_determined: the image points determine all six degrees of freedom.
    """

    T_ee_needle: NDArray[np.float64]
    covariance: NDArray[np.float64] | None
    residuals: NDArray[np.float64]
    chi2: float
    dof: int
    rms_px: float
    iterations: int
    converged: bool
    well_determined: bool


class PoseObservations:
    """Image points of the needle's markers, stacked across cameras (and frames) for one pass.

    Each row is one centroid in ideal pixels, with the marker it belongs to and the camera that saw it.
    `evaluate` gives all residuals and their Jacobian w.r.t. ``[dc, dtheta]`` at once.
    """

    def __init__(self, rig: StereoRig, model: NeedleModel, uv: NDArray[np.float64], marker: NDArray[np.intp],
                 camera: NDArray[np.intp]) -> None:
        self.uv = uv
        self.marker = marker
        self.camera = camera
        self.M = model.marker_points[marker]  # model point of each observation (n, 3)
        right = camera == 1
        self._right = right
        self._any_right = bool(right.any())
        self._R_rl = rig.T_er_ee[:3, :3]
        self._t_rl = rig.T_er_ee[:3, 3]
        Kl, Kr = rig.left.K, rig.right.K
        # Camera matrix entries of each row: fx, skew, cx, fy, cy.
        self.f = np.where(right[:, None], [Kr[0, 0], Kr[0, 1], Kr[0, 2], Kr[1, 1], Kr[1, 2]],
                          [Kl[0, 0], Kl[0, 1], Kl[0, 2], Kl[1, 1], Kl[1, 2]])

    @classmethod
    def from_points(cls, rig: StereoRig, model: NeedleModel, points: StereoPoints) -> PoseObservations:
        """The seen rows of one frame's `StereoPoints` (left first, then right)."""
        return cls(rig, model, *cls.rows(points))

    @staticmethod
    def rows(points: StereoPoints) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
        """(uv (k, 2), marker (k,), camera (k,)) of the seen views of one frame, left first."""
        il, ir = np.flatnonzero(points.seen_left), np.flatnonzero(points.seen_right)
        uv = np.concatenate([points.uv_left[il], points.uv_right[ir]], axis=0)
        cam = np.concatenate([np.zeros(il.size, dtype=np.intp), np.ones(ir.size, dtype=np.intp)])
        return uv, np.concatenate([il, ir]), cam

    @classmethod
    def stack(cls, rig: StereoRig, model: NeedleModel,
              rows: list[tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]]) -> PoseObservations:
        """Several frames' `rows` of a needle that did not move, as one set (for a batch fit)."""
        return cls(rig, model, np.concatenate([r[0] for r in rows], axis=0), np.concatenate([r[1] for r in rows]),
                   np.concatenate([r[2] for r in rows]))

    @property
    def n_points(self) -> int:
        return int(self.uv.shape[0])

    def evaluate(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                                 NDArray[np.float64]]:
        """Residuals (n, 2) [px] (measured minus projected) and their Jacobian (2n, 6) w.r.t.
        ``[dc, dtheta]`` at the pose (R, c)."""
        q = self.M @ R.T  # needle points relative to the centre, in ee orientation
        pc = q + c
        if self._any_right:
            pc[self._right] = pc[self._right] @ self._R_rl.T + self._t_rl
        if np.any(pc[:, 2] <= 0.0):
            raise InvalidInput("pose puts a marker behind a camera: start the fit from a valid pose")
        iz = 1.0 / pc[:, 2]
        x, y = pc[:, 0] * iz, pc[:, 1] * iz
        f = self.f
        fx, s, cx, fy, cy = f[:, 0], f[:, 1], f[:, 2], f[:, 3], f[:, 4]
        n = q.shape[0]
        res = np.empty((n, 2))
        res[:, 0] = self.uv[:, 0] - (fx * x + s * y + cx)
        res[:, 1] = self.uv[:, 1] - (fy * y + cy)
        # d uv / d p_cam = [[fx, s, -(fx x + s y)], [0, fy, -fy y]] / z; then d p_cam / d p_ee = R_rl (right).
        Jp = np.zeros((n, 2, 3))
        Jp[:, 0, 0] = fx * iz
        Jp[:, 0, 1] = s * iz
        Jp[:, 0, 2] = -(fx * x + s * y) * iz
        Jp[:, 1, 1] = fy * iz
        Jp[:, 1, 2] = -fy * y * iz
        if self._any_right:
            Jp[self._right] = Jp[self._right] @ self._R_rl
        J = np.empty((n, 2, 6))
        J[:, :, :3] = Jp
        # d p / d dtheta = -[q]x, so each Jacobian row a maps to cross(q, a).
        qx, qy, qz = q[:, None, 0], q[:, None, 1], q[:, None, 2]
        ax, ay, az = Jp[:, :, 0], Jp[:, :, 1], Jp[:, :, 2]
        J[:, :, 3] = qy * az - qz * ay
        J[:, :, 4] = qz * ax - qx * az
        J[:, :, 5] = qx * ay - qy * ax
        return res, J.reshape(-1, 6)


def refine_pose(rig: StereoRig, model: NeedleModel, T_init: NDArray[np.float64], uv_left: NDArray[np.float64],
                uv_right: NDArray[np.float64], seen_left: NDArray[np.bool_], seen_right: NDArray[np.bool_], *,
                sigma_px: float, max_iterations: int = 10) -> RefinedPose:
    """Needle pose minimising the reprojection error of its markers in both images of one frame.

    Args:
        rig: the calibrated stereo rig.
        model: the needle model (marker points in the needle frame).
        T_init: starting pose ``T_ee_needle`` (the filter's prediction, or the triangulate-then-fit pose).
        uv_left, uv_right: (3, 2) ideal (undistorted) pixels of the markers tail, middle, tip [px];
            rows not marked as seen are ignored.
        seen_left, seen_right: (3,) bool, which markers each camera saw.
        sigma_px: standard deviation of a centroid, per coordinate [px].
        max_iterations: cap on Levenberg-Marquardt steps.
    """
    T0 = as_transform(T_init, "T_init")
    ul = as_array(uv_left, (3, 2), "uv_left")
    ur = as_array(uv_right, (3, 2), "uv_right")
    sl = np.asarray(seen_left, dtype=bool).reshape(3)
    sr = np.asarray(seen_right, dtype=bool).reshape(3)
    obs = PoseObservations.from_points(rig, model, StereoPoints(ul, ur, sl, sr))
    return fit_pose(obs, T0, sigma_px=sigma_px, max_iterations=max_iterations)


def fit_pose(obs: PoseObservations, T_init: NDArray[np.float64], *, sigma_px: float,
             max_iterations: int = 10) -> RefinedPose:
    """Levenberg-Marquardt fit of the pose to stacked observations (one frame, or a still batch)."""
    sigma = as_float(sigma_px, "sigma_px", 0.0, math.inf, lower_open=True)
    n = obs.n_points
    if n < 3:
        raise InvalidInput(f"a pose fit needs >= 3 image points (6 constraints for 6 DoF), got {n}")
    R, c = T_init[:3, :3].copy(), T_init[:3, 3].copy()
    r, J = obs.evaluate(R, c)
    cost = float(np.sum(r * r))
    lam = 0.0  # plain Gauss-Newton while it descends; Levenberg-Marquardt damping only after a failure
    iterations, converged = 0, False
    for _ in range(LM_EVALUATIONS_PER_ITERATION * max_iterations):
        if iterations >= max_iterations:
            break
        H = J.T @ J
        g = J.T @ r.reshape(-1)
        try:
            step = np.linalg.solve(H + lam * np.diag(np.diag(H)), g)
        except np.linalg.LinAlgError:
            if lam == 0.0:
                lam = LM_LAMBDA0
                continue
            break
        small = bool(np.linalg.norm(step[:3]) < STEP_TOLERANCE_M and np.linalg.norm(step[3:]) < STEP_TOLERANCE_RAD)
        c_new = c + step[:3]
        R_new = frames.so3_exp(step[3:]) @ R
        try:
            r_new, J_new = obs.evaluate(R_new, c_new)
            cost_new = float(np.sum(r_new * r_new))
        except InvalidInput:
            cost_new = math.inf
        if cost_new <= cost:
            R, c, r, J, cost = R_new, c_new, r_new, J_new, cost_new
            lam = lam / LM_FACTOR if lam > LM_LAMBDA0 else 0.0
            iterations += 1
            if small:
                converged = True
                break
        else:
            if small:  # no further descent is possible at this resolution
                converged = True
                break
            lam = LM_LAMBDA0 if lam == 0.0 else lam * LM_FACTOR
    H = J.T @ J
    d = np.sqrt(np.diag(H))
    well = bool(np.all(d > 0.0))
    if well:
        Hs = H / np.outer(d, d)
        well = bool(np.linalg.eigvalsh(Hs)[0] > MIN_SCALED_EIGENVALUE)
    cov = sigma * sigma * np.linalg.inv(H) if well else None
    T = frames.transform(frames.orthonormalise(R), c)
    dof = 2 * n - 6
    return RefinedPose(T, cov, r, cost / (sigma * sigma), dof, math.sqrt(cost / n), iterations, converged, well)
