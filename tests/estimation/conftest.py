"""Shared fixtures of the estimation tests: the nominal endoscope rig, the needle model, the config."""

from __future__ import annotations

import numpy as np
import pytest

from estimation.camera import CameraIntrinsics, StereoRig
from estimation.config import EstimationConfig
from estimation.needle import NeedleModel
from planner import frames

# The synthetic endoscope of the issue: 640x480, f = 800 px, 5 mm baseline.
WIDTH, HEIGHT, FOCAL_PX, BASELINE = 640, 480, 800.0, 0.005


@pytest.fixture
def rig() -> StereoRig:
    return StereoRig.parallel(WIDTH, HEIGHT, FOCAL_PX, BASELINE)


@pytest.fixture
def distorted_rig() -> StereoRig:
    """A slightly verged rig with lens distortion and unequal cameras (like a real calibration)."""
    K1 = np.array([[805.0, 0.0, 322.0], [0.0, 803.0, 241.5], [0.0, 0.0, 1.0]])
    K2 = np.array([[798.0, 0.0, 317.5], [0.0, 799.5, 238.0], [0.0, 0.0, 1.0]])
    d1 = np.array([-0.12, 0.05, 0.0008, -0.0005, 0.0])
    d2 = np.array([-0.10, 0.03, -0.0004, 0.0006, 0.0])
    R = frames.so3_exp(np.array([0.004, -0.02, 0.003]))
    T = frames.transform(R, np.array([-0.005, 0.0001, 0.0002]))
    left, right = CameraIntrinsics(WIDTH, HEIGHT, K1, d1, "left"), CameraIntrinsics(WIDTH, HEIGHT, K2, d2, "right")
    return StereoRig(left, right, T)


@pytest.fixture
def model() -> NeedleModel:
    return NeedleModel.from_yaml()


@pytest.fixture
def config() -> EstimationConfig:
    return EstimationConfig.from_yaml()
