# The claim of scenarios/paper_claims.yaml that scenarios/paper_openvins_online.yaml
# tests, for OpenVINS with its online calibration on (results label openvins_online):
#   vio-gym paper results/paper-openvins-online --claims scenarios/paper_openvins_online_claims.yaml
# The file's vocabulary and criterion: scenarios/paper_claims.yaml's header.
criterion:
  factor: 2.0        # tolerated: tracks and penalised RMSE <= 2 x the unperturbed run of its seed
claims:
  - id: openvins-visual-extrinsic-stable-online
    section: "V-A, OpenVINS"
    quote: >-
      Despite demonstrating significant stability against visual parameter variances and
      extrinsic miscalibration
    systems: [openvins_online]
    quantity: tolerated at every level of R_IC, t_IC, f, c_p, k1 (online calibration on)
    paper: "stable at every level"
    rule: {kind: stable, protocol: oat, parameters: [R_IC, t_IC, f, c_p, k1]}
    figure: sensitivity
  - id: openvins-online-per-parameter
    section: "V-A, OpenVINS"
    quote: >-
      the MSCKF architecture of OpenVINS inherently provides geometric redundancy that
      desensitizes the estimator to absolute intrinsic precision
    systems: [openvins_online]
    quantity: tolerated at every level of f, c_p (online calibration on)
    paper: "stable at every level"
    rule: {kind: stable, protocol: oat, parameters: [f, c_p]}
    figure: sensitivity
