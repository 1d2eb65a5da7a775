"""recorder: every vr_uav topic, bytes exactly as rmw serialized them, into a rosbag2 MCAP bag.

Subscriptions are raw (no deserialization) with the publishers' reliability and durability
(transient local for `description`) and a reader history of RECORDER_DEPTH, deeper than the
publishers' 1000: a recorder that falls behind a fast lockstep graph buffers the backlog
instead of dropping the oldest messages. No executor dispatches them: the record loop waits
on one wait set and takes every queued message at each wake-up, at most one wake-up per
BATCH_S (a Python callback per message cost ~0.2 ms of CPU, a core the lockstep chain needed);
the executor only serves the node's parameter services, every POLL_S. `nice` (default 0) can
lower that loop's thread alone (the DDS threads keep the process's priority): at 19 it yields
the cores to the lockstep chain (graph p99 2.93 vs 3.97 ms over 8 interleaved pairs), but
under CPU load from other processes it was starved long enough to end its drain with
messages still in flight (test_recorder's SIGINT/SIGTERM test lost the tail in 3 of 4 runs
beside two busy loops, 0 of 3 at nice 0). So it is off by default.

Loss is never silent: a gap in a lockstep topic's publication sequence numbers is said
(ERROR, log and /diagnostics 'recorder: messages'), a second writer too (WARN, naming the
topic's publishers), and the closing lines give the totals per topic and writer stream: the
rules are in vr_uav_msgs_py.recorder_streams.

Ready: matching is not symmetric, and a volatile reader that a writer already counts as
matched drops what it is sent until it has matched that writer on its own side (a graph bag
once lacked reference t_0: the producers' output gates had counted this reader). So while each
recorded lockstep topic's reader has matched a writer (its own side, get_publisher_count),
the record loop publishes an std_msgs/Empty on `recorder/ready` every POLL_S; with
`wait_for_recorder` the plant holds tick 0 until it hears one.

Log time = sim time, and each topic's message class and subscription QoS: the rules are in
vr_uav_msgs_py.recording (a stamped message at its own stamp, a header-less one at the newest
clock published before it).

Shutdown: SIGINT and SIGTERM only flag a stop (rclpy's own handlers would shut the context
down, leaving nothing to drain with). The recorder then keeps taking until nothing has come
for `drain_timeout_s`, or until it takes a message published more than `drain_timeout_s`
after the stop (the backlog is written; what follows is new traffic), or until a second
signal. Then it closes the bag (MCAP summary and footer, metadata.yaml) exactly once, also
after an error or an external shutdown, and logs the counts per topic.

A SIGKILL cannot be caught: the .mcap then holds every chunk completed so far (each one is
written through to the file as it fills, `chunk_size_bytes`), but no summary, footer or
metadata.yaml. `vr_uav_bag_recover BAG_DIR OUT_DIR` rebuilds a bag from those chunks.
"""
from contextlib import ExitStack
import functools
from pathlib import Path
import sys
import time

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from vr_uav_msgs_py import rclpy_private, recorder_streams, topics
from vr_uav_msgs_py.bag import NS_PER_S, BagWriter
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.parameters import RECORDER_PARAMETERS
from vr_uav_msgs_py.recorder_streams import Channel, StreamAccounts, loss_line, shared_streams
from vr_uav_msgs_py.recording import (
    STAMP_OFFSET,
    HeaderlessClock,
    companion_topic,
    header_stamp_ns,
    is_lockstep,
    is_stamped,
    stamp_offset,
    subscription_qos,
    topic_class,
)
from vr_uav_msgs_py.ros_node import (
    Diagnostics,
    StopSignals,
    lower_thread_priority,
    publish_description,
    teardown_deadline,
)
from vr_uav_msgs_py.ros_params import (
    command_line_arguments,
    refuse_stray_rules,
    ros_arguments_sentence,
)
from vr_uav_msgs_py.wire_guard import writer_name

NODE_NAME = 'recorder'
MAX_DRAIN_S = 5.0  # s, upper limit of drain_timeout_s
CHUNK_SIZE_BYTES = 1 << 20  # bytes, default MCAP chunk size (a SIGKILL loses the open chunk)
CHUNK_SIZE_RANGE = IntegerRange(from_value=1 << 10, to_value=1 << 26, step=1)  # bytes
DEFAULT_NICE = 0  # nice value of the record loop's thread (see the `nice` parameter)
LOSS_STATUS = 'recorder: messages'  # /diagnostics name of a gap in a lockstep topic
POLL_S = 0.1  # s, how often the record loop looks at the stop request and serves services
# s, shortest time between two wake-ups of the record loop: it then takes every message that
# came meanwhile at once, instead of waking (and taking a core from the lockstep chain) for
# each of the graph's 11 messages per tick. Reader history holds what waits meanwhile.
BATCH_S = 0.005


