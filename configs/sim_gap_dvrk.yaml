# A dVRK as shipped (factory calibration), docs/reality-gap.md "Presets": the nominal-FK tool-tip error is
# about 3 mm mean over the Table I workspace (Hwang et al., RA-L 2020: 2.96 mm mean tracking error), and
# much of it is not rigid: cable backlash, a servo that stops short, grip deflection and shaft sag. The
# camera faults are sim_gap.yaml's. Measured by sim_bridge.gap_study (400 configurations, yaw/pitch +-14 deg,
# insertion 130-170 mm, wrist +-40 deg): nominal FK of the command vs the true tip 3.2 mm mean, 2.8 mm p95
# after the best rigid fit; nominal FK of the measured joints vs the true tip 2.8 mm mean, 1.0 mm p95 and
# 1.4 mm max after the best rigid fit; measured vs command (Table I's measure) 1.5 mm mean.
base: sim_gap.yaml

reality_gap:
  # Static offsets [rad, rad, m, rad, rad, rad]: yaw +0.4 deg, pitch -0.4 deg (~1 mm each at 150 mm: the
  # potentiometer-homed joints 1-2, absorbed by a rigid registration); insertion +2 mm ("a few mm", the
  # offset that warps space, issue 13); wrist 1 deg each (cable-driven, homed on its own limits).
  joint_offsets: [0.0070, -0.0070, 0.002, 0.0175, 0.0175, -0.0175]
  insertion_scale: 1.002                 # as sim_gap.yaml (~0.3 mm at 0.15 m)
  # Full dead band between motor and link [rad, m]: 0.3 deg on joints 1-2 and 1-1.5 deg on the
  # cable-driven wrist (the ranges of issue 13: 0.1-0.3 deg and 0.5-2 deg; Hwang et al. 2020 and Miyasaka
  # et al. 2015 name backlash, stretch and hysteresis as the cable effects); 0.3 mm on the insertion.
  backlash: [0.0052, 0.0052, 0.0003, 0.0175, 0.0262, 0.0262]
  # The servo stops up to this short [rad, m]: half width drawn per episode and at each reversal. Sized so
  # that FK of the measured joints against the command is ~1.5 mm mean at the tip, inside the paper's
  # Table I range (D'Ettorre et al. 2018: 3.2 mm mean, 8.1 mm max), and far inside the dVRK PID's
  # tracking-error tolerances (20 deg, 20 mm, 35 deg; docs/psm.md).
  servo_stop_short: [0.0087, 0.0087, 0.002, 0.0087, 0.0087, 0.0087]
  # Wrist pitch and yaw deflect 1 deg at the jaws' full closing torque (cable stretch under the grip
  # cables' tension): an estimate inside the wrist's hysteresis range above, no published figure.
  grip_deflection: [0.0, 0.0, 0.0, 0.0, 0.0175, 0.0175]
  # 0.5 mm at 150 mm, with the square of the insertion: a bending estimate of the 8 mm shaft beyond the
  # cannula gives ~0.02 mm, so this is mostly the cannula's clearance and the arm's compliance
  # (an estimate, half the feasibility study's 1 mm).
  shaft_sag_m: 0.0005
  shaft_sag_insertion_m: 0.15
  seed: 13                               # the gap's own random stream (with the trial's episode seed)
