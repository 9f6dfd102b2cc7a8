"""Triangulation: exactness, error within what the stereo geometry predicts, optimal vs DLT."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.errors import InvalidInput
from estimation.triangulation import (
    fundamental_from_projections,
    project,
    triangulate,
    triangulation_covariance,
)

SIGMA_PX = 0.3


def _scene(rng: np.random.Generator, n: int, depth: tuple[float, float] = (0.10, 0.15)) -> np.ndarray:
    z = rng.uniform(*depth, n)
    return np.column_stack([rng.uniform(-0.3, 0.3, n) * z, rng.uniform(-0.2, 0.2, n) * z, z])


def test_noise_free_is_exact(rig: StereoRig, distorted_rig: StereoRig) -> None:
    rng = np.random.default_rng(0)
    X = _scene(rng, 100)
    for r in (rig, distorted_rig):
        ul, ur = r.project_ideal(X)
        for method in ("optimal", "dlt"):
            np.testing.assert_allclose(triangulate(r.P_left, r.P_right, ul, ur, method=method), X, atol=1e-12)


def test_fundamental_from_projections_matches_rig(distorted_rig: StereoRig) -> None:
    F = fundamental_from_projections(distorted_rig.P_left, distorted_rig.P_right)
    G = distorted_rig.fundamental
    assert min(np.abs(F - G).max(), np.abs(F + G).max()) < 1e-9


def test_error_matches_the_predicted_stereo_covariance(rig: StereoRig) -> None:
    """With 0.3 px noise the errors follow sigma^2 (J^T J)^-1; depth is Z^2 sqrt(2) sigma / (f b)."""
    rng = np.random.default_rng(1)
    n = 20000
    X = _scene(rng, n)
    ul, ur = rig.project_ideal(X)
    ul += rng.normal(0, SIGMA_PX, ul.shape)
    ur += rng.normal(0, SIGMA_PX, ur.shape)
    Xh = triangulate(rig.P_left, rig.P_right, ul, ur)
    e = Xh - X
    C = triangulation_covariance(rig.P_left, rig.P_right, X, SIGMA_PX)
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(C), e)
    # Mean NEES of 3-D Gaussian errors is 3 (+-0.035 standard error at n = 20000).
    assert nees.mean() == pytest.approx(3.0, abs=0.12)
    # Per-axis RMS within 5 % of the prediction; the depth axis dominates.
    rms = np.sqrt(np.mean(e**2, axis=0))
    pred = np.sqrt(np.mean(C[:, [0, 1, 2], [0, 1, 2]], axis=0))
    np.testing.assert_allclose(rms, pred, rtol=0.05)
    assert rms[2] > 4 * max(rms[0], rms[1])  # lateral errors also inherit depth error off-axis
    # The textbook depth sigma at Z: Z^2 sqrt(2) sigma / (f b).
    z_pred = np.sqrt(np.mean((X[:, 2] ** 2 * np.sqrt(2) * SIGMA_PX / (800.0 * 0.005)) ** 2))
    assert rms[2] == pytest.approx(z_pred, rel=0.05)


def test_optimal_correction_never_worse_than_dlt() -> None:
    """Hartley-Sturm minimises the image error, so per point it is never worse there; on average it is
    no worse in 3-D either. A verged, wide-baseline pair with unequal depths makes the two differ."""
    rng = np.random.default_rng(2)
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    P1 = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    a = 0.6
    R = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    t = -R @ np.array([0.08, 0.0, 0.0])
    P2 = K @ np.hstack([R, t[:, None]])
    n = 5000
    X = np.column_stack([rng.uniform(-0.02, 0.06, n), rng.uniform(-0.03, 0.03, n), rng.uniform(0.08, 0.2, n)])
    u1, u2 = project(P1, X), project(P2, X)
    sigma = 1.0
    n1, n2 = u1 + rng.normal(0, sigma, u1.shape), u2 + rng.normal(0, sigma, u2.shape)
    Xo = triangulate(P1, P2, n1, n2, method="optimal")
    Xd = triangulate(P1, P2, n1, n2, method="dlt")

    def reproj(Y: np.ndarray) -> np.ndarray:
        return np.sum((project(P1, Y) - n1) ** 2, axis=1) + np.sum((project(P2, Y) - n2) ** 2, axis=1)

    ro, rd = reproj(Xo), reproj(Xd)
    assert np.all(ro <= rd + 1e-9)
    assert ro.mean() < rd.mean()
    eo = np.linalg.norm(Xo - X, axis=1)
    ed = np.linalg.norm(Xd - X, axis=1)
    assert np.mean(eo**2) <= np.mean(ed**2)


def test_bad_input_is_named() -> None:
    P = np.hstack([np.eye(3), np.zeros((3, 1))])
    with pytest.raises(InvalidInput, match="P_left"):
        triangulate(np.eye(3), P, np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(InvalidInput, match="uv_right"):
        triangulate(P, P, np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(InvalidInput, match="same shape"):
        triangulate(P, P, np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(InvalidInput, match="finite"):
        triangulate(P, P, np.array([[np.nan, 0.0]]), np.zeros((1, 2)))
    with pytest.raises(InvalidInput, match="method"):
        triangulate(P, P, np.zeros((1, 2)), np.zeros((1, 2)), method="magic")  # type: ignore[arg-type]
    assert triangulate(P, P, np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, 3)
