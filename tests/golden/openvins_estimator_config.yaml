%YAML:1.0
---
{verbosity: INFO, use_fej: true, integration: rk4, use_stereo: true, max_cameras: 2,
  calib_cam_extrinsics: false, calib_cam_intrinsics: false, calib_cam_timeoffset: false,
  calib_imu_intrinsics: false, calib_imu_g_sensitivity: false, max_clones: 11, max_slam: 50,
  max_slam_in_update: 25, max_msckf_in_update: 40, dt_slam_delay: 1, gravity_mag: 9.81,
  init_window_time: 2.0, init_imu_thresh: 1.5, init_max_disparity: 10.0, init_max_features: 50,
  init_dyn_use: false, num_pts: 200, fast_threshold: 20, grid_x: 5, grid_y: 5, min_px_dist: 10,
  use_klt: true, downsample_cameras: false, relative_config_imu: kalibr_imu_chain.yaml,
  relative_config_imucam: kalibr_imucam_chain.yaml, record_timing_information: false,
  save_total_state: false}
