# Estimation pipeline settings (estimation.config.EstimationConfig). SI units: m, s, rad; pixels [px].
# Every number says where it comes from. The needle geometry is in needle.yaml, the cameras in camera_*.yaml.
estimation:
  detector:
    # Images as OpenCV captures them (the sim adapter may hand RGB: then set rgb).
    colour_order: bgr
    # Green in OpenCV's 8-bit HSV (hue = degrees / 2): pure green is 60; 35-85 (70-170 deg) keeps
    # yellow-green to cyan-green under a warm or cool light, and excludes tissue reds (0-15, 165-179).
    hue_min: 35
    hue_max: 85
    # Saturation >= 90/255: the painted band is ~200; specular highlights, the steel wire and grey tools
    # are < 40; anti-aliased band edges half-covering the pixel sit near 100 (kept, weighted less).
    saturation_min: 90
    # Value >= 40/255: rejects dark noise where hue is meaningless (the paper's light intensity was 30 %).
    value_min: 40
    # Blobs under 6 px are noise: a whole band at the far end of the range (250 mm) still covers
    # ~ (800 * 3 / 250) x (800 * 0.8 / 250) ~ 25 px.
    min_area_px: 6
    # At initialisation keep the 12 largest green blobs per image: the 3 markers plus up to 9 distractors.
    max_candidates: 12
  tracker:
    # Centroid noise per coordinate: the issue's 0.3 px; the synthetic renderer's bands measure 0.1-0.15 px
    # RMS, so 0.3 px also covers the shape bias of a band seen obliquely.
    pixel_sigma: 0.3
    # Association gate: 4 sigma of the predicted centroid innovation (2-D: P(miss) = exp(-8) = 3e-4).
    gate_sigma: 4.0
    # ... but never narrower than 8 px (an unmodelled 1 m/s^2 acceleration of a hand-held needle moves it
    # 0.5 a dt^2 = 0.8 mm ~ 5 px off the constant-velocity prediction in 40 ms at 125 mm) ...
    gate_min_px: 8.0
    # ... nor wider than 80 px (~12 mm at 120 mm): beyond that, re-initialise instead of searching.
    gate_max_px: 80.0
    # Extra border of each search window beyond gate + half the band's length [px].
    roi_margin_px: 4
    # Epipolar tolerance: the symmetric epipolar distance of two 0.3 px centroids has sigma ~0.3 px; 2 px
    # is ~5 sigma plus ~0.5 px for a real rig's calibration error (typical RMS of stereo calibrations).
    epipolar_max_px: 2.0
    # Working range of the endoscope for initialisation: the paper's 100-150 mm, with margin both ways.
    depth_min: 0.04
    depth_max: 0.30
    # Model error allowed on each chord at initialisation, on top of the triangulation covariance:
    # 0.5 mm (needle manufacturing tolerance and band placement).
    chord_tolerance: 0.0005
    # A second triple or identity order whose chord chi-square is within 3x the best's (floored at 1) is
    # a competitor at initialisation: two needle-like candidates must not be guessed.
    ambiguity_ratio: 3.0
    # Candidates the chords cannot separate are fitted by reprojection; the best must beat the next by
    # 9 in chi-square (a likelihood ratio of e^4.5 ~ 90), or the initialisation waits (init_ambiguous).
    ambiguity_chi2_margin: 9.0
    # A blob below 50 % of the marker's predicted area is partly hidden (its centroid would be off by up
    # to a quarter of the band, ~5 px): not used. Above 250 %, it merged with something green.
    partial_area_ratio: 0.5
    merged_area_ratio: 2.5
    # Opt-in: correct a partly covered band's centroid from its uncovered end (estimation/partial.py;
    # docs/estimation.md, "Partly covered markers"), when known to partial_max_sigma_px (~3x the 0.3 px
    # centroid noise the fit assumes, ~the 0.9 px of wire.marker_sigma_px). false = dropped (shipped).
    partial_correction: false
    partial_max_sigma_px: 1.0
    # Triangulate-then-fit consistency at initialisation (needle.FIT_RMS_THRESHOLD): ~4 sigma of the
    # 3-point fit residual at 120 mm.
    fit_rms_threshold: 0.003
    # Reprojection chi-square test of each measurement and of the initial chord test: a 0.1 % false alarm.
    consistency_probability: 0.999
    # Leave-one-out may drop one view (of up to 6) to recover a consistent measurement.
    max_consistency_drops: 1
    # Levenberg-Marquardt steps of the refinement (it converges in 2-4 from the prediction).
    max_iterations: 10
    # Fits that must find the best optimum of a needle facing the camera (initialisation, and the first
    # still-pose batch fit) also start from the mirror pose and from the pose tilted by +/- 0.45 rad
    # (26 deg) about the needle's in-plane axes: the second optimum of a face-on needle's reprojection
    # error lies 10-40 deg away in tilt at 100-150 mm (synthetic sequences).
    alternative_tilt: 0.45
  filter:
    # White-noise acceleration spectral densities. 1e-3 m^2/s^3: a per-frame (40 ms) velocity change of
    # sqrt(q dt) = 6 mm/s, enough for an assistant moving the needle at 10-50 mm/s and stopping it within
    # ~0.3 s; 1.0 rad^2/s^3 ~ 0.2 rad/s per frame for wrist rotations of ~1 rad/s. Checked on synthetic
    # sequences (tests/estimation/test_pipeline.py): no gated frame on a needle moving 10 mm / 0.5 rad
    # sinusoidally at 0.3-0.5 Hz; 10x smaller values lost it there.
    accel_psd: 1.0e-3
    angular_accel_psd: 1.0
    # Mahalanobis gate on the innovation: chi-square at 99.99 % (27.9 for a 6-D pose; 37.3 for the 12
    # coordinates of three markers in stereo). A good frame is rejected once in 10^4.
    gate_probability: 0.9999
    # LOST after 0.5 s (12 frames at 25 Hz) without an accepted measurement: the constant-velocity
    # prediction's 1-sigma position spread is then sqrt(q t^3 / 3) ~ 6.5 mm (~40 px at 125 mm): the
    # gates approach their 80 px cap and a full-image search is the better way back.
    lost_timeout: 0.5
    # After LOST, for up to 3 s since the last accepted update, a frame where the full-image search finds
    # no marker triple is still searched around the filter's (widening, 80 px-capped) prediction: two
    # markers in stereo there re-acquire the track (counted as reacquisitions), the last pose supplying
    # the rotation about their chord. 3 s: a needle held in the jaws hides one marker from the jaw closing
    # to the end of the check (servo.task: 0.3 s settle + 1.5 s lift + 1.0 s hold = 2.8 s). 0 disables it.
    reacquire_timeout: 3.0
    # Velocity prior at initialisation: 50 mm/s and 1 rad/s (1 sigma) cover a hand-held needle.
    initial_velocity_std: 0.05
    initial_angular_velocity_std: 1.0
    # The flip gate (estimation/flips.py, docs/estimation.md#no-flips): a candidate pose whose plane normal
    # or tail -> tip direction points more than 90 deg away from the prediction's (a turn no needle makes
    # in a frame) is not used and counted (flips_gated), unless it is seen in 8 frames in a row (counted
    # flips_accepted: the filter re-initialises on it). 8 frames = 0.32 s at 25 Hz: longer than the 0.2 s
    # (5-frame) marker occlusions of the robustness sweep, during which a wrong optimum may persist, and
    # shorter than the 0.5 s lost_timeout (12 frames), so a real reversal is taken before the track is LOST.
    # On by default since issue 14 (measured on the renders: docs/estimation.md, "No flips").
    flip_gate: true
    flip_persistence_frames: 8
  stillness:
    # Decided on the markers' image motion (estimation/stillness.py): over a 0.4 s window (10 frames at
    # 25 Hz) each marker view's track is fitted by a line; its largest slope times depth / focal length
    # is the apparent speed. With 0.3 px centroids the slope's noise is 0.3 px / sqrt(sum (t - mean t)^2)
    # = 0.8 px/s per coordinate, ~0.13 mm/s at 125 mm; the largest of 12 is ~0.35 mm/s. Still below
    # 1 mm/s (3x that noise; a needle drifting at 1 mm/s moves the grasp point 0.4 mm per window),
    # moving again above 2 mm/s.
    speed_enter: 0.001
    speed_exit: 0.002
    # Depth motion hardly moves the markers in the image; the filter's centre speed (its depth part has
    # a still-needle noise of ~8 mm/s at the 95th percentile, ~11 mm/s at the 99th, synthetic sequences)
    # catches fast depth motion: still only below 20 mm/s, moving again above 40 mm/s.
    filter_speed_enter: 0.02
    filter_speed_exit: 0.04
    dwell: 0.4
    # The still pose is one fit to the image points of up to the last 50 resting frames (2 s at 25 Hz):
    # 300 points, ~1 ms per fit; older frames add little (the error is then dominated by calibration).
    batch_frames: 50
  # Which image evidence the pose is fitted to: markers | markers+wire | wire (estimation/config.py).
  # "markers" here, for the library and its synthetic tests; the pick-up trials set it from their own
  # needle_features, markers+wire by default (experiments/trial/config.py; docs/estimation.md).
  # exposure (default: absent, no test): skip blown-out or dark frames, counted (estimation/exposure.py;
  # docs/estimation.md, "Bad input and faults"). Opt in with:
  #   exposure: {stride_px: 4, clipped_level: 250, overexposed_fraction: 0.25, dark_percentile: 99.0}
  features: markers
  wire:
    # The soft wire score (estimation/wire.py), tuned on MuJoCo renders (configs/sim_default.yaml's wire,
    # rgba 0.78 0.80 0.84): the lit wire has blue - red = +8..+12 and value 170-210; the light board
    # squares -3 and 150-165, the dark ones value ~10, the grey tools and jaws blue - red ~0, the green
    # bands -6. After the 3x3 box blur the per-pixel noise of sim_gap.yaml (2 levels per channel) is
    # ~0.9 levels of blue - red: a 2..7 ramp leaves the board > 5 sigma below its start.
    blue_minus_red_min: 2
    blue_minus_red_full: 7
    # Value 80..120: keeps the wire's shaded side (~100-140), drops the dark board squares.
    value_min: 80
    value_full: 120
    # 48 centre-line samples over the 180 deg arc (0.8 mm apart, ~4 px at 120 mm): the wire between
    # and beyond the bands gives ~30 usable samples per image.
    samples: 48
    # The wire's profile is searched +- 12 px across the projected arc: a 15 deg tilt error of a needle
    # tilted 45 deg moves the far arc ~10 px at 120 mm (f = 580 px, r = 12 mm).
    search_px: 12
    # Noise of one wire sample, and of a marker centroid when fitted with the wire. On MuJoCo renders
    # (sim_gap.yaml, 15 still poses, tilt 0-65 deg, 100-145 mm) the samples' residuals at the true pose
    # are 0.15-0.2 px RMS, biased by ~0.1 px (shading), coherently over neighbouring samples: 0.3 px; the
    # markers' are 0.2-1.5 px RMS (median 0.5: the sleeves' shading moves their centroids), far above
    # tracker.pixel_sigma's 0.3 px: 0.9 px, so that biased markers no longer set the tilt. The ratio 3
    # measured best there (mean normal error 5.0 deg with the markers alone -> 0.9; ratio 1 left 4-7 deg
    # at face-on).
    sigma_px: 0.3
    marker_sigma_px: 0.9
    # Huber beyond 2 sigma (0.6 px): a profile caught on a jaw or a tool edge weighs less (~1/|r|).
    huber_k: 2.0
    # No samples within 0.6 mm of a band or an end of the wire (a band's sleeve ends and the cut wire ends
    # shade the profile).
    band_margin: 0.0006
  # Tool feedback (issue 15; docs/estimation.md, "Tool feedback: the lumped-error filter"): the orange
  # bands painted on the instrument (configs/psm_lnd400006.yaml `tool_features`, drawn by the sim with
  # `arm.tool_bands: true`) and the filter on the lumped error T_corr between nominal FK and the cameras.
  tool:
    detector:
      colour_order: bgr
      # The bands' rgba (0.95, 0.65, 0.05) is OpenCV hue 20 (40 deg) at every shade (cv2 on 242/166/13
      # scaled by 0.25..1: 20); 2-level pixel noise moves it ~1.5 levels at value 60. 16-24 keeps 2x that
      # margin and stays clear of the needle's green (35-85) and of tissue reds (0-15, 165-179).
      hue_min: 16
      hue_max: 24
      # Saturation >= 90/255 as for the needle: the band is ~240; the grey shaft, the steel jaws and
      # specular highlights are < 40.
      saturation_min: 90
      # Value >= 40/255: below it hue is noise (the needle detector's reason).
      value_min: 40
      # The smallest band (clevis: 3 x 4.2 mm) covers ~10 x 13 px = 130 px at 250 mm (f = 800 px); 20 px
      # drops noise specks and the anti-aliased fringes of orange-ish edges.
      min_area_px: 20
      # Only for a full-image search (the tool detector searches windows around FK's prediction: unused).
      max_candidates: 12
    # Centroid noise per coordinate [px]. Measured on MuJoCo renders with the sim's true rig and no gap
    # (tests/experiments/test_tool_bands_on_renders.py; 150-1500 px blobs at 75-105 mm): detected minus
    # modelled centroid 0.09-0.10 px RMS, 0.2 px max without multisampling (the trials' renders; 2-level
    # pixel noise adds nothing measurable), 0.10 / 0.14 px RMS (u / v), 0.28 px max and a -0.1 px bias in v
    # with 4x multisampling (anti-aliased edges against the dark shaft weigh more than against the
    # background). Before the model had the bands' end faces it was 0.6 px off (estimation/tool_bands.py).
    # 0.5 px is kept: it also covers the calibrated rig's reprojection error (its stereo RMS ~0.3 px) and
    # a band the detector takes whole while a part hides a sliver of it.
    pixel_sigma: 0.5
    # Per-feature Mahalanobis gate: chi-square at 99.99 % (18.4 for one view, 23.5 for a stereo feature),
    # the needle filter's: a good feature is refused once in 10^4.
    gate_probability: 0.9999
    # Association gate radius around each predicted centroid, from the innovation covariance at the gate
    # probability, but never narrower than 8 px (~1.2 mm at 120 mm: a band whose model centroid is a few
    # px off, e.g. a joint reading a frame off the capture, is still associated and left to the filter's
    # gate, where it is counted) nor wider than 80 px (12 mm at 120 mm, about the plausibility bound; the
    # two shaft bands are 20 mm ~ 130 px apart, so nearest-neighbour association stays unambiguous).
    gate_min_px: 8.0
    gate_max_px: 80.0
    # Extra border of each search window beyond gate + the band's predicted half-extent [px].
    window_margin_px: 4
    # The band's predicted area (its visible surface, estimation/tool_bands.py) is within ~20 % (a few
    # degrees of orientation error; at the true pose MuJoCo's blobs are 0.98-1.01x it without multisampling,
    # 1.04x with): a blob above 1.6x has fused with another band or an orange object (MERGED); below 0.7x
    # the band is > 30 % covered by the needle, a jaw or the shaft's end (the clevis seen ~10 deg off its
    # axis through the grasp: 0.4-0.65x) and its centroid is off by > 15 % of its 3 mm (~3 px at 120 mm,
    # 6 sigma): PARTIAL. Neither used.
    merged_area_ratio: 1.6
    partial_area_ratio: 0.7
    # Random walk of the error at the features' pivot: backlash taken up and deflection changing with
    # load drift over seconds. 5e-8 m^2/s is 0.5 mm (1 sigma) in 5 s (0.22 mm in 1 s); 1.5e-5 rad^2/s is
    # 0.5 deg in 5 s. With 0.5 px centroids this averages depth (~1.5 mm per frame from the 5 mm
    # baseline) over ~1 s instead of following each frame's noise (tests/estimation/test_lumped_error.py).
    position_psd: 5.0e-8
    rotation_psd: 1.5e-5
    # ... and per metre the features travel: the error is a function of the configuration and of the last
    # motion's direction (docs/reality-gap.md: a backlash reversal of 0.3 deg on joints 1-2 ~100 mm from the
    # RCM and 0.3 mm of insertion is ~0.5 mm at the tool, taken up within a few mm of travel; the bench's
    # lumped error changes by ~0.8 mm over the 15 mm from the pre-grasp to the grasp, docs/tool-feedback.md).
    # 5e-5 m^2/m is 0.5 mm (1 sigma) per 5 mm of travel; 1.5e-2 rad^2/m is 0.5 deg per 5 mm. At rest only the
    # clock's walk above remains, so the frames at a configuration are averaged there.
    position_psd_per_m: 5.0e-5
    rotation_psd_per_m: 1.5e-2
    # Initial 1-sigma error of the nominal chain: 5 mm covers the SRC-level preset's tip errors (3.8 mm
    # mean, 5.7 mm max) and 1-2 sigma of the robustness sweep's 3-10 mm T_rc_ws displacement; 5 deg its
    # +-5 deg joint errors.
    initial_position_std: 0.005
    initial_rotation_std: 0.087
    # Bounded steps: one update moves the correction by at most 0.5 mm and 0.5 deg (larger steps are
    # scaled down, counted). The initial 5 mm / 5 deg is taken up in ~10 frames (0.4 s at 25 Hz), while a
    # wrong association that passed the gates moves the grasp by at most 0.5 mm before the next frames
    # outvote it.
    max_step_m: 0.0005
    max_step_rad: 0.0087
    # The issue's plausibility bound: a correction beyond 15 mm or 10 deg (~3 sigma / 2 sigma of the
    # initial error) is refused with status IMPLAUSIBLE, the correction unchanged, the task holds.
    plausible_position_m: 0.015
    plausible_rotation_rad: 0.1745
    # LOST after 3 s without an accepted update: the needle held in the jaws may hide the clevis band
    # through the grasp check (servo.task: 2.8 s, filter.reacquire_timeout's reason); the random walk
    # has by then grown by sqrt(q t) = 0.39 mm and 0.39 deg, still within the 0.5 mm / 1 deg target.
    lost_timeout: 3.0
