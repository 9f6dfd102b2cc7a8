# robustness.yaml on the issue-13 bench (approach_grasp_40_bench.yaml: a gap preset, compliant assistant,
# tool collisions, compute on the sim clock, a human operator). One factor at a time, 4 trials per point
# on the same seeds, each point recalibrated. Run it per preset (~30-40 min each on 2 cores):
#   needle-pickup run configs/robustness_bench.yaml --workers 2 --set sim_config=sim_bench_<gap|dvrk|src>.yaml
job: robustness
seed: 0
trials: 4
base: approach_grasp_40_bench.yaml
sim_config: sim_bench_dvrk.yaml  # the base's own preset; --set sim_config= picks another
sweeps:
  pixel_noise_sigma: [0.0, 2.0, 6.0, 12.0]        # [intensity levels]; the presets have 2
  drop_probability: [0.0, 0.05, 0.2, 0.4]         # [-]; the presets have 0.05
  latency_s: [0.0, 0.04, 0.1, 0.2]                # [s]; the presets have 0.04 (a dVRK video pipeline: 30-100 ms)
  marker_occlusion_probability: [0.0, 0.02, 0.05, 0.1]  # per marker and frame, each hiding it for 0.2 s
  kinematic_error_scale: [0.0, 0.5, 1.0, 2.0]     # [x the preset's whole gap]; 1 = the preset (dVRK: ~3 mm raw)
  calibration_error_mm: [0.0, 1.0, 3.0, 6.0]      # [mm] T_rc_ws displaced on top of the touch registration
