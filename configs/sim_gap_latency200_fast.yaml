# sim_gap_fast.yaml with 0.2 s of camera latency instead of 0.04 s: the estimation issue's latency target
# (approach_grasp_40.yaml at 0.2 s, >= 38 of 40 successes; docs/estimation.md, "Latency-aware estimates").
# 0.2 s is the top of the robustness sweep's latency factor (configs/robustness.yaml), 2x the top of the
# 30-100 ms of endoscope video pipelines (docs/reality-gap.md, "How large the errors are on a real dVRK").
base: sim_gap_fast.yaml

camera:
  faults:
    latency: 0.2
