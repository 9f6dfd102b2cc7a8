# The README's main job (`make demo`): one end-to-end needle pick-up trial in the simulator.
# Calibration from rendered boards and touched corners, stereo estimation, grasp planning, the MPC servo and the task state machine,
# sim physics; scored against ground truth (ground truth is used only for scoring and to play the humans).
job: pickup_trial
seed: 0
trials: 1
sim_config: sim_default.yaml   # the ideal bench (no reality gap, no camera faults)
controller: mpc
time_budget_s: 40.0            # a trial ends here whatever its state (the paper's task took 8 s)
picture: true                  # trial_XXX.png: the left view at the grasp, trajectories, states
video_trials: 1                # trial_000.gif: the left view with the markers, the estimate, the plan, the state
calibration:
  stereo_views: 12             # rendered 3 mm board views (>= 3 for Zhang)
  registration: touch          # the paper's 10 corners touched with the tool tip ("ground_truth" = shortcut)
  touch_points: 10             # the paper's 10 corners
  touch_hover_m: 0.001         # rest 1 mm above each corner so the jaws do not press on the board
  touch_settle_s: 0.3          # ~5 time constants of the 20 Hz joint servos
assistant:
  wander_s: 3.0                # the assistant moves the needle for 3 s, then holds it still
  wander_amplitude_m: 0.005    # a slow hand: 5 mm ...
  wander_angle_rad: 0.05       # ... 3 deg ...
  wander_max_frequency_hz: 0.5 # ... at up to 0.5 Hz (the estimator's still threshold is 1 mm/s)
scoring:
  desired_fraction_from_tip: 0.6666666666666666   # the paper: 2/3 of the needle from the tip
  fraction_tolerance: 0.1      # 2 prior standard deviations (configs/grasp.yaml s_std 0.05)
servo:
  control_rate_hz: 500.0       # must equal the simulator's control rate (sim_default.yaml physics.control_rate)
task:
  still_hold_s: 0.5            # the still flag must hold 0.5 s before planning
  follow_timeout_s: 15.0       # FOLLOW gives up after 15 s (the assistant stills the needle after 2 s)
  motion_timeout_s: 10.0       # each trajectory state; the longest dVRK-limited move here is ~2 s
