# Section 6.3 with the paper's Remark 2 made concrete (all values ours, typical of a 6-7 kg
# tilt-rotor inspection quad): rotor lag, tilt servo bandwidth and slew limit, tighter thrust
# and tilt limits, odometry noise and delay, and physical wind at orchard height: mean wind +
# MIL-F-8785C Dryden turbulence + a 1-cosine gust, turned into force and torque by drag.
/**:
  ros__parameters:
    scenario: paper_6_3_realistic
    duration_s: 20.0
    actuators:
      thrust_min_n: 0.5         # N, ESCs keep the rotors spinning
      thrust_max_n: 35.0        # N per rotor (2.1 x hover)
      tilt_max_deg: 45.0        # deg, servo stops
      rotor_time_constant_s: 0.03   # s, brushless rotor + prop thrust lag
      tilt_bandwidth_hz: 8.0        # Hz, hobby-grade digital servo
      tilt_rate_limit_dps: 300.0    # deg/s, servo slew (0.2 s / 60 deg)

/**/plant:
  ros__parameters:
    uncertainty_profile: paper_6_3
    sensors:
      delay_s: 0.004            # s, estimator + transport delay (one 250 Hz tick)
      position_noise_m: 0.005   # m, RTK-grade position
      velocity_noise_mps: 0.02  # m/s
      attitude_noise_deg: 0.1   # deg
      angular_rate_noise_dps: 0.3   # deg/s, gyro after filtering
    drag:
      air_density_kgpm3: 1.225
      cd_area_m2: [0.12, 0.12, 0.20]   # m^2, Cd*A per body axis (frame, payload, rotor disks)
      center_of_pressure_m: [0.0, 0.0, 0.05]

/**/wind:
  ros__parameters:
    wind:
      model: composite
      parts: [dryden, gust]
      dryden:                   # mean wind + turbulence (the model adds the mean)
        wind_speed_20ft_mps: 5.0     # m/s, W20: "moderate breeze" at 6 m
        altitude_m: 5.0              # m, orchard canopy height
        mean_wind_world_mps: [4.0, 2.0, 0.0]   # m/s, world, about 4.5 m/s from the south-west
      gust:
        amplitude_world_mps: [3.0, 1.5, 0.0]   # m/s, world, on top of the mean
        start_s: 14.0
        duration_s: 2.0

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
