# dVRK Classic PSM with the Large Needle Driver 400006: the ONE source of truth for its kinematics.
# The numpy FK, the CasADi FK, the Pinocchio model and the MuJoCo model are all derived from this file,
# and tests/test_kinematics_agreement.py proves that they agree.
#
# Sources (docs/psm.md):
#   DH table, joint limits, tool-tip rotation: sawIntuitiveResearchKit share/kinematic/PSM.json and
#     share/tool/LARGE_NEEDLE_DRIVER_400006.json;
#   velocity and acceleration limits: mtsIntuitiveResearchKitPSM.cpp (joint trajectory limits);
#   min_insertion: mtsIntuitiveResearchKit::PSM::SafeDistanceFromRCM = 45 mm, compared with joint 3;
#   min_goal_distance_from_rcm: the dVRK refuses IK goals within 1 mm of the RCM.
#   max_jerk: NOT published by the dVRK (its trajectory generator limits only velocity and acceleration).
#     Chosen here as max_acceleration / 0.1 s: acceleration ramps up in 0.1 s, which lengthens a
#     rest-to-rest move by at most about 0.1 s over the jerk-unlimited profile while keeping the torque
#     ramp of the cable-driven wrist bounded.
#
# Convention: modified DH (Craig), T_i = Rx(alpha) Tx(a) Rz(theta) Tz(d).
#   revolute:  theta = offset + q, d = D;   prismatic: theta = 0, d = D + offset + q.
# Units: SI (m, rad, s). Angles are written as exact doubles; the comment gives degrees.
name: dvrk_classic_psm_large_needle_driver_400006

joints:
  - name: outer_yaw
    type: revolute
    alpha: 1.5707963267948966        # +90 deg
    a: 0.0
    D: 0.0
    offset: 1.5707963267948966       # +90 deg
    lower: -1.588                    # -91 deg
    upper: 1.588
    max_velocity: 1.5707963267948966       # 90 deg/s
    max_acceleration: 1.5707963267948966   # 90 deg/s^2
    max_jerk: 15.707963267948966           # max_acceleration / 0.1 s
  - name: outer_pitch
    type: revolute
    alpha: -1.5707963267948966       # -90 deg
    a: 0.0
    D: 0.0
    offset: -1.5707963267948966      # -90 deg
    lower: -0.925                    # -53 deg
    upper: 0.925
    max_velocity: 1.5707963267948966
    max_acceleration: 1.5707963267948966
    max_jerk: 15.707963267948966
  - name: insertion
    type: prismatic
    alpha: 1.5707963267948966        # +90 deg
    a: 0.0
    D: 0.0
    offset: -0.4318                  # [m]
    lower: 0.0                       # [m]
    upper: 0.240
    max_velocity: 0.2                # [m/s]
    max_acceleration: 0.2            # [m/s^2]
    max_jerk: 2.0                    # max_acceleration / 0.1 s
  - name: tool_roll
    type: revolute
    alpha: 0.0
    a: 0.0
    D: 0.4162                        # [m]
    offset: 0.0
    lower: -4.538                    # -260 deg
    upper: 4.538
    max_velocity: 18.84955592153876        # 1080 deg/s
    max_acceleration: 12.566370614359172   # 720 deg/s^2
    max_jerk: 125.66370614359172
  - name: wrist_pitch
    type: revolute
    alpha: -1.5707963267948966
    a: 0.0
    D: 0.0
    offset: -1.5707963267948966
    lower: -1.396                    # -80 deg
    upper: 1.396
    max_velocity: 18.84955592153876
    max_acceleration: 12.566370614359172
    max_jerk: 125.66370614359172
  - name: wrist_yaw
    type: revolute
    alpha: -1.5707963267948966
    a: 0.0091                        # [m] wrist pitch axis to wrist yaw axis
    D: 0.0
    offset: -1.5707963267948966
    lower: -1.396
    upper: 1.396
    max_velocity: 18.84955592153876
    max_acceleration: 12.566370614359172
    max_jerk: 125.66370614359172

# R_6_tip: the fixed rotation from the last DH frame to the tool-tip frame (no translation).
tool_tip_rotation:
  - [0.0, -1.0, 0.0]
  - [0.0, 0.0, 1.0]
  - [-1.0, 0.0, 0.0]

jaw:
  lower: -0.698                      # -40 deg (below 0 squeezes; the dVRK grips at -20 deg)
  upper: 1.396                       # +80 deg
  max_velocity: 18.84955592153876
  max_acceleration: 12.566370614359172
  max_jerk: 125.66370614359172
  length: 0.010                      # [m] Large Needle Driver jaws are about 10 mm long

safety:
  min_insertion: 0.045               # [m] SafeDistanceFromRCM
  min_goal_distance_from_rcm: 0.001  # [m]

# The dVRK's simulated homing: all joints 0, insertion 0.12 m.
home: [0.0, 0.0, 0.12, 0.0, 0.0, 0.0]

# Tool features (issue 15, docs/psm.md "Tool features"): orange-yellow bands painted on the instrument, which
# the endoscope sees, so the lumped error between nominal FK and the images can be estimated. Each is a
# band of length_m along `axis`, diameter_m across, centred at centre_m, in the MDH frame of the joint
# `link` (planner.kinematics.PSM.link_frames). The sim paints them (sim_bridge/psm_mjcf.py, only with
# `arm.tool_bands: true`) and the estimator's model reads them: both from this list.
# Geometry they sit on (sim_bridge/psm_mjcf.py `_link_visuals`, docs/psm.md "Shaft geometry"): the shaft is
# z of tool_roll's frame, whose origin is the wrist-pitch axis; the drawn shaft (8.4 mm, SHAFT_RADIUS)
# ends 3 mm before it, at z = -0.003 m. The clevis (4.0 mm, WRIST_RADIUS) runs in wrist_pitch's frame
# from its origin to the wrist-yaw axis at (a of wrist_yaw = 0.0091 m, 0, 0).
# Drawn diameter = the geom's + 0.2 mm, so the band sits on its surface; length 3 mm (issue 15's design).
tool_features:
  - name: shaft_distal
    link: tool_roll
    centre_m: [0.0, 0.0, -0.008]     # [m] 5 mm behind the shaft's wrist end (z = -0.003)
    axis: [0.0, 0.0, 1.0]            # the shaft's axis (z of tool_roll's frame)
    length_m: 0.003                  # [m]
    diameter_m: 0.0086               # [m] shaft 8.4 mm + 0.2 mm
  - name: shaft_proximal
    link: tool_roll
    centre_m: [0.0, 0.0, -0.028]     # [m] 20 mm behind shaft_distal: a baseline along the shaft
    axis: [0.0, 0.0, 1.0]
    length_m: 0.003                  # [m]
    diameter_m: 0.0086               # [m] shaft 8.4 mm + 0.2 mm
  - name: clevis
    link: wrist_pitch
    centre_m: [0.00455, 0.0, 0.0]    # [m] mid-clevis: half of wrist_yaw's a (0.0091 m) along x
    axis: [1.0, 0.0, 0.0]            # along the clevis (x of wrist_pitch's frame, toward the yaw axis)
    length_m: 0.003                  # [m]
    diameter_m: 0.0042               # [m] clevis 4.0 mm + 0.2 mm
