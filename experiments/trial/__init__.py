"""The pick-up trial (``job: pickup_trial``): one closed-loop episode in the simulator, scored on ground truth.

Module map:
- `config`: `TrialConfig` and `ScoringConfig`.
- `job`: building the world, calibrating, running trials through the runner, summarising.
"""

from experiments.trial.config import ScoringConfig, TrialConfig
from experiments.trial.job import (
    prepare_sim,
    run,
    run_on,
    sim_config_for,
    sim_marker_fractions,
    state_durations,
    summarise,
    task_time,
)

__all__ = [
    "ScoringConfig",
    "TrialConfig",
    "prepare_sim",
    "run",
    "run_on",
    "sim_config_for",
    "sim_marker_fractions",
    "state_durations",
    "summarise",
    "task_time",
]
