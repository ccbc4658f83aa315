%YAML:1.0
---
# The example 1280x720 lens (configs/camera_1280x720.yaml) at half resolution, for the
# simulator: the intrinsics are halved (principal point at pixel centres: (c + 0.5) / 2 - 0.5),
# the distortion is the same lens's. Half the pixels keeps closed-loop runs fast.
image_width: 640
image_height: 360
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 532.5, 0., 320.4, 0., 531.75, 178.85, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.12, -0.25, 0.0004, -0.0003, 0.09 ]
