# The paper's §IV-B experiment: 40 trials of follow, approach and grasp, with the needle moved by the
# assistant. Counts of success / miss (< 4 mm) / fail (> 20 mm) beside the paper's 32 / 3 / 5, the per-axis
# tool-tip error boxplot (the paper's Fig. 6a) and the task time (the paper: 8 s).
# Run: needle-pickup run configs/approach_grasp_40.yaml --workers 2
job: pickup_trial
seed: 0
trials: 40
sim_config: sim_gap_fast.yaml  # the reality gap (kinematic and camera errors, noise, drops, latency)
controller: mpc
needle_features: markers+wire  # markers | markers+wire | wire (markerless: the sim paints no bands); docs/estimation.md
time_budget_s: 30.0            # a trial ends here whatever its state (the paper's task took 8 s)
picture: true
video_trials: 2
calibration:
  stereo_views: 12
  registration: touch          # the paper's 10 touched corners, under the reality gap
  touch_points: 10
assistant:
  present_s: 1.0               # the assistant brings the needle to a new place each trial ...
  start_position_spread_m: 0.008   # ... within +-8 mm (x, y) and +-4 mm (z, depth) of the scene's nominal pose
  start_angle_spread_rad: 0.25     # ... turned by up to ~14 deg
  wander_s: 2.0                # then moves it about for 2 s
  wander_amplitude_m: 0.005
  wander_angle_rad: 0.05
  wander_max_frequency_hz: 0.5
servo:
  control_rate_hz: 500.0       # the simulator's control rate
  mpc:
    jerk_limit_scale: null     # off (the published figures); 1.0 bounds the setpoints' jerk (issue 16, servo.jerk)
task:
  still_hold_s: 0.5
  follow_timeout_s: 15.0
  motion_timeout_s: 10.0
