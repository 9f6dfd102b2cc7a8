# `needle-pickup bench`: every hot path, timed in one process after warm-up (medians and p99s).
# Targets are per call on one core of the project's 2-core machines; sources in `source`.
job: bench
seed: 0
repeats: 3000        # timed calls per item (each on a different random input)
quick_repeats: 100   # --quick: a schema smoke test for CI, not a measurement
warmup: 200
targets:
  analytic_ik:
    stat: median
    max: 20.0
    unit: us
    source: "issue 2 / issue 8: analytic IK <= 20 us"
  ruckig_7dof:
    stat: p99
    max: 50.0
    unit: us
    source: "issue 2 / issue 8: Ruckig 7-DoF trajectory <= 50 us p99"
