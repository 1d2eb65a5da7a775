# vr_uav: parameters of every node, in ros__parameters form.
# Use with any node: ros2 run vr_uav_control arcfc_node --ros-args --params-file config/vr_uav.yaml
# A scenario file (config/scenarios/*.yaml) is given after this one and overrides it.
# Sources: "Table 1" / "Sec. x" = Zhou et al., Appl. Mech. 2026, 7(2), 46; "ours" = project
# decision (see MODEL.md). Angles in YAML are in degrees where the name says _deg.
# ROS parameter files have no infinity: for bandwidths, rates and limits 0.0 means "none".

/**:
  ros__parameters:
    use_sim_time: true          # every node runs on the plant's /clock
    scenario: default           # name written into the bag's description and metrics
    duration_s: 20.0            # s, scenario length (Sec. 6 figures span 20 s)
    control_rate_hz: 250.0      # Hz, lockstep tick (/clock, odom, wrench_cmd...); ours
    plant_dt_s: 0.001           # s, RK4 step of the truth; must divide the control period; ours
    seed: 0                     # root seed of every random draw (wind, sensor noise)
    initial_position_m: [0.0, 0.0, 0.0]  # m, world, start at rest (Sec. 6.1); plant + setpoint
    vehicle_kind: vr_uav        # vr_uav (tilting rotors) or quav (tilts locked at 0, Sec. 6.2)
    mode: lockstep              # lockstep (deterministic, stamp-matched) | realtime (wall clock)
    vehicle:                    # read-only geometry and constants
      mass_kg: 6.73             # kg, m2, Table 1
      inertia_kg_m2: [0.1534, 0.1694, 0.3209]  # kg m^2, Jxx Jyy Jzz, Table 1
      arm_length_m: 0.2         # m, d, Table 1 (a = c = d / sqrt(2), ours)
      rotor_height_m: 0.0       # m, h, rotor plane above CoM; not in the paper, ours
      gravity_mps2: 9.8         # m/s^2, g, Table 1
      thrust_coeff: 3.447e-5    # N/(rad/s)^2, s_f, Table 1
      torque_coeff: 3.447e-6    # N m/(rad/s)^2, s_m, Table 1
    actuators:                  # limits (allocator and plant) and dynamics (plant)
      thrust_min_n: 0.0         # N per rotor; rotors do not push; ours
      thrust_max_n: 40.0        # N per rotor (2.4 x hover 16.5 N); ours
      tilt_max_deg: 60.0        # deg, |alpha_i|, |beta_i| servo stop; ours
      rotor_time_constant_s: 0.0   # s, rotor thrust lag; 0 = ideal (paper)
      tilt_bandwidth_hz: 0.0       # Hz, tilt servo bandwidth; 0 = ideal (paper)
      tilt_rate_limit_dps: 0.0     # deg/s, tilt servo slew limit; 0 = none (paper)

/**/plant:
  ros__parameters:
    nice: 0                     # 0..19, nice of the callback thread (on the odom -> actuator_cmd chain); ours
    uncertainty_profile: none   # none (truth = Table 1) or paper_6_3 (Sec. 6.3 profiles)
    sensors:
      delay_s: 0.0              # s, odometry delay, whole plant steps; 0 = none (paper)
      position_noise_m: 0.0     # m, 1-sigma; 0 = none (paper)
      velocity_noise_mps: 0.0   # m/s, 1-sigma, body axes
      attitude_noise_deg: 0.0   # deg, 1-sigma small rotation
      angular_rate_noise_dps: 0.0  # deg/s, 1-sigma
    drag:                       # quadratic drag of the air-relative velocity (physical wind)
      air_density_kgpm3: 1.225  # kg/m^3, ISA sea level
      cd_area_m2: [0.0, 0.0, 0.0]   # m^2, Cd*A per body axis; 0 = no drag (paper)
      center_of_pressure_m: [0.0, 0.0, 0.05]  # m, body axes, above the CoM; ours
    # Rotor physics the control model (Eq. 14) lacks (vr_uav_sim/rotor_physics.py); all 0 =
    # off (the paper). config/scenarios/paper_6_3_physical.yaml turns them on with:
    #   inertia 2.0e-4 (estimate: a 15-inch, ~25 g two-blade prop, I ~ m R^2 / 4 with
    #   R = 0.19 m, 1.8e-4, plus an outrunner bell ~60 g at 2.5 cm, 0.4e-4), tilt inertia
    #   3.0e-4 (estimate: ~0.2 kg motor + mount 3 cm off the tilt axes, 1.8e-4, plus the prop
    #   about a diameter ~1e-4), motor 0.03 s (the realistic scenario's rotor lag, now on
    #   speed; RotorPy uses 0.005-0.072 s), drag 4.7e-4 (RotorPy's AscTec Hummingbird k_d
    #   1.19e-4 N/(rad/s m/s) scaled by (s_f / k_eta)^(3/4) = 3.92: H ~ rho A R Omega v,
    #   thrust ~ rho A R^2 Omega^2), flap 0 (RotorPy ships k_flap = 0 for every vehicle).
    rotor:
      inertia_kg_m2: 0.0        # kg m^2, I_r of rotor + bell (gyroscopic, spin-up); 0 = none
      tilt_inertia_kg_m2: 0.0   # kg m^2, I_t of each tilting assembly (servo reaction); 0 = none
      motor_time_constant_s: 0.0   # s, tau_m, first order on rotor speed; 0 = ideal
      speed_min_radps: 0.0      # rad/s, motor model speed floor
      speed_max_radps: 0.0      # rad/s, motor model speed ceiling; 0 = none
      drag_coeff: 0.0           # N/((rad/s)(m/s)), k_d, H-force per rotor; 0 = none (RotorPy form)
      flap_coeff: 0.0           # N m/((rad/s)(m/s)), k_flap, flapping moment; 0 = none (RotorPy form)
    ground:                     # a rule (rotor_physics): rest, take-off, landing, crash; ours
      enabled: false            # false: free space (the paper)
      height_m: 0.0             # m, world z of the ground
      crash_speed_mps: 2.0      # m/s, faster touch-down = crash (skid gear rating); ours
    faults:                     # rotor fault in the truth (ours, issue 21; run-time settable)
      rotor: 0                  # PX4 numbering 1-4 of the rotor that fails; 0 = none
      at_s: 0.0                 # s, sim time from which it fails
      thrust_fraction: 0.0      # share of commanded thrust and drag torque left; 0 = total loss
    # Lockstep input loss (ours, README "Reliability"): an input of tick k missing this long
    # (wall time) is declared lost; `continue` flies on (zero wind; hover-hold m g / 4 per
    # rotor, tilts 0, for actuator_cmd), paced at real time, reports ERROR and lets the input
    # rejoin when it returns; `abort` exits 1 naming it.
    lockstep_timeout_s: 5.0     # s wall (an input not heard yet at all: start_timeout_s, 60 s default)
    lost_input_policy: continue  # continue | abort

