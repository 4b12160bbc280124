# The paper's claims, transcribed once, as data (read by `vio-gym paper OUT`).
#
# Source: "Benchmarking Visual-Inertial Odometry in Subterranean Environments Under
# Sensor Degradation, Miscalibration, and Dynamic Occlusion", Sec. V (Discussion) and
# Sec. VI (Conclusion); the figures they cite are Fig. "sensitivity grid" (OAT) and
# Fig. "occlusion heatmaps" (grid).
#
# Each claim: id, the paper's sentence (quoted) with its section, the systems (results
# labels: orbslam3, openvins, schurvins, airslam, and the paradigm stand-ins msckf and
# sliding_window), the quantity, the paper's value or ordering, and a rule saying how the
# verdict is read off a results folder. A rule is data: `kind` is one of the fixed
# vocabulary below, evaluated by vio_gym.paper (no value here names code).
#
#   threshold  protocol, parameter, side (above|below); tolerated and/or failing: the
#              paper's last tolerated / first failing level (in the table's own unit,
#              x for the 10^x tables); or fails_within: the first failing level is at most
#              this far from nominal. Read with the shared criterion (tolerance.py).
#   stable     protocol, parameters: every run of them is tolerated by the criterion.
#   linear     protocol, parameters, min_r2: mean penalised RMSE over seeds grows linearly
#              with |level - nominal| (R^2 of a least-squares line >= min_r2, slope > 0).
#   onset      protocol, axis, value: the smallest level of `axis` at which some grid cell
#              is not tolerated equals `value`.
#   cell       protocol, at ({axis: level}; an axis left out: every level), statistic
#              (max|mean|min of the cells' mean penalised RMSE), and low/high (m): the
#              paper's range, or value and factor: within value/factor .. value*factor.
#   order      protocol, parameters (oat; omit for a grid), statistic (failed_fraction |
#              mean_relative_rmse), groups: a list of lists of labels, best first: every
#              present member of a group is below every present member of the next, by
#              `margin` (a fraction of the larger; default 0: any difference counts).
#   none       reason: the protocol measures nothing that decides this claim.
#
# `unavailable: {label: why}` names systems that cannot run here; a claim whose systems
# are all unavailable or absent from the folder is "not measurable here", with why.
criterion:
  factor: 2.0        # tolerated: tracks and penalised RMSE <= 2 x the unperturbed run of its seed
unavailable:
  airslam: "AirSLAM needs CUDA and TensorRT (its learned front end); this machine has neither"
