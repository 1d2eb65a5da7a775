"""Plumbing shared by the vr_uav nodes: parameters, description, diagnostics, lockstep QoS and
graph, the producers' output gate (RoleNode), the plant's stepping pattern, and the Jazzy
main(). No equations live here.

Parameters. Each node lists its parameters as `ParamSpec` rows and declares them with a
ParameterDescriptor (description with unit, range, read-only). Default values are the
package's base config (config/vr_uav.yaml resolved for the node's role exactly as
`params_file` resolves it, the same file the bring-up passes first), so `ros2 run` without a
params file flies the base config. A parameter the base config does not set (e.g. the Dryden
wind model's `wind.dryden.*`) is declared typed but unset: it stays out of the flat dict and
the core's own default applies, as in the offline runner. `declare_parameters` returns the
flat {dotted name: value} dict that the `scenario.build_*` builders take.
"""
from array import array
from dataclasses import dataclass
import difflib
import math
import os
from pathlib import Path
import re
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node, NodeNameNonExistentError
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String
import yaml

from vr_uav_control.errors import ControlError
from vr_uav_control.offline import description
from vr_uav_control.params_file import config_dir, node_parameters, read_params_files
from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv

DOUBLE = Parameter.Type.DOUBLE
INTEGER = Parameter.Type.INTEGER
STRING = Parameter.Type.STRING
BOOL = Parameter.Type.BOOL
DOUBLES = Parameter.Type.DOUBLE_ARRAY
STRINGS = Parameter.Type.STRING_ARRAY
_TYPE_WORDS = {DOUBLE: 'a floating-point number (write 1.0, not 1)', INTEGER: 'an integer',
               STRING: 'a string', BOOL: 'true or false',
               DOUBLES: 'a list of floating-point numbers (write 1.0, not 1)',
               STRINGS: 'a list of strings'}

# Lockstep publishers and their subscribers in this graph are transient local: a reader that
# matches after a writer's first messages (discovery is not symmetric) still gets them, so no
# tick is lost at start-up. Reliable, depth and history are topics.LOCKSTEP_QOS's.
LOCKSTEP_QOS = QoSProfile(history=topics.LOCKSTEP_QOS.history, depth=topics.LOCKSTEP_QOS.depth,
                          reliability=topics.LOCKSTEP_QOS.reliability,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# What a node that only needs the sim time takes /clock with: rclpy's TimeSource profile.
SIM_CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)

