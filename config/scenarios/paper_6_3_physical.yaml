# paper_6_3_realistic plus what the control model (Eq. 14) leaves out of a real vector-rotor
# (issue 22; vr_uav_sim/rotor_physics.py, sources in config/vr_uav.yaml): rotor gyroscopics,
# spin-up and tilt-assembly reactions, a motor model on rotor speed (the realistic rotor lag
# of 0.03 s, now on Omega: thrust s_f Omega^2), rotor drag (H-force), and the ground. The
# run starts at rest on the ground, takes off, flies the paper's position then attitude
# profile (Sec. 6.3), levels, and lands where it is. The controllers are the paper's: they
# learn none of this.
/**:
  ros__parameters:
    scenario: paper_6_3_physical
    duration_s: 34.0
    actuators:
      thrust_min_n: 0.5         # N, ESCs keep the rotors spinning
      thrust_max_n: 35.0        # N per rotor (2.1 x hover)
      tilt_max_deg: 45.0        # deg, servo stops
      rotor_time_constant_s: 0.0    # s: the motor model below lags the speed instead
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
    rotor:                      # values and sources: config/vr_uav.yaml
      inertia_kg_m2: 2.0e-4     # kg m^2, I_r (estimate, 15-inch prop + bell)
      tilt_inertia_kg_m2: 3.0e-4    # kg m^2, I_t (estimate, motor + mount + prop)
      motor_time_constant_s: 0.03   # s, tau_m on rotor speed
      speed_min_radps: 120.0    # rad/s, = sqrt(0.5 N / s_f): the thrust floor above
      speed_max_radps: 1008.0   # rad/s, = sqrt(35 N / s_f): the thrust ceiling above
      drag_coeff: 4.7e-4        # N/((rad/s)(m/s)), k_d (RotorPy Hummingbird, scaled)
      flap_coeff: 0.0           # N m/((rad/s)(m/s)), RotorPy's k_flap
    ground:
      enabled: true
      height_m: 0.0             # m, the start position is on it
      crash_speed_mps: 2.0      # m/s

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
        start_s: 17.0           # s, in the hold at the paper's attitude
        duration_s: 2.0

/**/setpoint:
  ros__parameters:
    # 0-1 s on the ground; 1-4 s take-off to 2 m; 4-12 s the paper's position transition to
    # (10, 10, 5); 12-16 s its attitude (15, 25, 0) deg; hold; 20-24 s level; 24-30 s land;
    # 30-34 s on the ground.
    mission:
      start_s: [1.0, 4.0, 12.0, 20.0, 24.0]
      end_s: [4.0, 12.0, 16.0, 24.0, 30.0]
      x_m: [0.0, 10.0, 10.0, 10.0, 10.0]
      y_m: [0.0, 10.0, 10.0, 10.0, 10.0]
      z_m: [2.0, 5.0, 5.0, 5.0, 0.0]
      roll_deg: [0.0, 0.0, 15.0, 0.0, 0.0]
      pitch_deg: [0.0, 0.0, 25.0, 0.0, 0.0]
      yaw_deg: [0.0, 0.0, 0.0, 0.0, 0.0]

/**/controller:
  ros__parameters:
    controller: arcfc
