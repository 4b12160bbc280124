# SchurVINS (SVO-based) under ROS 1 (estimator `schurvins_ros`; the live build is `schurvins`):
# its launch file with our camera/IMU files, the bag played.
name: schurvins
input:
  format: bag
  ros_version: 1
  topics: {cam0: /cam0/image_raw, cam1: /cam1/image_raw, imu: /imu0}
config:
  dialect: schurvins
command: [roslaunch, svo_ros, euroc_vio_stereo.launch, "calib_file:={config.camera}",
          "imu_file:={config.imu}", "bag:={data}", "log_dir:={output}"]
cwd: "{workdir}"
env: {ROS_LOG_DIR: "{workdir}/ros_log"}
timeout: 1800
trajectory:
  path: "{output}/imu_traj.txt"   # SchurVINS's logs/imu_traj.txt
  format: tum
  frame: body
