# Head camera calibration in the standard camera_info format (camera_calibration_parsers /
# camera_info_manager), read by fumsnake_sensors camera_node and published as
# sensor_msgs/CameraInfo. Nominal values for a 640x480 IP camera with a ~60 deg horizontal field of
# view (fx = 320 / tan(30 deg)); replace with the output of `ros2 run camera_calibration
# cameracalibrator` for the real camera.
image_width: 640
image_height: 480
camera_name: head_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [554.256, 0.0, 320.0, 0.0, 554.256, 240.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [554.256, 0.0, 320.0, 0.0, 0.0, 554.256, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
