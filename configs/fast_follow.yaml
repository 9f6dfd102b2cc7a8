# Issue 16, scenario 2: following a fast needle (peak ~30 mm/s), DLS vs MPC on the same seeds, needle poses
# and assistant motion (controller: both, as configs/ablation_dls_vs_mpc.yaml). The MPC tracks the needle
# filter's constant-velocity prediction over its horizon (task.predict_target) with jerk-bounded setpoints;
# DLS reacts to the error. What separates them: tracking RMS, settle time, jerk (stream and servo-only),
# constraint activity (summary.json `controllers`, report.md "DLS vs MPC"). Then the assistant holds the
# needle still and the paper's still protocol grasps it, so every trial completes and is scored.
#
# The needle's speed (sim_bridge.grasper.RandomWander: per ws axis, amplitude x the mean of three sinusoids
# of frequency U(0.2, 1.0) x max_frequency, plus the rotation's 12 mm lever from the assistant's hold to the
# needle centre), Monte Carlo over 100 wander seeds, needle centre, after the 0.5 s ramp, over 6 s:
#   amplitude 12 mm, 0.05 rad, max 1.0 Hz: peak speed median 27.9 mm/s (p90 34.1, max 36.6), mean speed
#   median 16.0 mm/s (p10 12.9, p90 19.3). (The ablation's 5 mm at 0.5 Hz: peak 4.7 mm/s.)
# What it asks of the arm (dVRK limits, configs/psm_lnd400006.yaml: outer yaw/pitch 90 deg/s, 90 deg/s^2,
# max_jerk 900 deg/s^3; insertion 0.2 m/s, 0.2 m/s^2, 2 m/s^3; the servo uses velocity_scale 0.5 of the
# velocities, servo.config.SafetyConfig): 30 mm/s at the 130 mm follow lever is 13 deg/s (30 % of the
# servo's 45 deg/s); at 1 Hz its acceleration 2 pi f v = 0.19 m/s^2 is 1.45 rad/s^2, 92 % of the outer
# joints' 1.57 rad/s^2, and its jerk (2 pi f)^2 v = 1.2 m/s^3 is 9.1 rad/s^3, 58 % of max_jerk: the
# acceleration and jerk limits, not the velocity limit, are what the laws meet.
# Run: needle-pickup run configs/fast_follow.yaml --workers 2
job: pickup_trial
seed: 0
trials: 20                     # x 2 controllers = 40 simulated trials, as the ablation
sim_config: sim_gap_fast.yaml  # the reality gap of sim_gap.yaml (issue 16), rendered for batch runs (3x faster)
controller: both
time_budget_s: 30.0            # 1 s present + 6 s wander + ~1 s still + the ~5 s still-protocol grasp, with margin
picture: true
video_trials: 0
calibration:                   # as configs/ablation_dls_vs_mpc.yaml: the paper's touch registration
  stereo_views: 12
  registration: touch
  touch_points: 10
assistant:
  present_s: 1.0               # as the ablation
  start_position_spread_m: 0.008   # as the ablation: +-8 mm (x, y), +-4 mm (z)
  start_angle_spread_rad: 0.25     # as the ablation (~14 deg)
  wander_s: 6.0                # 6 s of fast wander (~5 periods at the mean 0.6 Hz): a follow long enough for its RMS
  wander_amplitude_m: 0.012    # with 1.0 Hz: peak speed ~28 mm/s median over seeds (header)
  wander_angle_rad: 0.05       # as the ablation (~3 deg; the 12 mm lever adds < 1 mm/s)
  wander_max_frequency_hz: 1.0 # frequencies in [0.2, 1.0] Hz: a fast hand, still ~25 camera frames a period
servo:
  control_rate_hz: 500.0       # the simulator's control rate
  mpc:
    jerk_limit_scale: 1.5      # as configs/dynamic_grasp.yaml (docs/moving-grasp.md#the-limiters-scale)
task:
  predict_target: true         # FOLLOW hands the MPC the needle filter's velocity (ServoTarget.v_rc)
  still_hold_s: 0.5            # as the ablation: the still protocol at the end
  follow_timeout_s: 15.0       # > 6 s of wander + the still hold
  motion_timeout_s: 10.0
