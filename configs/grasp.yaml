# Grasp planner (planner/grasp/): the teleoperation prior, the bounds and keep-out arcs, the
# cost weights, the NLP solver and the fallback grids. SI units (m, rad). Every key is required.
#
# Grasp parameters (planner/grasp/params.py has the figure): s = arc fraction from the needle's tip;
# roll = rotation of the jaws about the needle tangent (0: jaws normal to the needle plane, from its +z
# side); tilt = the needle's deviation from perpendicular to the jaws, within the jaw faces; depth =
# hinge-to-wire distance along the 10 mm jaws; flip = the two jaws swapped (a half turn about the jaws).
#
# Paper: D'Ettorre et al., "Automated pick-up of suturing needles for robotic surgical assistance",
# ISMR 2018 (arXiv:1804.03141; docs/README.md).

prior:
  # Fig. 1(c): "the right-hand tool grasps the needle at 2/3 of its length (starting from the tip)".
  s_mean: 0.6666666666666666
  # Not in the paper ("about 2/3"). 0.05 of the arc = 1.9 mm on the 12 mm half circle (configs/needle.yaml),
  # about one jaw width: grasps within a jaw width of 2/3 are all "at 2/3" to a surgeon.
  s_std: 0.05
  # Jaws normal to the needle plane, approaching from the needle's +z side (in the simulator's default
  # scene, sim_default.yaml, +z faces the endoscope, as the paper's assistant holds the needle). With the
  # needle also perpendicular to the jaws (Fig. 1(c)), turning the jaws about their own axis then turns
  # the needle in its own plane, the wrist motion that drives a curved needle into tissue: what "ready to
  # start suturing" needs. The paper does not say which side; pi gives the mirror grasp (the needle's
  # point on the other side of the jaws) for a surgeon who sutures the other way round.
  roll_mean_rad: 0.0
  # 30 deg: chosen. The paper gives no spread; 30 deg lets reachability move the roll within a sector
  # while a roll of 90 deg (jaws in the needle plane) already costs kappa = 1/std^2 = 3.6 nats.
  roll_std_rad: 0.5235987755982988
  # Fig. 1(c) and Staub et al. [17] (cited in the paper's section II): the needle perpendicular to the jaws.
  tilt_mean_rad: 0.0
  # 5 deg: chosen, tight: a needle held askew in the jaws turns in the jaws when it meets tissue.
  tilt_std_rad: 0.08726646259971647
  # 6 mm from the hinge = the distal half of the 10 mm LND jaws (psm_lnd400006.yaml jaw.length), where
  # needle drivers hold a needle for control; the grip force there, 0.03 N m per blade / 6 mm = 5 N in the
  # sim (sim_default.yaml torque_limit), is above the 3 N that held the needle in docs/stack.md's probe.
  depth_mean_m: 0.006
  # 1.5 mm: chosen, a quarter of the usable 3-9 mm depth range below.
  depth_std_m: 0.0015
  # The two jaw orders are the same contact on a symmetric jaw: no preference. fit_prior learns it.
  flip_probability: 0.5

bounds:
  # 15 deg = 3 prior standard deviations: beyond, the needle is no longer "perpendicular to the jaws".
  tilt_max_rad: 0.2617993877991494
  # The wire (0.4 mm radius, needle.yaml) must clear the jaw clevis at the hinge: the sim's pulley has a
  # 1.8 mm radius (sim_bridge/psm_mjcf.py); 1.8 + 0.4 + 0.8 mm margin = 3 mm.
  depth_min_m: 0.003
  # 10 mm jaws minus the wire radius (0.4 mm) minus 0.6 mm so the wire cannot slip off the jaw ends.
  depth_max_m: 0.009

# Arcs of the needle the jaws must not touch, as wire length from one end [m]. Only arcs anchored at an
# end are supported (an interior keep-out would split the free arc in two).
keep_out:
  # The assistant holds the needle at s = 0.95 (sim_default.yaml grasper.hold_arc_fraction_from_tip: 1.9 mm
  # from the tail end) with jaws 1.6 mm wide (sim_bridge/grasper.py) on a 5 mm shaft; one shaft diameter of
  # clearance beyond them: 1.9 + 0.8 + 5 = 7.7 mm, rounded up to 8 mm.
  - name: assistant_grasper
    anchor: tail
    length_m: 0.008
  # The point and the cutting edges of the paper's 1/2-circle crested needle (Fig. 2): grasping there
  # blunts it, and the point must be free to enter tissue. 5 mm: chosen (a crested point is ~3-5 mm long).
  - name: needle_tip
    anchor: tip
    length_m: 0.005

