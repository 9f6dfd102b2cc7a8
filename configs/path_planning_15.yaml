# The paper's Table I (§IV-B, path planning evaluation): 15 repetitions of the three-step grasping path
# home -> pre-grasp -> grasp (Ruckig trajectories streamed to the joint servos) to the 15 "ideal positions"
# of configs/paper_reference.yaml table1, under the reality gap. Reached = FK of the measured joints (the
# paper's "/rc position" column); the true tip (ground truth) is reported beside it.
job: path_planning
seed: 0                    # the path is deterministic (no camera, no noise); kept so --set seed=... works
trials: 15                 # one repetition per Table I row
sim_config: sim_gap.yaml   # the reality gap: kinematic offsets the pipeline does not know about
pregrasp_backoff_m: 0.010  # pre-grasp 10 mm back along the tool axis: one jaw length (docs/psm.md), as the dry run
jaw_open_rad: 1.047        # 60 deg open for the approach, inside the LND's -40..80 deg range
settle_s: 0.5              # hold the grasp sample 0.5 s (~10 servo time constants) before reading the tip
row5_typo_check: true      # also run row 5 at x = -10.8 mm (the probable typo), reported apart, not counted
needle: parked             # needle and grasper out of reach: the figure is the servo and the gap alone ("in_hand": jaws may hit our needle)
