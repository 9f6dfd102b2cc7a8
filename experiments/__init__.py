"""experiments: runs configs, drives and scores trials, writes results and reports, benchmarks.

The only package that may import every other one, and the only one that uses the simulator's ground
truth (for scoring and to play the humans, docs/architecture.md); nothing imports it.

Module map (one concept each):

- `cli`, `__main__`: the ``needle-pickup`` command (``run``, ``report``, ``bench``); `config`: the job
  configs, with ``--set key.path=value`` overrides; `errors`: `ExperimentError`, `Interrupted`;
- `runner`, `results`: trials one by one, in a process pool or on Ray, each record appended to
  ``trials.jsonl`` as it finishes (``--resume``); `environment`: machine, versions and commit of a run;
- `trial` (subpackage): the pick-up trial, the closed-loop episode, its ground-truth scoring
  (docs/scoring.md) and its typed record;
- `assistant`: the scripted surgical assistant; `calibration`: the stereo rig, ``T_ws_ee`` and the touch
  registration ``T_rc_ws`` from rendered boards;
- `calibration_experiment`, `path_planning`, `kinematics_dry_run`, `robustness`: the other jobs (the
  paper's calibration accuracy and Table I, the simulator-free dry run, one-factor robustness sweeps);
- `servo_metrics`: the DLS-vs-MPC ablation's metrics; `video`: the trial GIF;
- `report`, `report_format`, `report_plots`, `stats`, `paper`: ``report.md`` and its figures beside the
  paper's numbers (``configs/paper_reference.yaml``);
- `bench` (subpackage): ``needle-pickup bench``, one module per domain behind one registry.
"""
