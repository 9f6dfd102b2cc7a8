# The surgical_robotics_challenge's hidden joint error (docs/reality-gap.md "Presets"): offsets on joints
# 1-3 drawn per episode, uniform within +-5 deg, +-5 deg, +-5 mm (`generate_random_from_max_value` in the
# SRC's utils/joint_errors_model.py; its evaluation conditions B and C used [0.044, -0.008, 0.04] and
# [0.036, -0.04, -0.03]), on top of sim_gap_dvrk.yaml (its static offsets and all its non-rigid parts).
# The episode seed is the trial's, so a trial sees the same error in every run and with every controller.
base: sim_gap_dvrk.yaml

reality_gap:
  random_offsets: [0.0873, 0.0873, 0.005]   # [rad, rad, m]: 5 deg, 5 deg, 5 mm
