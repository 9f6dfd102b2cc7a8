"""Analytic and DLS inverse kinematics: round trips, convergence, the paper's Table I, typed failures."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from planner.errors import InvalidInput, JointLimitError, RCMLimitError, Unreachable
from planner.frames import transform
from planner.ik import DLSStatus, analytic_ik, dls_ik
from planner.kinematics import PSM
from planner.psm_params import CONFIG_DIR
from tests.planner.sampling import random_configs

ROUND_TRIP_N = 10_000
ROUND_TRIP_TOL = 1e-9  # [m] and [rad], issue 2


def table1_ideal_positions_m() -> np.ndarray:
    with (CONFIG_DIR / "paper_reference.yaml").open() as f:
        doc = yaml.safe_load(f)
    return np.array(doc["table1"]["ideal_position_mm"], dtype=float) / 1000.0


def test_analytic_round_trip(psm: PSM) -> None:
    """FK -> IK -> FK on 10,000 random in-limit configurations (insertion >= 50 mm)."""
    worst_q = worst_p = worst_R = 0.0
    for q in random_configs(psm, ROUND_TRIP_N, seed=1):
        T = psm.fk(q)
        q_ik = analytic_ik(psm, T, q_ref=q)
        T_ik = psm.fk(q_ik)
        worst_q = max(worst_q, float(np.abs(q_ik - q).max()))
        worst_p = max(worst_p, float(np.abs(T_ik[:3, 3] - T[:3, 3]).max()))
        worst_R = max(worst_R, float(np.abs(T_ik[:3, :3] - T[:3, :3]).max()))
    assert worst_q < ROUND_TRIP_TOL
    assert worst_p < ROUND_TRIP_TOL
    assert worst_R < ROUND_TRIP_TOL


def test_analytic_roll_alias_follows_reference(psm: PSM) -> None:
    """Roll spans +-260 deg, so q4 and q4 - 2 pi reach the same pose: q_ref picks the alias."""
    q = np.array([0.1, -0.2, 0.12, 2.0, 0.3, -0.4])
    T = psm.fk(q)
    near_zero = analytic_ik(psm, T)
    assert near_zero[3] == pytest.approx(2.0, abs=1e-12)
    alias = analytic_ik(psm, T, q_ref=q - np.array([0, 0, 0, 2 * np.pi, 0, 0]))
    assert alias[3] == pytest.approx(2.0 - 2 * np.pi, abs=1e-12)
    np.testing.assert_allclose(psm.fk(alias), T, atol=1e-12)


def test_dls_converges_from_nearby_seeds(psm: PSM) -> None:
    """Seeds within 0.2 rad per revolute joint (20 mm insertion): >= 99.9 % converge to 1e-6 m."""
    rng = np.random.default_rng(2)
    n = 2000
    converged = 0
    for q in random_configs(psm, n, seed=3):
        delta = rng.uniform(-0.2, 0.2, psm.n_joints)
        delta[psm.insertion_index] *= 0.1  # 0.2 rad at a 0.1 m lever ~ 20 mm
        seed = np.clip(q + delta, psm.cartesian_lower, psm.upper)
        result = dls_ik(psm, psm.fk(q), seed)
        reached = np.linalg.norm(psm.fk(result.q)[:3, 3] - psm.fk(q)[:3, 3])
        assert psm.within_limits(result.q)  # every iterate is projected inside the limits
        if result.converged and reached < 1e-6:
            converged += 1
    assert converged / n >= 0.999


def test_dls_reports_iterations_and_error(psm: PSM) -> None:
    q = np.array([0.2, 0.1, 0.15, -0.5, 0.4, 0.3])
    result = dls_ik(psm, psm.fk(q), psm.q_home)
    assert result.status is DLSStatus.CONVERGED
    assert 1 <= result.iterations <= 100
    assert result.error.position <= 1e-9
    assert result.error.rotation <= 1e-9
    np.testing.assert_allclose(result.q, q, atol=1e-8)  # unique solution in range


@pytest.mark.parametrize("row", range(15))
def test_paper_table1_reachable_by_both(psm: PSM, row: int) -> None:
    """Each 'ideal position' of the paper's Table I, with the home orientation, by both IK methods."""
    p = table1_ideal_positions_m()[row]
    T = transform(psm.fk(psm.q_home)[:3, :3], p)
    q_a = analytic_ik(psm, T)
    np.testing.assert_allclose(psm.fk(q_a)[:3, 3], p, atol=1e-9)
    result = dls_ik(psm, T, psm.q_home)
    assert result.converged, result
    np.testing.assert_allclose(psm.fk(result.q)[:3, 3], p, atol=1e-9)
    np.testing.assert_allclose(result.q, q_a, atol=1e-7)