# The lockstep graph: (topic, publishing role, subscribing roles); the recorder takes all.
LOCKSTEP_TOPICS = (
    (topics.CLOCK, 'plant', ('wind', 'setpoint')),
    (topics.ODOM, 'plant', ('controller',)),
    (topics.ACTUATOR_STATE, 'plant', ()),
    (topics.WIND_WRENCH, 'wind', ('plant',)),
    (topics.WIND_VELOCITY, 'wind', ('plant',)),
    (topics.REFERENCE, 'setpoint', ('controller',)),
    (topics.WRENCH_CMD, 'controller', ('allocator',)),
    (topics.ETA_HAT, 'controller', ()),
    (topics.CONSTRAINT_ERROR, 'controller', ()),
    (topics.ACTUATOR_CMD, 'allocator', ('plant',)),
    (topics.UNALLOCATED, 'allocator', ('controller',)),
)
RECORDER = 'recorder'
GATE_POLL_S = 0.02     # wall-clock poll of the output gate, s
SPIN_SLICE_S = 0.1     # wall time of one executor slice (shutdown is seen this often), s


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: ROS type, unit, meaning, inclusive range, run-time policy."""

    name: str
    type: Parameter.Type
    unit: str
    text: str
    low: float | None = None
    high: float | None = None
    read_only: bool = True       # read once at start; False: changeable at run time
    choices: tuple = ()          # allowed strings
    default: object = None       # for node-only settings the base config does not hold

    def descriptor(self):
        text = f'{self.text} [{self.unit}]' if self.unit else self.text
        descriptor = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.choices:
            descriptor.additional_constraints = f'one of: {", ".join(self.choices)}'
        if self.low is not None or self.high is not None:
            low = -math.inf if self.low is None else self.low
            high = math.inf if self.high is None else self.high
            if self.type == INTEGER:
                descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                         step=0)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(low), to_value=float(high), step=0.0)]
        return descriptor

    def limit(self):
        """The range as words: '>= 0.0 m', 'within [0.0, 90.0] deg'."""
        if self.high is None or self.high == math.inf:
            words = f'>= {self.low}'
        elif self.low is None or self.low == -math.inf:
            words = f'<= {self.high}'
        else:
            words = f'within [{self.low}, {self.high}]'
        return f'{words} {self.unit}'.rstrip()


def vehicle_specs():
    """vehicle.*: read-only geometry and constants (Table 1)."""
    rows = (('mass_kg', DOUBLE, 'kg', 'vehicle mass m'),
            ('inertia_kg_m2', DOUBLES, 'kg m^2', 'principal inertia Jxx, Jyy, Jzz, body axes'),
            ('arm_length_m', DOUBLE, 'm', 'arm length d (rotor offset a = c = d / sqrt 2)'),
            ('rotor_height_m', DOUBLE, 'm', 'rotor plane above the CoM, h'),
            ('gravity_mps2', DOUBLE, 'm/s^2', 'gravity g'),
            ('thrust_coeff', DOUBLE, 'N/(rad/s)^2', 'thrust coefficient s_f'),
            ('torque_coeff', DOUBLE, 'N m/(rad/s)^2', 'reaction torque coefficient s_m'))
    low = {'mass_kg': 0.0, 'arm_length_m': 0.0, 'gravity_mps2': 0.0, 'thrust_coeff': 0.0,
           'torque_coeff': 0.0}
    return tuple(ParamSpec(f'vehicle.{name}', kind, unit, text, low=low.get(name))
                 for name, kind, unit, text in rows)


def actuator_specs():
    """actuators.*: limits (allocator, plant, setpoint feasibility) and dynamics (plant)."""
    return (
        ParamSpec('actuators.thrust_min_n', DOUBLE, 'N', 'per-rotor thrust floor', low=0.0),
        ParamSpec('actuators.thrust_max_n', DOUBLE, 'N', 'per-rotor thrust ceiling; 0 = none',
                  low=0.0),
        ParamSpec('actuators.tilt_max_deg', DOUBLE, 'deg',
                  'servo stop of |alpha_i| and |beta_i|; 0 = none', low=0.0, high=90.0),
        ParamSpec('actuators.rotor_time_constant_s', DOUBLE, 's',
                  'rotor thrust lag; 0 = ideal', low=0.0),
        ParamSpec('actuators.tilt_bandwidth_hz', DOUBLE, 'Hz',
                  'tilt servo bandwidth; 0 = ideal', low=0.0),
        ParamSpec('actuators.tilt_rate_limit_dps', DOUBLE, 'deg/s',
                  'tilt servo slew limit; 0 = none', low=0.0),
    )


def timing_specs():
    """The lockstep timing every time-aware node resolves (scenario.timing)."""
    return (
        ParamSpec('control_rate_hz', DOUBLE, 'Hz', 'lockstep tick rate (/clock, odom, ...)',
                  low=0.0),
        ParamSpec('plant_dt_s', DOUBLE, 's', 'RK4 step of the truth; divides the control period',
                  low=0.0),
        ParamSpec('duration_s', DOUBLE, 's', 'scenario length', low=0.0),
    )


SCENARIO = ParamSpec('scenario', STRING, '', 'scenario name written into descriptions/metrics')
SEED = ParamSpec('seed', INTEGER, '', 'root seed of every random draw (wind, sensor noise)',
                 low=0, high=2 ** 63 - 1)
VEHICLE_KIND = ParamSpec('vehicle_kind', STRING, '', 'tilting rotors (vr_uav) or locked (quav)',
                         choices=('vr_uav', 'quav'))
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
# Set on every node by rclpy itself or by a QoS override file; never "unknown".
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')
ROS_PARAMETER_PREFIXES = ('qos_overrides.',)
# The recorder is not a RoleNode; its parameters (recorder_node) count as known graph-wide.
RECORDER_PARAMETERS = ('bag_path', 'drain_timeout_s', 'topics', 'chunk_size_bytes', 'nice')


def lower_thread_priority(nice):
    """Give the calling thread the nice value `nice`, or keep a higher one it already has.

    Linux nice values are per thread: threads started before (the DDS participant's) keep
    theirs. Raising a nice value needs no privilege; lowering one would.
    """
    thread = threading.get_native_id()
    if nice > os.getpriority(os.PRIO_PROCESS, thread):
        os.setpriority(os.PRIO_PROCESS, thread, nice)


def plain(value):
    """A parameter value as the flat dict holds it (lists for arrays, like params_file)."""
    if isinstance(value, (list, tuple, array)):
        return list(value)
    return value


def base_defaults(role):
    """{name: value} the package's base config gives node `role`."""
    return node_parameters(read_params_files([config_dir() / 'vr_uav.yaml']), role)


def declare_parameters(node, role, specs):
    """Declare `specs` on `node`; return the flat dict of every set parameter (+ use_sim_time).

    Raises ControlError with one sentence naming the parameter and its limit when an override
    has the wrong type, is out of range or is not one of the allowed strings.
    """
    _refuse_unknown(node, role, specs)
    defaults = base_defaults(role)
    params = {'use_sim_time': node.get_parameter('use_sim_time').value}
    for spec in specs:
        value = _declare(node, spec, defaults.get(spec.name, spec.default))
        if value is not None:
            params[spec.name] = value
    return params


def graph_parameter_names():
    """Every parameter name some node of the graph declares (the six nodes' SPECS)."""
    # Imported here, not at the top: these modules import this one.
    from vr_uav_control import allocator_node, arcfc_node, setpoint_node
    from vr_uav_sim import plant_node, wind_node
    return {spec.name for module in (allocator_node, arcfc_node, setpoint_node, plant_node,
                                     wind_node) for spec in module.SPECS} | {
        *RECORDER_PARAMETERS, *ROS_PARAMETERS}


def _refuse_unknown(node, role, specs):
    """ControlError naming an override (-p or --params-file) that no vr_uav node declares.

    Files may set `/**` values for other nodes, so only a name unknown to the whole graph is
    refused: a misspelt gain would otherwise be ignored silently and the default flown.
    """
    # rclpy keeps the overrides of the command line and params files here; no public getter.
    given = set(node._parameter_overrides)
    known = {spec.name for spec in specs}
    unknown = sorted(name for name in given - known
                     if not name.startswith(ROS_PARAMETER_PREFIXES))
    if not unknown:
        return
    graph = graph_parameter_names()
    strays = [name for name in unknown if name not in graph]
    if strays:
        close = difflib.get_close_matches(strays[0], sorted(graph), n=1)
        hint = f'; did you mean {close[0]}?' if close else ''
        raise ControlError(f'unknown parameter {strays[0]} given to node {role}: no vr_uav node '
                           f'declares it{hint}')


def _declare(node, spec, default):
    if default is not None and Parameter.Type.from_parameter_value(default) != spec.type:
        raise ControlError(f'{spec.name} in the base config {config_dir() / "vr_uav.yaml"} '
                           f'must be {_TYPE_WORDS[spec.type]} (got {default!r})')
    try:
        value = plain(node.declare_parameter(
            spec.name, spec.type if default is None else default, spec.descriptor()).value)
    except InvalidParameterTypeException as error:
        got = re.search(r"to '(.*)' of type '(\w+)'", str(error))
        detail = f' (got {got.group(1)}, {got.group(2).lower()})' if got else ''
        raise ControlError(f'{spec.name} must be {_TYPE_WORDS[spec.type]}{detail}') from None
    except InvalidParameterValueException as error:
        raise ControlError(_range_sentence(spec, str(error))) from None
    if spec.choices and value is not None and value not in spec.choices:
        raise ControlError(f'{spec.name} must be one of {", ".join(spec.choices)} '
                           f'(got {value!r})')
    return value


def _range_sentence(spec, message):
    got = re.search(r'value \((.*)\) for parameter', message)
    value = got.group(1) if got else '?'
    finite = '' if value.lstrip('-') not in ('nan', 'inf') else 'a finite number '
    return f'{spec.name} must be {finite}{spec.limit()} (got {value})'


def publish_description(node, role, params):
    """Publish description(role, params) once, latched; keep the returned publisher alive."""
    publisher = node.create_publisher(String, topics.DESCRIPTION, topics.DESCRIPTION_QOS)
    publisher.publish(conv.description_to_msg(description(role, params)))
    return publisher


class Diagnostics:
    """One DiagnosticStatus per report on /diagnostics, named e.g. 'setpoint: goal'."""

    OK = DiagnosticStatus.OK
    WARN = DiagnosticStatus.WARN
    ERROR = DiagnosticStatus.ERROR

    def __init__(self, node, name):
        self._node = node
        self._name = name
        self._publisher = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                topics.qos_for(topics.DIAGNOSTICS))

    def report(self, level, message):
        """Publish `message` at `level` (OK, WARN, ERROR), stamped with the node's sim time."""
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name=self._name, message=message,
            hardware_id=self._node.get_namespace())])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(msg)

    def flush(self, timeout):
        """Wait (rclpy Duration) until every reader acknowledged what was published: for a
        node about to exit, whose writer could not resend a lost status."""
        return self._publisher.wait_for_all_acked(timeout)


