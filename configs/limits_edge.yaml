# Issue 16, scenario 1: grasps where the servo's limits bind, reachable but tight. DLS vs MPC on the same
# seeds, needle poses and assistant motion (controller: both, as configs/ablation_dls_vs_mpc.yaml). The MPC
# plans with the cone and tip-box rows over its horizon; DLS only learns of them from the safety filter.
# What separates them: constraint_activity, filter_interventions, the filter's own jerk
# (filter_peak_joint_jerk_frac), tracking RMS and time to grasp (summary.json `controllers`, report.md).
#
# Where the limits are (kinematics of the nominal scene, sim_default.yaml: the needle 150 mm below the RCM,
# the shaft 5 deg off the port axis when it follows the nominal needle, the follow point at
# y_rc = -9.8 mm): the default 60 deg cone and the +-100 mm box are 50 deg and 90 mm away, and no needle
# the endoscope can see comes near a joint limit (insertion 111-161 mm against 45 / 240 mm; outer pitch
# and yaw within +-15 deg against +-53 / +-91 deg; the planned wrist pitch 0.5-0.8 rad against 1.4).
# So this config narrows the servo's own cone and box (servo.safety, below) to put them where the needle
# is presented, and presents it at two chosen offsets (assistant.start_offsets_ws_m), alternating. The follow
# point is 25 mm above the needle along ws z: in /rc 22 mm up, 6 mm along -x and 10 mm along -y of it, so it
# leans further from the port axis and further along +x than the grasp, the pre-grasp and the lift's end;
# a limit placed between them binds while the arm follows and leaves the grasp reachable:
#   trial 2k:   (5, -20, 0) mm, the cone: the follow point's shaft 1.7-2.8 deg beyond the 8 deg cone (it
#               also crosses the x wall by up to 2.2 mm); grasp, pre-grasp and lift end 1.5-2.8 deg inside.
#   trial 2k+1: (20, -10, 0) mm, the box: the follow point 1.0-3.9 mm beyond the x_rc <= 11.6 mm wall (and
#               0.5-1.8 deg inside the cone); grasp, pre-grasp and lift end 1.6-4.8 mm inside it.
# The follow point is beyond the limit even at rest, so the servo holds the tip on it for the whole FOLLOW
# (the task plans once the needle is still; FOLLOW does not wait for the tip to converge), and the wander
# moves it along and across the limit. When the needle rests the grasp is inside both, so the planner finds
# it (reachable) and the paths to it pass the arm's command rules (sim_bridge's arm refuses setpoints
# outside the same cone and box: experiments/trial/sim.py). The margins are of the order of the calibrated
# T_rc_ws error (~1.2 mm under sim_gap.yaml): tight on purpose.
# Numbers from a kinematics-only sweep (the planner's grasp, the follow point's position IK, the lift's end
# 10 mm up ws z; the nominal needle pose + offset, +-1 mm / +-0.5 mm of spread, 0 or 0.05 rad of turn),
# not from a run.
# Run: needle-pickup run configs/limits_edge.yaml --workers 2
job: pickup_trial
seed: 0
trials: 20                     # x 2 controllers = 40 simulated trials; 10 at each offset
sim_config: sim_gap_fast.yaml  # the reality gap of sim_gap.yaml (issue 16: the calibrated-dVRK errors), rendered for batch runs
controller: both
time_budget_s: 30.0            # as configs/ablation_dls_vs_mpc.yaml
picture: true
video_trials: 0
calibration:                   # as configs/ablation_dls_vs_mpc.yaml: the paper's touch registration
  stereo_views: 12
  registration: touch
  touch_points: 10
assistant:
  present_s: 1.0               # as the ablation: carried to the start pose in 1 s
  start_offsets_ws_m:          # [m] ws axes, trial k gets offsets[k % 2] (see the header)
    - [0.005, -0.020, 0.0]     # the cone
    - [0.020, -0.010, 0.0]     # the box's x wall
  start_position_spread_m: 0.001   # +-1 mm (x, y), +-0.5 mm (z): varied within the margins above (the ablation's 8 mm would cross them)
  start_angle_spread_rad: 0.05     # ~3 deg: moves the grasp point on the 12 mm arc by < 0.6 mm (0.25 rad: 3 mm, beyond the margins)
  wander_s: 2.0                # as the ablation: 2 s of wander, then still
  wander_amplitude_m: 0.005    # as the ablation: +-5 mm per ws axis, what pushes the follow point across the limits
  wander_angle_rad: 0.05
  wander_max_frequency_hz: 0.5
servo:
  control_rate_hz: 500.0       # the simulator's control rate
  safety:
    # 8 deg (0.1396 rad; default 60 deg): between the follow point's 10.2 deg and the grasp's, pre-grasp's
    # and lift's <= 5.8 deg at the (5, -20, 0) offset, 2.2 deg from each (header).
    cone_half_angle_rad: 0.1396
    # x_rc <= 11.6 mm (default 100 mm): between the follow point's 14.0 mm and the grasp's, pre-grasp's and
    # lift's <= 8.6 mm at the (20, -10, 0) offset (header). The other faces are the defaults: the home pose
    # (tip at x 0, y 0, z -113.5 mm) is inside, and a ceiling below it would make home unsafe.
    workspace_lower_rc: [-0.15, -0.10, -0.22]
    workspace_upper_rc: [0.0116, 0.10, -0.06]
  mpc:
    jerk_limit_scale: 1.5      # as configs/dynamic_grasp.yaml (docs/moving-grasp.md#the-limiters-scale)
task:                          # as configs/ablation_dls_vs_mpc.yaml
  still_hold_s: 0.5
  follow_timeout_s: 15.0
  motion_timeout_s: 10.0
