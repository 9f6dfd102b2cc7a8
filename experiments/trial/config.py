"""The pick-up trial's config (``job: pickup_trial``): what a run of trials does and how it is scored."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from experiments.assistant import AssistantConfig
from experiments.calibration import CalibrationConfig
from servo.config import ServoConfig
from servo.task import TaskConfig


@dataclass(frozen=True)
class ScoringConfig:
    # The desired grasp: the paper's 2/3 of the needle from the tip (configs/grasp.yaml prior s_mean).
    desired_fraction_from_tip: float = field(default=2.0 / 3.0, metadata={"range": (0.0, 1.0)})
    # Held within 2 prior standard deviations (s_std 0.05) of it counts as the desired place.
    fraction_tolerance: float = field(default=0.1, metadata={"range": (0.0, 1.0)})


@dataclass(frozen=True)
class TrialConfig:
    job: Literal["pickup_trial"]
    seed: int = field(default=0, metadata={"range": (0, 2**31 - 1)})
    trials: int = field(default=1, metadata={"range": (1, 10_000)})
    sim_config: str = "sim_default.yaml"
    # "both" is the ablation: every trial runs once with each controller, on the same seed and needle path.
    controller: Literal["mpc", "dls", "both"] = "mpc"
    # A trial ends after this much sim time whatever the state [s]; the paper's task took 8 s.
    time_budget_s: float = field(default=40.0, metadata={"range": (1.0, 600.0)})
    picture: bool = True
    # Trials 0 .. video_trials-1 also get trial_XXX.gif: the left view with the estimate, the plan and the state.
    video_trials: int = field(default=0, metadata={"range": (0, 10_000)})
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    assistant: AssistantConfig = field(default_factory=AssistantConfig)
    scoring: ScoringConfig = field(default_factory=ScoringConfig)
    servo: ServoConfig = field(default_factory=lambda: ServoConfig(control_rate_hz=500.0))
    task: TaskConfig = field(default_factory=TaskConfig)
