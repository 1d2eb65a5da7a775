"""The parameter contract of the graph: every parameter each role declares, as data.

One `ParamSpec` row per parameter (ROS type, unit, meaning, inclusive range, run-time
policy); `ROLE_SPECS[role]` is what node `role` declares, so the graph-wide name set
(`graph_parameter_names`) is read from this table, never by importing the nodes. Default
values are the base config's (config/vr_uav.yaml), which every node resolves first
(ros_params.declare_parameters); `ParamSpec.default` holds only node-only settings the base
config lacks. Pure data: no rclpy import.
"""
from dataclasses import dataclass
import math

from vr_uav_msgs_py.roster import CONTROLLER_KINDS, VEHICLE_KINDS

# ROS parameter types by name (ros_params maps them to rclpy's Parameter.Type): the table is
# plain data, importable without rclpy.
DOUBLE = 'double'
INTEGER = 'integer'
STRING = 'string'
BOOL = 'bool'
DOUBLES = 'double_array'
INTEGERS = 'integer_array'
STRINGS = 'string_array'


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: ROS type, unit, meaning, inclusive range, run-time policy."""

    name: str
    type: str                    # DOUBLE, INTEGER, STRING, BOOL, DOUBLES or STRINGS
    unit: str
    text: str
    low: float | None = None
    high: float | None = None
    read_only: bool = True       # read once at start; False: changeable at run time
    choices: tuple = ()          # allowed strings
    default: object = None       # for node-only settings the base config does not hold

    def limit(self):
        """The range as words: '>= 0.0 m', 'within [0.0, 90.0] deg'."""
        if self.high is None or self.high == math.inf:
            words = f'>= {self.low}'
        elif self.low is None or self.low == -math.inf:
            words = f'<= {self.high}'
        else:
            words = f'within [{self.low}, {self.high}]'
        return f'{words} {self.unit}'.rstrip()


def _rows(prefix, rows, **policy):
    """ParamSpec rows `prefix + name` from (name, type, unit, text, low, high) tuples."""
    return tuple(ParamSpec(f'{prefix}{name}', kind, unit, text, low=low, high=high, **policy)
                 for name, kind, unit, text, low, high in rows)


VEHICLE = _rows('vehicle.', (   # read-only geometry and constants (Table 1)
    ('mass_kg', DOUBLE, 'kg', 'vehicle mass m', 0.0, None),
    ('inertia_kg_m2', DOUBLES, 'kg m^2', 'principal inertia Jxx, Jyy, Jzz, body axes', None,
     None),
    ('arm_length_m', DOUBLE, 'm', 'arm length d (rotor offset a = c = d / sqrt 2)', 0.0, None),
    ('rotor_height_m', DOUBLE, 'm', 'rotor plane above the CoM, h', None, None),
    ('gravity_mps2', DOUBLE, 'm/s^2', 'gravity g', 0.0, None),
    ('thrust_coeff', DOUBLE, 'N/(rad/s)^2', 'thrust coefficient s_f', 0.0, None),
    ('torque_coeff', DOUBLE, 'N m/(rad/s)^2', 'reaction torque coefficient s_m', 0.0, None)))
ACTUATORS = _rows('actuators.', (  # limits (allocator, plant, setpoint) and dynamics (plant)
    ('thrust_min_n', DOUBLE, 'N', 'per-rotor thrust floor', 0.0, None),
    ('thrust_max_n', DOUBLE, 'N', 'per-rotor thrust ceiling; 0 = none', 0.0, None),
    ('tilt_max_deg', DOUBLE, 'deg', 'servo stop of |alpha_i| and |beta_i|; 0 = none', 0.0,
     90.0),
    ('rotor_time_constant_s', DOUBLE, 's', 'rotor thrust lag; 0 = ideal', 0.0, None),
    ('tilt_bandwidth_hz', DOUBLE, 'Hz', 'tilt servo bandwidth; 0 = ideal', 0.0, None),
    ('tilt_rate_limit_dps', DOUBLE, 'deg/s', 'tilt servo slew limit; 0 = none', 0.0, None)))
TIMING = _rows('', (            # the lockstep timing every time-aware node resolves
    ('control_rate_hz', DOUBLE, 'Hz', 'lockstep tick rate (/clock, odom, ...)', 0.0, None),
    ('plant_dt_s', DOUBLE, 's', 'RK4 step of the truth; divides the control period', 0.0,
     None),
    ('duration_s', DOUBLE, 's', 'scenario length', 0.0, None)))

SCENARIO = ParamSpec('scenario', STRING, '', 'scenario name written into descriptions/metrics')
SEED = ParamSpec('seed', INTEGER, '', 'root seed of every random draw (wind, sensor noise)',
                 low=0, high=2 ** 63 - 1)
VEHICLE_KIND = ParamSpec('vehicle_kind', STRING, '', 'tilting rotors (vr_uav) or locked (quav)',
                         choices=VEHICLE_KINDS)
WAIT_FOR_RECORDER = ParamSpec('wait_for_recorder', BOOL, '',
                              'lockstep outputs (and tick 0) also wait for the recorder',
                              default=False)
INITIAL_POSITION = ParamSpec('initial_position_m', DOUBLES, 'm',
                             'start position x, y, z in world, at rest and level')
MODE = ParamSpec('mode', STRING, '', 'lockstep (deterministic, stamp-matched) or realtime (wall '
                 'clock, zero-order hold, stale-input failsafes)',
                 choices=('lockstep', 'realtime'))
NICE = ParamSpec('nice', INTEGER, '', "nice value of the thread that runs the node's callbacks "
                 '(its DDS threads keep the process priority): 19 for a node off the '
                 'odom -> actuator_cmd chain lets that chain have the cores first',
                 low=0, high=19, default=0)

SENSORS = _rows('sensors.', (   # the plant's odometry model
    ('delay_s', DOUBLE, 's', 'odometry delay, whole plant steps', 0.0, None),
    ('position_noise_m', DOUBLE, 'm', '1-sigma, world axes', 0.0, None),
    ('velocity_noise_mps', DOUBLE, 'm/s', '1-sigma, body axes', 0.0, None),
    ('attitude_noise_deg', DOUBLE, 'deg', '1-sigma small rotation', 0.0, None),
    ('angular_rate_noise_dps', DOUBLE, 'deg/s', '1-sigma, body axes', 0.0, None)))
DRAG = _rows('drag.', (         # quadratic drag of the air-relative velocity (plant)
    ('air_density_kgpm3', DOUBLE, 'kg/m^3', 'air density', 0.0, None),
    ('cd_area_m2', DOUBLES, 'm^2', 'Cd*A per body axis; 0 = no drag', None, None),
    ('center_of_pressure_m', DOUBLES, 'm', 'centre of pressure, body axes', None, None)))
ROTOR = _rows('rotor.', (       # rotor physics beyond Eqs. 6-13 (plant; vr_uav_sim.rotor_physics)
    ('inertia_kg_m2', DOUBLE, 'kg m^2', 'I_r, spinning rotor + motor bell about its axis '
     '(gyroscopic and spin-up torques); 0 = none', 0.0, None),
    ('tilt_inertia_kg_m2', DOUBLE, 'kg m^2', 'I_t, each tilting assembly about its tilt axes '
     '(servo reaction torques); 0 = none', 0.0, None),
    ('motor_time_constant_s', DOUBLE, 's', 'tau_m, first-order motor lag on rotor speed; '
     '0 = ideal', 0.0, None),
    ('speed_min_radps', DOUBLE, 'rad/s', 'rotor speed floor of the motor model', 0.0, None),
    ('speed_max_radps', DOUBLE, 'rad/s', 'rotor speed ceiling of the motor model; 0 = none',
     0.0, None),
    ('drag_coeff', DOUBLE, 'N/((rad/s)(m/s))', 'k_d, rotor drag (H-force) -k_d Omega v_inplane '
     'per rotor; 0 = none', 0.0, None),
    ('flap_coeff', DOUBLE, 'N m/((rad/s)(m/s))', 'k_flap, blade flapping moment -k_flap Omega '
     '(v x n) per rotor; 0 = none', 0.0, None)))
GROUND = (                      # the ground rule (plant; vr_uav_sim.rotor_physics)
    ParamSpec('ground.enabled', BOOL, '', 'a ground at ground.height_m: rest, take-off, '
              'landing, crash'),
    ParamSpec('ground.height_m', DOUBLE, 'm', 'world z of the ground'),
    ParamSpec('ground.crash_speed_mps', DOUBLE, 'm/s', 'touch-down speed above which the run '
              'is a crash (ended, marked in metrics)', low=0.0))
FAULTS = (                      # rotor fault injection in the truth (plant; vr_uav_sim.faults)
    ParamSpec('faults.rotor', INTEGER, '', 'rotor that fails (PX4 numbering 1-4); 0 = none',
              low=0, high=4, read_only=False),
    ParamSpec('faults.at_s', DOUBLE, 's', 'sim time from which the rotor fails', low=0.0,
              read_only=False),
    ParamSpec('faults.thrust_fraction', DOUBLE, '1', 'share of the commanded thrust (and drag '
              'torque) the failed rotor still makes; 0 = total loss', low=0.0, high=1.0,
              read_only=False))
# What the plant does with an input missing for lockstep_timeout_s (vr_uav_sim.input_book).
LOST_INPUT_POLICIES = ('continue', 'abort')
# What the setpoint does with an infeasible mission pose (vr_uav_control.scenario).
MISSION_FEASIBILITY = ('enforce', 'warn')

PLANT = (
    SCENARIO, NICE, SEED, VEHICLE_KIND, WAIT_FOR_RECORDER, INITIAL_POSITION, *TIMING,
    *VEHICLE, *ACTUATORS,
    ParamSpec('uncertainty_profile', STRING, '', 'truth vs nominal: none or paper_6_3'),
    *SENSORS, *DRAG, *ROTOR, *GROUND, *FAULTS,
    MODE,
    ParamSpec('lockstep_timeout_s', DOUBLE, 's', 'wall time an input of a tick may be missing',
              low=0.001),
    ParamSpec('lost_input_policy', STRING, '', 'after lockstep_timeout_s: continue (substitute '
              'and pace at real time) or abort (exit 1)', choices=LOST_INPUT_POLICIES),
    ParamSpec('start_timeout_s', DOUBLE, 's', 'wall time to wait for the graph (realtime: and '
              'for the first answers to tick 0); 0 = forever',
              low=0.0, default=60.0),
    ParamSpec('latency_log_path', STRING, '',
              'file of per-tick odom -> actuator_cmd wall latencies (us); empty = off',
              default=''),
)

WIND = (
    SCENARIO, NICE, SEED, WAIT_FOR_RECORDER, *TIMING,
    ParamSpec('wind_scale', DOUBLE, '1', 'multiplies the disturbance wrench and air velocities',
              low=0.0),
    ParamSpec('wind.model', STRING, '', 'wind model',
              choices=('none', 'paper_profile', 'constant', 'dryden', 'gust', 'composite')),
    ParamSpec('wind.parts', STRINGS, '', 'models summed by the composite model, by name'),
    *_rows('wind.paper_profile.', (
        ('peak_force_n', DOUBLES, 'N', 'peak disturbance force, world axes', None, None),
        ('peak_torque_nm', DOUBLES, 'N m', 'peak disturbance torque, world axes', None, None),
        ('ramp_start_s', DOUBLE, 's', 'envelope leaves 0', 0.0, None),
        ('ramp_end_s', DOUBLE, 's', 'envelope reaches 1', 0.0, None),
        ('hold_end_s', DOUBLE, 's', 'envelope starts to decay', 0.0, None),
        ('decay_end_s', DOUBLE, 's', 'envelope back at 0', 0.0, None),
        ('turbulence_fraction', DOUBLE, '1', 'peak oscillation / envelope', 0.0, 1.0),
        ('turbulence_band_hz', DOUBLES, 'Hz', 'oscillation band [low, high]', None, None),
        ('scale', DOUBLE, '1', 'multiplies the whole wrench', 0.0, None))),
    *_rows('wind.dryden.', (
        ('wind_speed_20ft_mps', DOUBLE, 'm/s', 'mean wind speed at 20 ft', 0.0, None),
        ('altitude_m', DOUBLE, 'm', 'height above ground (MIL-F-8785C low altitude)', 0.0,
         304.8),
        ('mean_wind_world_mps', DOUBLES, 'm/s', 'mean wind, world axes', None, None),
        ('sigma_u_mps', DOUBLE, 'm/s', 'longitudinal intensity override', 0.0, None),
        ('sigma_v_mps', DOUBLE, 'm/s', 'lateral intensity override', 0.0, None),
        ('sigma_w_mps', DOUBLE, 'm/s', 'vertical intensity override', 0.0, None),
        ('min_airspeed_mps', DOUBLE, 'm/s', 'floor of the airspeed in the filters', 0.0, None))),
    *_rows('wind.gust.', (
        ('amplitude_world_mps', DOUBLES, 'm/s', 'peak gust velocity, world axes', None, None),
        ('start_s', DOUBLE, 's', 'gust onset', 0.0, None),
        ('duration_s', DOUBLE, 's', 'gust length', 0.0, None))),
    *_rows('wind.constant.', (
        ('velocity_world_mps', DOUBLES, 'm/s', 'steady air velocity, world axes', None, None),)),
)

# Gains may change at run time (the controller re-validates them in its on-set callback).
# Ranges (ours) bound every entry of an array gain too (ControllerGains checks them; rcl's
# descriptor range covers scalars only). vr_uav_tune searches the tuned ones log-scaled over
# [high / 1e4, high]: four decades below the ceiling, inside the declared range.
GAINS = _rows('gains.', (
    ('K', DOUBLES, '1/s', 'servo-constraint gain, 6 entries (Eq. 15)', 0.0, 50.0),
    ('nu', DOUBLE, '1/s', 'P2 gain (Eq. 23)', 0.0, 100.0),
    ('P', DOUBLES, '1', 'diagonal of P > 0, 6 entries (Eq. 21)', 0.0, 100.0),
    ('sigma1', DOUBLE, '1', 'adaptation gain (Eq. 61)', 0.0, 1000.0),
    ('sigma2', DOUBLE, '1/s', 'adaptation leakage (Eq. 61)', 0.0, 10.0),
    ('xi', DOUBLE, '1', 'boundary layer of gamma (Eq. 31)', 0.0, 1.0),
    ('eta_hat0', DOUBLE, '1', 'initial eta_hat (Eq. 61)', 0.0, None),
    ('eta_hat_max', DOUBLE, '1', 'clamp on eta_hat (anti-windup)', 0.0, None),
    ('smc_gamma', DOUBLES, '1/s', 'SMC Gamma, 6 entries (Sec. 6.3)', 0.0, 100.0),
    ('smc_xi', DOUBLES, '1', 'SMC switching gain Xi, 6 entries (Sec. 6.3)', 0.0, 100.0),
    ('smc_phi', DOUBLES, '1/s', 'SMC Phi, 6 entries (Sec. 6.3)', 0.0, 100.0)),
    read_only=False)

CONTROLLER = (
    SCENARIO, NICE, VEHICLE_KIND, MODE, WAIT_FOR_RECORDER, *TIMING, *VEHICLE,
    ParamSpec('controller', STRING, '', 'control law', choices=CONTROLLER_KINDS),
    ParamSpec('odom_timeout_s', DOUBLE, 's', 'realtime: wall time without odom before the '
              'hover-hold failsafe', low=0.001),
    ParamSpec('reference_max_step_m', DOUBLE, 'm', 'largest reference position step per tick; '
              '0 = off', low=0.0),
    ParamSpec('reference_max_step_deg', DOUBLE, 'deg', 'largest reference attitude step per '
              'tick; 0 = off', low=0.0),
    ParamSpec('reference_recovery_speed_mps', DOUBLE, 'm/s', 'speed at which the held pose '
              'slews toward a refused reference stream', low=0.001),
    ParamSpec('reference_recovery_rate_dps', DOUBLE, 'deg/s', 'the same per Euler angle',
              low=0.001),
    ParamSpec('divergence.force_n', DOUBLE, 'N', '|wrench_cmd force| counted as diverged; '
              '0 = off', low=0.0),
    ParamSpec('divergence.torque_nm', DOUBLE, 'N m', '|wrench_cmd torque| counted as '
              'diverged; 0 = off', low=0.0),
    *GAINS,
)

ALLOCATOR = (
    SCENARIO, NICE, VEHICLE_KIND, MODE, WAIT_FOR_RECORDER, *TIMING, *VEHICLE, *ACTUATORS,
    ParamSpec('wrench_timeout_s', DOUBLE, 's', 'realtime: wall time without wrench_cmd '
              'before the hover-hold failsafe', low=0.001),
    ParamSpec('failed_rotors', INTEGERS, '', 'rotors (PX4 numbering 1-4, no repeats) flown '
              'without (annunciated failure; detected ones are added); unset = all four '
              '(entries within [1, 4], checked by the allocator)', read_only=False),
    ParamSpec('tilt_rate_box', BOOL, '', 'keep every tilt command within '
              'actuators.tilt_rate_limit_radps x the control period of the previous command '
              '(linear rows of the QP; the per-rotor rate saturation flag); no effect while the '
              'rate limit is inf', default=False),
)

# The columns of `mission.*` (segment i moves the pose over [start_s, end_s]) and their units.
MISSION_UNITS = {'start_s': 's', 'end_s': 's', 'x_m': 'm', 'y_m': 'm', 'z_m': 'm',
                 'roll_deg': 'deg', 'pitch_deg': 'deg', 'yaw_deg': 'deg'}
MISSION_COLUMNS = tuple(MISSION_UNITS)

# The columns of `targets.*` (look-at target i is inspected over [start_s, end_s]: the pose at
# standoff_m from (x_m, y_m, z_m) along the line of sight of azimuth_deg / elevation_deg),
# their units and inclusive ranges (vr_uav_control.look_at).
TARGET_UNITS = {'start_s': ('s', 0.0, None), 'end_s': ('s', 0.0, None),
                'x_m': ('m', None, None), 'y_m': ('m', None, None), 'z_m': ('m', None, None),
                'standoff_m': ('m', 0.05, 100.0), 'azimuth_deg': ('deg', -360.0, 360.0),
                'elevation_deg': ('deg', -89.0, 89.0)}
TARGET_COLUMNS = tuple(TARGET_UNITS)


def target_limit(column):
    """The range of a `targets.*` column's entries as words: 'within [0.05, 100.0] m'."""
    unit, low, high = TARGET_UNITS[column]
    words = f'>= {low}' if high is None else f'within [{low}, {high}]'
    return f'{words} {unit}'

