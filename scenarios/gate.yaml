# A small stress suite to run on every commit and gate on `vio-gym compare` (docs/compare.md):
# the MSCKF filter on 8 s of the synthetic tunnel, three seeds, the parameters a visual-
# inertial filter is most sensitive to at the levels where the demo sweep saw it change
# (focal length, principal point, extrinsic rotation, accelerometer bias) and one
# occlusion cell: 39 runs (CPU time measured by bench/bench_gate.py, in bench/RESULTS.md).
#   vio-gym sweep gate --out results/gate-main        # once, on main (keep it as a CI artifact)
#   vio-gym sweep gate --out results/gate-new         # on the commit
#   vio-gym compare results/gate-main results/gate-new --junit gate.xml
# Edit `estimators` to gate your own estimator (its registered name and config).
name: gate
description: >
  Regression gate: msckf on 8 s of the synthetic tunnel, three seeds, four one-at-a-time
  parameters at three levels and one occlusion cell.
sequences:
  - id: synthetic/tunnel
    options: {duration: 8.0}
estimators:
  - msckf
seeds: [0, 1, 2]
failure_rule:
  lost_timeout: 1.0
  init_timeout: 6.0
timeout: 600
baseline: true
metric: penalised_rmse
levels: paper
protocols:
  oat:
    kind: oat
    parameters:
      f: {levels: [0.98, 1.0, 1.02]}
      c_p: {levels: [-20, 0, 20]}
      R_IC: {levels: [-0.8, 0.0, 0.8]}
      b_a: {levels: [0.0, 0.8]}
  occlusion:
    kind: grid
    table: occlusion
    axes:
      rate: [30]
      dynamics: [1]
