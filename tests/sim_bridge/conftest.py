"""Shared fixtures for the sim_bridge tests. Worlds are expensive (~1 s): one per module."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import pytest

from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()
