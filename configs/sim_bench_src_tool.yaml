# sim_bench_src.yaml with the tool's orange bands painted (arm.tool_bands; docs/tool-feedback.md): the
# renders both arms of the tool-feedback ablation see (servo.tool_feedback: true | false, identical seeds).
base: sim_bench_src.yaml

arm:
  tool_bands: true
