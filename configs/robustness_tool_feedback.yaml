# Issue 15's tool-feedback sweep (docs/tool-feedback.md): tool_feedback_40.yaml (the dVRK bench with the tool's
# bands painted) under each gap preset, one factor at a time, with tool feedback on and off on identical seeds
# and renders. 4 trials per point, each point recalibrated.
#   needle-pickup run configs/robustness_tool_feedback.yaml --workers 2   (32 points x 4 trials: ~1 h on 2 cores)
# The issue's 40-trial targets (6 mm, 0.2 s): tool_feedback_stress_40.yaml.
job: robustness
seed: 0
trials: 4
base: tool_feedback_40.yaml
sim_configs: [sim_bench_dvrk_tool.yaml, sim_bench_src_tool.yaml]
arms:
  "on": []                         # the base: tool feedback, the re-plan at the pre-grasp, the grasp correction
  "off": [servo.tool_feedback=false, task.replan_at_pregrasp=false, task.correct_at_grasp=false]
sweeps:
  calibration_error_mm: [0.0, 3.0, 6.0, 10.0]    # [mm] T_rc_ws displaced on top of the touch registration
  latency_s: [0.0, 0.1, 0.2]                     # [s]; the presets have 0.04 (a dVRK video pipeline: 30-100 ms)
  tool_occlusion_probability: [0.2]              # per band and frame, each hiding it for 5 frames (0.2 s)
