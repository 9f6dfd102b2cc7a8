# The paper's §IV-B calibration accuracy (D'Ettorre et al. 2018), in the simulator: the stereo rig from rendered
# 3 mm boards, T_ws_ee over board points (paper 0.88 mm over 20), T_rc_ws from touched corners (paper ~1 mm)
# and the plane scan D_mean of eq. (6) (paper 0.94 mm, m = 500). Run it also with --set sim_config=sim_default.yaml.
job: calibration
seed: 0
sim_config: sim_gap.yaml         # the reality gap: kinematic offsets and a noisy camera the pipeline does not know
stereo_views: 12                 # rendered 3 mm board views, as the pick-up trial (>= 3 for Zhang)
ws_ee_points: 20                 # the paper's 20 board points (of the extrinsic board's 35 inner corners)
ws_ee_method: backproject        # left-image rays onto the board's known plane ("triangulate": with the rig)
ws_ee_board_position_m: [0.025, 0.020]  # held-out place on the floor, >= 33 px inside both images (calibrated at 35, 15 mm, 25 deg)
ws_ee_board_yaw_deg: 10.0        # turned off the floor's grid, so the detector finds the board alone
touch_points: 10                 # the paper's 10 touched corners fit T_rc_ws
heldout_points: 10               # 10 further touched corners score it (never used by the fit)
touch_hover_m: 0.001             # rest 1 mm above each corner so the jaws do not press on the board
touch_settle_s: 0.3              # ~5 time constants of the 20 Hz joint servos
operator: scripted               # who touches and scans; human: teleoperation with tremor (experiments/operator.py)
scan:
  patch_m: 0.04                  # a 40 mm square on the floor around the touched patch
  line_spacing_m: 0.01           # 5 lines, one floor square apart: 240 mm of path
  speed_m_s: 0.01                # 10 mm/s, a slow hand: 24 s of sim time, 12000 samples at 500 Hz
  hover_m: 0.001                 # the jaws' end 1 mm above the floor, as the touches
  points: 500                    # the paper's m = 500
  operator_bandwidth_hz: 1.0     # the operator corrects the tip by eye at ~1 Hz
