"""Step 2 of the data flow (shared/notes/design.md): stereo images -> marker detections -> needle estimate.

One concept per module:

- `errors`, `checks`, `frames`, `config`, `state`: exceptions, input checks, SE(3) helpers, the validated
  configuration (``configs/estimation.yaml``), the frozen value objects handed out;
- `camera`, `camera_io`: pinhole + distortion, the stereo rig, rectification; OpenCV / ROS YAML files;
- `calibration`, `registration`, `plane`: Zhang calibration, ``T_ws_ee``, ``T_rc_ws`` by absolute
  orientation, the paper's plane-scan check;
- `markers`, `tracking`: green-blob detection; automatic initialisation, association, identities;
- `triangulation`, `needle`, `reprojection`, `measurement`: DLT / Hartley-Sturm, the needle model and
  its triangulate-then-fit pose, the reprojection refinement, the checked per-frame measurement;
- `kalman`, `stillness`, `pipeline`: the constant-velocity filter, the still decision and still pose,
  and the pipeline (stereo pair + timestamp -> `state.NeedleEstimate`);
- `synthetic`, `benchmark`: rendered test scenes, speed and accuracy figures.

It imports nothing from the project's other packages, and never the simulator.
"""
