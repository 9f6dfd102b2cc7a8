# A dry run of the kinematics (no simulator): the paper's three-step grasp path (home -> pre-grasp ->
# grasp -> home) to each "ideal position" of Table I, solved by analytic and DLS IK and timed by Ruckig under the dVRK limits, then checked by FK.
job: kinematics_dry_run
seed: 0
trials: 15                 # one per Table I row
control_rate_hz: 1000.0    # dVRK teleoperation loop rate (docs/psm.md)
pregrasp_backoff_m: 0.010  # pre-grasp 10 mm back along the tool axis: one jaw length (docs/psm.md)
jaw_open_rad: 1.047        # 60 deg, inside the LND's -40..80 deg range
jaw_closed_rad: -0.349     # -20 deg: the dVRK closes to -20 deg to grip firmly (docs/psm.md)
dls_seed_noise_rad: 0.1    # DLS starts from home plus this uniform noise, independent of the analytic IK
