# Issue 15, tool feedback (docs/tool-feedback.md): approach_grasp_40_bench.yaml with the tool's orange bands
# painted, the lumped-error filter correcting the calibration every frame, and the grasp planned again at
# the pre-grasp in the frame corrected there. The ablation, on identical seeds and renders:
#   needle-pickup run configs/tool_feedback_40.yaml --workers 2 [--set sim_config=sim_bench_src_tool.yaml]
#   ... --set servo.tool_feedback=false --set task.replan_at_pregrasp=false \
#       --set task.correct_at_grasp=false --out results/tool_feedback_40_off
job: pickup_trial
seed: 0
trials: 40
sim_config: sim_bench_dvrk_tool.yaml  # sim_bench_dvrk.yaml (a dVRK as shipped) with the tool bands painted
controller: mpc
time_budget_s: 30.0            # a trial ends here whatever its state (the paper's task took 8 s)
picture: true
video_trials: 2
calibration:
  stereo_views: 12
  registration: touch          # the paper's 10 touched corners, under the reality gap
  touch_points: 10
  operator: human              # teleoperated touches with physiological tremor (experiments/operator.py)
assistant:
  present_s: 1.0               # the assistant brings the needle to a new place each trial ...
  start_position_spread_m: 0.008   # ... within +-8 mm (x, y) and +-4 mm (z, depth) of the scene's nominal pose
  start_angle_spread_rad: 0.25     # ... turned by up to ~14 deg
  wander_s: 2.0                # then moves it about for 2 s
  wander_amplitude_m: 0.005
  wander_angle_rad: 0.05
  wander_max_frequency_hz: 0.5
needle_features: markers+wire  # the estimator of issue 14
compute:
  enabled: true                # perception, planning and control advance the sim clock (bench medians)
servo:
  control_rate_hz: 500.0       # the simulator's control rate
  tool_feedback: true          # the ablation switch (servo/config.py)
task:
  replan_at_pregrasp: true     # correct at the end of the move (servo/task_types.py) ...
  correct_at_grasp: true       # ... and at the grasp, on the relative pose seen there (servo/grasp_correction.py)
  still_hold_s: 0.5
  follow_timeout_s: 15.0
  motion_timeout_s: 10.0
