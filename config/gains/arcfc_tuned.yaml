# ARCFC gains tuned by vr_uav_tune (doc/campaigns.md "Tuning"):
#   vr_uav_tune --controller arcfc --budget 200 --seed 0 --out out/tune/arcfc
# objective on the training set: 1.6484 (the base config's gains: 2.2987),
# evaluation 189 of 200. Use with --controller arcfc: --params-file THIS.yaml
/**/controller:
  ros__parameters:
    gains:
      K: [9.0642040917, 9.0642040917, 9.0642040917, 18.5011111967, 18.5011111967, 18.5011111967]
      P: [1.0, 1.0, 1.0, 1.51073081885, 1.51073081885, 1.51073081885]
      nu: 0.140391413016
      sigma1: 57.5900987313
      sigma2: 1.50987197809
      xi: 0.975860402258
