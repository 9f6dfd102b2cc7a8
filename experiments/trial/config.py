"""The pick-up trial's config (``job: pickup_trial``): what a run of trials does and how it is scored."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from experiments.assistant import AssistantConfig
from experiments.calibration import CalibrationConfig
from experiments.trial.compute import ComputeConfig
from planner.schema import Bool, Float, Int, Str, config_dataclass
from servo.config import ServoConfig
from servo.task import TaskConfig


@config_dataclass
class ScoringConfig:
    # The desired grasp: the paper's 2/3 of the needle from the tip (configs/grasp.yaml prior s_mean).
    desired_fraction_from_tip: Float = Field(2.0 / 3.0, ge=0.0, le=1.0)
    # Held within 2 prior standard deviations (s_std 0.05) of it counts as the desired place.
    fraction_tolerance: Float = Field(0.1, ge=0.0, le=1.0)
    # Suture-ready: the jaws within this of perpendicular to the needle plane (issue 13; the SRC's "gripper
    # orthogonal to the plane of the needle"; docs/scoring.md#suture-ready) [deg].
    jaw_perpendicular_tolerance_deg: Float = Field(10.0, ge=0.0, le=90.0)


@config_dataclass
class TrialConfig:
    job: Literal["pickup_trial"]
    seed: Int = Field(0, ge=0, le=2**31 - 1)
    trials: Int = Field(1, ge=1, le=10_000)
    sim_config: Str = "sim_default.yaml"
    # "both" is the ablation: every trial runs once with each controller, on the same seed and needle path.
    controller: Literal["mpc", "dls", "both"] = "mpc"
    # A trial ends after this much sim time whatever the state [s]; the paper's task took 8 s.
    time_budget_s: Float = Field(40.0, ge=1.0, le=600.0)
    picture: Bool = True
    # Trials 0 .. video_trials-1 also get trial_XXX.gif: the left view with the estimate, the plan and the state.
    video_trials: Int = Field(0, ge=0, le=10_000)
    calibration: CalibrationConfig = Field(default_factory=CalibrationConfig)
    assistant: AssistantConfig = Field(default_factory=AssistantConfig)
    scoring: ScoringConfig = Field(default_factory=ScoringConfig)
    servo: ServoConfig = Field(default_factory=lambda: ServoConfig(control_rate_hz=500.0))
    task: TaskConfig = Field(default_factory=TaskConfig)
    # Compute latency on the sim clock (experiments/trial/compute.py); off by default: today's records.
    compute: ComputeConfig = Field(default_factory=ComputeConfig)
    # What the estimator fits (estimation.config.EstimationConfig.features, docs/estimation.md): the three
    # bands alone, the bands and the wire's image, or the wire alone (then the sim paints no bands).
    # Default "markers+wire" since issue 14 (docs/estimation.md): the README's results name what they used.
    needle_features: Literal["markers", "markers+wire", "wire"] = "markers+wire"
