# sim_gap_src.yaml rendered for batch runs, as sim_gap_fast.yaml renders sim_gap.yaml: no multisampling and
# no shadows (3x faster stereo renders on the CPU, aliased edges). The gap is the same.
base: sim_gap_src.yaml

camera:
  msaa_samples: 0
  shadows: false
