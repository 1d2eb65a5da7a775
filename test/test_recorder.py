"""recorder_node: a real recorder process on real DDS, and the bag it closes on SIGINT/SIGTERM.

Each test runs on its own ROS_DOMAIN_ID, discovery kept on this host. After a handshake
(one acknowledged probe per writer), the test process publishes a lockstep-like sequence
unpaced; each bag must hold all of it, per topic in order, logged at sim time, readable by
our BagReader and by the independent `rosbags` library.
"""
import json
from pathlib import Path
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

from conftest import ask_parameters, thread_nice_values, wait_until
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import recorder_node, recorder_streams, topics
from vr_uav_msgs_py.bag import BagReader
from vr_uav_msgs_py.recording import (
    TAKEOVER_NS,
    HeaderlessClock,
    header_stamp_ns,
    is_stamped,
)
from vr_uav_msgs_py.ros_node import Diagnostics
from vr_uav_msgs_py.wire_guard import UNNAMED

CONFIG = Path(__file__).resolve().parents[1] / 'config'
NAMESPACE = '/vr_uav'
TICKS = 500
TICK_NS = 4_000_000  # 250 Hz
CLOCK = '/clock'
ODOM = '/vr_uav/odom'
JOINTS = '/vr_uav/actuator_state'
ETA = '/vr_uav/controller/eta_hat'
WRENCH = '/vr_uav/wrench_cmd'
DESCRIPTION = '/vr_uav/description'
OTHER_NODES = ('plant', 'controller', 'allocator')  # latched descriptions before recording
MATCH_TIMEOUT_S = 15.0
ACK_TIMEOUT = Duration(seconds=10)  # an acknowledgement may wait for a 3 s DDS heartbeat
PROBE_TEXT = 'handshake'
EXIT_TIMEOUT_S = 15.0
# Test side of `description`: latched like the graph's, deep enough to hold every string.
STRING_QOS = QoSProfile(depth=2 * TICKS, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp_ns(k):
    """Sim time of tick k; ticks start at 1 so that 0 means 'before the first clock'."""
    return (k + 1) * TICK_NS


def recorder_command(*ros_args):
    return [sys.executable, '-m', 'vr_uav_msgs_py.recorder_node', '--ros-args', *ros_args]


@pytest.fixture
def start_recorder(child_env):
    """Starts recorder processes in the test's domain; kills any still running at the end."""
    processes = []

    def start(bag_dir, *ros_args):
        process = subprocess.Popen(
            recorder_command('--params-file', str(CONFIG / 'vr_uav.yaml'),
                             '--params-file', str(CONFIG / 'scenarios' / 'paper_6_3.yaml'),
                             '-p', f'bag_path:={bag_dir}', '-r', f'__ns:={NAMESPACE}',
                             *ros_args),
            env=child_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        processes.append(process)
        return process

    yield start
    for process in processes:
        if process.poll() is None:
            process.kill()
            process.communicate()


class Source:
    """The test's publishers: lockstep topics as the graph offers them, plus descriptions."""

    def __init__(self, context):
        self.node = rclpy.create_node('recorder_test_source', namespace=NAMESPACE,
                                      context=context)
        lockstep = topics.LOCKSTEP_QOS
        self.clock = self.node.create_publisher(Clock, CLOCK, lockstep)
        self.odom = self.node.create_publisher(Odometry, ODOM, lockstep)
        self.joints = self.node.create_publisher(JointState, JOINTS, lockstep)
        self.eta = self.node.create_publisher(Float64, ETA, lockstep)
        self.strings = self.node.create_publisher(String, DESCRIPTION, STRING_QOS)
        self.described = [self.node.create_publisher(String, DESCRIPTION, topics.DESCRIPTION_QOS)
                          for _ in OTHER_NODES]
        for publisher, name in zip(self.described, OTHER_NODES, strict=True):
            publisher.publish(conv.description_to_msg({'node': name, 'parameters': {}}))

    def wait_matched(self, processes, extra=()):
        """Until every recorder subscribes to every topic (and to /clock for use_sim_time), and
        to the `extra` publishers of the test (created on the test's node or another one)."""
        per_recorder = [(self.clock, 2), (self.odom, 1), (self.joints, 1), (self.eta, 1),
                        (self.strings, 1)] + [(publisher, 1) for publisher in
                                              (*self.described, *extra)]
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while any(publisher.get_subscription_count() < count * len(processes)
                  for publisher, count in per_recorder):
            for process in processes:
                assert process.poll() is None, process.communicate()[1]
            assert time.monotonic() < deadline, 'the recorders did not subscribe in time'
            time.sleep(0.02)

    def handshake(self):
        """One probe per writer, acknowledged: then each recorder reader has matched it.

        A VOLATILE reader that matches a writer late skips what that writer sent before, so a
        probe may or may not be in the bag; whatever is published after it must be.
        """
        probe = np.full(4, -1.0)
        self.clock.publish(conv.clock_to_msg(0))
        self.odom.publish(conv.odom_to_msg(0, [-1, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0]))
        self.joints.publish(conv.actuators_to_msg(0, probe, probe, probe, probe))
        self.eta.publish(Float64(data=-1.0))
        self.strings.publish(String(data=PROBE_TEXT))
        for publisher in (self.clock, self.odom, self.joints, self.eta, self.strings):
            assert publisher.wait_for_all_acked(ACK_TIMEOUT), publisher.topic_name

    def publish_ticks(self):
        """TICKS ticks, unpaced: each Clock first, then stamped and header-less messages."""
        for k in range(TICKS):
            stamp = stamp_ns(k)
            rotor = np.full(4, float(k))
            self.clock.publish(conv.clock_to_msg(stamp))
            self.odom.publish(conv.odom_to_msg(stamp, [k, 0, 0], [1, 0, 0, 0], [0, 0, 0],
                                               [0, 0, 0]))
            self.joints.publish(conv.actuators_to_msg(stamp, rotor, rotor, rotor, rotor))
            self.eta.publish(Float64(data=float(k)))
            self.strings.publish(String(data=f'tick {k}'))

    def destroy(self):
        self.node.destroy_node()


def record(context, start_recorder, stops):
    """Recorders (bag folder -> signal) through the published sequence; stderr per bag.

    Each recorder is stopped at once after the last message: its drain must collect what is
    still in flight.
    """
    source = Source(context)
    try:
        processes = {bag_dir: start_recorder(bag_dir) for bag_dir in stops}
        source.wait_matched(list(processes.values()))
        source.handshake()
        source.publish_ticks()
        for bag_dir, process in processes.items():
            process.send_signal(stops[bag_dir])
        outputs = {bag_dir: process.communicate(timeout=EXIT_TIMEOUT_S)
                   for bag_dir, process in processes.items()}
    finally:
        source.destroy()
    for bag_dir, process in processes.items():
        assert process.returncode == 0, outputs[bag_dir][1]
    return {bag_dir: stderr for bag_dir, (_, stderr) in outputs.items()}


def split_descriptions(texts):
    """(the JSON documents, the test's other strings) of the description topic."""
    documents = [json.loads(text) for text in texts if text.startswith('{')]
    return documents, [text for text in texts if not text.startswith('{')]


def without_probe(entries, is_probe):
    """The published sequence of one topic: its handshake probe, if recorded, must come first."""
    assert not any(is_probe(entry) for entry in entries[1:])
    return entries[1:] if entries and is_probe(entries[0]) else entries


def check_our_reader(bag_dir):
    """Order and log times of every published message; the JSON descriptions found."""
    reader = BagReader(bag_dir)
    unused = set(reader.topics) - {CLOCK, ODOM, JOINTS, ETA, DESCRIPTION}
    assert {topic: reader.message_counts[topic] for topic in unused} == dict.fromkeys(unused, 0)
    received = {topic: [] for topic in reader.topics}
    for topic, log_time_ns, msg in reader.messages():
        received[topic].append((log_time_ns, msg))
    stamped = [(stamp_ns(k), stamp_ns(k), k) for k in range(TICKS)]  # (log, header, value)
    clocks = [(t, conv.clock_from_msg(m)) for t, m in received[CLOCK]]
    assert [(t, stamp, (stamp - TICK_NS) // TICK_NS)
            for t, stamp in without_probe(clocks, lambda entry: entry[1] == 0)] == stamped
    odoms = [(t, conv.stamp_from_msg(m.header), m.pose.pose.position.x)
             for t, m in received[ODOM]]
    assert without_probe(odoms, lambda entry: entry[2] == -1) == stamped
    joints = [(t, conv.stamp_from_msg(m.header), m.effort[0]) for t, m in received[JOINTS]]
    assert without_probe(joints, lambda entry: entry[2] == -1) == stamped
    # Header-less: logged at the clock published just before each message.
    etas = [(t, m.data) for t, m in received[ETA]]
    assert without_probe(etas, lambda entry: entry[1] == -1) == [
        (stamp_ns(k), k) for k in range(TICKS)]
    documents, strings = split_descriptions([m.data for _, m in received[DESCRIPTION]])
    assert without_probe(strings, PROBE_TEXT.__eq__) == [f'tick {k}' for k in range(TICKS)]
    log_times = {m.data: t for t, m in received[DESCRIPTION]}
    assert [log_times[f'tick {k}'] for k in range(TICKS)] == [stamp_ns(k) for k in range(TICKS)]
    return documents


def check_rosbags(bag_dir):
    """The independent reader sees the same topics, counts, order and log times."""
    with AnyReader([bag_dir]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        etas = [(time_ns, reader.deserialize(raw, c.msgtype).data)
                for c, time_ns, raw in reader.messages(
                    [c for c in reader.connections if c.topic == ETA])]
        odoms = [(time_ns, reader.deserialize(raw, c.msgtype))
                 for c, time_ns, raw in reader.messages(
                     [c for c in reader.connections if c.topic == ODOM])]
    assert counts == BagReader(bag_dir).message_counts
    assert without_probe(etas, lambda entry: entry[1] == -1) == [
        (stamp_ns(k), float(k)) for k in range(TICKS)]
    odom_entries = [(time_ns, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                     msg.pose.pose.position.x) for time_ns, msg in odoms]
    assert without_probe(odom_entries, lambda entry: entry[2] == -1) == [
        (stamp_ns(k), stamp_ns(k), k) for k in range(TICKS)]


def check_descriptions(documents, bag_dir, recorders):
    """Latched descriptions of the other nodes and of every recorder; this one's parameters."""
    assert sorted(document['node'] for document in documents) == sorted(
        [*OTHER_NODES] + ['recorder'] * recorders)
    own, = (document for document in documents
            if document['parameters'].get('bag_path') == str(bag_dir))
    assert (own['node'], own['package']) == ('recorder', 'vr_uav_control')
    assert own['parameters']['use_sim_time'] is True  # from config/vr_uav.yaml
    assert own['parameters']['drain_timeout_s'] == 0.5
    assert own['parameters']['topics'] == [
        topics.full_name(NAMESPACE, name) for name in topics.TOPIC_CLASSES]


def test_sigint_and_sigterm_each_close_a_bag_holding_every_message(context, start_recorder,
                                                                   tmp_path):
    stops = {tmp_path / 'sigint': signal.SIGINT, tmp_path / 'sigterm': signal.SIGTERM}
    stderr = record(context, start_recorder, stops)
    for bag_dir in stops:
        assert {path.name for path in bag_dir.iterdir()} == {
            f'{bag_dir.name}_0.mcap', 'metadata.yaml'}
        documents = check_our_reader(bag_dir)
        check_rosbags(bag_dir)
        check_descriptions(documents, bag_dir, len(stops))
        counts = BagReader(bag_dir).message_counts
        assert (f'recorded {sum(counts.values())} messages into {bag_dir}: '
                + ', '.join(f'{topic} {count}' for topic, count in counts.items())
                in stderr[bag_dir])


def test_messages_a_stopped_recorder_never_got_are_counted_and_said(context, start_recorder,
                                                                   tmp_path):
    """SIGSTOP the recorder, publish three writer histories of odom, SIGCONT: the writer
    kept only its last 1000, and the recorder names exactly how many it never got."""
    bag_dir = tmp_path / 'bag'
    source = Source(context)
    published = 3 * topics.LOCKSTEP_QOS.depth
    try:
        process = start_recorder(bag_dir)
        source.wait_matched([process])
        source.handshake()
        process.send_signal(signal.SIGSTOP)
        for k in range(published):
            source.odom.publish(conv.odom_to_msg(stamp_ns(k), [k, 0, 0], [1, 0, 0, 0],
                                                 [0, 0, 0], [0, 0, 0]))
        process.send_signal(signal.SIGCONT)
        assert source.odom.wait_for_all_acked(ACK_TIMEOUT)
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=EXIT_TIMEOUT_S)
    finally:
        source.destroy()
    assert process.returncode == 0, stderr
    positions = [msg.pose.pose.position.x for topic, _, msg in BagReader(bag_dir).messages()
                 if topic == ODOM]
    recorded = [x for x in positions if x >= 0]      # without the handshake probe
    lost = published - len(recorded)
    assert 0 < lost < published    # the SHM queue of the reader also held some
    assert recorded == sorted(recorded) and recorded[-1] == published - 1
    assert stderr.count(f'{ODOM}: ') == 1            # one sentence at the first gap
    assert 'messages published were never received' in stderr
    assert f'the bag misses {lost} published messages: {ODOM} {lost}' in stderr


def test_eta_hat_is_logged_at_the_wrench_cmd_published_before_it(context, start_recorder,
                                                                 tmp_path):
    """The controller publishes wrench_cmd(k), then eta_hat(k); the plant may publish
    /clock(k+1) in between. eta_hat(k) is still logged at t_k (by /clock it would be t_k+1)."""
    bag_dir = tmp_path / 'bag'
    source = Source(context)
    wrench = source.node.create_publisher(WrenchStamped, WRENCH, topics.LOCKSTEP_QOS)
    try:
        process = start_recorder(bag_dir)
        source.wait_matched([process], extra=[wrench])
        source.handshake()
        wrench.publish(conv.wrench_to_msg(0, [-1, 0, 0], [0, 0, 0], 'base_link'))
        assert wrench.wait_for_all_acked(ACK_TIMEOUT)
        for k in range(TICKS):
            source.clock.publish(conv.clock_to_msg(stamp_ns(k)))
            wrench.publish(conv.wrench_to_msg(stamp_ns(k), [k, 0, 0], [0, 0, 0], 'base_link'))
            source.clock.publish(conv.clock_to_msg(stamp_ns(k + 1)))   # the race
            source.eta.publish(Float64(data=float(k)))
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=EXIT_TIMEOUT_S)
    finally:
        source.destroy()
    assert process.returncode == 0, stderr
    etas = [(log_time_ns, msg.data) for topic, log_time_ns, msg in BagReader(bag_dir).messages()
            if topic == ETA]
    assert without_probe(etas, lambda entry: entry[1] == -1) == [
        (stamp_ns(k), k) for k in range(TICKS)]


def test_a_second_writer_is_said_and_counts_no_false_loss(context, start_recorder, tmp_path):
    """A foreign node's odom numbered from #1 between the source's #100..#500: its own
    writer stream, said once with the topic's publishers; nothing counted as lost."""
    bag_dir = tmp_path / 'bag'
    source = Source(context)
    foreign_node = rclpy.create_node('intruder', namespace='/elsewhere', context=context)
    foreign = foreign_node.create_publisher(Odometry, ODOM, topics.LOCKSTEP_QOS)
    try:
        process = start_recorder(bag_dir)
        source.wait_matched([process], extra=[foreign])
        source.handshake()
        foreign.publish(conv.odom_to_msg(0, [-2, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0]))
        assert foreign.wait_for_all_acked(ACK_TIMEOUT)
        for k in range(TICKS):
            source.odom.publish(conv.odom_to_msg(stamp_ns(k), [k, 0, 0], [1, 0, 0, 0],
                                                 [0, 0, 0], [0, 0, 0]))
            if k % 100 == 99:
                foreign.publish(conv.odom_to_msg(0, [-3, 0, 0], [1, 0, 0, 0], [0, 0, 0],
                                                 [0, 0, 0]))
        for publisher in (source.odom, foreign):
            assert publisher.wait_for_all_acked(ACK_TIMEOUT)
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=EXIT_TIMEOUT_S)
    finally:
        foreign_node.destroy_node()
        source.destroy()
    assert process.returncode == 0, stderr
    positions = [msg.pose.pose.position.x for topic, _, msg in BagReader(bag_dir).messages()
                 if topic == ODOM]
    assert positions.count(-3) == TICKS // 100
    assert [x for x in positions if x >= 0] == list(range(TICKS))
    assert 'never received' not in stderr and 'the bag misses' not in stderr, stderr
    # The handshake probes (source -1, then the foreign -2 once -1 was acknowledged): each its
    # stream's #1, taken and so recorded (the per-stream figures below count them), first in
    # the bag: log time 0, ties in arrival order.
    assert positions[:2] == [-1, -2], positions
    said = [line for line in stderr.splitlines() if 'so another writer publishes' in line]
    assert len(said) == 1 and f'{ODOM}: message #1 is not above the newest #' in said[0]
    assert 'publishers now: /elsewhere/intruder, /vr_uav/recorder_test_source)' in said[0]
    # The foreign stream: its acknowledged first message and the TICKS // 100 later ones.
    assert (f'; more than one writer stream: {ODOM} #1-#{TICKS + 1}: {TICKS + 1} taken, 0 lost, '
            f'#1-#{TICKS // 100 + 1}: {TICKS // 100 + 1} taken, 0 lost') in stderr


def test_a_new_writer_stream_is_said_once_its_publishers_are_named(monkeypatch):
    """rmw learns a remote node's name after its endpoints (a CI run said 'an unnamed writer'
    for the test's two named writers): the sentence waits until every publisher is named, or
    NAME_WAIT_S, then calls one still unnamed an unnamed writer. The wait is measured on a
    fake wall clock that only the accounts' own sleeps advance."""
    monkeypatch.setattr(recorder_streams, 'NAME_WAIT_S', 0.5)
    poll_s = 0.05
    clock = {'s': 1000.0}

    def sleep(seconds):
        clock['s'] += seconds

    said, errors = [], []
    answers = iter([[UNNAMED, '/vr_uav/plant'], ['/vr_uav/plant', '/elsewhere/intruder']])
    names = {'now': lambda topic: next(answers)}
    accounts = recorder_streams.StreamAccounts(said.append, errors.append,
                                               lambda topic: names['now'](topic), poll_s,
                                               clock=lambda: clock['s'], sleep=sleep)
    channel = recorder_streams.Channel(ODOM, lockstep=True)
    for sequence in range(1, 41):
        accounts.take(channel, sequence)
    accounts.take(channel, 1)       # a second writer's #1
    assert said == []
    accounts.say_new_streams()
    assert len(said) == 1 and said[0].startswith(f'{ODOM}: message #1 is not above the '
                                                 'newest #40 taken')
    assert 'publishers now: /elsewhere/intruder, /vr_uav/plant)' in said[0]
    names['now'] = lambda topic: [UNNAMED]
    accounts.report_new_stream(channel, 1, 80)
    assert len(said) == 1
    started_s = clock['s']
    accounts.say_new_streams(wait_s=5.0)
    # said after NAME_WAIT_S (within one poll), not after the 5 s the caller would wait
    assert 0.5 <= clock['s'] - started_s <= 0.5 + poll_s + 1e-9
    assert len(said) == 2 and f'publishers now: {UNNAMED})' in said[1]
    # the graph can no longer be asked (context shut down): said at once
    names['now'] = lambda topic: None
    accounts.report_new_stream(channel, 1, 90)
    assert len(said) == 3 and 'publishers now: unknown (the node has shut down))' in said[2]
    assert errors == []


def test_losses_are_said_once_per_topic_and_totalled_per_writer_stream():
    """A gap in one writer's numbers is lost messages; another writer's restart from #1 is not."""
    said, errors = [], []
    accounts = recorder_streams.StreamAccounts(said.append, errors.append,
                                               lambda topic: ['/vr_uav/plant'], 0.05)
    channel = recorder_streams.Channel(ODOM, lockstep=True)
    for sequence in (1, 2, 5, 6, 9):           # 2 lost before #5, 2 before #9
        accounts.take(channel, sequence)
    for sequence in (1, 2, 4):                 # a second stream: 1 lost before #4
        accounts.take(channel, sequence)
    assert channel.lost == 5 and len(errors) == 1
    assert errors[0].startswith(f'{ODOM}: 2 messages published were never received (a gap '
                                'in the publication sequence before #5)')
    assert recorder_streams.loss_line([channel]) == (
        f'the bag misses 5 published messages: {ODOM} 5 (stream 1 4, stream 2 1)')
    assert recorder_streams.shared_streams([channel]) == (
        f'; more than one writer stream: {ODOM} #1-#9: 5 taken, 4 lost, #1-#4: 3 taken, 1 lost')
    quiet = recorder_streams.Channel('/vr_uav/odom2', lockstep=True)
    accounts.take(quiet, 1)
    assert recorder_streams.loss_line([quiet]) is None
    assert recorder_streams.shared_streams([quiet]) == ''


def test_the_recorder_reports_a_loss_as_error_and_a_new_stream_as_warn(context, tmp_path,
                                                                       monkeypatch):
    """The node's wiring of StreamAccounts: a loss goes to /diagnostics at ERROR, a second
    writer stream at WARN (its topic has no publishers here, so it is said at once)."""
    node = recorder_node.RecorderNode(
        ['recorder', '--ros-args', '-p', f'bag_path:={tmp_path / "bag"}', '-p',
         f'topics:=[{ODOM}]'], context=context)
    reported = []
    monkeypatch.setattr(node._diagnostics, 'report', lambda level, sentence: reported.append(
        (level, sentence)))
    try:
        channel, = node._channels
        for sequence in (1, 2, 4, 1):       # #3 lost; then a second writer's #1
            node._take(channel, {'source_timestamp': sequence,
                                 'publication_sequence_number': sequence})
        assert [level for level, _ in reported] == [Diagnostics.ERROR, Diagnostics.WARN]
        assert reported[0][1].startswith(f'{ODOM}: 1 messages published were never received')
        assert 'publishers now: none left)' in reported[1][1]
    finally:
        node.close_bag()
        node.destroy_node()


@pytest.mark.parametrize('nice', [19, 0])
def test_only_the_record_loop_thread_is_niced(context, start_recorder, tmp_path, nice):
    """The thread that takes and writes runs at `nice`; the DDS threads keep the process's 0."""
    process = start_recorder(tmp_path / 'bag', '-p', f'nice:={nice}')
    try:
        source = Source(context)
        source.wait_matched([process])
        # Subscribed means the node exists; main() lowers the thread just after that.
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while (values := thread_nice_values(process.pid))[process.pid] != nice:
            if time.monotonic() > deadline:
                break
            time.sleep(0.02)
        source.destroy()
    finally:
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=EXIT_TIMEOUT_S)
    assert process.returncode == 0, stderr
    main_thread = values.pop(process.pid)
    assert main_thread == nice
    assert len(values) >= 3 and set(values.values()) == {0}


