# A small stress suite to run on every commit and gate on `vio-gym compare` (docs/compare.md):
# the MSCKF filter on 8 s of the synthetic tunnel, five seeds, the parameters a visual-
# inertial filter is most sensitive to at the levels where the demo sweep saw it change
# (focal length, principal point, extrinsic rotation, accelerometer bias) and one
# occlusion cell: 65 runs (CPU time measured by bench/bench_gate.py, in bench/RESULTS.md).
# Five seeds, not three: a regression confined to one parameter -- both +-0.8 deg levels of
# R_IC newly lost at every seed, 10 new failures against 0 fixed -- gives an exact sign-test
# p of 2^-10, below alpha = 0.01 after Holm over the 6 parameters and the pooled test;
# three seeds (6 against 0, p = 2^-6) can never reach it (docs/compare.md, "Power"). The
# directions of R_IC, c_p and b_a are drawn per seed, so seeds 3 and 4 are experiments of
# their own and not repeats of seeds 0 and 1 (the paper's axis "seed" is the seed modulo 3).
#   vio-gym sweep gate --out results/gate-main        # once, on main (keep it as a CI artifact)
#   vio-gym sweep gate --out results/gate-new         # on the commit
#   vio-gym compare results/gate-main results/gate-new --junit gate.xml
# Edit `estimators` to gate your own estimator (its registered name and config).
name: gate
description: >
  Regression gate: msckf on 8 s of the synthetic tunnel, five seeds, four one-at-a-time
  parameters at three levels and one occlusion cell.
sequences:
  - id: synthetic/tunnel
    options: {duration: 8.0}
estimators:
  - msckf
seeds: [0, 1, 2, 3, 4]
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
      # the paper's tables turn along axis "seed" (the seed modulo 3: x, y, z), so seeds 3
      # and 4 would repeat seeds 0 and 1 exactly on a deterministic estimator -- copies,
      # counted once; a direction drawn per seed makes every seed its own experiment
      c_p:
        perturbation: {name: PrincipalPointError, offset: $level, direction: random, cameras: all}
        levels: [-20, 0, 20]
      R_IC:
        perturbation: {name: ExtrinsicRotationError, angle: $level, axis: random, mode: rig}
        levels: [-0.8, 0.0, 0.8]
      b_a:
        perturbation: {name: ImuBias, sensor: accel, nominal: 0.1, axis: random, x: $level}
        levels: [0.0, 0.8]
  occlusion:
    kind: grid
    table: occlusion
    axes:
      rate: [30]
      dynamics: [1]
