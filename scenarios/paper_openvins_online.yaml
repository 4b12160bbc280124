# A companion of scenarios/paper.yaml: does OpenVINS's "stability against visual parameter
# variances and extrinsic miscalibration" (the paper, Sec. V) come from its online
# calibration? The paper perturbs "initial calibration errors" and does not say how
# OpenVINS was configured; OpenVINS's own EuRoC config estimates the camera intrinsics,
# the camera-IMU extrinsics and the time offset online (calib_cam_intrinsics,
# calib_cam_extrinsics, calib_cam_timeoffset: true), which vio_gym turns off by default
# (it would absorb injected errors). Here the same mission, rig, level tables and seed as
# paper.yaml, on the five visual and extrinsic parameters, with online calibration on:
#   vio-gym sweep scenarios/paper_openvins_online.yaml --out results/paper-openvins-online
#   vio-gym paper results/paper-openvins-online
# beside results/paper's `openvins` (online calibration off). docs/paper.md has the result.
name: paper_openvins_online
description: >
  OpenVINS with its online calibration on (its EuRoC default) under the paper's visual and
  extrinsic OAT perturbations, on paper.yaml's mission: is its stability the estimator's
  or its calibration's?
sequences:
  - id: synthetic/tunnel
    options:
      duration: 60.0
      standstill: 2.0
      calibration: scenarios/rigs/alphasense_core.yaml   # the current folder's, else the rig vio-gym ships
estimators:
  - name: openvins
    label: openvins_online
    config: {online_calibration: true}
seeds: [0]
failure_rule:
  lost_timeout: 1.0
  init_timeout: 10.0
timeout: 3600
baseline: true
metric: penalised_rmse
levels: levels/paper.yaml
protocols:
  oat:
    kind: oat
    parameters:
      R_IC: {}
      t_IC: {}
      f: {}
      c_p: {}
      k1: {}
