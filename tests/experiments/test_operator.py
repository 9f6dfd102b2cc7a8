"""The human operator of the touch registration and the plane scan (experiments/operator.py)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.calibration_experiment import CalibrationExperimentConfig, touch_figures
from experiments.operator import HumanOperator, HumanOperatorConfig, Tremor
from planner.kinematics import PSM
from sim_bridge.world import SimWorld

RATE_HZ = 500.0


def _tremor_signal(cfg: HumanOperatorConfig, seconds: float = 20.0) -> np.ndarray:
    tremor = Tremor.from_config(cfg, np.random.default_rng(3))
    t = np.arange(round(seconds * RATE_HZ)) / RATE_HZ
    return np.array([tremor.at(float(x)) for x in t])  # (n, 3) [m]


@pytest.mark.parametrize(("rms", "lo", "hi"), [(0.0002, 8.0, 12.0), (0.0004, 9.0, 11.0)])
def test_the_tremor_spectrum_peaks_in_its_band_with_the_configured_amplitude(rms: float, lo: float, hi: float) -> None:
    x = _tremor_signal(HumanOperatorConfig(tremor_rms_m=rms, tremor_low_hz=lo, tremor_high_hz=hi))
    f = np.fft.rfftfreq(len(x), 1.0 / RATE_HZ)
    for axis in range(3):
        s = x[:, axis]
        assert float(np.sqrt(np.mean(s**2))) == pytest.approx(rms, rel=0.05)  # RMS per axis
        power = np.abs(np.fft.rfft(s)) ** 2
        assert lo <= f[int(np.argmax(power))] <= hi
        in_band = power[(f >= lo) & (f <= hi)].sum() / power.sum()
        assert in_band > 0.95, in_band
    assert np.corrcoef(x.T)[0, 1] == pytest.approx(0.0, abs=0.1)  # independent axes


def test_no_tremor_is_no_motion() -> None:
    assert float(np.abs(_tremor_signal(HumanOperatorConfig(tremor_rms_m=0.0), 1.0)).max()) == 0.0


@pytest.fixture(scope="module")
def gap_world() -> SimWorld:
    world = SimWorld("configs/sim_gap.yaml")
    world.camera.set_streaming(False)
    yield world
    world.close()


def test_the_touched_point_is_nominal_fk_of_the_measured_joints_not_the_true_tip(gap_world: SimWorld) -> None:
    world = gap_world
    world.reset()
    world.calibration_session()  # park the needle and grasper
    world.arm.jaw.move_jp(0.0)
    psm, gt = PSM(world.params), world.ground_truth
    jaw_end = np.array([0.0, 0.0, world.params.jaw.length, 1.0])
    person = HumanOperator(world, psm, HumanOperatorConfig(), seed=0)
    corner = np.array([0.03, 0.03, 0.0])
    person.bring_over(corner, 0.3)
    person.press_on(corner, 0.3)
    recorded = person.recorded_rc()
    q_meas, q_true = world.arm.measured_js().position, gt.q_true()
    true_rc = (gt.T_rc_tip() @ jaw_end)[:3]
    # recorded - true = FK(measured) - FK(true): the reality gap at this configuration, exactly.
    gap = (psm.fk(q_meas) @ jaw_end)[:3] - (psm.fk(q_true) @ jaw_end)[:3]
    np.testing.assert_allclose(recorded - true_rc, gap, atol=1e-9)
    assert float(np.linalg.norm(gap)) > 3e-4  # sim_gap.yaml: ~1 mm at the tip
    # The tip pressed on the board: the true jaw end within 1.5 mm above the corner, in tremor and contact.
    true_ws = person.true_jaw_end_ws()
    assert -2e-4 < true_ws[2] < 1.5e-3
    assert float(np.linalg.norm(true_ws[:2] - corner[:2])) < 1e-3


@pytest.mark.slow
def test_the_human_registration_residual_is_larger_than_the_scripted_one_but_under_a_millimetre(
        gap_world: SimWorld) -> None:
    world = gap_world
    psm = PSM(world.params)
    out = {}
    for operator in ("scripted", "human"):
        world.reset()
        world.calibration_session()
        world.arm.jaw.move_jp(0.0)
        cfg = CalibrationExperimentConfig(job="calibration", touch_points=10, heldout_points=5, operator=operator)
        _, touch = touch_figures(world, psm, cfg)
        out[operator] = touch
    s, h = out["scripted"], out["human"]
    assert h["heldout"]["mean"] > s["heldout"]["mean"]
    assert h["fit"]["mean"] > s["fit"]["mean"]
    assert h["heldout"]["mean"] < 1.0  # [mm]
    assert h["operator_placement_error_mm"]["mean"] > s["operator_placement_error_mm"]["mean"]
