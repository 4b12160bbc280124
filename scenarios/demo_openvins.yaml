# scenarios/demo.yaml with OpenVINS added (the live `openvins` agent, built from source):
# the same reduced one-at-a-time set and 3 x 3 occlusion grid, three estimators, 12 s of
# the synthetic tunnel per run. OpenVINS runs with vio_gym's defaults (its EuRoC config,
# online calibration off); give it options with {name: openvins, config: {options: {...}}}.
#   vio-gym build openvins --source ../shared/third_party/open_vins-6948812.tar.gz
#   vio-gym sweep scenarios/demo_openvins.yaml --out results/demo_openvins && vio-gym report results/demo_openvins
name: demo_openvins
description: >
  Reduced paper protocol on the synthetic tunnel: MSCKF filter vs sliding-window
  optimiser vs OpenVINS built from source, five OAT parameters x five levels and a
  3 x 3 occlusion grid.
sequences:
  - id: synthetic/tunnel
    options: {duration: 12.0}
estimators:
  - msckf
  - sliding_window
  - openvins                  # vio-gym build openvins --source DIR_OR_TARBALL first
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