/**/wind:
  ros__parameters:
    nice: 19                    # 0..19, nice of the callback thread (0 elsewhere; the recorder's
                                # record loop 0 by default): wind answers /clock off the odom ->
                                # actuator_cmd chain, so it yields the cores to it; ours
    wind_scale: 1.0             # multiplies the disturbance (swept in the README)
    wind:
      model: none               # none | paper_profile | constant | dryden | composite

/**/setpoint:
  ros__parameters:
    nice: 0                     # 0..19, nice of the callback thread (on the odom -> actuator_cmd chain); ours
    # Inspection-pose sequence: segment i moves the whole pose to (x, y, z, roll, pitch, yaw)
    # with a quintic over [start_s[i], end_s[i]]; before the first, hold the start pose.
    mission:
      start_s: [0.0]
      end_s: [8.0]
      x_m: [0.0]
      y_m: [0.0]
      z_m: [5.0]
      roll_deg: [0.0]
      pitch_deg: [0.0]
      yaw_deg: [0.0]
    # Look-at targets (none here; see config/scenarios/orchard_row.yaml): target i at
    # (x_m, y_m, z_m) is inspected over [start_s[i], end_s[i]] from standoff_m along the line
    # of sight of azimuth_deg (from +x toward +y) and elevation_deg (+ = target above the
    # vehicle): the manager computes the pose (vr_uav_control/look_at.py). Columns, all the
    # same length: targets.start_s, end_s, x_m, y_m, z_m, standoff_m, azimuth_deg, elevation_deg.
    sensor_axis_body: [1.0, 0.0, 0.0]   # base_link axis the inspection sensor looks along (+x: forward); ours
    look_at:                    # a target on setpoint/look_at (PointStamped); changeable at run time
      standoff_m: 1.5           # m, distance from the vehicle to the target; ours
      elevation_deg: 0.0        # deg, line of sight elevation (+ = target above); ours
    mission_feasibility: enforce   # enforce: refuse an infeasible mission pose; warn: fly it
    geofence_min_m: [-50.0, -50.0, 0.0]   # m, world; goals and targets outside are refused; ours
    geofence_max_m: [50.0, 50.0, 30.0]    # m, world; ours
    goal_speed_mps: 1.0         # m/s, average speed used to time a transition to a goal; ours
    goal_turn_rate_dps: 10.0    # deg/s, average attitude rate for the same; ours
    goal_rate_limit_hz: 5.0     # goals/s accepted (sliding second, wall clock; 0 = unlimited); more are refused; ours

