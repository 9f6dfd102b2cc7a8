# The issue-13 bench's harder physics (opt-in): the assistant holds the needle with a hand's compliance, and
# the PSM's shaft and wrist and the assistant's grasper collide (docs/reality-gap.md "A compliant assistant",
# docs/stack.md "Tool collisions"). No reality gap: combine with a gap preset by basing on it instead.
base: sim_default.yaml

contact:
  tool_collisions: true

grasper:
  hold: compliant                  # the springs of sim_default.yaml's grasper.compliance
