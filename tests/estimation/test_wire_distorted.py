"""The wire's evidence on a calibrated (distorted) camera: ideal pixels go to raw pixels and back (a round
trip), so the wire is searched where it is in the image. The double application of K this test guards
against lost the wire on every calibrated rig (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.camera import CameraIntrinsics
from estimation.wire import _to_raw, evidence_window


def _camera() -> CameraIntrinsics:
    K = np.array([[578.4, 0.0, 319.8], [0.0, 578.4, 240.4], [0.0, 0.0, 1.0]])
    return CameraIntrinsics(640, 480, K, np.array([-0.2, 0.1, 0.001, -0.0005, 0.0]))


def test_ideal_to_raw_round_trips_through_undistort() -> None:
    cam = _camera()
    uv = np.array([[320.0, 240.0], [380.0, 200.0], [100.0, 420.0], [600.0, 40.0]])
    raw = _to_raw(cam, uv)
    np.testing.assert_allclose(cam.undistort(raw), uv, atol=1e-6)
    assert np.abs(raw - uv).max() > 1.0  # [px] the corners do move: the test sees a wrong mapping


def test_the_evidence_window_is_around_the_raw_pixels() -> None:
    cam = _camera()
    uv = np.array([[560.0, 60.0], [600.0, 40.0]])
    x0, y0, x1, y1 = evidence_window(cam, uv, 12)
    raw = _to_raw(cam, uv)
    assert x0 <= raw[:, 0].min()
    assert raw[:, 0].max() <= x1
    assert y0 <= raw[:, 1].min()
    assert raw[:, 1].max() <= y1
    assert x1 - x0 < 200  # a window, not the whole image


def test_tilt_from_the_line_of_sight_has_known_answers() -> None:
    import math

    from estimation.wire_fit import tilt_from_line_of_sight_deg

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.12]  # on the optical axis, normal along it: face-on
    assert tilt_from_line_of_sight_deg(T) == 0.0
    a = math.radians(60.0)
    T[:3, :3] = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    assert tilt_from_line_of_sight_deg(T) == pytest.approx(60.0, abs=1e-9)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # turned over: still face-on (the angle ignores the sign)
    assert tilt_from_line_of_sight_deg(T) == pytest.approx(0.0, abs=1e-9)