def missing_endpoints(node, with_recorder):
    """What the lockstep graph still lacks, seen from `node`: a list of short phrases.

    Namespaced topics are checked with count_publishers / count_subscribers (expected: the
    roles of LOCKSTEP_TOPICS, plus the recorder); /clock by node name, because every node
    with use_sim_time subscribes it too (RoleNode.follow_sim_clock) and makes its count useless.
    """
    namespace = node.get_namespace()
    missing = []
    for topic, publisher, subscribers in LOCKSTEP_TOPICS:
        roles = subscribers + ((RECORDER,) if with_recorder else ())
        if topic == topics.CLOCK:
            missing += [f'{role} subscribed to {topic}' for role in roles
                        if not _subscribes(node, role, namespace, topic)]
            continue
        name = topics.full_name(namespace, topic)
        if node.count_publishers(name) < 1:
            missing.append(f'{publisher} publishing {name}')
        if node.count_subscribers(name) < len(roles):
            missing.append(f'{len(roles)} subscribers of {name} ({", ".join(roles)})')
    return missing


def _subscribes(node, role, namespace, topic):
    try:
        found = node.get_subscriber_names_and_types_by_node(role, namespace)
    except NodeNameNonExistentError:
        return False
    return any(name == topic for name, _ in found)


def expected_readers(topic, with_recorder):
    """How many subscriptions a lockstep `topic` (relative name) has in the graph."""
    subscribers = next(roles for name, _, roles in LOCKSTEP_TOPICS if name == topic)
    return len(subscribers) + (1 if with_recorder else 0)


