# OpenVINS (ov_msckf) through its ROS 1 serial node on an exported ROS 1 bag.
# Online calibration is OFF: it would absorb the calibration errors a sweep injects.
# Turn it on per run with ExternalProcess("openvins", options={"calib_cam_intrinsics": true}).
name: openvins
input:
  format: bag
  ros_version: 1
  topics: {cam0: /cam0/image_raw, cam1: /cam1/image_raw, imu: /imu0}
  image_format: raw
config:
  dialect: openvins
  options:
    calib_cam_extrinsics: false
    calib_cam_intrinsics: false
    calib_cam_timeoffset: false
command: [roslaunch, ov_msckf, serial.launch, "config_path:={config}/estimator_config.yaml",
          "path_bag:={data}", "dosave:=true", "path_est:={output}/traj_estimate.txt"]
cwd: "{workdir}"
env: {ROS_LOG_DIR: "{workdir}/ros_log"}
timeout: 1800
trajectory:
  path: "{output}/traj_estimate.txt"
  format: tum          # timestamp tx ty tz qx qy qz qw, then 12 covariance columns (ignored)
  frame: body
