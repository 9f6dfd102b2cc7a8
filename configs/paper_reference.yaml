# Reference results of D'Ettorre et al., "Automated pick-up of suturing needles for robotic surgical
# assistance", ISMR 2018 (arXiv:1804.03141; docs/README.md), on a real dVRK. Experiments print ours beside these.
table1:
  # Table I, "measurement coming from the path planning evaluation", all in mm, RCM frame (/rc).
  # reached = the "/rc position" column (tool tip by the dVRK's FK); ideal = the planned position.
  reached_position_mm:
    - [-10.5, 4.3, -151.5]
    - [-8.7, -5.9, -151.4]
    - [-10.8, -5.5, -164.0]
    - [-10.1, -3.6, -148.8]
    - [-107.2, -5.8, -155.4]
    - [-2.0, 2.9, -136.2]
    - [-6.3, 5.9, -143.0]
    - [-9.1, -6.7, -142.4]
    - [3.6, 6.3, -143.4]
    - [0.9, 12.0, -151.0]
    - [-10.2, -7.7, -144.4]
    - [-16.0, 2.0, -143.4]
    - [-11.0, -0.9, -148.5]
    - [-9.1, 0.3, -145.0]
    - [-14.5, -5.5, -152.0]
  ideal_position_mm:
    - [-11.4, 6.2, -150.6]
    - [-9.4, -3.1, -152.6]
    - [-11.0, -6.1, -163.7]
    - [-12.2, -1.8, -153.8]
    - [-108.0, -4.4, -156.7]
    - [-2.8, 3.0, -142.8]
    - [-7.3, 7.4, -142.0]
    - [-17.0, -5.9, -143.9]
    - [2.4, 7.0, -145.9]
    - [0.1, 13.7, -150.4]
    - [-10.5, -8.1, -144.2]
    - [-11.6, 4.6, -144.5]
    - [-10.0, 0.1, -145.7]
    - [-10.5, 0.1, -147.9]
    - [-14.4, -6.0, -151.9]
  error_mm: [2.3, 3.1, 0.7, 5.7, 2.1, 6.6, 2.1, 8.1, 2.9, 2.0, 0.5, 5.2, 3.1, 3.2, 0.5]
  mean_error_mm: 3.2

approach_grasp:          # Section IV-B, 40 trials
  trials: 40
  success: 32
  miss_below_4mm: 3
  fail_above_20mm: 5
task_time_s: 8.0         # end of following to grasp
tracking_fps: 8.0        # STRUCK tracker; the endoscope streams at 25 fps
calibration_mm:
  plane_scan_d_mean: 0.94   # eq. (6)
  T_rc_ws: 1.0
  T_ws_ee: 0.88             # over 20 board points
