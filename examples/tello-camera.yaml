# The Tello's 960x720 stream in ROS camera_info format: the intrinsics published with
# clydemcqueen/tello_ros (tello_driver/cfg/camera_info.yaml). Units differ; calibrate your own
# drone (ROS camera_calibration writes this same format) and point the drone's `camera` at it.
image_width: 960
image_height: 720
camera_name: tello
camera_matrix:
  rows: 3
  cols: 3
  data: [921.170702, 0.0, 459.904354, 0.0, 919.018377, 351.238301, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.033458, 0.105152, 0.001256, -0.006647, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [925.811035, 0.0, 454.815025, 0.0, 0.0, 927.915833, 352.139027, 0.0, 0.0, 0.0, 1.0, 0.0]