def test_parameter_services_answer_while_recording(context, start_recorder, tmp_path):
    """The record loop takes the raw subscriptions itself; its executor still serves
    `ros2 param get` (here the same service through rclpy's parameter client)."""
    bag_dir = tmp_path / 'bag'
    process = start_recorder(bag_dir)
    node = rclpy.create_node('recorder_param_test', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = AsyncParameterClient(node, f'{NAMESPACE}/recorder')
        assert client.wait_for_services(timeout_sec=MATCH_TIMEOUT_S), process.communicate()
        answer = ask_parameters(executor, client, ['bag_path', 'drain_timeout_s'],
                                EXIT_TIMEOUT_S)
        assert [value.string_value for value in answer.values[:1]] == [str(bag_dir)]
        assert answer.values[1].double_value == 0.5
    finally:
        executor.shutdown()
        node.destroy_node()
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=EXIT_TIMEOUT_S)
    assert process.returncode == 0, stderr
    assert BagReader(bag_dir).message_counts[CLOCK] == 0


def test_existing_bag_folder_is_refused(child_env, tmp_path):
    bag_dir = tmp_path / 'bag'
    bag_dir.mkdir()
    (bag_dir / 'keep.txt').write_text('earlier flight')
    result = subprocess.run(recorder_command('-p', f'bag_path:={bag_dir}'), env=child_env,
                            capture_output=True, text=True, timeout=EXIT_TIMEOUT_S, check=False)
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f'bag folder {bag_dir} already exists; refusing to overwrite a recorded bag')
    assert [path.name for path in bag_dir.iterdir()] == ['keep.txt']


