# Simulation bench for the needle pick-up (sim_bridge): the dVRK PSM with the Large Needle Driver, a
# suture needle held by the assistant's grasper, three checkerboard planes (/ws), a fixed stereo endoscope.
# SI units: m, kg, s, rad; keys ending in _deg are degrees. World frame = /ws unless workspace.T_world_ws
# says otherwise. Loaded by sim_bridge.config.load_sim_config; unknown keys are errors.
# Poses are written {position, z_axis, x_axis}: x_axis is made orthogonal to z_axis.
# A variant file may say `base: sim_default.yaml` and override some keys (see sim_gap.yaml).

physics:
  # 1 ms: the friction grasp of docs/stack.md held at 1, 0.5 and 0.2 ms, and here (with
  # noslip, below) it holds without creep at 1 ms too, at twice the speed of 0.5 ms.
  timestep: 0.001
  # 500 Hz: the servo loop runs at 500-1000 Hz (docs/architecture.md); 2 physics steps per tick.
  control_rate: 500
  gravity: [0.0, 0.0, -9.81]

contact:
  # docs/stack.md's verified physical-grasp settings (needle and jaws; the boards use the same).
  friction: [1.0, 0.005, 0.0001]   # sliding ~1 (docs/stack.md), MuJoCo's default torsional and rolling
  condim: 6                        # sliding + torsional + rolling friction: the wire cannot spin in the jaws
  # Stiff contact, critically damped: docs/stack.md's 1 ms time constant is clamped by MuJoCo to 2 timesteps,
  # so at a 1 ms step the stiffest honest value is 2 ms.
  solref: [0.002, 1.0]
  solimp: [0.95, 0.99, 0.0001]     # a 0.1 mm transition: no visible sinking of the jaws into the 0.8 mm wire
  cone: elliptic                   # elliptic cones with a high impratio: no slip creep under a steady grip
  impratio: 10
  # MuJoCo's soft friction lets a squeezed, very light needle (0.15 g) creep: measured here 0.35 mm/s and
  # 14 mrad/s of rolling about the wire in the jaws without it. 5 noslip iterations remove it (0.000 mm/s
  # over 1 s) for ~5 % more step time.
  noslip_iterations: 5
  # Off: only the jaw blades, the needle and the boards collide. On: the PSM's shaft and wrist and the
  # assistant's grasper collide too, with these same settings (docs/stack.md; configs/sim_bench_hard.yaml).
  tool_collisions: false

