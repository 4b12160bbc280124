# The paper's dynamic-occlusion stress test (Sec. IV-B, Fig. "occlusion x dynamics").
#
# A centred occluder carrying moving features covers p of the image,
# p in {3.35, 10, 20, ..., 90} %, and changes with dynamic factor d = F_mask / F_dataset,
# d in {0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20}: a 10 x 9 grid (levels/paper.yaml, table
# "occlusion"). The paper reports one run per cell and estimator on the CERBERUS
# sequences (270 configurations for three systems).
name: paper_occlusion
description: >
  Occlusion rate x dynamic factor grid (10 x 9) of a centred, moving, textured occluder.
sequences:
  - cerberus/*
estimators:
  - msckf
  - sliding_window
  - orbslam3
seeds: [0]
failure_rule:
  lost_timeout: 1.0
  init_timeout: 10.0
timeout: 3600
baseline: true
metric: penalised_rmse
levels: levels/paper.yaml
protocols:
  occlusion:
    kind: grid
    table: occlusion       # axes rate [%] x dynamics, template Occlusion(style: textured)