@pytest.mark.parametrize('override', [[], ['-p', "bag_path:=''"]], ids=['absent', 'empty'])
def test_empty_bag_path_is_refused(child_env, tmp_path, override):
    result = subprocess.run(recorder_command(*override), env=child_env, cwd=tmp_path,
                            capture_output=True, text=True, timeout=EXIT_TIMEOUT_S, check=False)
    assert result.returncode == 2
    assert result.stderr.strip() == (
        "parameter 'bag_path' is empty; give the bag folder to write, e.g. --ros-args "
        '-p bag_path:=runs/flight1')
    assert list(tmp_path.iterdir()) == []


def clock_cdr(sec, nanosec):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = sec, nanosec
    return serialize_message(msg)


def test_header_stamp_is_read_from_the_cdr_bytes():
    odom = conv.odom_to_msg(12_345_678_901, [1, 2, 3], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0])
    assert header_stamp_ns(serialize_message(odom)) == 12_345_678_901
    assert header_stamp_ns(clock_cdr(7, 9)) == 7_000_000_009
    assert header_stamp_ns(clock_cdr(-1, 5)) == 0  # before 0: a log time is unsigned
    big_endian = b'\x00\x00\x00\x00' + (7).to_bytes(4, 'big') + (9).to_bytes(4, 'big')
    assert header_stamp_ns(big_endian) == 7_000_000_009
    assert header_stamp_ns(b'\x00\x09' + clock_cdr(7, 9)[2:]) is None  # D_CDR2: not plain


