"""Node plumbing shared by the vr_uav nodes: the RoleNode base (output gate, raw /clock,
guarded raw subscriptions, sliced EventsExecutor spin), Diagnostics, the lockstep graph's
expected endpoints, the description publisher and the Jazzy main(). It knows no physics.
"""
import faulthandler
import os
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node, NodeNameNonExistentError
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String

from vr_uav_msgs_py import cdr, rclpy_private, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.parameters import ROLE_SPECS
from vr_uav_msgs_py.params_file import description
from vr_uav_msgs_py.ros_params import (
    command_line_arguments,
    params_file_problem,
    refuse_stray_rules,
    ros_arguments_sentence,
)
from vr_uav_msgs_py.roster import RECORDER
from vr_uav_msgs_py.topics import expected_readers
from vr_uav_msgs_py.wire_guard import WireGuard, WriterWatch

# Lockstep publishers and their subscribers in this graph are transient local: a reader that
# matches after a writer's first messages (discovery is not symmetric) still gets them, so no
# tick is lost at start-up. Reliable, depth and history are topics.LOCKSTEP_QOS's.
LOCKSTEP_QOS = QoSProfile(history=topics.LOCKSTEP_QOS.history, depth=topics.LOCKSTEP_QOS.depth,
                          reliability=topics.LOCKSTEP_QOS.reliability,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# What a node that only needs the sim time takes /clock with: rclpy's TimeSource profile.
SIM_CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
GATE_POLL_S = 0.02     # wall-clock poll of the output gate (RoleNode.once), s
SPIN_SLICE_S = 0.1     # wall time of one executor slice (shutdown is seen this often), s
# A teardown (destroy_node, context shutdown, exit) still running this long (wall) prints
# every thread's stack and ends the process with exit code 1 (teardown_deadline), s.
TEARDOWN_DEADLINE_S = 20.0
# A stopping node waits at most this long (wall) for its readers to acknowledge its last
# messages before it destroys its writers (flush_publishers), s.
FLUSH_TIMEOUT_S = 2.0
WRITER_CHECK_S = 1.0   # wall time between two looks for foreign writers, s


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

    def report(self, level, message, stamp_ns=None):
        """Publish `message` at `level` (OK, WARN, ERROR), stamped stamp_ns (ns of sim time) or,
        when None, with the node's sim time now."""
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name=self._name, message=message,
            hardware_id=self._node.get_namespace())])
        msg.header.stamp = (self._node.get_clock().now().to_msg() if stamp_ns is None
                            else conv.stamp_to_msg(stamp_ns))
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


