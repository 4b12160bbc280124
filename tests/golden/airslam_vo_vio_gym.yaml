%YAML:1.0
---
plnet: {use_superpoint: 1, max_keypoints: 400, keypoint_threshold: 0.004, remove_borders: 4,
  line_threshold: 0.75, line_length_threshold: 50}
point_matcher: {matcher: 0, image_width: 640, image_height: 480, onnx_file: superpoint_lightglue.onnx,
  engine_file: superpoint_lightglue.engine}
keyframe: {min_init_stereo_feature: 90, lost_num_match: 10, min_num_match: 30, max_num_match: 80,
  tracking_point_rate: 0.65, tracking_parallax_rate: 0.1}
optimization:
  tracking: {mono_point: 50, stereo_point: 75, mono_line: 50, stereo_line: 75, rate: 0.5}
  backend: {mono_point: 50, stereo_point: 75, mono_line: 50, stereo_line: 75, rate: 0.5}
