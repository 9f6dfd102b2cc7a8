# The DLS-vs-MPC ablation, the paper's still-needle protocol (issue 16's first scenario): every trial runs once with each controller, on the same seed, needle start pose,
# assistant motion and camera faults (everything random is drawn from (seed, trial), never from the
# controller). Reports, per controller: success, tracking RMS, settle time, limit violations and clamps,
# peak joint speed and jerk, solve-time percentiles and time to grasp (summary.json `controllers`).
# Run: needle-pickup run configs/ablation_dls_vs_mpc.yaml --workers 2
job: pickup_trial
seed: 0
trials: 20                     # x 2 controllers = 40 simulated trials
sim_config: sim_gap_fast.yaml  # the reality gap, as in approach_grasp_40.yaml
controller: both
time_budget_s: 30.0
picture: true
video_trials: 0
calibration:
  stereo_views: 12
  registration: touch
  touch_points: 10
assistant:                     # as in approach_grasp_40.yaml
  present_s: 1.0
  start_position_spread_m: 0.008
  start_angle_spread_rad: 0.25
  wander_s: 2.0
  wander_amplitude_m: 0.005
  wander_angle_rad: 0.05
  wander_max_frequency_hz: 0.5
servo:
  control_rate_hz: 500.0
  mpc:
    jerk_limit_scale: 1.5      # issue 16: as configs/dynamic_grasp.yaml (docs/moving-grasp.md#the-limiters-scale)
task:
  still_hold_s: 0.5
  follow_timeout_s: 15.0
  motion_timeout_s: 10.0
