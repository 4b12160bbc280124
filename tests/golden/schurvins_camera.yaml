label: vio_gym
id: vio_gym
cameras:
- camera:
    distortion:
      parameters:
        cols: 1
        rows: 4
        data: [-0.1, 0.02, 0.001, -0.002]
      type: radial-tangential
    image_height: 480
    image_width: 640
    intrinsics:
      cols: 1
      rows: 4
      data: [400.5, 401.25, 320.125, 240.0625]
    label: cam0
    line-delay-nanoseconds: 0
    type: pinhole
  T_B_C:
    cols: 4
    rows: 4
    data: [0.0, 0.0, 1.0, 0.1, -1.0, 0.0, 0.0, 0.05, 0.0, -1.0, 0.0, -0.02, 0.0, 0.0,
      0.0, 1.0]
- camera:
    distortion:
      parameters:
        cols: 1
        rows: 4
        data: [-0.11, 0.021, 0.0005, -0.001]
      type: radial-tangential
    image_height: 480
    image_width: 640
    intrinsics:
      cols: 1
      rows: 4
      data: [399.75, 400.5, 318.5, 241.25]
    label: cam1
    line-delay-nanoseconds: 0
    type: pinhole
  T_B_C:
    cols: 4
    rows: 4
    data: [0.0, 0.0, 1.0, 0.1, -1.0, 0.0, 0.0, -0.05, 0.0, -1.0, 0.0, -0.02, 0.0,
      0.0, 0.0, 1.0]
