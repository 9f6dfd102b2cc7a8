# The reality gap switched on (docs/reality-gap.md): the TRUE robot differs from the nominal kinematics by about
# 1 mm at the tool tip (a calibrated dVRK tracks within ~0.65 mm mean, Hwang et al. 2020), and the camera
# is noisy, drops frames and delivers them late. Estimation and calibration must earn their accuracy.
base: sim_default.yaml

reality_gap:
  # yaw 0.2 deg and pitch -0.15 deg move the tip ~0.5 and ~0.4 mm at 150 mm; insertion +0.4 mm and
  # x1.002 (~0.3 mm at 0.15 m); wrist offsets 0.5 deg (~0.1 mm over the 9.1 mm wrist link).
  joint_offsets: [0.0035, -0.0026, 0.0004, 0.0087, 0.0087, -0.0087]
  insertion_scale: 1.002

camera:
  faults:
    pixel_noise_sigma: 2.0
    drop_probability: 0.05
    latency: 0.04
    seed: 1
