# Pick-up success against each source of error, one factor at a time (issue 7). Every point is a whole
# run of the base config (recalibrated) with `trials` trials on the same seeds; points resume one by one.
# Run: needle-pickup run configs/robustness.yaml --workers 2   (24 points x 4 trials: ~30 min on 2 cores)
# The tool-feedback sweep (issue 15: gap preset, T_rc_ws displacement, latency, tool-band occlusion, feedback on
# and off) is robustness_tool_feedback.yaml: it needs the tool's bands painted, so it has its own base.
job: robustness
seed: 0
trials: 4
base: approach_grasp_40.yaml   # the reality gap of sim_gap_fast.yaml: noise 2, drops 5 %, latency 40 ms, ~1 mm kinematics
sweeps:
  pixel_noise_sigma: [0.0, 2.0, 6.0, 12.0]        # [intensity levels]; the base has 2
  drop_probability: [0.0, 0.05, 0.2, 0.4]         # [-]; the base has 0.05
  latency_s: [0.0, 0.04, 0.1, 0.2]                # [s]; the base has 0.04 (a dVRK video pipeline: 30-100 ms)
  marker_occlusion_probability: [0.0, 0.02, 0.05, 0.1]  # per marker and frame, each hiding it for 0.2 s
  kinematic_error_scale: [0.0, 1.0, 3.0, 6.0]     # [x the base gap, ~1 mm at the tip]
  calibration_error_mm: [0.0, 1.0, 3.0, 6.0]      # [mm] T_rc_ws displaced (the paper's registration: ~1 mm)