@pytest.mark.parametrize(
    ("index", "value", "joint"),
    # No roll case: roll spans more than 2 pi, so every roll angle has an in-range alias.
    [(0, 1.7, "outer_yaw"), (1, -1.0, "outer_pitch"), (4, 1.45, "wrist_pitch"), (5, -1.5, "wrist_yaw"),
     (2, 0.25, "insertion")],
)
def test_out_of_range_target_names_the_joint(psm: PSM, index: int, value: float, joint: str) -> None:
    q = np.array([0.1, 0.1, 0.12, 0.2, 0.2, 0.2])
    q[index] = value
    T = psm.fk(q)  # FK itself is pure geometry and accepts any q
    with pytest.raises(JointLimitError) as info:
        analytic_ik(psm, T, q_ref=q)
    assert info.value.joint == joint
    assert info.value.value == pytest.approx(value, abs=1e-9)
    assert joint in str(info.value)
    i = psm.joint_names.index(joint)
    assert (info.value.lower, info.value.upper) == (psm.lower[i], psm.upper[i])


def test_insertion_below_rcm_rule(psm: PSM) -> None:
    """Joint range allows 0 m, but Cartesian goals need the shaft 45 mm past the RCM."""
    T = psm.fk([0.0, 0.0, 0.03, 0.0, 0.0, 0.0])
    with pytest.raises(RCMLimitError) as info:
        analytic_ik(psm, T)
    assert info.value.rule == "min_insertion"
    assert info.value.limit == pytest.approx(0.045)


def test_goal_at_the_rcm_is_refused(psm: PSM) -> None:
    T = transform(np.eye(3), np.array([0.0, 0.0, -0.0005]))
    for solve in (lambda: analytic_ik(psm, T), lambda: dls_ik(psm, T, psm.q_home)):
        with pytest.raises(RCMLimitError) as info:
            solve()
        assert info.value.rule == "min_goal_distance_from_rcm"


def test_dls_failure_names_the_blocking_joint(psm: PSM) -> None:
    q = np.array([0.1, 0.1, 0.12, 0.2, 1.5, 0.2])  # wrist pitch 86 deg > 80 deg limit
    seed = np.array([0.1, 0.1, 0.12, 0.2, 1.3, 0.2])
    result = dls_ik(psm, psm.fk(q), seed)
    assert not result.converged
    assert "wrist_pitch" in result.joints_at_limit
    assert psm.within_limits(result.q)
    with pytest.raises(JointLimitError) as info:
        result.raise_if_failed(psm)
    assert info.value.joint == "wrist_pitch"


@pytest.mark.parametrize(
    "bad",
    [np.eye(3), np.full((4, 4), np.nan), np.diag([2.0, 1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0, 1.0]), "pose"],
)
def test_bad_pose_is_invalid_input(psm: PSM, bad: object) -> None:
    with pytest.raises(InvalidInput):
        analytic_ik(psm, bad)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput):
        dls_ik(psm, bad, psm.q_home)  # type: ignore[arg-type]


def test_bad_seed_and_settings(psm: PSM) -> None:
    T = psm.fk(psm.q_home)
    with pytest.raises(InvalidInput, match="q0"):
        dls_ik(psm, T, [0.0, 0.0, 0.12])
    with pytest.raises(InvalidInput, match="insertion"):
        dls_ik(psm, T, [0.0, 0.0, 0.01, 0.0, 0.0, 0.0])  # seed below the RCM rule
    with pytest.raises(InvalidInput, match="damping"):
        dls_ik(psm, T, psm.q_home, damping=float("nan"))
    with pytest.raises(InvalidInput, match="max_iterations"):
        dls_ik(psm, T, psm.q_home, max_iterations=0)


def test_unreachable_is_the_common_root() -> None:
    assert issubclass(JointLimitError, Unreachable)
    assert issubclass(RCMLimitError, Unreachable)