class RoleNode(Node):
    """A node of the graph named after its role; `configure()` builds it, `spin()` runs it.

    Output gate: a producer holds its first lockstep output until each of its publishers has
    matched the readers the graph expects (`topics.expected_readers`, the recorder too when
    `wait_for_recorder`). The plant sees only its own matches. A writer counts a reader on the
    writer's side only, which the recorder's volatile readers need on their own side too: the
    plant waits for recorder/ready before tick 0 (recorder_node's docstring). Held work runs
    when the gate opens; lockstep waits for it.
    """

    ROLE = ''

    def __init__(self, argv=None):
        """argv: the process's command line (run() passes it); its `-p` rules are given to
        the node again as its own arguments, so that they outrank every params file
        (ros_params.command_line_arguments). None: the params files and `-p` resolve by rcl's
        rules alone."""
        super().__init__(self.ROLE, cli_args=command_line_arguments(argv or []))
        self.argv = list(argv or [])
        self.exit_code = 0
        self.outputs_matched = False
        self._clock_subscription = None
        # Created now, not at the first drop: a volatile /diagnostics reader matches a new
        # writer only after discovery, and would miss a status published at once.
        self._wire_diagnostics = Diagnostics(self, f'{self.ROLE}: wire')
        self.wire = WireGuard(self._say_dropped)
        self.writers = WriterWatch(self.count_publishers, self._publishers_info,
                                   self._say_foreign_writer, self._say_writer_gone)
        self._writer_timer = None

    # One method per level, not one shared `_say(log_level, ...)`: rclpy ties each logging
    # call site (file, line, instruction) to the severity of its first call and raises
    # ValueError ('Logger severity cannot be changed between calls') at another one.
    def _say_dropped(self, sentence):
        self.get_logger().warning(sentence)
        self._wire_diagnostics.report(Diagnostics.WARN, sentence)

    def _say_foreign_writer(self, sentence):
        self.get_logger().error(sentence)
        self._wire_diagnostics.report(Diagnostics.ERROR, sentence)

    def _say_writer_gone(self, sentence):
        self.get_logger().info(sentence)
        self._wire_diagnostics.report(Diagnostics.OK, sentence)

    def _publishers_info(self, topic):
        return [(info.endpoint_gid, info.node_namespace, info.node_name)
                for info in self.get_publishers_info_by_topic(topic)]

    def subscribe_raw(self, msg_class, topic, decode, on_message, qos=LOCKSTEP_QOS):
        """Subscribe `topic` raw; on_message(*decode(bytes)) for each message that decodes.

        A message that does not (decode raises ValueError, or rclpy's deserializer fails) is
        dropped, counted and said (WireGuard): any node on the domain can publish anything
        here. A lockstep topic is also watched for writers other than the graph's node of
        its role (WriterWatch, every WRITER_CHECK_S of wall time): rclpy gives a node no
        writer per message, so a foreign message that decodes reaches on_message; the
        nodes' stamp books drop the stale, ahead-of-tick and duplicate ones.
        """
        writer = topics.lockstep_writer(topic)
        if writer is not None:
            self.writers.watch(topics.full_name(self.get_namespace(), topic),
                               self.get_namespace(), writer)
            if self._writer_timer is None:
                self._writer_timer = self.wall_timer(WRITER_CHECK_S, self.writers.check)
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
        expected readers, then call on_open()."""
        gated = [(publisher, expected_readers(topic, with_recorder))
                 for topic, publisher in publishers.items()]

        def opened():
            self.outputs_matched = True
            on_open()

        self.once(lambda: all(publisher.get_subscription_count() >= count
                              for publisher, count in gated), opened)

    def once(self, condition, then):
        """Call then() once condition() holds, polled every GATE_POLL_S on the wall clock."""
        def poll():
            if condition():
                timer.cancel()
                then()

        timer = self.wall_timer(GATE_POLL_S, poll)

    def wall_timer(self, period_s, callback):
        """A timer on the steady wall clock (watchdogs, gates, pacing), not on sim time."""
        return self.create_timer(period_s, callback,
                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    def configure(self):
        raise NotImplementedError

    def spin(self, until=None):
        """Process callbacks until the Future `until` is done, a stop signal came (STOP) or
        the context was shut down elsewhere; then cancel the timers and shut the executor
        down, so that no callback runs any more (run() then destroys the node, then the
        context: nothing can publish on an invalid context).

        rclpy's EventsExecutor (a C++ event queue) costs a third of the CPU per callback of
        the Python SingleThreadedExecutor here (270 vs 840 us per message in a two-process
        ping-pong), which the lockstep graph's speed needs. Its spin() without a timeout
        busy-waits in rclpy 7.1, and a signal does not end a slice (STOP's handler runs at the
        next callback or when the slice ends), so it is driven in SPIN_SLICE_S slices and
        STOP is looked at between them.
        """
        until = until if until is not None else Future()
        executor = rclpy_private.events_executor(self.context)
        executor.add_node(self)
        try:
            while self.context.ok() and not until.done() and not STOP.requested:
                executor.spin_until_future_complete(until, timeout_sec=SPIN_SLICE_S)
        except RuntimeError:
            # A context shut down elsewhere (not by a signal: run() keeps it valid to the
            # end) under a running slice; the EventsExecutor may then fail to hand a callback
            # its argument. That is the end, not an error.
            if self.context.ok():
                raise
        finally:
            for timer in self.timers:
                timer.cancel()
            executor.shutdown()     # waits for a running callback; unhooks every entity
        if STOP.requested:
            self.get_logger().info(f'stopping on {STOP.first.name}')


class StopSignals:
    """SIGINT and SIGTERM as a stop request that the main thread carries out in order.

    rclpy's own handlers shut the context down from their signal thread while callbacks
    still run (a publish then fails: "publisher's context is invalid", a FATAL callback
    exception), and raise KeyboardInterrupt in the main thread wherever it is, also inside
    the EventsExecutor's or destroy_node's teardown (a second SIGINT there aborted the
    process: "terminate called ... Attempt to remove nonexistent callback"). This handler
    only records: the first signal requests the stop (RoleNode.spin ends, run() tears down);
    later ones are ignored (`ros2 run` under `timeout -s INT` delivers two: the process
    group's and the forwarded one), during the teardown too, and after it (`ignore`) up to
    the end of the interpreter's exit.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.first = None   # signal.Signals of the first stop signal; None before

    def install(self):
        """Take SIGINT and SIGTERM (main thread only, before rclpy.init); returns self."""
        for signum in self.SIGNALS:
            signal.signal(signum, self._on_signal)
        return self

    def ignore(self):
        """Ignore SIGINT and SIGTERM from now on: for a process that is ending. Python's
        finalization resets a handler function to the default action (a late signal would
        then kill the process: exit -2), but leaves SIG_IGN in place."""
        for signum in self.SIGNALS:
            signal.signal(signum, signal.SIG_IGN)

    @property
    def requested(self):
        return self.first is not None

    def _on_signal(self, signum, frame):
        if self.first is None:
            self.first = signal.Signals(signum)


# The process's stop request (signal handlers are per process); run() installs it.
STOP = StopSignals()


def teardown_deadline(seconds=TEARDOWN_DEADLINE_S):
    """Bound the rest of the process (destroy_node, context shutdown, exit) to `seconds` of
    wall time: past it, every thread's Python stack goes to stderr after faulthandler's
    'Timeout (h:mm:ss)!' line, and the process exits with code 1. Call it once the node's
    work is done (its outputs closed), so that nothing recorded can be lost.

    rclpy's Node.destroy_node can hang in rmw_fastrtps' teardown of the DDS participant (seen
    3 times in thousands of stops: doc/limitations.md), and it holds the GIL there, so
    no Python thread could end the wait; faulthandler's watchdog is a C thread.
    """
    faulthandler.dump_traceback_later(seconds, exit=True)


def run(node_class, args=None):
    """The Jazzy main(): 0 when done or stopped by SIGINT/SIGTERM, node.exit_code if it set
    one, 2 for a bad config.

    `node_class()` only creates the rclpy node; `configure()` declares parameters and builds
    the cores, so a ValueError there (every package's error type is one) is a bad config: one
    sentence on the log, no traceback. The node gets the command line, so its `-p` values
    outrank every params file; a `-p` that could not take effect is a bad config too
    (ros_params.refuse_stray_rules). `spin()` returns when the node is done or a stop
    signal came (STOP; rclpy installs no handler of its own); then, in this thread and in
    this order, the node is destroyed and the context shut down.
    """
    argv = sys.argv if args is None else args
    problem = params_file_problem(argv)
    if problem is not None:
        print(problem, file=sys.stderr)
        return 2
    STOP.install()  # from here on, for the rest of the process
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_private.RCLError as error:
        print(ros_arguments_sentence(error), file=sys.stderr)
        return 2
    node = None
    exit_code = 2
    try:
        node = node_class(argv)
        if _configure(node):
            node.follow_sim_clock()
            lower_thread_priority(node.params['nice'])  # after the DDS threads start
            node.spin()
            exit_code = node.exit_code
    except ExternalShutdownException:
        exit_code = 0
    finally:
        teardown_deadline()
        if node is not None:
            flush_publishers(node, FLUSH_TIMEOUT_S)
            node.destroy_node()
        rclpy.try_shutdown()
        STOP.ignore()
    return exit_code


def flush_publishers(node, timeout_s):
    """Wait, at most timeout_s of wall time in all, until every reader has acknowledged what
    the node's reliable writers sent. A node stopped right after its last message (the graph's
    end: the bring-up stops the producers once the plant finishes) would otherwise take a
    sample the recorder has not received yet down with its writer, which can no longer resend
    it: the bag then missed the last tick's message of a topic under load."""
    deadline = time.monotonic() + timeout_s
    try:
        for publisher in list(node.publishers):
            left_s = deadline - time.monotonic()
            if left_s <= 0.0:
                return
            publisher.wait_for_all_acked(Duration(nanoseconds=int(left_s * 1e9)))
    except Exception:   # noqa: BLE001 - a context already shut down: nothing left to flush
        return


def _configure(node):
    try:
        declared = {spec.name for spec in ROLE_SPECS.get(node.ROLE, ())}
        refuse_stray_rules(node, node.ROLE, declared, node.argv)
        node.configure()
    except ValueError as error:
        node.get_logger().fatal(str(error))
        return False
    return True
