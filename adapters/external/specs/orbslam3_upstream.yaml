# ORB-SLAM3's own example binary on an exported EuRoC folder:
#   stereo_inertial_euroc VOCABULARY SETTINGS SEQUENCE_FOLDER TIMES_FILE OUTPUT_NAME
# It writes f_<OUTPUT_NAME>.txt (EuRoC: ns timestamps, IMU poses) into its working folder.
name: orbslam3_upstream
input:
  format: euroc
config:
  dialect: orbslam3
command: [stereo_inertial_euroc, "{vocabulary}", "{config.settings}", "{data}", "{config.times}", vio_gym]
cwd: "{output}"
timeout: 1800
trajectory:
  path: "{output}/f_vio_gym.txt"
  format: euroc_ns
  frame: body
