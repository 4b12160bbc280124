# Sobol' indices of the MSCKF for the four parameters whose combinations the issue names
# as what breaks estimators that survive each alone: a focal-length error with a
# camera-IMU rotation error, occlusion on top of a biased accelerometer. First-order S1
# (the share of the RMSE's variance a parameter explains alone) and total ST (alone and
# in every interaction); ST - S1 is its interactions' share.
#   vio-gym sweep scenarios/global_sobol.yaml --out results/global_sobol
#   vio-gym sensitivity results/global_sobol
# N = 32 base samples x (4 + 2) = 192 runs of 10 s of the synthetic tunnel: sized for
# under an hour on two cores, extrapolated from the wall time a run of global_demo took
# (bench/RESULTS.md, section sensitivity; `bench/bench_sensitivity.py --sobol` measures
# it). Double N for CIs about
# 1/sqrt(2) as wide; the runs of N = 32 are kept (the Sobol' sequence is a prefix).
name: global_sobol
description: >
  Sobol' indices (N = 32, first and total order) of the MSCKF on 10 s of the synthetic
  tunnel: focal length, camera-IMU rotation, accelerometer bias and occlusion rate.
sequences:
  - id: synthetic/tunnel
    options: {duration: 10.0}
estimators:
  - msckf
seeds: [0]
failure_rule:
  lost_timeout: 1.0
  init_timeout: 10.0
timeout: 900
baseline: false
metric: penalised_rmse
levels: levels/paper.yaml
protocols:
  sobol:
    kind: sobol
    N: 32
    second_order: false
    seed: 0
    parameters:
      f: {}
      R_IC: {}
      b_a: {}
      occlusion_rate: {table: occlusion, axis: rate, hold: {dynamics: 1}}
