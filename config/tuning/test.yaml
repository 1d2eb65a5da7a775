# vr_uav_compare's default held-out test set (README "Is ARCFC better?"): seeds 100.. (the
# training set uses 0 and 1), wind scales between (0.75, 1.5, 2.5) and beyond (4) the
# training ones (0.5, 1, 2, 3), and the realistic scenario (Dryden turbulence + a 1-cosine
# gust + drag, sensor noise and delay, actuator dynamics). --seeds N sets every count.
runs:
  - scenario: paper_6_3
    wind_scales: [0.75, 1.5, 2.5, 4.0]
    seeds: {first: 100, count: 50}
  - scenario: paper_6_3_realistic
    seeds: {first: 100, count: 50}
