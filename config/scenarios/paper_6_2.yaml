# Section 6.2, structural validation: nominal truth, no wind, CFC (P1 + P2).
# p: (0,0,0) -> (0,0,5) m over 0-8 s, then w: 0 -> (15, 25, 0) deg over 8-12 s (the paper
# gives no attitude transition time: ours). Run with vehicle_kind vr_uav and quav: the QUAV
# flies as a conventional quadrotor (collective thrust holds the altitude, the attitude is
# flown as commanded, the horizontal force is lost: it drifts; README Sec. 6.2).
/**:
  ros__parameters:
    scenario: paper_6_2
    duration_s: 20.0            # s, Fig. 7 time axis

/**/plant:
  ros__parameters:
    uncertainty_profile: none   # Sec. 6.2: uncertainty terms set to zero

/**/wind:
  ros__parameters:
    wind:
      model: none               # Sec. 6.2: no external disturbance

/**/setpoint:
  ros__parameters:
    # The QUAV cannot hold (15, 25, 0) deg in place: flying it anyway is the experiment.
    mission_feasibility: warn
    mission:
      start_s: [0.0, 8.0]
      end_s: [8.0, 12.0]
      x_m: [0.0, 0.0]
      y_m: [0.0, 0.0]
      z_m: [5.0, 5.0]
      roll_deg: [0.0, 15.0]
      pitch_deg: [0.0, 25.0]
      yaw_deg: [0.0, 0.0]

/**/controller:
  ros__parameters:
    controller: cfc             # Sec. 6.2: "reduces to the nominal CFC part"
