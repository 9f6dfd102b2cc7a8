# Issue 15's 40-trial stress targets (docs/tool-feedback.md): the dVRK bench (tool_feedback_40.yaml) with
# T_rc_ws displaced by 6 mm, and with 0.2 s of camera latency, tool feedback on and off on identical seeds.
#   needle-pickup run configs/tool_feedback_stress_40.yaml --workers 2   (4 points x 40 trials: ~1 h on 2 cores)
job: robustness
seed: 0
trials: 40
base: tool_feedback_40.yaml
arms:
  "on": []
  "off": [servo.tool_feedback=false, task.replan_at_pregrasp=false, task.correct_at_grasp=false]
sweeps:
  calibration_error_mm: [6.0]      # [mm] the issue's "T_rc_ws displaced by 6 mm"
  latency_s: [0.2]                 # [s] the issue's "0.2 s camera latency"
