# CFC gains tuned by vr_uav_tune (doc/campaigns.md "Tuning"):
#   vr_uav_tune --controller cfc --budget 200 --seed 0 --out out/tune/cfc
# objective on the training set: 1.6899 (the base config's gains: 13.5614),
# evaluation 181 of 200. Use with --controller cfc: --params-file THIS.yaml
/**/controller:
  ros__parameters:
    gains:
      K: [13.374823675, 13.374823675, 13.374823675, 22.7153709452, 22.7153709452, 22.7153709452]
      P: [1.0, 1.0, 1.0, 0.524798998909, 0.524798998909, 0.524798998909]
      nu: 18.1796802425
