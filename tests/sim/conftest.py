"""Shared fixtures for the sim_bridge tests. Worlds are expensive (~1 s): one per module."""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sim_bridge.world import SimWorld


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()
