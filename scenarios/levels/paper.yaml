# Level tables of the paper's one-at-a-time stress tests, as data.
#
# Source: "Benchmarking Visual-Inertial Odometry in Subterranean Environments Under
# Sensor Degradation, Miscalibration, and Dynamic Occlusion", Sec. IV-A (nine sensor
# parameters, 11 levels each, three seeds) and Sec. IV-B (occlusion rate x dynamics).
#
# Each table names a vio_gym perturbation (vio_gym.wrappers), the arguments held fixed,
# and the level axes: a list of values in the argument's own unit, or
# {unit: ..., values: [...]} when the table is written in another unit (vio_gym converts).
# Seeds s0, s1, s2 are the reset seeds 0, 1, 2; with axis/direction "seed" they choose
# the body or camera axis x, y, z (image direction +u, +v, diagonal for c_p).
#
# Nominals: b_a = 0.1 m/s^2 (the paper's threshold 10^0.4 is quoted as 0.2512 m/s^2);
# b_g = 0.01 rad/s is vio_gym's choice (the paper gives no number; see
# vio_gym/wrappers/imu.py). sigma_a, sigma_g: the sequence's calibrated densities, so
# x = 0 is the unperturbed run on any sequence; the paper's quoted 0.02512 at 10^0.4
# implies sigma_a = 0.01 m/s^2/sqrt(Hz) on CERBERUS (add `nominal: 0.01` to `fixed` to
# impose that absolute scale on another sequence). The noise tables change the density
# the estimator believes (target: belief), the reading that fits the paper's low-noise
# instabilities; target: measurement adds noise to the data instead.

seeds: [0, 1, 2]

tables:
  b_a:
    perturbation: ImuBias
    fixed: {sensor: accel, nominal: 0.1, axis: seed}
    levels:
      x: [-2.0, -1.6, -1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2, 1.6, 2.0]

  b_g:
    perturbation: ImuBias
    fixed: {sensor: gyro, nominal: 0.01, axis: seed}
    levels:
      x: [-2.0, -1.6, -1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2, 1.6, 2.0]

  sigma_a:
    perturbation: ImuNoise
    fixed: {sensor: accel, target: belief}
    levels:
      x: [-2.0, -1.6, -1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2, 1.6, 2.0]

  sigma_g:
    perturbation: ImuNoise
    fixed: {sensor: gyro, target: belief}
    levels:
      x: [-2.0, -1.6, -1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2, 1.6, 2.0]

  R_IC:
    perturbation: ExtrinsicRotationError
    fixed: {axis: seed, mode: rig}
    levels:
      angle: {unit: deg, values: [-2.0, -1.6, -1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2, 1.6, 2.0]}

  t_IC:
    perturbation: ExtrinsicTranslationError
    fixed: {axis: seed, mode: rig}
    levels:
      offset: {unit: cm, values: [-5, -4, -3, -2, -1, 0, 1, 2, 3, 4, 5]}

  f:
    perturbation: FocalLengthError
    fixed: {cameras: all}
    levels:
      scale: [0.89, 0.91, 0.93, 0.95, 0.98, 1.0, 1.02, 1.05, 1.07, 1.1, 1.12]

  c_p:
    perturbation: PrincipalPointError
    fixed: {direction: seed, cameras: all}
    levels:
      offset: {unit: px, values: [-50, -40, -30, -20, -10, 0, 10, 20, 30, 40, 50]}

  k1:
    perturbation: DistortionError
    fixed: {cameras: all}
    levels:
      scale: [0.5, 0.58, 0.66, 0.76, 0.87, 1.0, 1.15, 1.32, 1.51, 1.74, 2.0]

  # style textured: the flat cut-out of the paper's centred masks (exact coverage). The
  # rendered person / machine (style rendered, or auto) is in scenarios/occlusion_tunnel.yaml
  # and docs/occlusion.md.
  occlusion:
    perturbation: Occlusion
    fixed: {style: textured}
    levels:
      rate: {unit: "%", values: [3.35, 10, 20, 30, 40, 50, 60, 70, 80, 90]}
      dynamics: [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20]
