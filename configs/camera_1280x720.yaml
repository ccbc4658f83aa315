%YAML:1.0
---
# A Raspberry Pi Camera Module 2 class lens at 1280x720 (about 62 x 37 degrees), with the mild
# barrel distortion such modules show. An example: calibrate your own camera
# (landing-target calibrate) before flying.
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1065.0, 0., 641.3, 0., 1063.5, 358.2, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.12, -0.25, 0.0004, -0.0003, 0.09 ]
