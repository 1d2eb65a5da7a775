# orchard_row with rotor 2 lost at mid-mission (issue 21): the same row, wind and targets as
# orchard_row.yaml (kept in step with it by hand: a scenario file cannot include another),
# and a total loss of rotor 2 (PX4 numbering, rear-left) at 18 s, between the third and the
# fourth target. The allocator is not told: it detects the loss from actuator_state and flies
# the rest of the mission on rotors 1, 3 and 4.
/**:
  ros__parameters:
    scenario: orchard_row_rotor_out
    duration_s: 36.0            # s, the last hold ends at 34 s

/**/plant:
  ros__parameters:
    drag:
      air_density_kgpm3: 1.225
      cd_area_m2: [0.12, 0.12, 0.20]   # m^2, Cd*A per body axis (as paper_6_3_realistic)
      center_of_pressure_m: [0.0, 0.0, 0.05]
    faults:
      rotor: 2                  # rear-left
      at_s: 18.0                # s, mid-mission (the third hold ends at 18 s)
      thrust_fraction: 0.0      # total loss

/**/wind:
  ros__parameters:
    wind:
      model: dryden
      dryden:                   # mean wind + MIL-F-8785C turbulence
        wind_speed_20ft_mps: 3.0     # m/s, W20: a light breeze in the canopy
        altitude_m: 2.0              # m, inspection height
        mean_wind_world_mps: [0.5, 2.0, 0.0]   # m/s, world: across the row

/**/setpoint:
  ros__parameters:
    mission:                    # take off to the row's entrance
      start_s: [0.0]
      end_s: [4.0]
      x_m: [0.0]
      y_m: [0.0]
      z_m: [2.0]
      roll_deg: [0.0]
      pitch_deg: [0.0]
      yaw_deg: [0.0]
    sensor_axis_body: [1.0, 0.0, 0.0]   # forward camera
    targets:                    # fruit clusters; elevations put every hold near 2 m height
      start_s: [4.0, 9.0, 14.0, 19.0, 24.0, 29.0]
      end_s: [8.0, 13.0, 18.0, 23.0, 28.0, 33.0]
      x_m: [2.0, 5.0, 8.0, 8.5, 5.5, 2.5]
      y_m: [1.2, 1.2, 1.2, -1.2, -1.2, -1.2]
      z_m: [1.6, 2.4, 1.9, 2.5, 1.5, 2.1]
      standoff_m: [1.2, 1.2, 1.2, 1.2, 1.2, 1.2]
      azimuth_deg: [90.0, 90.0, 90.0, -90.0, -90.0, -90.0]
      elevation_deg: [-20.0, 20.0, -5.0, 25.0, -25.0, 5.0]

/**/controller:
  ros__parameters:
    controller: arcfc