def _descriptor(description, **limits):
    return ParameterDescriptor(description=description, read_only=True, **limits)


class StopRequest(StopSignals):
    """Counts SIGINT and SIGTERM: the first stops recording, a second cuts the drain short.

    Installed when created. wall_ns: system time (ns, the clock of DDS source timestamps) of
    the first signal.
    """

    def __init__(self):
        super().__init__()
        self.count = 0
        self.wall_ns = None
        self.install()

    def _on_signal(self, signum, frame):
        super()._on_signal(signum, frame)
        self.count += 1
        if self.wall_ns is None:
            self.wall_ns = time.time_ns()


class TakenByRecordLoop(CallbackGroup):
    """Callback group no executor serves: RecorderNode.record takes its messages itself."""

    def can_execute(self, entity):
        return False


class RecorderNode(Node):
    """Raw subscriptions to the recorded topics, written into one BagWriter."""

    def __init__(self, argv=None, context=None):
        """argv: the process's command line; its `-p` rules outrank every params file, as
        for the other nodes (ros_params.command_line_arguments). context: rclpy's default
        one unless given."""
        super().__init__(NODE_NAME, cli_args=command_line_arguments(argv or []),
                         context=context)
        refuse_stray_rules(self, NODE_NAME, RECORDER_PARAMETERS, argv or [])
        self._declare_parameters()
        self._writer = self._open_bag()
        self._headerless = HeaderlessClock()           # timed by /clock
        # companion topic -> HeaderlessClock of the recorded header-less topics it times
        self._companion_clocks = {companion: HeaderlessClock() for companion in map(
            companion_topic, self._topic_classes) if companion in self._topic_classes}
        self._latest_clock_ns = 0  # sim ns, for stamps of an unknown encapsulation
        self._published_ns = 0  # source timestamp (ns) of the last message taken
        self._diagnostics = Diagnostics(self, LOSS_STATUS)
        self._accounts = StreamAccounts(self._warn, self._error, self._publisher_names, POLL_S)
        self._record_loop_group = TakenByRecordLoop()
        self._raw_subscriptions = []
        self._stamp_offsets = {}    # topic -> byte offset of its stamp (recording.stamp_offset)
        self._channels = [self._subscribe(topic, msg_class)
                          for topic, msg_class in self._topic_classes.items()]
        self._lockstep = [subscription for channel, subscription in zip(
            self._channels, self._raw_subscriptions, strict=True) if channel.streams is not None]
        self._ready_pub = self.create_publisher(topics.RECORDER_READY_CLASS,
                                                topics.RECORDER_READY,
                                                topics.qos_for(topics.RECORDER_READY))
        self._closed = False
        self._description = publish_description(self, NODE_NAME, {
            name: self.get_parameter(name).value
            for name in (*RECORDER_PARAMETERS, 'use_sim_time')})

    def _declare_parameters(self):
        namespace = self.get_namespace()
        default_topics = [topics.full_name(namespace, name) for name in topics.TOPIC_CLASSES]
        bag_path = self._declare('bag_path', '', _descriptor(
            'folder of the rosbag2 MCAP bag to write (path); it must not exist yet'))
        listed = self._declare('topics', default_topics, _descriptor(
            'topics to record (names; relative ones resolve under the node namespace)'))
        self._drain_timeout_s = self._declare('drain_timeout_s', 0.5, _descriptor(
            'on shutdown, keep recording until no message arrived for this long (s)',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=MAX_DRAIN_S)]))
        self._nice = self._declare('nice', DEFAULT_NICE, _descriptor(
            'nice value of the thread that takes and writes the messages (its DDS threads keep '
            "the process's): 19 lets the lockstep chain have the cores first but can lose the "
            'tail of a bag on a loaded machine; 0 = unchanged',
            integer_range=[IntegerRange(from_value=0, to_value=19, step=1)]))
        self._chunk_size_bytes = self._declare('chunk_size_bytes', CHUNK_SIZE_BYTES, _descriptor(
            'MCAP chunk size (bytes): each chunk is on disk once it fills, so a SIGKILL loses '
            'at most the open one', integer_range=[CHUNK_SIZE_RANGE]))
        if not bag_path:
            raise MsgsError("parameter 'bag_path' is empty; give the bag folder to write, e.g. "
                            '--ros-args -p bag_path:=runs/flight1')
        if not listed:
            raise MsgsError("parameter 'topics' is empty; list at least one topic to record")
        self._bag_path = Path(bag_path).expanduser()
        # Checked before the bag folder is created, so a bad list leaves nothing behind.
        resolved = dict.fromkeys(topics.full_name(namespace, topic) for topic in listed)
        self._topic_classes = {topic: topic_class(topic) for topic in resolved}

    def _declare(self, name, default, descriptor):
        """Value of a declared parameter; MsgsError naming it if rclpy rejects the override."""
        try:
            return self.declare_parameter(name, default, descriptor).value
        except ParameterException as err:
            raise MsgsError(f"parameter '{name}' is invalid ({err})") from None

    def _open_bag(self):
        try:
            return BagWriter(self._bag_path, chunk_size=self._chunk_size_bytes)
        except OSError as err:
            raise MsgsError(f'bag folder {self._bag_path} cannot be created '
                            f'({err.strerror})') from None

    def _subscribe(self, topic, msg_class):
        self._writer.add_topic(topic, topics.type_name(msg_class))
        channel = Channel(topic, is_lockstep(topic))
        if msg_class is Clock:
            callback = self._on_clock
        elif is_stamped(msg_class):
            self._stamp_offsets[topic] = stamp_offset(msg_class)
            callback = self._on_stamped
            if topic in self._companion_clocks:
                callback = functools.partial(self._on_companion,
                                             self._companion_clocks[topic])
        else:
            clock = self._companion_clocks.get(companion_topic(topic), self._headerless)
            callback = functools.partial(self._on_headerless, clock)
        self._raw_subscriptions.append(self.create_subscription(
            msg_class, topic, functools.partial(callback, channel), subscription_qos(topic),
            callback_group=self._record_loop_group, raw=True))
        return channel

    def _take(self, channel, info):
        """Book-keeping of one taken message: (its publication time (source timestamp, ns),
        its WriterStream or None on a topic without)."""
        self._published_ns = info['source_timestamp']
        if channel.streams is None:
            return self._published_ns, None
        return self._published_ns, self._accounts.take(
            channel, info['publication_sequence_number'])

    def _warn(self, sentence):
        self.get_logger().warning(sentence)
        if self.context.ok():
            self._diagnostics.report(Diagnostics.WARN, sentence)

    def _error(self, sentence):
        self.get_logger().error(sentence)
        self._diagnostics.report(Diagnostics.ERROR, sentence)

    def _publisher_names(self, topic):
        """Names of `topic`'s publishers (writer_name), None once the context is shut down."""
        if not self.context.ok():
            return None
        return [writer_name(info.node_namespace, info.node_name)
                for info in self.get_publishers_info_by_topic(topic)]

    def _write(self, channel, cdr, log_time_ns):
        self._writer.write(channel.topic, cdr, log_time_ns)
        channel.count += 1

    def _write_settled(self, settled):
        for (channel, cdr), log_time_ns in settled:
            self._write(channel, cdr, log_time_ns)

    def _stamp_ns(self, channel, cdr):
        stamp_ns = header_stamp_ns(cdr, self._stamp_offsets.get(channel.topic, STAMP_OFFSET))
        if stamp_ns is not None:
            return stamp_ns
        if not channel.warned:
            channel.warned = True
            self.get_logger().warning(
                f'{channel.topic}: CDR encapsulation {cdr[:2].hex()} is not plain CDR/XCDR2; '
                'its messages are logged at the latest clock')
        return self._latest_clock_ns

    def _on_stamped(self, channel, cdr, info):
        """Header (or Time) first: logged at its own stamp."""
        self._take(channel, info)
        self._write(channel, cdr, self._stamp_ns(channel, cdr))

    def _on_clock(self, channel, cdr, info):
        """A /clock: logged at its stamp; settles the header-less messages published before.

        Header-less messages whose companion topic has not delivered anything (no controller
        publishing wrench_cmd) are timed by /clock instead.
        """
        published_ns, writer = self._take(channel, info)
        self._latest_clock_ns = self._stamp_ns(channel, cdr)
        self._write(channel, cdr, self._latest_clock_ns)
        self._time_unpaced_by_clock()
        self._write_settled(self._headerless.add_clock(published_ns, self._latest_clock_ns,
                                                       writer))

    def _time_unpaced_by_clock(self):
        """Hand what waits for a companion that never delivered anything to /clock's timing."""
        for clock in self._companion_clocks.values():
            if not clock.paced:
                for item, published_ns in clock.take_waiting():
                    self._write_settled(self._headerless.add(item, published_ns))

    def _on_companion(self, clock, channel, cdr, info):
        """A stamped companion of header-less topics: logged at its stamp; settles the
        header-less messages its node published before it."""
        published_ns, writer = self._take(channel, info)
        stamp_ns = self._stamp_ns(channel, cdr)
        self._write(channel, cdr, stamp_ns)
        self._write_settled(clock.add_clock(published_ns, stamp_ns, writer))

    def _on_headerless(self, clock, channel, cdr, info):
        """No stamp: waits for the clock (or companion) that fixes its log time."""
        self._write_settled(clock.add((channel, cdr), self._take(channel, info)[0]))

    def _message_count(self):
        return sum(channel.count for channel in self._channels)

    def record(self, executor, stop):
        """Record until a stop is requested, then drain.

        The raw subscriptions are not served by `executor` (one Python dispatch per message
        costs ~0.2 ms here): one wait set takes every message that came since the last
        wake-up, at most one wake-up per BATCH_S. `executor` serves the node's parameter
        and type-description services every POLL_S.
        """
        with ExitStack() as handles:
            for subscription in self._raw_subscriptions:
                handles.enter_context(subscription.handle)
            wait_set = rclpy_private.wait_set(len(self._raw_subscriptions), self.context)
            served_s = time.monotonic()
            while not stop.count:
                self._take_ready(wait_set, POLL_S)
                if time.monotonic() - served_s >= POLL_S:
                    executor.spin_once(timeout_sec=0.0)
                    self._accounts.say_new_streams()
                    self._say_ready()
                    served_s = time.monotonic()
            self._drain(wait_set, stop)

    def _say_ready(self):
        """Publish recorder/ready while each recorded lockstep topic's reader has matched a
        writer on the reader's side (why: "Ready" in the module docstring)."""
        if all(subscription.get_publisher_count() >= 1 for subscription in self._lockstep):
            self._ready_pub.publish(topics.RECORDER_READY_CLASS())

    def _take_ready(self, wait_set, timeout_s, published_by_ns=None):
        """Wait up to timeout_s for a message, then take all that are queued; return how many.

        Stops after a message published later than `published_by_ns` (source timestamp).
        Then sleeps for what is left of BATCH_S since this wake-up.
        """
        woke_s = time.monotonic()
        wait_set.clear_entities()
        for subscription in self._raw_subscriptions:
            wait_set.add_subscription(subscription.handle)
        wait_set.wait(int(timeout_s * NS_PER_S))
        ready = wait_set.get_ready_entities('subscription')
        taken = 0
        for subscription in self._raw_subscriptions:
            if subscription.handle.pointer not in ready:
                continue
            while (message := rclpy_private.take_raw(subscription)) is not None:
                subscription.callback(*message)
                taken += 1
                if published_by_ns is not None and self._published_ns > published_by_ns:
                    return taken
        if taken:
            time.sleep(max(BATCH_S - (time.monotonic() - woke_s), 0.0))
        return taken

    def _drain(self, wait_set, stop):
        """Write the backlog and what is published within drain_timeout_s of the stop request.

        Ends when nothing came for drain_timeout_s, when the message just taken was published
        later than drain_timeout_s after the stop request, or at a second signal.
        """
        published_by_ns = stop.wall_ns + int(self._drain_timeout_s * NS_PER_S)
        quiet_since_s = time.monotonic()
        while stop.count < 2 and self._published_ns <= published_by_ns:
            if self._take_ready(wait_set, min(POLL_S, self._drain_timeout_s), published_by_ns):
                quiet_since_s = time.monotonic()
            elif time.monotonic() - quiet_since_s >= self._drain_timeout_s:
                return

    def close_bag(self):
        """Write what still waits for a clock, finish the bag, log the counts; runs once."""
        if self._closed:
            return
        self._closed = True
        self._accounts.say_new_streams(wait_s=recorder_streams.NAME_WAIT_S)
        self._time_unpaced_by_clock()
        for clock in (self._headerless, *self._companion_clocks.values()):
            self._write_settled(clock.flush())
        self._writer.close()
        counts = ', '.join(f'{channel.topic} {channel.count}' for channel in self._channels)
        self.get_logger().info(
            f'recorded {self._message_count()} messages into {self._bag_path}: {counts}'
            + shared_streams(self._channels))
        lost = loss_line(self._channels)
        if lost is not None:
            self.get_logger().error(lost)

    def lower_priority(self):
        """The record loop's thread at nice `nice` (the DDS threads keep theirs)."""
        lower_thread_priority(self._nice)


def main(args=None):
    """Record until SIGINT/SIGTERM; exit 0, or 2 with one sentence for a bad parameter."""
    argv = sys.argv if args is None else args
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_private.RCLError as error:
        print(ros_arguments_sentence(error), file=sys.stderr)
        return 2
    stop = StopRequest()
    executor = SingleThreadedExecutor()
    node = None
    try:
        node = RecorderNode(argv)
        node.lower_priority()    # after the DDS participant and its threads exist
        executor.add_node(node)
        node.record(executor, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except MsgsError as err:
        print(err, file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.close_bag()
        teardown_deadline()     # the bag is closed: what is left can only hang
        if node is not None:
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        # Python's shutdown resets handler functions to the default action, so a signal still
        # on its way (a forwarded copy, a third Ctrl-C) would end a clean exit with -2.
        stop.ignore()
    return 0


if __name__ == '__main__':
    sys.exit(main())
