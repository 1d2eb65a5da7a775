"""Node plumbing shared by the vr_uav nodes: the RoleNode base (output gate, raw /clock,
guarded raw subscriptions, sliced EventsExecutor spin), Diagnostics, the lockstep graph's
expected endpoints, the description publisher and the Jazzy main(). It knows no physics.
"""
import os
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node, NodeNameNonExistentError
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String

from vr_uav_msgs_py import cdr, rclpy_private, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.ros_params import params_file_problem
from vr_uav_msgs_py.roster import RECORDER
from vr_uav_msgs_py.wire_guard import WireGuard

# Lockstep publishers and their subscribers in this graph are transient local: a reader that
# matches after a writer's first messages (discovery is not symmetric) still gets them, so no
# tick is lost at start-up. Reliable, depth and history are topics.LOCKSTEP_QOS's.
LOCKSTEP_QOS = QoSProfile(history=topics.LOCKSTEP_QOS.history, depth=topics.LOCKSTEP_QOS.depth,
                          reliability=topics.LOCKSTEP_QOS.reliability,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# What a node that only needs the sim time takes /clock with: rclpy's TimeSource profile.
SIM_CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
GATE_POLL_S = 0.02     # wall-clock poll of the output gate, s
SPIN_SLICE_S = 0.1     # wall time of one executor slice (shutdown is seen this often), s


def lower_thread_priority(nice):
    """Give the calling thread the nice value `nice`, or keep a higher one it already has.

    Linux nice values are per thread: threads started before (the DDS participant's) keep
    theirs. Raising a nice value needs no privilege; lowering one would.
    """
    thread = threading.get_native_id()
    if nice > os.getpriority(os.PRIO_PROCESS, thread):
        os.setpriority(os.PRIO_PROCESS, thread, nice)


def publish_description(node, role, params):
    """Publish the node's description (role, resolved parameters) once, latched; keep the
    returned publisher alive."""
    publisher = node.create_publisher(String, topics.DESCRIPTION, topics.DESCRIPTION_QOS)
    publisher.publish(conv.description_to_msg(conv.description(role, params)))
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
    for topic, publisher, subscribers in topics.LOCKSTEP_TOPICS:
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
    subscribers = next(roles for name, _, roles in topics.LOCKSTEP_TOPICS if name == topic)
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
        self._wire_diagnostics = None
        self.wire = WireGuard(self._say_dropped)

    def _say_dropped(self, sentence):
        if self._wire_diagnostics is None:
            self._wire_diagnostics = Diagnostics(self, f'{self.ROLE}: wire')
        self.get_logger().warning(sentence)
        self._wire_diagnostics.report(Diagnostics.WARN, sentence)

    def subscribe_raw(self, msg_class, topic, decode, on_message, qos=LOCKSTEP_QOS):
        """Subscribe `topic` raw; on_message(*decode(bytes)) for each message that decodes.

        A message that does not (decode raises ValueError) is dropped, counted and said
        (WireGuard): any node on the domain can publish anything here.
        """
        return self.create_subscription(msg_class, topic,
                                        self.wire.guard(topic, decode, on_message), qos,
                                        raw=True)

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
            rclpy_private.drop_time_source_subscription(self)
        clock = self.get_clock()

        def on_clock(stamp_ns):
            if sim_time:
                clock.set_ros_time_override(Time(nanoseconds=stamp_ns,
                                                 clock_type=ClockType.ROS_TIME))
            if callback is not None:
                callback(stamp_ns)

        if sim_time or callback is not None:
            self._clock_subscription = self.subscribe_raw(
                ClockMsg, topics.CLOCK, lambda data: (cdr.decode_clock(data),), on_clock, qos)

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
        executor = rclpy_private.events_executor(self.context)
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


def run(node_class, args=None):
    """The Jazzy main(): 0 when done, node.exit_code if it set one, 2 for a bad config.

    `node_class()` only creates the rclpy node; `configure()` declares parameters and builds
    the cores, so a ValueError there (every package's error type is one) is a bad config: one
    sentence on the log, no traceback. `spin()` returns when the node is done.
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
