"""Shared fixtures: one PSM for the session."""

from __future__ import annotations

import pytest

from planner.kinematics import PSM


@pytest.fixture(scope="session")
def psm() -> PSM:
    return PSM.default()
