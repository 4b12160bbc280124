%YAML:1.0
---
image_height: 480
image_width: 640
use_imu: 1
depth_lower_thr: 0.1
depth_upper_thr: 10.0
max_y_diff: 2
cam0:
  T_type: 0
  T:
    - [0.0, 0.0, 1.0, 0.1]
    - [-1.0, 0.0, 0.0, 0.05]
    - [0.0, -1.0, 0.0, -0.02]
    - [0.0, 0.0, 0.0, 1.0]
  intrinsics: [400.5, 401.25, 320.125, 240.0625]
  distortion_type: 1
  distortion_coeffs: [-0.1, 0.02, 0.001, -0.002]
cam1:
  T_type: 0
  T:
    - [0.0, 0.0, 1.0, 0.1]
    - [-1.0, 0.0, 0.0, -0.05]
    - [0.0, -1.0, 0.0, -0.02]
    - [0.0, 0.0, 0.0, 1.0]
  intrinsics: [399.75, 400.5, 318.5, 241.25]
  distortion_type: 1
  distortion_coeffs: [-0.11, 0.021, 0.0005, -0.001]
imu: {gyroscope_noise_density: 0.00017, gyroscope_random_walk: 1.9e-05, accelerometer_noise_density: 0.002,
  accelerometer_random_walk: 0.003, rate: 200.0}
