# The issue-13 bench under the kinematic gap of sim_gap.yaml (a calibrated dVRK, ~1 mm), rendered for batch runs:
# the assistant holds the needle with a hand's compliance and the tools collide (as sim_bench_hard.yaml;
# docs/reality-gap.md). Used by approach_grasp_40_bench.yaml.
base: sim_gap_fast.yaml

contact:
  tool_collisions: true

grasper:
  hold: compliant