arm:
  kinematics: psm_lnd400006.yaml   # THE kinematic source of truth (planner.psm_params)
  # The RCM (port) in the world: 150 mm from the needle centre, the port axis (rc z) tilted 35 deg from
  # the needle normal, from the upper left as the endoscope sees it. At q = 0 the shaft points along -z_rc.
  # position = needle centre + 0.15 m * normalize(0.5, 0.1, 1).
  T_world_rc:
    position: [0.126816, 0.073363, 0.178631]
    z_axis: [0.5, 0.1, 1.0]
    x_axis: [1.0, -1.0, 0.0]
  # Link inertia, passive joint terms and the position servo of each joint. The dVRK publishes no dynamic
  # model; these are plausible orders of magnitude, not identified values:
  #  - outer yaw/pitch: the remote-centre parallelogram (a few kg of aluminium, counterweighted: MuJoCo
  #    gravcomp models the counterbalance) and reflected motor inertia (armature) through the capstans;
  #  - insertion: the tool carriage plus the tool (~0.3 kg), 0.5 kg reflected motor inertia;
  #  - tool roll: the 8 mm shaft, 0.43 m long (~50 g); wrist links and blades weigh grams;
  #  - wrist armature 1e-4 kg m^2: the cable-driven wrist's motor inertia seen at the joint.
  # kp gives each servo a closed-loop bandwidth of ~20 Hz (kp = I_eff * (2 pi 20 Hz)^2, I_eff from
  # armature + link inertia); dampratio 1 (critical). Force limits: motor torque through the transmission.
  links:
    outer_yaw:   {mass: 1.5,   inertia: [0.02, 0.02, 0.02],    armature: 0.05,  damping: 0.5,  frictionloss: 0.0, kp: 1500.0,  force_limit: 10.0}
    outer_pitch: {mass: 1.0,   inertia: [0.01, 0.01, 0.01],    armature: 0.05,  damping: 0.5,  frictionloss: 0.0, kp: 1500.0,  force_limit: 10.0}
    insertion:   {mass: 0.3,   inertia: [0.002, 0.002, 0.0002], armature: 0.5,   damping: 2.0,  frictionloss: 0.0, kp: 13000.0, force_limit: 30.0}
    tool_roll:   {mass: 0.05,  inertia: [1.0e-4, 1.0e-4, 4.0e-7], armature: 2.0e-4, damping: 1.0e-3, frictionloss: 0.0, kp: 3.0, force_limit: 0.5}
    wrist_pitch: {mass: 0.002, inertia: [1.0e-8, 1.0e-8, 1.0e-8], armature: 1.0e-4, damping: 1.0e-3, frictionloss: 0.0, kp: 1.6, force_limit: 0.3}
    wrist_yaw:   {mass: 0.001, inertia: [5.0e-9, 5.0e-9, 5.0e-9], armature: 1.0e-4, damping: 1.0e-3, frictionloss: 0.0, kp: 1.6, force_limit: 0.3}
  dampratio: 1.0
  # Add kv * (command velocity) to every servo, the velocity being the finite difference of successive
  # servo_jp commands: removes the ramp-following lag of a pure PD (as the dVRK's PID + feed-forward do).
  velocity_feedforward: true
  # Paint the tool features of the kinematic config (tool_features: orange-yellow bands on the shaft and the
  # wrist clevis, issue 15; docs/psm.md "Tool features") for the tool-feedback estimator. Off: no band geoms
  # exist and the renders are as before.
  tool_bands: false
  jaw:
    blade_width: 0.002       # [m] the LND blade is ~2-2.5 mm wide
    blade_thickness: 0.001   # [m]
    blade_mass: 0.0003       # [kg] a 10 x 2 x 1 mm steel blade is ~0.16 g; with its pulley ~0.3 g
    armature: 1.0e-5         # [kg m^2] cable-driven blade, reflected motor inertia
    damping: 1.0e-4          # [N m s/rad]
    kp: 0.5                  # [N m/rad] of the jaw-angle servo (each blade feels the same torque)
    # 0.03 N m on each blade ~ 6 N of squeeze at the middle of a 10 mm jaw (a plausible needle-driver grip;
    # docs/stack.md's probe held with 3 N).
    torque_limit: 0.03
    initial_angle_deg: 40.0  # open at reset, so no blade starts inside the wire (docs/stack.md trap)

needle:
  radius: 0.012              # [m] a common 1/2-circle suture needle (10-13 mm radius)
  wire_diameter: 0.0008      # [m] 0.8 mm wire
  segments: 24               # capsules along the half circle (docs/stack.md's probe)
  density: 7850.0            # [kg/m^3] stainless steel -> ~0.15 g
  rgba: [0.78, 0.80, 0.84, 1.0]
  markers:
    # configs/needle.yaml's bands (165, 80, 20 deg from the tail end of the 180 deg arc), as arc fractions
    # from the tip (1 - angle / 180 deg): the estimator's model and the painted needle must agree, and
    # experiments refuse a sim config where they do not. Tip-side, middle (the tracked one), tail-side.
    arc_fractions_from_tip: [0.08333333333333333, 0.5555555555555556, 0.8888888888888888]
    length: 0.003            # [m] painted bands, 3 mm along the wire
    # [m] painted bands as configs/needle.yaml models them: a straight 3 mm band must be >= 0.99 mm to
    # cover the curved 0.8 mm wire (sagitta 0.09 mm at r = 12 mm), so 1.0 mm, visible from any side.
    diameter: 0.0010
    rgba: [0.10, 0.85, 0.15, 1.0]
    emission: 0.25           # saturated green under the endoscope light, as in the paper's Fig. 4
  # Held facing the endoscope (the paper's assumption): normal toward the camera, tail to the right of
  # the image, the arc above the centre.
  T_world_needle:
    position: [0.060, 0.060, 0.045]
    z_axis: [1.0, 1.0, 1.0]
    x_axis: [-1.0, 1.0, 0.0]