# Half the LND blade width: the blade is ~2-2.5 mm wide (sim_default.yaml blade_width 2 mm); half of
# 2.5 mm. Added to each keep-out, because the jaws cover this much wire either side of the grasp point.
jaw_half_width_m: 0.00125

costs:
  # The prior NLL in nats sets the scale of the other terms.
  prior: 1.0
  # A joint sitting exactly at a limit costs 1 nat, as much as the roll being 43 deg off its mode:
  # the planner gives up some of the prior to keep the wrist room to move while suturing.
  joint_margin: 1.0
  # The margin term is zero except within 10 % of a joint's range from either limit, where it grows
  # quadratically from 0 to 1 (so a reachable mode well inside the limits is the optimum, unbiased).
  joint_margin_band: 0.1
  # Squared joint distance from the current configuration, each joint normalised by its range: moving one
  # joint across its whole range costs 1 nat. A tie-breaker between nearly equal grasps (shorter motion).
  distance: 1.0
  # The wrist-manipulability deficit: 1 nat at a singular wrist.
  manipulability: 1.0
  # Wrist manipulability |det J_w| of the roll, pitch and yaw axes = cos(wrist pitch) for the LND. Below
  # 0.5 (|wrist pitch| > 60 deg) the roll of the tool stops turning the jaws about their own axis, which
  # is how the surgeon drives the needle; above it the term is zero.
  manipulability_threshold: 0.5

# Pre-grasp 10 mm behind the grasp along -z_tip: one jaw length (configs/default.yaml). The wire is then
# at depth + 10 mm in the tip frame while the jaw tips are at 10 mm, so they stop depth - 0.4 mm (the wire
# radius) >= 2.6 mm short of the wire: the approach starts with the wire clear of the jaws.
pregrasp_backoff_m: 0.010

solver:
  # IPOPT: measured here 1.3 ms median, 5 iterations, no failures on 200 random needles; sqpmethod with
  # qpOASES needed ~23 iterations and failed on ~12 % (see the issue's report).
  name: ipopt
  max_iterations: 100
  tolerance: 1.0e-9
  # The FK equality is scaled to 1 cm (position) and 1 rad (rotation): 1e-9 is 1e-11 m, 1e-9 rad.
  constraint_tolerance: 1.0e-9
  # A solution whose numpy FK misses the grasp pose by more than 1 um or 1 urad is refused (the servo
  # grasps a 0.8 mm wire; 1 um is far below every other error in the chain).
  pose_tolerance_m: 1.0e-6
  pose_tolerance_rad: 1.0e-6

# Seeds the NLP, per flip branch, when the prior's mode has no IK solution: 3 s x 24 rolls (15 deg apart)
# at the mode's tilt and depth = 72 analytic IK calls (~1.5 ms). The s axis spans the prior's mean +- 2
# standard deviations (where the prior wants the grasp), not the whole free arc.
seed_grid:
  s_steps: 3
  roll_steps: 12
  tilt_steps: 1
  depth_steps: 1
seed_s_span_stds: 2.0
# When the mode is unreachable the feasible rolls form an interval that excludes it, with a local optimum at
# each end. Measured on 60 random needles against a 39600-grasp grid (tests/test_grasp_plan.py, slow): one
# start with the s axis over the whole free arc ended 2 needles 0.06 and 2.6 nats above the grid's best;
# the centred s axis alone left 1 (0.06 nats); two starts left none. So start the NLP twice per branch: from
# the cheapest seed, and from the cheapest seed whose roll is at least 45 deg from it (1.5 seed steps: a
# different end of the interval).
seed_starts: 2
seed_roll_separation_rad: 0.7853981633974483

# The fallback when the NLP fails: both flips x 7 s x 24 rolls (15 deg) x 3 tilts x 3 depths = 3024 grasps,
# each solved by analytic IK (~60-100 ms in all).
fallback_grid:
  s_steps: 7
  roll_steps: 24
  tilt_steps: 3
  depth_steps: 3

# If no fallback-grid grasp has an analytic IK solution, DLS IK (from the current configuration) tries
# this many of them, the most likely under the prior first (~0.2-1 ms each).
dls_candidates: 48
