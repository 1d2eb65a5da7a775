# A held-out cell on paper_6_3_physical (issue 22: rotor gyroscopics, spin-up and tilt
# reactions, motor speed dynamics, rotor drag, take-off from and landing on the ground):
# physics no gain set was tuned on (the training set, train.yaml, has none of it).
#   vr_uav_compare --test config/tuning/test_physical.yaml --out out/compare_physical
runs:
  - scenario: paper_6_3_physical
    seeds: {first: 100, count: 50}
