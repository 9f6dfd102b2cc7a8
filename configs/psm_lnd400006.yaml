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
