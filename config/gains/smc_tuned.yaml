# SMC gains tuned by vr_uav_tune (doc/campaigns.md "Tuning"):
#   vr_uav_tune --controller smc --budget 200 --seed 0 --out out/tune/smc
# objective on the training set: 2.0514 (the base config's gains: 94.7927),
# evaluation 100 of 200. Use with --controller smc: --params-file THIS.yaml
/**/controller:
  ros__parameters:
    gains:
      smc_gamma: [6.27698845018, 6.27698845018, 6.27698845018, 30.4324958629, 30.4324958629, 30.4324958629]
      smc_phi: [21.1845632962, 21.1845632962, 21.1845632962, 12.2833161248, 12.2833161248, 12.2833161248]
      smc_xi: [0.245065348722, 0.245065348722, 0.245065348722, 0.309774811259, 0.309774811259, 0.309774811259]
