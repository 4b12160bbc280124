# The paper's occlusion x dynamics grid with real systems, on the synthetic tunnel, with
# the rendered occluder (vio_gym.wrappers.Occlusion, style rendered): a person (1.75 m,
# walking) below 25 % coverage, a loader (2.5 m wide) from 25 %, standing in the drift at
# the distance that makes it cover p of camera 0, lit by the headlamp, hiding only what is
# behind it, in both cameras. Dynamics d = F_mask / F_dataset: its own motion (gait at the
# robot's mean pace, lateral wander) runs d times as fast; d < 1 holds each state 1/d
# frames. A subset of the paper's 10 x 9 levels (scenarios/levels/paper.yaml):
#   p in {3.35, 10, 30, 60, 90} %,  d in {0.1, 1, 5, 20};  20 s of tunnel, seed 0.
#
#   vio-gym sweep scenarios/occlusion_tunnel.yaml --out results/occlusion_tunnel
#   vio-gym report results/occlusion_tunnel
#   python bench/bench_occlusion.py grid results/occlusion_tunnel   # the bench/RESULTS.md table
#
# 25 runs per estimator (20 cells, the unperturbed baseline, and four cells again with the
# cut-out). ORB-SLAM3 runs at 5-15
# frames/s here and the occluder costs 20-300 ms of CPU per stereo frame (more at high
# p), so the grid takes hours of CPU on this machine: interrupt it at any time, the same
# command resumes where it stopped. `openvins` needs its build first
# (`vio-gym build openvins --source ../shared/third_party/open_vins-6948812.tar.gz`);
# without it, drop it from the list and the rest runs.
name: occlusion_tunnel
description: >
  Occlusion rate x dynamic factor (5 x 4) of the rendered person / machine occluder on 20 s
  of the synthetic tunnel, for ORB-SLAM3, OpenVINS, the MSCKF filter and the sliding-window
  optimiser.
sequences:
  - id: synthetic/tunnel
    options: {duration: 20.0}
estimators:
  - orbslam3
  - openvins
  - msckf
  - sliding_window
seeds: [0]
failure_rule:
  lost_timeout: 1.0
  init_timeout: 10.0
timeout: 3600
baseline: true
metric: penalised_rmse
protocols:
  occlusion:
    kind: grid
    axes:
      rate: [3.35, 10, 30, 60, 90]
      dynamics: [0.1, 1, 5, 20]
    perturbation: {name: Occlusion, rate: "$rate/100", dynamics: $dynamics, style: rendered}
  cutout:
    # four of the cells again with the flat cut-out of the paper's masks (style textured:
    # corner-rich blocks at 2 m), to see what the occluder itself does to the numbers
    kind: grid
    axes:
      rate: [30, 90]
      dynamics: [5, 20]
    perturbation: {name: Occlusion, rate: "$rate/100", dynamics: $dynamics, style: textured}