def test_stamped_types_are_those_opening_with_a_time():
    stamped = {name for name, msg_class in topics.TOPIC_CLASSES.items() if is_stamped(msg_class)}
    assert set(topics.TOPIC_CLASSES) - stamped == {
        topics.ETA_HAT, topics.CONSTRAINT_ERROR, topics.DESCRIPTION}


def test_headerless_log_time_is_the_clock_published_before_whatever_the_arrival_order():
    stamper = HeaderlessClock()
    # Published: clock 10 at t=100, a at t=150, clock 20 at t=200, b at t=250, clock 30 at 300.
    # Taken: a, b before any clock (retransmitted clocks), then the clocks in their order.
    assert stamper.add('a', 150) == ()
    assert stamper.add('b', 250) == ()
    assert stamper.add_clock(100, 10) == []
    assert stamper.add_clock(200, 20) == [('a', 10)]
    assert stamper.add_clock(300, 30) == [('b', 20)]
    assert stamper.add('c', 310) == ()
    assert stamper.add('d', 50) == ()  # published before every clock taken: log time 0
    assert stamper.flush() == [('c', 30), ('d', 0)]
    assert stamper.flush() == []


def test_headerless_items_beyond_the_limit_leave_without_waiting():
    stamper = HeaderlessClock(limit=2)
    stamper.add_clock(100, 10)
    assert [stamper.add(name, 200) for name in 'abc'] == [(), (), [('a', 10)]]
    assert stamper.flush() == [('b', 10), ('c', 10)]


