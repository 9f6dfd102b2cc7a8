# The reality gap of sim_gap.yaml, rendered for batch runs: no multisampling and no shadows, 3x faster
# stereo renders on the CPU (88 -> 29 ms per 640x480 pair, Mesa llvmpipe), with aliased edges. Used by
# the 40-trial, ablation and robustness runs so they fit their wall-time budget; the README's single
# trial renders at full quality.
base: sim_gap.yaml

camera:
  msaa_samples: 0
  shadows: false
