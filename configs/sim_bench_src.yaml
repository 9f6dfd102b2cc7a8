# The issue-13 bench under the kinematic gap of sim_gap_src.yaml (the SRC's hidden joint errors on top of the dVRK preset), rendered for batch runs:
# the assistant holds the needle with a hand's compliance and the tools collide (as sim_bench_hard.yaml;
# docs/reality-gap.md). Used by approach_grasp_40_bench.yaml.
base: sim_gap_src_fast.yaml

contact:
  tool_collisions: true

grasper:
  hold: compliant
