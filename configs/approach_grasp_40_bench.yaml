# approach_grasp_40.yaml on the issue-13 bench, as unkind as a real dVRK (docs/reality-gap.md): a kinematic
# gap preset (default: the dVRK as shipped), a compliant assistant, tool collisions, compute time on the sim
# clock and a human operator (tremor) touching the registration corners. Scored as approach_grasp_40.yaml,
# with suture-ready beside the paper's classes. Run it per preset:
#   needle-pickup run configs/approach_grasp_40_bench.yaml --workers 2 --set sim_config=sim_bench_gap.yaml
#   (sim_bench_gap.yaml, sim_bench_dvrk.yaml, sim_bench_src.yaml)
job: pickup_trial
seed: 0
trials: 40
sim_config: sim_bench_dvrk.yaml  # a dVRK as shipped, compliant assistant, collisions; camera faults of sim_gap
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
needle_features: markers     # markers | markers+wire | wire (default markers+wire): what the estimator fits
compute:
  enabled: true                # perception, planning and control advance the sim clock (bench medians)
servo:
  control_rate_hz: 500.0       # the simulator's control rate
task:
  still_hold_s: 0.5
  follow_timeout_s: 15.0
  motion_timeout_s: 10.0
