%YAML:1.0
---
cam0:
  T_imu_cam:
    - [0.0, 0.0, 1.0, 0.1]
    - [-1.0, 0.0, 0.0, 0.05]
    - [0.0, -1.0, 0.0, -0.02]
    - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.1, 0.02, 0.001, -0.002]
  distortion_model: radtan
  intrinsics: [400.5, 401.25, 320.125, 240.0625]
  resolution: [640, 480]
  rostopic: /cam0/image_raw
  timeshift_cam_imu: 0.0025
cam1:
  T_imu_cam:
    - [0.0, 0.0, 1.0, 0.1]
    - [-1.0, 0.0, 0.0, -0.05]
    - [0.0, -1.0, 0.0, -0.02]
    - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [-0.11, 0.021, 0.0005, -0.001]
  distortion_model: radtan
  intrinsics: [399.75, 400.5, 318.5, 241.25]
  resolution: [640, 480]
  rostopic: /cam1/image_raw
  timeshift_cam_imu: 0.0025
