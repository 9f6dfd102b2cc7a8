"""The pick-up trial (``job: pickup_trial``): one closed-loop episode in the simulator, scored on ground truth.

Module map (one concept each):
- `config`: `TrialConfig` and `ScoringConfig`.
- `sim`: the sim config, checked against the estimator's needle and the servo's rate (`prepare_sim`).
- `episode`: `Episode`, the closed loop (camera -> pipeline -> task -> arm) with `step()`; it sees only
  the arm, camera and clock interfaces and the assistant; `EpisodeObserver`, the hooks everything else
  uses.
- `scorer`: `GroundTruthScorer`, the only part that reads ground truth to judge the trial (`Score`).
- `suture`: the suture-ready verdict (six checks) from what the scorer measured.
- `observers`: the picture's arrays (`TrialTrace`), the streamed setpoints (`CommandLog`), the GIF
  (`EpisodeVideo`).
- `record`: `TrialRecord`, the typed record, and its JSON line of ``trials.jsonl``.
- `timeline`: figures from the task's transitions (`task_time`, `state_durations`).
- `pickup`: `run_trial`, one trial: the parts above wired together.
- `picture`: ``trial_XXX.png``.
- `summary`: ``summary.json`` from the records (`summarise`).
- `job`: the job: calibrate once, run the trials through `experiments.runner`, write the results
  (`run`, `run_on`).
"""

from experiments.trial.config import ScoringConfig, TrialConfig
from experiments.trial.job import run, run_on
from experiments.trial.record import TrialRecord
from experiments.trial.sim import prepare_sim, sim_config_for, sim_marker_fractions
from experiments.trial.summary import summarise
from experiments.trial.timeline import state_durations, task_time

__all__ = [
    "ScoringConfig",
    "TrialConfig",
    "TrialRecord",
    "prepare_sim",
    "run",
    "run_on",
    "sim_config_for",
    "sim_marker_fractions",
    "state_durations",
    "summarise",
    "task_time",
]