grasper:
  hold_arc_fraction_from_tip: 0.95   # near the tail
  shaft_direction: [-0.2, 1.0, 0.5]  # from the held point out to the assistant's port (image right)
  shaft_diameter: 0.005              # [m] a 5 mm laparoscopic grasper
  shaft_length: 0.08                 # [m] drawn length
  weld_solref: [0.002, 1.0]          # the assistant's hold (a weld: it is not the grasp being scored)
  retract_distance: 0.03             # [m] after release the grasper backs away along its shaft
  retract_duration: 0.5              # [s]
  # weld: the needle welded to the grasper (MuJoCo's weld, measured ~1 kN/m and 8 mN m/rad at this needle's
  # mass: docs/reality-gap.md). compliant: held rigidly by a hand on the springs below (the issue-13 bench).
  hold: weld
  weld_solimp: [0.9, 0.95, 0.001]    # MuJoCo's default solimp of an equality: today's weld
  weld_torquescale: 1.0              # [m] MuJoCo's default (rotational stiffness grows with its square)
  compliance:                        # the hold = compliant hand (docs/reality-gap.md "A compliant assistant")
    stiffness: 300.0                 # [N/m] hand endpoint stiffness through a 30 cm instrument, fulcrum midway
    damping: 15.0                    # [N s/m] hand endpoint viscosity
    mass: 1.0                        # [kg] hand and instrument referred to the jaws
    rot_stiffness: 1.0               # [N m/rad] a relaxed wrist, through the rigid instrument
    rot_damping: 0.055               # [N m s/rad] damping ratio 0.5 with rot_inertia
    rot_inertia: 3.0e-3              # [kg m^2] a 0.1 kg, 30 cm instrument about its end (m L^2 / 3)

workspace:
  T_world_ws:                        # /ws: the corner where the three boards meet
    position: [0.0, 0.0, 0.0]
    z_axis: [0.0, 0.0, 1.0]
    x_axis: [1.0, 0.0, 0.0]
  square: 0.010                      # [m] the paper's 10 mm squares
  squares: 12                        # per board edge: three 120 x 120 mm boards
  thickness: 0.010                   # [m] thick enough that a falling needle (~1 mm per step) cannot tunnel through

camera:
  rate: 25.0                         # [Hz] the paper streams at 25 fps
  width: 640                         # [px] da Vinci SD endoscope, 640x480
  height: 480
  fovy_deg: 45.0                     # vertical field of view of the TRUE camera
  baseline: 0.005                    # [m] ~5 mm for a 12 mm stereo scope (docs/estimation.md)
  # MuJoCo's default 4x multisampling: smooth edges for sub-pixel corners and centroids. 0 renders ~2.4x
  # faster on the CPU (Mesa llvmpipe) with aliased edges.
  msaa_samples: 4
  # Shadows (and reflections) of the endoscope light: the real view has them. Off renders a stereo pair
  # ~1.4x faster on the CPU (88 -> 64 ms at 640x480 with 4x MSAA; 38 -> 29 ms without MSAA).
  shadows: true
  pose:                              # left camera, 120 mm from the needle centre along its normal
    position: [0.129282, 0.129282, 0.114282]
    look_at: [0.060, 0.060, 0.045]
    up: [0.0, 0.0, 1.0]
  light:
    diffuse: 0.55                    # endoscope spot light at the scope tip
    specular: 0.25
    ambient: 0.25
    cutoff_deg: 50.0
  faults:                            # off by default: the ideal pipeline
    pixel_noise_sigma: 0.0           # [intensity levels]
    drop_probability: 0.0
    latency: 0.0                     # [s]
    marker_occlusion_probability: 0.0  # per marker and frame: something starts hiding it from both cameras ...
    marker_occlusion_frames: 5       # ... for 5 frames (0.2 s at 25 Hz: a tool passing in front)
    seed: 0

reality_gap:                         # off by default (zero gap): q_true = q_measured
  joint_offsets: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # [rad, rad, m, rad, rad, rad]
  insertion_scale: 1.0
  # The non-rigid parts, all off (docs/reality-gap.md, "Presets"; configs/sim_gap_dvrk.yaml sets them):
  backlash: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]          # full dead band, motor to link [rad, m]
  servo_stop_short: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # the servo stops up to this short [rad, m]
  grip_deflection: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # true-joint deflection at full grip torque [rad, m]
  shaft_sag_m: 0.0                   # tip sag along gravity at shaft_sag_insertion_m [m]
  shaft_sag_insertion_m: 0.15        # [m]
  random_offsets: [0.0, 0.0, 0.0]    # per-episode offsets on joints 1-3, uniform in +- [rad, rad, m]
  seed: 0                            # the gap's random stream (with the episode seed)

calibration:
  stereo_board:                      # the paper's stereo calibration board: 3 mm squares
    squares_x: 9
    squares_y: 7
    square: 0.003
    thickness: 0.001
    margin: 0.003
  extrinsic_board:                   # the paper's 6 x 8 cm extrinsic board with 10 mm squares
    squares_x: 8
    squares_y: 6
    square: 0.010
    thickness: 0.002
    margin: 0.010