SETPOINT = (
    SCENARIO, NICE, VEHICLE_KIND, MODE, WAIT_FOR_RECORDER, INITIAL_POSITION, *TIMING, *VEHICLE,
    *ACTUATORS,
    *(ParamSpec(f'mission.{column}', DOUBLES, unit,
                f'mission column {column}: segment i moves the pose over [start_s, end_s]')
      for column, unit in MISSION_UNITS.items()),
    *(ParamSpec(f'targets.{column}', DOUBLES, unit,
                f'look-at target column {column}: target i is inspected over [start_s, end_s]'
                + ('' if low is None else f' (entries {target_limit(column)})'))
      for column, (unit, low, high) in TARGET_UNITS.items()),
    ParamSpec('sensor_axis_body', DOUBLES, '1', 'body axis (base_link, normalized) the '
              'inspection sensor looks along: look-at poses point it at the target'),
    ParamSpec('look_at.standoff_m', DOUBLE, 'm', 'standoff of a target on setpoint/look_at',
              low=0.05, high=100.0, read_only=False),
    ParamSpec('look_at.elevation_deg', DOUBLE, 'deg', 'elevation of the line of sight to a '
              'target on setpoint/look_at (+ = target above the vehicle)', low=-89.0,
              high=89.0, read_only=False),
    ParamSpec('mission_feasibility', STRING, '',
              'enforce: refuse an infeasible mission pose; warn: fly it',
              choices=MISSION_FEASIBILITY),
    ParamSpec('geofence_min_m', DOUBLES, 'm', 'lower corner x, y, z of allowed goals, world'),
    ParamSpec('geofence_max_m', DOUBLES, 'm', 'upper corner x, y, z of allowed goals, world'),
    ParamSpec('goal_speed_mps', DOUBLE, 'm/s', 'average speed that times a goal transition',
              low=0.01, high=100.0),
    ParamSpec('goal_turn_rate_dps', DOUBLE, 'deg/s', 'average attitude rate of the same',
              low=0.1, high=3600.0),
    ParamSpec('goal_rate_limit_hz', DOUBLE, '1/s', 'goals accepted per sliding second of wall '
              'time; 0 = unlimited', low=0.0),
)

