# The paper's protocol, whole (Sec. IV-A and IV-B): the one-at-a-time stress test of nine
# sensor parameters at their 11 levels x 3 seeds, and the 10 x 9 occlusion-rate x
# dynamic-factor grid, on a CERBERUS-like synthetic mission, for the paper's systems that
# run here and the two built-in estimators of their paradigms.
#
# The mission: synthetic/tunnel (a mine drift walked by a legged robot: gait 1.5-3 Hz with
# bob, sway, roll and pitch), 60 s from a 2 s standstill, rendered through the Alphasense Core rig of CERBERUS
# (rigs/alphasense_core.yaml: the factory calibration's front pair cam0/cam1 at the paper's
# 720x540 / 20 Hz, the second camera mounted rolled 180 deg as on the robot, equidistant
# distortion; IMU 200 Hz with sigma_a = 0.01 m/s^2/sqrt(Hz), the nominal the paper's
# "0.02512 at 10^0.4" implies). Level tables: levels/paper.yaml (the paper's values).
#
# Runs per estimator: 9 x 11 x 3 = 297 OAT + 3 unperturbed + 90 cells of the cut-out and
# 72 of the rendered actor (8 rates x 9 d; seed 0: the paper ran one seed per cell) = 462;
# x 5 estimators = 2,310 runs.
# Cost and the
# claims: docs/paper.md. On a cluster, unchanged:
#   vio-gym sweep scenarios/paper.yaml --out results/paper --workers 2
#   vio-gym sweep scenarios/paper.yaml --out results/paper --executor dask --address tcp://HOST:8786
#   vio-gym sweep scenarios/paper.yaml --out results/paper --executor ray
#   vio-gym paper results/paper
# Validation refuses an estimator that is not built (`vio-gym build openvins|schurvins
# --source ...`; ORB-SLAM3 is installed with the package): run the others with
# `--only estimator=NAME` (repeatable), and `vio-gym paper` says the missing system's claims
# are not measurable here, and why. AirSLAM (CUDA + TensorRT) is not run.
name: paper
description: >
  The paper's full protocol: nine OAT sensor parameters x 11 levels x 3 seeds and the
  10 x 9 occlusion x dynamics grid (flat centred cut-out and rendered actor), 60 s of a
  legged robot in a mine drift seen by the Alphasense Core rig.
sequences:
  - id: synthetic/tunnel
    options:
      duration: 60.0
      standstill: 2.0   # the robot stands for 2 s before it walks, as the CERBERUS runs begin:
                        # SchurVINS initialises only at rest (as its source does; from a
                        # moving start it diverges within a metre, which is our mission's
                        # fault, not the system's)
      calibration: scenarios/rigs/alphasense_core.yaml   # the current folder's, else the rig vio-gym ships
estimators:
  - orbslam3         # ORB-SLAM3 (optimisation, the paper's)
  - openvins         # OpenVINS (filtering, the paper's)
  - schurvins        # SchurVINS (optimisation, the paper's): needs `vio-gym build schurvins`;
  #                  # without it, run the others with --only estimator=...
  - msckf            # vio_gym's MSCKF: the filtering paradigm
  - sliding_window   # vio_gym's sliding-window optimiser: the optimisation paradigm
seeds: [0, 1, 2]
failure_rule:
  lost_timeout: 1.0     # the paper's "no valid pose for 1 s"
  init_timeout: 10.0
timeout: 3600
baseline: true
metric: penalised_rmse   # ATE RMSE with the paper's 0.025 m/s drift penalty after a failure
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
  # the paper's "centered synthetic masks": the flat centred cut-out (style textured)
  occlusion:
    kind: grid
    table: occlusion
    seeds: [0]          # the paper ran one seed per cell
  # a physical occluder on the same grid: a person / machine rendered into the drift
  # A body cannot cover 80 % or 90 % of this rig's image: the rendered machine covers at
  # most 77.6 % (its back 0.05 m from the lens; the Occlusion wrapper refuses more), so the
  # physical grid stops at 70 % (the paper's masks are drawn, not standing in the drift).
  occlusion_actor:
    kind: grid
    axes:
      rate: [3.35, 10, 20, 30, 40, 50, 60, 70]      # %, as the table's up to 70
      dynamics: [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20]
    perturbation: {name: Occlusion, rate: "$rate*0.01", dynamics: $dynamics, style: rendered}
    seeds: [0]
