# `needle-pickup bench`: every hot path, timed in one process after warm-up (medians and p99s).
# Targets are per call on one core of the project's 2-core machines; sources in `source`.
job: bench
seed: 0
repeats: 3000        # timed calls per item (each on a different random input or control tick)
quick_repeats: 100   # --quick: a schema smoke test for CI, not a measurement
warmup: 200
targets:
  analytic_ik:
    unit: us
    median_max: 20.0
    source: "issue 2 / issue 8: analytic IK <= 20 us"
  ruckig_7dof:
    unit: us
    p99_max: 50.0
    source: "issue 2 / issue 8: Ruckig 7-DoF trajectory <= 50 us p99"
  mpc_step_n10:
    unit: ms
    median_max: 0.5
    p99_max: 2.0
    source: "issue 5 / issue 8: MPC N=10 median <= 0.5 ms, p99 <= 2 ms, so the servo runs at 1 kHz"
  mpc_step_predicted_n10:
    unit: ms
    median_max: 0.5
    p99_max: 2.0
    source: "issue 16: the MPC step with the predicted reference (a moving, turning goal) and the jerk limiter, N=10: median <= 0.5 ms, p99 <= 2 ms"
  grasp_plan:
    unit: ms
    median_max: 20.0
    source: "issue 6 / issue 8: grasp optimisation <= 20 ms per plan, warm-started, median"
  perception_640x480:
    unit: ms
    median_max: 5.0
    source: "issue 8: >= 200 Hz at 640x480 (the paper tracked at 8 fps)"
  perception_1280x1024:
    unit: ms
    median_max: 16.7
    source: "issue 8: >= 60 Hz at 1280x1024"
  perception_markers_wire_640x480:
    unit: ms
    median_max: 5.0
    p99_max: 15.0
    source: "issue 14: markers+wire <= 5 ms median / 15 ms p99, one core, 640x480 stereo pair to a filtered pose"
  perception_wire_640x480:
    unit: ms
    median_max: 10.0
    p99_max: 25.0
    source: "issue 14: markerless (features: wire) <= 10 ms median / 25 ms p99, one core, 640x480 stereo pair"
  tool_feedback_frame_640x480:
    unit: ms
    median_max: 5.0
    p99_max: 15.0
    source: "our budget (issue 15): tool feedback runs on the perception worker once per 25 Hz frame, not in the 500 Hz / 1 kHz control loop; the markers+wire perception's own 5 ms / 15 ms (issue 14), so the two together stay within a quarter of the 40 ms frame period"
  control_step:
    unit: ms
    median_max: 1.0
    source: "issue 5 / issue 8: the full closed-loop control step excluding image processing <= 1 ms median"
  sim_step:
    unit: ms
    median_max: 0.2
    source: "issue 8: a sim step without rendering >= 10x real time: period / 10, period = 1 / physics.control_rate = 2 ms (sim_default.yaml)"
