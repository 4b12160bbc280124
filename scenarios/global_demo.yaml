# Global sensitivity of the MSCKF filter (Morris screening): the paper's nine sensor
# parameters and the occlusion rate, all at once, over the paper's extreme levels --
# the question a one-at-a-time sweep cannot answer: which parameters matter when the
# others are off too, and which interact.
#   vio-gym sweep scenarios/global_demo.yaml --out results/global_demo
#   vio-gym sensitivity results/global_demo --oat results/demo    # beside the demo's OAT ranking
#   vio-gym report results/global_demo
# r = 10 trajectories x (10 parameters + 1) = 110 runs of 10 s of the synthetic tunnel.
# Ranges are in each level table's own unit and scale: x in [-2, 2] for the 10^x tables
# (b_a, b_g, sigma_a, sigma_g), degrees for R_IC, cm for t_IC, the focal scale, pixels
# for c_p, the k1 scale, per cent for the occlusion rate (its dynamics held at d = 1).
# Failed runs count with their drift-penalised RMSE; the probability of failure is
# analysed as a response of its own.
name: global_demo
description: >
  Morris screening (r = 10, p = 4) of the MSCKF on 10 s of the synthetic tunnel: nine
  sensor parameters and the occlusion rate, over the paper's extreme levels.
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
  global:
    kind: morris
    trajectories: 10
    levels: 4
    seed: 0
    parameters:
      b_a: {}
      b_g: {}
      sigma_a: {}
      sigma_g: {}
      R_IC: {}
      t_IC: {}
      f: {}
      c_p: {}
      k1: {}
      occlusion_rate: {table: occlusion, axis: rate, hold: {dynamics: 1}}