class RoleNode(Node):
    """A node of the graph named after its role; `configure()` builds it, `spin()` runs it.

    Output gate: a producer holds its first lockstep output until each of its publishers has
    matched the readers the graph expects (`expected_readers`, the recorder too when
    `wait_for_recorder`). The plant sees only its own matches, and a volatile reader (the
    recorder's) that matches a writer late misses what came before; once matched, a reliable
    writer delivers everything. Held work runs when the gate opens; lockstep waits for it.
    """

    ROLE = ''

    def __init__(self):
        super().__init__(self.ROLE)
        self.exit_code = 0
        self.outputs_matched = False
        self._clock_subscription = None

    def subscribe_clock(self, callback):
        """callback(stamp_ns) for every /clock (reliable, as the lockstep topics). With
        use_sim_time, the same subscription also drives the node's clock (follow_sim_clock)."""
        self._drive_sim_clock(LOCKSTEP_QOS, callback)

    def follow_sim_clock(self):
        """With use_sim_time, take /clock raw instead of through rclpy's TimeSource.

        rclpy's TimeSource takes every /clock as a typed message (measured ~0.1 ms of CPU per
        tick and node, at the moment every node of the graph wakes for the same /clock); a raw
        subscription setting the same ROS time override does the same for a fraction. Nodes
        that trigger on /clock (subscribe_clock) share that one subscription. run() calls this
        after configure().
        """
        if self._clock_subscription is None:
            self._drive_sim_clock(SIM_CLOCK_QOS, None)

    def _drive_sim_clock(self, qos, callback):
        sim_time = self.get_parameter('use_sim_time').value
        if sim_time:
            # rclpy.node.Node has no public getter for its TimeSource or its subscription.
            source = self._time_source
            if source._clock_sub is not None:
                self.destroy_subscription(source._clock_sub)
                source._clock_sub = None
        clock = self.get_clock()

        def on_clock(data):
            stamp_ns = cdr.decode_clock(data)
            if sim_time:
                clock.set_ros_time_override(Time(nanoseconds=stamp_ns,
                                                 clock_type=ClockType.ROS_TIME))
            if callback is not None:
                callback(stamp_ns)

        if sim_time or callback is not None:
            self._clock_subscription = self.create_subscription(
                ClockMsg, topics.CLOCK, on_clock, qos, raw=True)

    def gate_outputs(self, publishers, with_recorder, on_open):
        """Open the output gate once publishers {relative topic: Publisher} have matched their
        expected readers, then call on_open(); polled on the wall clock until then."""
        self._gated = [(publisher, expected_readers(topic, with_recorder))
                       for topic, publisher in publishers.items()]
        self._on_open = on_open
        self._gate_timer = self.wall_timer(GATE_POLL_S, self._poll_outputs)

    def _poll_outputs(self):
        if all(publisher.get_subscription_count() >= count for publisher, count in self._gated):
            self._gate_timer.cancel()
            self.outputs_matched = True
            self._on_open()

    def wall_timer(self, period_s, callback):
        """A timer on the steady wall clock (watchdogs, gates, pacing), not on sim time."""
        return self.create_timer(period_s, callback,
                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    def configure(self):
        raise NotImplementedError

    def spin(self, until=None):
        """Process callbacks until shutdown, or until the Future `until` is done.

        rclpy's EventsExecutor (a C++ event queue) costs a third of the CPU per callback of
        the Python SingleThreadedExecutor here (270 vs 840 us per message in a two-process
        ping-pong), which the lockstep graph's speed needs. Its spin() without a timeout
        busy-waits in rclpy 7.1 and does not see SIGINT, so it is driven in 0.1 s slices.
        """
        until = until if until is not None else Future()
        executor = EventsExecutor(context=self.context)
        executor.add_node(self)
        try:
            while self.context.ok() and not until.done():
                executor.spin_until_future_complete(until, timeout_sec=SPIN_SLICE_S)
        except RuntimeError:
            # SIGINT shuts the context down under a running slice, and the EventsExecutor
            # may then fail to hand a callback its argument; that is the end, not an error.
            if self.context.ok():
                raise
        finally:
            executor.shutdown()


def params_file_problem(argv):
    """One sentence if a --params-file of `argv` cannot be read or is not YAML, else None.

    Checked before rclpy.init, whose parser answers a YAML error with a C-level message and
    an rcl log line but no line number.
    """
    files = [argv[index + 1] for index, word in enumerate(argv[:-1]) if word == '--params-file']
    for path in files:
        try:
            yaml.safe_load(Path(path).read_text(encoding='utf-8'))
        except OSError as problem:
            return f'--params-file {path} cannot be read ({problem.strerror})'
        except yaml.YAMLError as problem:
            mark = getattr(problem, 'problem_mark', None)
            where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            what = getattr(problem, 'problem', None) or str(problem)
            context, start = (getattr(problem, name, None) for name in ('context',
                                                                         'context_mark'))
            if context and start:
                what += f' ({context} that started at line {start.line + 1})'
            return f'--params-file {path} is not valid YAML{where}: {what}'
    return None


def run(node_class, args=None):
    """The Jazzy main(): 0 when done, node.exit_code if it set one, 2 for a bad config.

    `node_class()` only creates the rclpy node; `configure()` declares parameters and builds
    the cores, so a ValueError there (ControlError, SimError) is a bad config: one sentence
    on the log, no traceback. `spin()` returns when the node is done.
    """
    problem = params_file_problem(sys.argv if args is None else args)
    if problem is not None:
        print(problem, file=sys.stderr)
        return 2
    rclpy.init(args=args)
    node = node_class()
    exit_code = 2
    try:
        if _configure(node):
            node.follow_sim_clock()
            lower_thread_priority(node.params['nice'])  # after the DDS threads start
            node.spin()
            exit_code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        exit_code = 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return exit_code


def _configure(node):
    try:
        node.configure()
    except ValueError as error:
        node.get_logger().fatal(str(error))
        return False
    return True
