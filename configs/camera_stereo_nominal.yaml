%YAML 1.2
---
# Nominal stereo endoscope (OpenCV FileStorage; estimation.camera_io.load_stereo_opencv reads it).
# Frames: ee = left camera, er = right camera; p_er = R p_ee + T, T in metres.
# - 640x480: the Classic da Vinci SD endoscope's NTSC frames (docs/estimation.md).
# - f = 800 px: the issue's working value (a ~44 deg horizontal field of view).
# - Principal point at the image centre ((w - 1) / 2, (h - 1) / 2), no distortion: an ideal rig; a real
#   one comes from estimation.calibration.calibrate_stereo and is saved in this same format.
# - Baseline 5 mm, parallel cameras: typical of a 12 mm scope (docs/estimation.md; the true value is unpublished).
image_width: 640
image_height: 480
K1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 800., 0., 319.5, 0., 800., 239.5, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 800., 0., 319.5, 0., 800., 239.5, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -0.0050000000000000001, 0., 0. ]
