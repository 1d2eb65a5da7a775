# Our hand-set gains, as in the base config (config/vr_uav.yaml `gains:`): giving this file
# changes nothing; it names the "default" gain set of vr_uav_compare. ARCFC/CFC: ours (the
# paper gives none); SMC: the paper's Sec. 6.3 values (also config/gains/smc_paper.yaml).
/**/controller:
  ros__parameters:
    gains:
      K: [2.0, 2.0, 2.0, 5.0, 5.0, 5.0]
      nu: 5.0
      P: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
      sigma1: 30.0
      sigma2: 0.5
      xi: 0.05
      eta_hat0: 0.5
      eta_hat_max: 100.0
      smc_gamma: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
      smc_xi: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
      smc_phi: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
