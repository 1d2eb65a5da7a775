# Section 6.3, robustness: Sec. 6.3 parameter profiles, the Fig. 9 wind profile, ARCFC
# (compare with controller:=cfc and controller:=smc).
# p: (0,0,0) -> (10,10,5) m over 0-8 s, then w: 0 -> (15, 25, 0) deg over 8-12 s (ours).
/**:
  ros__parameters:
    scenario: paper_6_3
    duration_s: 20.0            # s, Figs. 9-12 time axis

/**/plant:
  ros__parameters:
    uncertainty_profile: paper_6_3   # m_u, J_u, s_m,u, s_f,u of Sec. 6.3 (phases in rad)

/**/wind:
  ros__parameters:
    wind:
      model: paper_profile      # Fig. 9: ramp 1-4 s, hold to 14 s, decay to 18 s
      paper_profile:            # magnitudes are not printed in the paper: ours
        peak_force_n: [5.0, 3.5, 1.0]       # N, world axes
        peak_torque_nm: [0.12, 0.12, 0.05]  # N m, world axes
        ramp_start_s: 1.0
        ramp_end_s: 4.0
        hold_end_s: 14.0
        decay_end_s: 18.0
        turbulence_fraction: 0.15           # +-15 % seeded oscillation

/**/setpoint:
  ros__parameters:
    mission:
      start_s: [0.0, 8.0]
      end_s: [8.0, 12.0]
      x_m: [10.0, 10.0]
      y_m: [10.0, 10.0]
      z_m: [5.0, 5.0]
      roll_deg: [0.0, 15.0]
      pitch_deg: [0.0, 25.0]
      yaw_deg: [0.0, 0.0]

/**/controller:
  ros__parameters:
    controller: arcfc
