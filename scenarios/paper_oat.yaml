# The paper's one-at-a-time sensor stress test (Sec. IV-A, Fig. "sensitivity grid").
#
# Nine parameters x 11 levels x 3 seeds per estimator per sequence, on the eight
# CERBERUS sequences seq0..seq7, plus one unperturbed run per estimator, sequence and
# seed (the baseline of relative RMSE). The level tables are the paper's, kept in
# levels/paper.yaml (b_a, b_g, sigma_a, sigma_g scaled by 10^x, x in {-2.0 ... 2.0};
# R_IC 0, +-0.4 ... +-2.0 deg; t_IC 0, +-1 ... +-5 cm; f x {0.89 ... 1.12};
# c_p 0, +-10 ... +-50 px; k1 x {0.5 ... 2}); seeds s0, s1, s2 choose the axis or the
# direction of the multi-dimensional perturbations.
#
# 3 estimators x 8 sequences x (1 + 99) points x 3 seeds = 7,200 runs: a cluster's job
#   vio-gym sweep scenarios/paper_oat.yaml --executor dask --address tcp://scheduler:8786
# Needs the CERBERUS archive (see vio_gym/data/cerberus.py).
name: paper_oat
description: >
  One-at-a-time stress test of nine sensor parameters (IMU bias and noise density,
  camera-IMU rotation and translation, focal length, principal point, radial
  distortion), 11 levels each, three seeds, eight CERBERUS sequences.
sequences:
  - cerberus/*
estimators:
  - msckf            # the filter paradigm (OpenVINS's place in the paper)
  - sliding_window   # the sliding-window optimiser paradigm (SchurVINS's)
  - orbslam3         # ORB-SLAM3 itself
seeds: [0, 1, 2]
failure_rule:
  lost_timeout: 1.0     # the paper's "no valid pose for 1 s"
  init_timeout: 10.0
timeout: 3600
baseline: true
metric: penalised_rmse   # ATE RMSE with the 0.025 m/s drift penalty after a failure
levels: levels/paper.yaml
protocols:
  oat:
    kind: oat
    parameters:
      b_a: {}
      b_g: {}
      R_IC: {}
      sigma_a: {}
      sigma_g: {}
      t_IC: {}
      f: {}
      c_p: {}
      k1: {}
