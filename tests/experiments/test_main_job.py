"""The README's main job picks the needle up: one real closed-loop trial of configs/default.yaml, in CI.

Nothing is mocked: the stereo rig and ``T_ws_ee`` are calibrated from rendered boards and ``T_rc_ws`` from
touched corners; each rendered frame goes through the estimator; the grasp planner, the MPC and the task
state machine drive the simulated PSM through its CRTK interfaces; the assistant lets go when the task
enters VERIFY. Ground truth only scores the trial and plays the assistant (`experiments.trial`).

To fit the quick suite (< 60 s on 2 cores; ~25 s here) it differs from ``needle-pickup run
configs/default.yaml`` in these ways only, none of them in the loop's logic:
- the ideal bench (sim_default.yaml: physics, scene, camera model, no reality gap) is RENDERED without
  multisampling and shadows: the same 640x480 frames at 25 fps with aliased edges, ~3x cheaper to render
  (sim_gap_fast.yaml's trade for batch runs);
- 4 touched corners instead of 10 (the registration is exact on the ideal bench either way);
- a 15 s time budget instead of 40 s (the trial is done at ~9.4 s of sim time), so a broken loop fails
  fast;
- no picture, GIF or report, and the trial runs in the job's worker (`PickupWorker`) without the runner.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments.calibration import calibrate
from experiments.config import apply_overrides, build, read_yaml
from experiments.trial import TrialConfig, prepare_sim
from experiments.trial.job import PickupWorker
from sim_bridge.grasp_eval import HOLD_DRIFT_TOLERANCE
from sim_bridge.world import SimWorld

REPO = Path(__file__).resolve().parents[2]
TIME_BUDGET_S = 15.0
# The needle's true rise over VERIFY may differ from the tool's 10 mm lift by this much [m]: a needle
# held by friction moves with the jaws (HOLD_DRIFT_TOLERANCE in the tip frame); one that slipped or
# dropped does not rise at all.
RISE_TOLERANCE_M = 0.001


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("main_job")
    sim_yaml = out / "sim_default_fast_render.yaml"
    sim_yaml.write_text(f"base: {REPO / 'configs' / 'sim_default.yaml'}\n"
                        "camera:\n  msaa_samples: 0\n  shadows: false\n")
    doc = apply_overrides(read_yaml(REPO / "configs" / "default.yaml"), [
        f"sim_config={sim_yaml}", "calibration.touch_points=4", f"time_budget_s={TIME_BUDGET_S}",
        "picture=false", "video_trials=0"])
    cfg = build(TrialConfig, doc)
    sim_cfg = prepare_sim(cfg)
    with SimWorld(sim_cfg) as world:
        cal = calibrate(world, cfg.calibration, cfg.seed)
        return PickupWorker(cfg, sim_cfg, cal, out, world).run((0, cfg.controller))


def test_the_main_job_picks_up_the_needle(record: dict) -> None:
    assert record["error"] is None, record["error"]
    assert record["outcome"] == "success", (record["outcome"], record["end_reason"])
    assert record["task_completed"], record["end_reason"]
    assert record["final_state"] == "done"
    assert record["sim_time_s"] < TIME_BUDGET_S
    # No ground-truth shortcut: T_rc_ws came from the touched corners.
    assert record["shortcuts"] == []
    assert record["calibration"]["T_rc_ws_source"].startswith("touch registration")
    # Success means held at the desired place: 2/3 of the needle from the tip, within the tolerance.
    assert abs(record["grasp_arc_fraction_from_tip"] - 2.0 / 3.0) <= 0.1


def test_the_needle_is_held_by_friction_through_the_lift(record: dict) -> None:
    """The assistant let go as VERIFY began, before the lift; then the PSM's jaws alone held the needle: both
    blades in contact, the needle still in the tip frame, and it rose with the 10 mm lift."""
    verify_at = next(t for t, _src, dst, _ in record["transitions"] if dst == "verify")
    assert record["assistant_released_at_s"] == pytest.approx(verify_at)
    hold = record["hold"]
    assert record["held"]
    assert hold["held"]
    assert hold["contacts_a"] > 0
    assert hold["contacts_b"] > 0
    assert hold["drift_max"] < HOLD_DRIFT_TOLERANCE
    rise_mm = record["true_needle_rise_ws_mm"]
    assert rise_mm[2] == pytest.approx(10.0, abs=RISE_TOLERANCE_M * 1e3)
    assert abs(rise_mm[0]) < RISE_TOLERANCE_M * 1e3
    assert abs(rise_mm[1]) < RISE_TOLERANCE_M * 1e3
