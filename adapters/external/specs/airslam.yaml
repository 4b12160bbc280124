# AirSLAM (needs CUDA/TensorRT) under ROS 1 on an exported EuRoC folder. Keyframe-only output:
# frames between keyframes are interpolated over gaps of up to max_gap seconds.
name: airslam
input:
  format: euroc
config:
  dialect: airslam
command: [roslaunch, air_slam, vo_euroc.launch, "config_path:={config.vo}",
          "camera_config_path:={config.camera}", "dataroot:={euroc_mav0}", "saving_dir:={output}"]
cwd: "{workdir}"
env: {ROS_LOG_DIR: "{workdir}/ros_log"}
timeout: 1800
trajectory:
  path: "{output}/trajectory_v0.txt"
  format: tum
  frame: body
  keyframes_only: true
  max_gap: 1.0
