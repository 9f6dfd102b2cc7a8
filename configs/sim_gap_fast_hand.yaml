# sim_gap_fast.yaml (the reality gap of sim_gap.yaml, rendered for batch runs) with the assistant's hand
# compliant: the needle is welded to a hand on a human hand's springs (300 N/m, 1 N m/rad; docs/reality-gap.md
# "A compliant assistant") instead of MuJoCo's weld to the mocap (~1 kN/m, 8 mN m/rad). Used by
# configs/dynamic_grasp.yaml, the grasp of a needle that never holds still: there the arm, braking after the
# grip, carries the needle 1.7-2.8 mm from a hand that has stopped, and a weld that stiff squeezed the wire out
# of the jaws (docs/moving-grasp.md, "The assistant in a hand-off").
base: sim_gap_fast.yaml

grasper:
  hold: compliant