# The visualizer (vr_uav_control.visualizer_node): off the lockstep chain, it only reads.
VISUALIZER = (
    SCENARIO, NICE,
    ParamSpec('rate_hz', DOUBLE, 'Hz', 'marker frames (topic markers) per second of sim time: '
              'one at the first tick at or after each 1 / rate_hz (at most one per tick); '
              'the offline runner writes the same', low=1e-9, high=1000.0),
)

# The Foxglove bridge (vr_uav_control.foxglove_node): a WebSocket server, loopback by default
# (it is unauthenticated). topics unset: the namespace's topics, /clock and /diagnostics.
FOXGLOVE = (
    NICE,
    ParamSpec('address', STRING, '', 'address the WebSocket server binds to (127.0.0.1: this '
              'host only; 0.0.0.0 exposes an unauthenticated server to the network)'),
    ParamSpec('port', INTEGER, '', 'TCP port of the WebSocket server; 0 = any free one (logged)',
              low=0, high=65535),
    ParamSpec('topics', STRINGS, '', "topics to forward (relative ones resolve under the "
              "node's namespace); unset: every vr_uav topic, /clock and /diagnostics"),
)

# The recorder declares its own (recorder_node: it is no RoleNode); their names count.
RECORDER_PARAMETERS = ('bag_path', 'drain_timeout_s', 'topics', 'chunk_size_bytes', 'nice')

ROLE_SPECS = {'plant': PLANT, 'wind': WIND, 'controller': CONTROLLER, 'allocator': ALLOCATOR,
              'setpoint': SETPOINT, 'visualizer': VISUALIZER, 'foxglove': FOXGLOVE}
# Set on every node by rclpy itself or by a QoS override file; never "unknown".
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')
ROS_PARAMETER_PREFIXES = ('qos_overrides.',)


def graph_parameter_names():
    """Every parameter name some node of the graph declares, rclpy's own included."""
    return ({spec.name for specs in ROLE_SPECS.values() for spec in specs}
            | set(RECORDER_PARAMETERS) | set(ROS_PARAMETERS))


def section_keys(specs, section):
    """The names under `section.` among `specs`, without the prefix: the keys a builder
    accepts in that section (e.g. section_keys(ACTUATORS, 'actuators') holds 'thrust_min_n')."""
    head = section + '.'
    return {spec.name[len(head):] for spec in specs if spec.name.startswith(head)}