claims:
  - id: openvins-ba-threshold
    section: "V-A, OpenVINS"
    quote: >-
      OpenVINS demonstrates acute vulnerability to inertial perturbations, particularly
      accelerometer bias (b_a) and noise (sigma_a), where an abrupt estimator divergence
      occurs as these parameters exceed a 2.512x baseline threshold (10^0.4),
      corresponding to b_a ~ 0.2512 m/s^2
    systems: [openvins]
    quantity: failure threshold of b_a (x of 10^x nominal)
    paper: "tolerated up to x = 0.4 (b_a = 0.2512 m/s^2), diverges above it (x = 0.8)"
    rule: {kind: threshold, protocol: oat, parameter: b_a, side: above, tolerated: 0.4, failing: 0.8}
    figure: sensitivity
  - id: openvins-sigma-a-threshold
    section: "V-A, OpenVINS"
    quote: >-
      ... and noise (sigma_a) ... exceed a 2.512x baseline threshold (10^0.4),
      corresponding to ... sigma_a ~ 0.02512 m/s^2/sqrt(Hz)
    systems: [openvins]
    quantity: failure threshold of sigma_a (x of 10^x nominal)
    paper: "tolerated up to x = 0.4 (sigma_a = 0.02512), diverges above it (x = 0.8)"
    rule: {kind: threshold, protocol: oat, parameter: sigma_a, side: above, tolerated: 0.4, failing: 0.8}
    figure: sensitivity
  - id: openvins-visual-extrinsic-stable
    section: "V-A, OpenVINS"
    quote: >-
      Despite demonstrating significant stability against visual parameter variances and
      extrinsic miscalibration
    systems: [openvins]
    quantity: tolerated at every level of R_IC, t_IC, f, c_p, k1
    paper: "stable at every level"
    rule: {kind: stable, protocol: oat, parameters: [R_IC, t_IC, f, c_p, k1]}
    figure: sensitivity
  - id: orbslam3-intrinsics-linear
    section: "V-A, ORB-SLAM3"
    quote: >-
      it preserves a strict linear dependency on the intrinsic matrix K, where offsets in
      focal length or the principal point induce systematic geometric residuals
    systems: [orbslam3]
    quantity: linearity of penalised RMSE in |f - 1| and |c_p|
    paper: "linear"
    rule: {kind: linear, protocol: oat, parameters: [f, c_p], min_r2: 0.8}
    figure: sensitivity
  - id: orbslam3-most-balanced
    section: "V-A, ORB-SLAM3"
    quote: "This framework provides the most balanced state estimation"
    systems: [orbslam3, openvins, schurvins, airslam]
    quantity: fraction of OAT runs not tolerated, over all nine parameters
    paper: "ORB-SLAM3 lowest of the four"
    rule:
      kind: order
      protocol: oat
      parameters: [b_a, b_g, R_IC, sigma_a, sigma_g, t_IC, f, c_p, k1]
      statistic: failed_fraction
      groups: [[orbslam3], [openvins, schurvins, airslam]]
    figure: sensitivity
  - id: schurvins-imu-noise-resilient
    section: "IV, Fig. nine_noise_trajectories; V-A, SchurVINS"
    quote: "SchurVINS is resilient to IMU noise"
    systems: [schurvins]
    quantity: tolerated at every level of sigma_a, sigma_g
    paper: "stable at every level"
    rule: {kind: stable, protocol: oat, parameters: [sigma_a, sigma_g]}
    figure: sensitivity
  - id: schurvins-ric-sensitive
    section: "V-A, SchurVINS"
    quote: >-
      exhibits high sensitivity to extrinsic, where minor misalignments trigger rapid
      estimator divergence
    systems: [schurvins]
    quantity: first failing R_IC level (deg from nominal)
    paper: "fails at a minor misalignment (read here: within 0.8 deg)"
    rule: {kind: threshold, protocol: oat, parameter: R_IC, side: above, fails_within: 0.8}
    figure: sensitivity
  - id: schurvins-illumination
    section: "V-A, SchurVINS"
    quote: >-
      the fragility of its photometric consistency assumption renders the SVO-based
      front-end prone to tracking failure under the non-uniform illumination
    systems: [schurvins]
    quantity: tracking under non-uniform illumination
    paper: "prone to tracking failure"
    rule:
      kind: none
      reason: the paper's protocol (and scenarios/paper.yaml) perturbs no illumination; no run decides it
  - id: airslam-imu-noise
    section: "V-A, AirSLAM"
    quote: "AirSLAM maintains superior immunity to high-magnitude IMU noise"
    systems: [airslam]
    quantity: tolerated at every level of sigma_a, sigma_g
    paper: "stable at every level"
    rule: {kind: stable, protocol: oat, parameters: [sigma_a, sigma_g]}
    figure: sensitivity
  - id: paradigm-inertial-bias
    section: "V-A, cross-dimensional"
    quote: >-
      Factor Graph Optimization (FGO)-based frameworks demonstrate superior mitigation of
      inertial bias drift compared to EKF-based systems
    systems: [orbslam3, schurvins, sliding_window, openvins, msckf]
    quantity: mean relative penalised RMSE over the b_a and b_g levels
    paper: "optimisation below filtering"
    rule:
      kind: order
      protocol: oat
      parameters: [b_a, b_g]
      statistic: mean_relative_rmse
      margin: 0.1      # "superior": at least 10 % lower, not a hair
      groups: [[orbslam3, schurvins, sliding_window], [openvins, msckf]]
    figure: sensitivity
  - id: paradigm-spatial-miscalibration
    section: "V-A, cross-dimensional"
    quote: >-
      OpenVINS and ORB-SLAM3 utilize robust cost functions to suppress the influence of
      spatial miscalibration
    systems: [openvins, orbslam3]
    quantity: tolerated at every level of R_IC and t_IC
    paper: "stable at every level"
    rule: {kind: stable, protocol: oat, parameters: [R_IC, t_IC]}
    figure: sensitivity
  - id: distortion-robust
    section: "V-A, cross-dimensional"
    quote: "rigorous pre-processing ensures robustness against radial distortion (k1)"
    systems: [orbslam3, openvins, schurvins]
    quantity: tolerated at every level of k1
    paper: "stable at every level"
    rule: {kind: stable, protocol: oat, parameters: [k1]}
    figure: sensitivity
  - id: openvins-intrinsics-vs-optimisation
    section: "V-A, cross-dimensional"
    quote: >-
      the MSCKF architecture of OpenVINS inherently provides geometric redundancy that
      desensitizes the estimator to absolute intrinsic precision, unlike the critical focal
      length and principal point dependencies observed in optimization-heavy frameworks
    systems: [openvins, orbslam3, schurvins]
    quantity: mean relative penalised RMSE over the f and c_p levels
    paper: "OpenVINS below the optimisers"
    rule:
      kind: order
      protocol: oat
      parameters: [f, c_p]
      statistic: mean_relative_rmse
      margin: 0.1      # "superior": at least 10 % lower, not a hair
      groups: [[openvins], [orbslam3, schurvins]]
    figure: sensitivity
  - id: openvins-occlusion-onset
    section: "V-B, OpenVINS"
    quote: >-
      with a distinct failure envelope emerging at a 30% occlusion rate
    systems: [openvins]
    quantity: lowest occlusion rate p [%] with a failing cell (any d)
    paper: "30 %"
    rule: {kind: onset, protocol: occlusion, axis: rate, value: 30}
    figure: heatmap
  - id: openvins-occlusion-peak
    section: "V-B, OpenVINS"
    quote: "where the Absolute Trajectory Error (ATE) RMSE peaks at 5.54 m"
    systems: [openvins]
    quantity: largest cell RMSE at p = 30 % (any d), m
    paper: "5.54 m"
    rule: {kind: cell, protocol: occlusion, at: {rate: 30}, statistic: max, value: 5.54, factor: 2.0}
    figure: heatmap
  - id: openvins-occlusion-most-susceptible
    section: "V-B, OpenVINS"
    quote: "This framework exhibits the highest susceptibility to these perturbations"
    systems: [openvins, orbslam3, airslam]
    quantity: fraction of grid cells not tolerated
    paper: "OpenVINS highest"
    rule:
      kind: order
      protocol: occlusion
      statistic: failed_fraction
      groups: [[orbslam3, airslam], [openvins]]
    figure: heatmap
  - id: orbslam3-occlusion-90-d20
    section: "V-B, ORB-SLAM3"
    quote: >-
      preserving an exceptionally low RMSE range of 0.04 m to 0.15 m even under the most
      demanding configurations of 90% occlusion and d = 20
    systems: [orbslam3]
    quantity: cell RMSE at p = 90 %, d = 20, m
    paper: "0.04 - 0.15 m"
    rule: {kind: cell, protocol: occlusion, at: {rate: 90, dynamics: 20}, statistic: max, low: 0.04, high: 0.15}
    figure: heatmap
  - id: airslam-occlusion-30
    section: "V-B, AirSLAM"
    quote: "maintaining estimator stability at the 30% occlusion threshold"
    systems: [airslam]
    quantity: lowest occlusion rate p [%] with a failing cell
    paper: "above 30 %"
    rule: {kind: onset, protocol: occlusion, axis: rate, after: 30}
    figure: heatmap
  - id: airslam-occlusion-80-d20
    section: "V-B, AirSLAM"
    quote: "the 2.80 m RMSE recorded at >= 80% occlusion and d = 20"
    systems: [airslam]
    quantity: largest cell RMSE at p >= 80 %, d = 20, m
    paper: "2.80 m"
    rule: {kind: cell, protocol: occlusion, at: {rate: [80, 90], dynamics: 20}, statistic: max, value: 2.80, factor: 2.0}
    figure: heatmap
  - id: paradigm-occlusion
    section: "V-B, comparative"
    quote: >-
      Optimization-based architectures ... effectively marginalize dynamic outliers even when
      they occupy a significant portion of the field of view, whereas filter-based
      estimators exhibit a critical vulnerability threshold
    systems: [orbslam3, schurvins, sliding_window, openvins, msckf]
    quantity: fraction of grid cells not tolerated
    paper: "optimisation below filtering"
    rule:
      kind: order
      protocol: occlusion
      statistic: failed_fraction
      groups: [[orbslam3, schurvins, sliding_window], [openvins, msckf]]
    figure: heatmap
  # The occlusion claims again under a physical occluder (protocol occlusion_actor of
  # scenarios/paper.yaml: a person or machine rendered into the drift): the paper's
  # "centered synthetic masks" are the cut-out above; these say whether its picture holds
  # when the occluder is a body in the scene.
  - id: openvins-occlusion-onset-actor
    section: "V-B, OpenVINS (rendered occluder)"
    quote: "with a distinct failure envelope emerging at a 30% occlusion rate"
    systems: [openvins]
    quantity: lowest occlusion rate p [%] with a failing cell (any d), rendered actor
    paper: "30 %"
    rule: {kind: onset, protocol: occlusion_actor, axis: rate, value: 30}
    figure: heatmap
  - id: openvins-occlusion-peak-actor
    section: "V-B, OpenVINS (rendered occluder)"
    quote: "where the Absolute Trajectory Error (ATE) RMSE peaks at 5.54 m"
    systems: [openvins]
    quantity: largest cell RMSE at p = 30 % (any d), rendered actor, m
    paper: "5.54 m"
    rule: {kind: cell, protocol: occlusion_actor, at: {rate: 30}, statistic: max, value: 5.54, factor: 2.0}
    figure: heatmap
  - id: orbslam3-occlusion-90-d20-actor
    section: "V-B, ORB-SLAM3 (rendered occluder)"
    quote: >-
      preserving an exceptionally low RMSE range of 0.04 m to 0.15 m even under the most
      demanding configurations of 90% occlusion and d = 20
    systems: [orbslam3]
    quantity: cell RMSE at p = 90 %, d = 20, rendered actor, m
    paper: "0.04 - 0.15 m"
    rule:
      kind: none
      reason: >-
        no physical occluder covers 90 % of this rig's image: the rendered machine covers at
        most 77.6 % (its back 0.05 m from the lens), so the rendered grid stops at 70 %
        (scenarios/paper.yaml); the paper's 90 % is a drawn mask (claim orbslam3-occlusion-90-d20)
    figure: heatmap
  - id: paradigm-occlusion-actor
    section: "V-B, comparative (rendered occluder)"
    quote: >-
      Optimization-based architectures ... effectively marginalize dynamic outliers ...
      whereas filter-based estimators exhibit a critical vulnerability threshold
    systems: [orbslam3, schurvins, sliding_window, openvins, msckf]
    quantity: fraction of grid cells not tolerated, rendered actor
    paper: "optimisation below filtering"
    rule:
      kind: order
      protocol: occlusion_actor
      statistic: failed_fraction
      groups: [[orbslam3, schurvins, sliding_window], [openvins, msckf]]
    figure: heatmap
