"""Workspace registration (absolute orientation) and the paper's plane-scan check, eq. (6)."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.calibration import absolute_orientation  # the public import path
from estimation.errors import InvalidInput, RegistrationError
from estimation.plane import fit_plane
from estimation.registration import plane_scan_error, register_points
from planner import frames

# A plausible T_rc_ws: the board ~150 mm below the RCM, rotated.
T_RC_WS = frames.transform(frames.so3_exp(np.array([2.6, -0.4, 0.9])), np.array([-0.012, 0.005, -0.148]))


def _corners() -> np.ndarray:
    """The paper's 10 touched corners: board corners (10 mm squares) in ws, z = 0."""
    i, j = np.meshgrid(np.arange(5), np.arange(2))
    return np.column_stack([i.ravel() * 0.01, j.ravel() * 0.02, np.zeros(10)])


def test_recovers_known_transform_noise_free() -> None:
    p_ws = _corners()
    p_rc = frames.apply(T_RC_WS, p_ws)
    T = absolute_orientation(p_ws, p_rc)
    np.testing.assert_allclose(T, T_RC_WS, atol=1e-9)
    reg = register_points(p_ws, p_rc)
    assert reg.rms < 1e-12
    assert reg.max < 1e-12


def test_exactly_three_points() -> None:
    p = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.03, 0.0]])
    T = absolute_orientation(p, frames.apply(T_RC_WS, p))
    np.testing.assert_allclose(T, T_RC_WS, atol=1e-9)


def test_noisy_pairs_residuals_and_error() -> None:
    """0.5 mm tool-tip noise on 10 corners: residual RMS ~ sigma sqrt(3 (N - 2) / N) (6 of the 3N
    degrees of freedom go to the fit), and the transform error far below the noise at the corners."""
    rng = np.random.default_rng(0)
    p_ws = _corners()
    sigma = 0.0005
    rms, err = [], []
    for _ in range(400):
        p_rc = frames.apply(T_RC_WS, p_ws) + rng.normal(0, sigma, (10, 3))
        reg = register_points(p_ws, p_rc)
        rms.append(reg.rms)
        err.append(np.linalg.norm(frames.apply(reg.T_b_a, p_ws) - frames.apply(T_RC_WS, p_ws), axis=1).mean())
        assert reg.residuals.shape == (10,)
    expected = sigma * np.sqrt(3 * (10 - 2) / 10)
    assert np.sqrt(np.mean(np.square(rms))) == pytest.approx(expected, rel=0.05)
    assert np.mean(err) < sigma


def test_reflection_is_never_returned() -> None:
    """Planar points admit a reflection that fits as well; the result must be a proper rotation."""
    rng = np.random.default_rng(1)
    p = _corners()
    q = frames.apply(T_RC_WS, p) + rng.normal(0, 1e-4, p.shape)
    T = absolute_orientation(p, q)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    mirrored = p * np.array([1.0, 1.0, -1.0])  # the same plane, flipped: still a rotation
    assert np.linalg.det(absolute_orientation(p, mirrored)[:3, :3]) == pytest.approx(1.0)


def test_degenerate_and_bad_inputs() -> None:
    line = np.column_stack([np.linspace(0, 0.05, 5), np.zeros(5), np.zeros(5)])
    with pytest.raises(RegistrationError, match="collinear"):
        absolute_orientation(line, line)
    with pytest.raises(InvalidInput, match="at least 3"):
        absolute_orientation(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InvalidInput, match="same shape"):
        absolute_orientation(_corners(), _corners()[:5])


def test_plane_scan_eq6() -> None:
    """A scanned plane with Gaussian out-of-plane noise sigma: eq. (6)'s mean |distance| is
    sigma sqrt(2 / pi); the fitted plane is the true one."""
    rng = np.random.default_rng(2)
    m = 500  # the paper's point count
    sigma = 0.001
    n_true = np.array([0.3, -0.2, 0.93])
    n_true /= np.linalg.norm(n_true)
    u = np.cross(n_true, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n_true, u)
    pts = (rng.uniform(-0.03, 0.03, (m, 1)) * u + rng.uniform(-0.03, 0.03, (m, 1)) * v
           + rng.normal(0, sigma, (m, 1)) * n_true + np.array([0.01, 0.02, -0.15]))
    scan = plane_scan_error(pts)
    assert scan.d_mean == pytest.approx(sigma * np.sqrt(2 / np.pi), rel=0.1)
    assert scan.d_rms == pytest.approx(sigma, rel=0.1)
    assert abs(abs(scan.plane.normal @ n_true) - 1.0) < 1e-4
    assert fit_plane(pts).signed_distance(pts).mean() == pytest.approx(0.0, abs=1e-12)
