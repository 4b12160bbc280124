imu_params: {delay_imu_cam: -0.0025, max_imu_delta_t: 0.01, acc_max: 176.0, omega_max: 7.8,
  sigma_omega_c: 0.00017, sigma_acc_c: 0.002, sigma_omega_bias_c: 1.9e-05, sigma_acc_bias_c: 0.003,
  sigma_integration: 0.0, g: 9.81, imu_rate: 200.0}
imu_initialization:
  velocity: [0.0, 0.0, 0.0]
  omega_bias: [0.0, 0.0, 0.0]
  acc_bias: [0.0, 0.0, 0.0]
  velocity_sigma: 2.0
  omega_bias_sigma: 0.01
  acc_bias_sigma: 0.1
