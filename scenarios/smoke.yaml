# A few short runs that touch every part of a sweep (both protocol kinds, a belief and
# a measurement perturbation, the baseline, the report) in well under three minutes:
#   vio-gym sweep scenarios/smoke.yaml --out results/smoke && vio-gym report results/smoke
# The estimators are the harness baselines (ground-truth replay and IMU dead reckoning),
# so the numbers are a check of the machinery, not of an estimator.
name: smoke
description: Short synthetic-tunnel runs of the two baseline estimators.
sequences:
  - id: synthetic/tunnel
    options: {duration: 3.0}
estimators:
  - gt_replay
  - dead_reckoning
seeds: [0]
failure_rule:
  lost_timeout: 1.0
timeout: 120
baseline: true
metric: penalised_rmse
levels: levels/paper.yaml
protocols:
  oat:
    kind: oat
    parameters:
      b_a: {levels: [-1.0, 0.0, 1.0]}
      f: {levels: [0.95, 1.0, 1.05]}
  occlusion:
    kind: grid
    table: occlusion
    axes:
      rate: [10, 50]
      dynamics: [1, 10]