def test_the_clock_follows_one_writer_and_a_restarted_one_takes_over():
    """Writer A's wrench_cmd times eta_hat; writer B's (a foreign node's) between A's times
    nothing, whatever its stamp; when A stops, B's messages alone for TAKEOVER_NS make it the
    clock, those messages included."""
    stamper, a, b = HeaderlessClock(), object(), object()
    stamper.add_clock(100, 10, a)
    assert stamper.add('x', 150) == ()
    assert stamper.add_clock(160, 999, b) == []     # foreign, stamped ahead: no clock
    assert stamper.add('y', 170) == ()
    for published_ns in range(180, 190):            # a burst, stale
        assert stamper.add_clock(published_ns, 1, b) == []
    assert stamper.add_clock(200, 20, a) == [('x', 10), ('y', 10)]
    # A stops (a restart): B's messages wait, then time what came after each.
    later = 260 + TAKEOVER_NS
    assert stamper.add('z', 250) == ()
    assert stamper.add_clock(260, 5, b) == []
    assert stamper.add('w', 265) == ()
    assert stamper.add_clock(270, 6, b) == []
    assert stamper.add_clock(later, 7, b) == [('z', 20), ('w', 5)]
    assert stamper.add('v', later + 5) == ()
    assert stamper.add_clock(later + 10, 8, b) == [('v', 7)]   # B is followed now
    assert stamper.add_clock(later + 20, 30, a) == []          # and A is the other writer