/**/controller:
  ros__parameters:
    nice: 0                     # 0..19, nice of the callback thread (on the odom -> actuator_cmd chain); ours
    controller: arcfc           # arcfc (P1+P2+P3) | cfc (P1+P2) | smc (Sec. 6.3 baseline)
    gains:                      # ARCFC/CFC: the paper gives no values; these are ours
      K: [2.0, 2.0, 2.0, 5.0, 5.0, 5.0]   # 1/s, servo constraint b = qd_dot - K (q - qd), Eq. 15
      nu: 5.0                   # 1/s, P2 gain, Eq. 23
      P: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # diag of P > 0, Eq. 21
      sigma1: 30.0              # adaptation gain, Eq. 61
      sigma2: 0.5               # 1/s, leakage, Eq. 61
      xi: 0.05                  # boundary layer of gamma, Eq. 31
      eta_hat0: 0.5             # initial eta_hat, Eq. 61
      eta_hat_max: 100.0        # clamp on eta_hat (anti-windup); ours
      smc_gamma: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # Gamma, Sec. 6.3
      smc_xi: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]      # Xi, switching gain, Sec. 6.3
      smc_phi: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]     # Phi, Sec. 6.3
    # Safety (ours, README "Reliability"). Failsafe = hover-hold: body force (0, 0, m g), no torque.
    odom_timeout_s: 0.5         # s wall; realtime mode: no odom this long -> failsafe, ERROR
    reference_max_step_m: 0.5   # m per tick; a bigger reference jump is refused (pose held); 0 = off
    reference_max_step_deg: 10.0  # deg per tick, the same for the attitude; 0 = off
    reference_recovery_speed_mps: 1.0  # m/s, a refused stream is rejoined: held pose slews to it
    reference_recovery_rate_dps: 10.0  # deg/s per Euler angle, the same for the attitude
    divergence:                 # output beyond these = diverged: eta_hat reset, failsafe, ERROR
      force_n: 500.0            # N, |wrench_cmd force| (hover 66 N, four rotors <= 160 N); 0 = off
      torque_nm: 100.0          # N m, |wrench_cmd torque|; 0 = off

/**/visualizer:
  ros__parameters:
    nice: 19                    # 0..19: off the odom -> actuator_cmd chain, it yields the cores; ours
    rate_hz: 25.0               # Hz of sim time, marker frames on `markers` (3D view); (0, 1000]; the
                                # offline runner writes the same frames into its bag; ours

/**/foxglove:
  ros__parameters:
    nice: 19                    # 0..19: a viewer's bridge yields the cores to the graph; ours
    address: 127.0.0.1          # the server is unauthenticated: loopback only (SSH -L to reach it); ours
    port: 8765                  # Foxglove's default WebSocket port; 0 = any free one (logged)
    # topics: [...]             # unset: every vr_uav topic of the namespace, /clock, /diagnostics

/**/allocator:
  ros__parameters:
    # Rotors flown without (ours, issue 21): PX4 numbers 1-4, no repeats, run-time settable
    # (annunciated failure); rotors the allocator detects from actuator_state are added.
    # Unset = all four (rcl cannot type an empty list in a params file), e.g.:
    # failed_rotors: [2]
    # Servo rate box (ours): each tilt command within tilt_rate_limit_radps x the control period
    # of the previous one, as QP rows. Off: measured on paper_6_3_realistic (300 deg/s, 250 Hz)
    # it binds on 93 % of the ticks (the wrench command's noise moves W^+ w's tilts more than
    # 1.2 deg per tick) and the refused wrench holds the controller's anti-windup on: ARCFC's
    # RMS position 17.9 mm instead of 5.6 (doc/model.md, bench/allocator_rate_box.py).
    tilt_rate_box: false
    nice: 0                     # 0..19, nice of the callback thread (on the odom -> actuator_cmd chain); ours
    # Realtime mode (ours): no wrench_cmd this long (wall) -> hover-hold actuator_cmd
    # (m g / 4 N per rotor, tilts 0) at the control rate, ERROR on /diagnostics, until it returns.
    wrench_timeout_s: 1.0       # s wall; above odom_timeout_s, so a lost odom alone (the
                                # controller then sends hover-hold) does not trip it too
