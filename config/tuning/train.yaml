# vr_uav_tune's default training set (README "Tuning"): Sec. 6.3 at four wind scales and two
# seeds, and the realistic scenario (Dryden + gust + drag, noise, delay, actuator dynamics)
# with two seeds: 10 runs per candidate. The held-out test set (test.yaml) shares none of
# these runs (vr_uav_compare refuses one that it does).
runs:
  - scenario: paper_6_3
    wind_scales: [0.5, 1.0, 2.0, 3.0]
    seeds: [0, 1]
  - scenario: paper_6_3_realistic
    seeds: [0, 1]
