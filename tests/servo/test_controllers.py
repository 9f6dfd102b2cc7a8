"""Both control laws: eq. (3) exactly, closed-loop convergence, and the MPC keeping limits DLS must clamp."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import ConfigError, InvalidInput
from planner.kinematics import PSM
from servo import make_controller
from servo.config import DLSConfig, MPCConfig, SafetyConfig, ServoConfig
from servo.dls import DLSController, dls_velocity
from servo.errors import ControllerNotReset, StateOutsideLimits
from servo.mpc import MPCController
from servo.types import CommandSource, ServoTarget


@pytest.fixture(scope="module")
def psm() -> PSM:
    return PSM.default()


def test_dls_step_is_equation_3(psm: PSM) -> None:
    """One DLS step equals J^T (J J^T + lambda^2 I)^-1 e / tau, computed directly from the numpy model."""
    cfg = ServoConfig()
    ctrl = DLSController(psm, cfg)
    q = np.array([0.1, -0.1, 0.13, 0.2, 0.1, -0.2])
    ctrl.reset(q, ctrl.law.velocity(q, ServoTarget.position(psm.fk(q)[:3, 3] + [1e-4, 0, 0])))
    target = ServoTarget.position(psm.fk(q)[:3, 3] + np.array([2e-4, -1e-4, 1.5e-4]))
    J = psm.jacobian(q)[:3]
    e = target.p_rc - psm.fk(q)[:3, 3]
    lam, tau = cfg.dls.damping, cfg.dls.time_constant_s
    expected = J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(3)) @ e / tau
    np.testing.assert_allclose(ctrl.law.velocity(q, target), expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dls_velocity(J, e, lam, 1 / tau), expected, rtol=1e-12, atol=1e-15)


def test_dls_with_orientation_uses_all_six_rows(psm: PSM) -> None:
    ctrl = DLSController(psm, ServoConfig())
    q = np.array([0.1, -0.1, 0.13, 0.2, 0.1, -0.2])
    T = psm.fk(q + np.array([0, 0, 0, 0.01, -0.01, 0.01]))
    v = ctrl.law.velocity(q, ServoTarget.pose(T))
    J = psm.jacobian(q)
    # Close to the target the law is J^-1 e / tau: the wrist moves, the first three joints barely do.
    assert np.abs(v[3:]).max() > 10 * np.abs(v[:3]).max()
    assert np.linalg.cond(J) < 1e4


@pytest.mark.parametrize("kind", ["mpc", "dls"])
@pytest.mark.parametrize("goal", [(-0.02, 0.01, -0.14), (0.03, -0.02, -0.10), (-0.09, 0.0, -0.16)])
def test_closed_loop_converges_to_a_static_target(psm: PSM, kind: str, goal: tuple[float, float, float]) -> None:
    ctrl = make_controller(kind, ServoConfig(), psm)
    ctrl.reset(psm.q_home)
    target = ServoTarget.position(goal)
    for _ in range(4000):  # 4 s at 1 kHz
        cmd = ctrl.step(target)
    err = np.linalg.norm(psm.fk(cmd.q)[:3, 3] - target.p_rc)
    assert err < 1e-5
    # The tip has come to rest (the redundant wrist may still settle for a position-only target).
    assert np.linalg.norm(psm.jacobian(cmd.q)[:3] @ cmd.qd) < 1e-4


def test_closed_loop_tracks_orientation(psm: PSM) -> None:
    q_goal = np.array([0.15, -0.1, 0.14, 0.4, 0.3, -0.2])
    target = ServoTarget.pose(psm.fk(q_goal))
    for kind in ("mpc", "dls"):
        ctrl = make_controller(kind, ServoConfig(), psm)
        ctrl.reset(psm.q_home)
        for _ in range(4000):
            cmd = ctrl.step(target)
        np.testing.assert_allclose(cmd.q, q_goal, atol=1e-4)


def test_mpc_keeps_the_workspace_where_dls_must_be_cut(psm: PSM) -> None:
    """A target outside the workspace box (too close to the RCM): the MPC's own constraints stop it at the
    boundary, so the safety filter never has to cut its commands; DLS drives into the box and is scaled."""
    target = ServoTarget.position([0.0, 0.0, -0.03])  # z above the box's -0.06 m
    cuts = {}
    fallbacks = 0
    for kind in ("mpc", "dls"):
        ctrl = make_controller(kind, ServoConfig(), psm)
        ctrl.reset(psm.q_home)
        events = []
        for _ in range(3000):
            cmd = ctrl.step(target)
            fallbacks += cmd.source is CommandSource.DLS_FALLBACK
            if cmd.source is not CommandSource.DLS_FALLBACK:  # judge each law by its own commands
                events += [e for e in cmd.events if not e.startswith("trim:")]
        z = psm.fk(cmd.q)[2, 3]
        assert z <= ServoConfig().safety.workspace_upper_rc[2] + 1e-12
        assert z > ServoConfig().safety.workspace_upper_rc[2] - 2e-3  # it got to the boundary
        cuts[kind] = events
    assert cuts["mpc"] == [], cuts["mpc"][:5]  # no clamp, no scaling: the MPC planned within the limits
    assert any(e == "scale:workspace" for e in cuts["dls"])
    assert fallbacks < 0.05 * 3000


def test_mpc_reports_solver_status_and_falls_back(psm: PSM) -> None:
    mpc = MPCController(psm, ServoConfig(mpc=MPCConfig(max_iter=1, cold_start_max_iter=1)))  # cannot solve it
    mpc.reset(psm.q_home)
    cmd = mpc.step(ServoTarget.position([-0.02, 0.01, -0.14]))
    assert cmd.source is CommandSource.DLS_FALLBACK
    assert cmd.solver_status != "solved"
    assert cmd.iterations >= 1
    ok = MPCController(psm, ServoConfig())
    ok.reset(psm.q_home)
    cmd = ok.step(ServoTarget.position([-0.02, 0.01, -0.14]))
    assert cmd.source is CommandSource.MPC
    assert cmd.solver_status == "solved"
    assert cmd.solve_time_s > 0.0


def test_controller_contract_errors(psm: PSM) -> None:
    ctrl = make_controller("dls", ServoConfig(), psm)
    with pytest.raises(ControllerNotReset):
        ctrl.step(ServoTarget.position([0, 0, -0.12]))
    bad = psm.q_home.copy()
    bad[4] = 1.5
    with pytest.raises(StateOutsideLimits, match="wrist_pitch"):
        ctrl.reset(bad)
    low = psm.q_home.copy()
    low[2] = 0.03  # joint range allows it; the RCM rule does not
    with pytest.raises(StateOutsideLimits, match="insertion"):
        ctrl.reset(low)
    with pytest.raises(InvalidInput):
        ServoTarget.position([0.0, np.nan, -0.1])
    with pytest.raises(ConfigError, match="controller"):
        make_controller("pid", ServoConfig(), psm)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("factory", "key"),
    [(lambda: MPCConfig(horizon=0), "horizon"), (lambda: DLSConfig(damping=-1.0), "damping"),
     (lambda: SafetyConfig(velocity_scale=2.0), "velocity_scale"),
     (lambda: SafetyConfig(workspace_lower_rc=(0.0, 0.0, 0.0), workspace_upper_rc=(0.0, 0.1, 0.1)),
      "workspace_upper_rc"),
     (lambda: ServoConfig(control_rate_hz=float("nan")), "control_rate_hz"),
     (lambda: ServoConfig(mpc={"horizon": 0}), "mpc.horizon")],  # a key relative to the object built
)
def test_bad_config_names_the_key(factory, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        factory()
    assert info.value.key_path == key
