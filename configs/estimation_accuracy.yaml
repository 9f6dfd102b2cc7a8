# Issue 14, item 1: the estimator's pose error on MuJoCo renders (experiments/estimation_accuracy.py;
# docs/estimation.md, "Accuracy on MuJoCo renders"). The real NeedlePipeline on rendered stereo sequences
# (experiments/render_sequences.py), scored against the TRUE pose in the left camera's frame ee.
# Run: needle-pickup run configs/estimation_accuracy.yaml   (~15 min on a loaded core; results/estimation_accuracy/)
job: estimation_accuracy
seed: 0
sim_config: sim_gap.yaml         # the calibrated reality gap: 2-level pixel noise, 5 % drops, 40 ms latency
rig: calibrated                  # the trial's stereo calibration from rendered boards ("ground_truth" = the sim's pinhole, a shortcut)
calibration:
  stereo_views: 12               # as the trials (configs/approach_grasp_40.yaml)
needle_features: markers+wire    # markers | markers+wire | wire: sets estimation.features (estimation/config.py)
estimation_config: estimation.yaml
estimation: {}                   # overrides of estimation.yaml's keys, e.g. {filter: {flip_gate: false}}
settled_after_s: 1.0             # the issue's targets are for a still needle "after 1 s"
marker_visibility: false        # true: frames.jsonl gets each band's visible pixels (2 segmentation renders a frame)
# depth_m: the needle centre on the left camera's optical axis; tilt_deg: the plane normal from the line of
# sight (0 face-on, 90 edge-on), about the needle's x axis (toward the tail band, horizontal in the image)
# unless tilt_axis: y. 3 s each (75 frames at 25 Hz) unless duration_s says otherwise.
scenarios:
  - {name: still_125mm_tilt00, depth_m: 0.125, tilt_deg: 0.0}
  - {name: still_125mm_tilt15, depth_m: 0.125, tilt_deg: 15.0}
  - {name: still_125mm_tilt30, depth_m: 0.125, tilt_deg: 30.0}
  - {name: still_125mm_tilt45, depth_m: 0.125, tilt_deg: 45.0}
  - {name: still_125mm_tilt60, depth_m: 0.125, tilt_deg: 60.0}
  - {name: still_125mm_tilt75, depth_m: 0.125, tilt_deg: 75.0}
  - {name: still_125mm_tilt90, depth_m: 0.125, tilt_deg: 90.0}
  - {name: still_100mm_tilt00, depth_m: 0.100, tilt_deg: 0.0}
  - {name: still_100mm_tilt30, depth_m: 0.100, tilt_deg: 30.0}
  - {name: still_100mm_tilt60, depth_m: 0.100, tilt_deg: 60.0}
  - {name: still_150mm_tilt00, depth_m: 0.150, tilt_deg: 0.0}
  - {name: still_150mm_tilt30, depth_m: 0.150, tilt_deg: 30.0}
  - {name: still_150mm_tilt60, depth_m: 0.150, tilt_deg: 60.0}
  - {name: still_125mm_tilt30_y, depth_m: 0.125, tilt_deg: 30.0, tilt_axis: y}
  # The assistant holds the needle on its tail band (8/9 from the tip) instead of near the tail end (0.95):
  # the grasper's jaws cover part of the band, as the issue's "marker under the jaws".
  - {name: tail_band_under_grasper, depth_m: 0.125, tilt_deg: 20.0, hold_fraction_from_tip: 0.8888888888888888}
  # FOLLOW: approach_grasp_40.yaml's wander (5 mm, 0.05 rad, up to 0.5 Hz), from the first frame on.
  # Each also face-on: the trials' nominal pose (sim_default.yaml's needle faces the endoscope at 120 mm).
  - {name: follow_wander, kind: follow, depth_m: 0.120, tilt_deg: 20.0, duration_s: 4.0, wander_amplitude_m: 0.005, wander_angle_rad: 0.05, wander_max_frequency_hz: 0.5}
  - {name: follow_wander_face_on, kind: follow, depth_m: 0.120, tilt_deg: 0.0, duration_s: 4.0, wander_amplitude_m: 0.005, wander_angle_rad: 0.05, wander_max_frequency_hz: 0.5}
  # The grasp: the PSM's jaws open, come to a pre-grasp 15 mm back, move over the wire at 2/3 from the tip and close.
  - {name: grasp, kind: grasp, depth_m: 0.120, tilt_deg: 20.0, duration_s: 4.0}
  - {name: grasp_face_on, kind: grasp, depth_m: 0.120, tilt_deg: 0.0, duration_s: 4.0}
