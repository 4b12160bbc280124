# The README's main job (`make demo`): the paper's protocol in miniature on the
# synthetic tunnel, with the two built-in estimators: 70 runs of 12 s of data, measured
# at 9 min 40 s with 2 workers on this 2-core machine while other jobs kept its load
# average at 9-11 (frames cached; a fresh cache adds the first render). A reduced one-at-a-time set (five of the nine parameters, five of the
# eleven levels each, the paper's values) and a 3 x 3 occlusion-by-dynamics grid.
#   vio-gym sweep scenarios/demo.yaml --out results/demo && vio-gym report results/demo
# Interrupt it at any time: the same command resumes where it stopped.
name: demo
description: >
  Reduced paper protocol on the synthetic tunnel: MSCKF filter vs sliding-window
  optimiser, five OAT parameters x five levels and a 3 x 3 occlusion grid.
sequences:
  - id: synthetic/tunnel
    options: {duration: 12.0}
estimators:
  - msckf
  - sliding_window
seeds: [0]
failure_rule:
  lost_timeout: 1.0
  init_timeout: 10.0
timeout: 600
baseline: true
metric: penalised_rmse
levels: levels/paper.yaml
protocols:
  oat:
    kind: oat
    parameters:
      b_a: {levels: [-2.0, -0.8, 0.0, 0.8, 2.0]}
      sigma_a: {levels: [-2.0, -0.8, 0.0, 0.8, 2.0]}
      R_IC: {levels: [-2.0, -0.8, 0.0, 0.8, 2.0]}
      f: {levels: [0.89, 0.95, 1.0, 1.05, 1.12]}
      c_p: {levels: [-50, -20, 0, 20, 50]}
  occlusion:
    kind: grid
    table: occlusion
    axes:
      rate: [10, 30, 60]
      dynamics: [0.1, 1, 10]