def test_ready_is_said_only_once_every_lockstep_reader_has_matched_a_writer(context, tmp_path):
    """recorder/ready (the plant's start gate waits for it): withheld while a recorded
    lockstep topic's reader has no writer matched on its own side, said once each has; a
    recorded topic that is not lockstep (description) needs no writer."""
    node = recorder_node.RecorderNode(
        ['recorder', '--ros-args', '-p', f'bag_path:={tmp_path / "bag"}', '-p',
         f'topics:=[{CLOCK}, {ODOM}, {DESCRIPTION}]'], context=context)
    said = []
    node._ready_pub = SimpleNamespace(publish=said.append)
    source = rclpy.create_node('ready_source', namespace=NAMESPACE, context=context)
    clock_sub, odom_sub = node._lockstep
    try:
        assert len(node._lockstep) == 2
        node._say_ready()
        assert said == []                       # no writers at all
        source.create_publisher(Clock, CLOCK, topics.LOCKSTEP_QOS)
        wait_until(lambda: clock_sub.get_publisher_count() >= 1, 'the clock reader matched',
                   MATCH_TIMEOUT_S)
        node._say_ready()
        assert said == []                       # odom's reader has no writer yet
        source.create_publisher(Odometry, ODOM, topics.LOCKSTEP_QOS)
        wait_until(lambda: odom_sub.get_publisher_count() >= 1, 'the odom reader matched',
                   MATCH_TIMEOUT_S)
        node._say_ready()
        assert len(said) == 1 and isinstance(said[0], topics.RECORDER_READY_CLASS)
    finally:
        source.destroy_node()
        node.close_bag()
        node.destroy_node()
