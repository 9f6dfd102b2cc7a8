"""Step 2 of the data flow (docs/architecture.md): stereo images -> marker detections -> needle estimate.

One concept per module:

- `errors`, `checks`, `config`, `state`: exceptions, input checks, the validated configuration
  (``configs/estimation.yaml``), the frozen value objects handed out (SE(3) maths: `planner.frames`);
- `camera`, `camera_io`: pinhole + distortion, the stereo rig, rectification; OpenCV / ROS YAML files;
- `calibration`, `registration`, `plane`: Zhang calibration, ``T_ws_ee``, ``T_rc_ws`` by absolute
  orientation, the paper's plane-scan check;
- `markers`, `prediction`, `tracking`: green-blob detection; the filter's predicted markers in both
  images; automatic initialisation, association, identities;
- `triangulation`, `needle`, `reprojection`, `measurement`: DLT / Hartley-Sturm, the needle model and
  its triangulate-then-fit pose, the reprojection refinement, the checked per-frame measurement;
- `kalman`, `flips`, `stillness`, `pipeline`: the constant-velocity filter, the gate on reversed poses,
  the still decision and still pose, and the pipeline (stereo pair + timestamp -> `state.NeedleEstimate`,
  which `NeedleEstimate.predicted_to` predicts to the time of use), with its steps `track_update` (a
  tracked frame's checked, flip-gated filter update) and `still_batch` (the still pose of a track);
- `tool_bands`, `tool_features`, `tool_correction`, `lumped_error`: tool feedback (issue 15): the image of a
  painted tool band, the orange bands' detection and association near their predicted pixels, and the
  error-state EKF on the lumped error ``T_corr`` between nominal FK and the cameras (docs/estimation.md,
  "Tool feedback: the lumped-error filter");
- `synthetic`: rendered test scenes (speed and accuracy figures: `experiments.bench`).

From the project's other packages it imports only planner's pure maths and roots (`planner.frames`,
`planner.errors`, `planner.schema`), and never the simulator.
"""
