%YAML:1.0
# written by vio_gym from the believed calibration

File.version: "1.0"
Camera.type: "PinHole"
Camera1.fx: 400.5
Camera1.fy: 401.25
Camera1.cx: 320.125
Camera1.cy: 240.0625
Camera1.k1: -0.1
Camera1.k2: 0.02
Camera1.p1: 0.001
Camera1.p2: -0.002
Camera2.fx: 399.75
Camera2.fy: 400.5
Camera2.cx: 318.5
Camera2.cy: 241.25
Camera2.k1: -0.11
Camera2.k2: 0.021
Camera2.p1: 0.0005
Camera2.p2: -0.001
Camera.width: 640
Camera.height: 480
Camera.fps: 20
Camera.RGB: 0
Stereo.ThDepth: 60.0
Stereo.T_c1_c2: !!opencv-matrix
   rows: 4
   cols: 4
   dt: f
   data: [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
IMU.T_b_c1: !!opencv-matrix
   rows: 4
   cols: 4
   dt: f
   data: [0.0, 0.0, 1.0, 0.1, -1.0, 0.0, 0.0, 0.05, 0.0, -1.0, 0.0, -0.02, 0.0, 0.0, 0.0, 1.0]
IMU.NoiseGyro: 0.00017
IMU.NoiseAcc: 0.002
IMU.GyroWalk: 1.9e-05
IMU.AccWalk: 0.003
IMU.Frequency: 200.0
IMU.InsertKFsWhenLost: 1
ORBextractor.nFeatures: 2000
ORBextractor.scaleFactor: 1.2
ORBextractor.nLevels: 8
ORBextractor.iniThFAST: 12
ORBextractor.minThFAST: 5
Viewer.KeyFrameSize: 0.05
Viewer.KeyFrameLineWidth: 1.0
Viewer.GraphLineWidth: 0.9
Viewer.PointSize: 2.0
Viewer.CameraSize: 0.08
Viewer.CameraLineWidth: 3.0
Viewer.ViewpointX: 0.0
Viewer.ViewpointY: -0.7
Viewer.ViewpointZ: -1.8
Viewer.ViewpointF: 500.0
loopClosing: 1
