# ablation_dls_vs_mpc.yaml on the issue-13 bench (as approach_grasp_40_bench.yaml: a kinematic gap preset,
# compliant assistant, tool collisions, compute on the sim clock, a human operator). Every trial runs once
# with each controller on the same seed, needle path and faults. Run it per preset:
#   needle-pickup run configs/ablation_dls_vs_mpc_bench.yaml --workers 2 --set sim_config=sim_bench_<gap|dvrk|src>.yaml
job: pickup_trial
seed: 0
trials: 20                     # x 2 controllers = 40 simulated trials
sim_config: sim_bench_dvrk.yaml  # as approach_grasp_40_bench.yaml
controller: both
time_budget_s: 30.0
picture: true
video_trials: 0
calibration:
  stereo_views: 12
  registration: touch
  touch_points: 10
  operator: human
assistant:                     # as in approach_grasp_40.yaml
  present_s: 1.0
  start_position_spread_m: 0.008
  start_angle_spread_rad: 0.25
  wander_s: 2.0
  wander_amplitude_m: 0.005
  wander_angle_rad: 0.05
  wander_max_frequency_hz: 0.5
compute:
  enabled: true
servo:
  control_rate_hz: 500.0
task:
  still_hold_s: 0.5
  follow_timeout_s: 15.0
  motion_timeout_s: 10.0
