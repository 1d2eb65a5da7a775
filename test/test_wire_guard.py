"""The wire is guarded: WireGuard counts and says dropped messages once per second per topic,
WriterWatch names a foreign writer once and says when it is gone, WriterStreams attributes
publication sequence numbers to writers without false losses; and, through real topics, a
foreign node publishing malformed and stale messages on actuator_cmd, wrench_cmd, odom,
reference and wind/wrench during a lockstep run changes nothing the graph computes."""
import itertools
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time

from conftest import SOURCE_ROOT, bad_lines
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from graph_harness import absolute
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory
import yaml

from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS
from vr_uav_msgs_py.roster import ROLE_NAMES
from vr_uav_msgs_py.wire_guard import (
    UNKNOWN_NAME,
    UNKNOWN_NAMESPACE,
    WireGuard,
    WriterStreams,
    WriterWatch,
    finite,
)

# --- WireGuard ----------------------------------------------------------------------------


class FakeClock:
    def __init__(self):
        self.now_s = 100.0

    def __call__(self):
        return self.now_s


def test_drops_are_counted_and_said_at_most_once_per_second_per_topic():
    said, clock = [], FakeClock()
    guard = WireGuard(said.append, now_s=clock)
    for at_s, topic in ((0.0, 'odom'), (0.2, 'odom'), (0.3, 'reference'), (0.9, 'odom'),
                        (1.05, 'odom'), (1.1, 'odom'), (3.0, 'odom')):
        clock.now_s = 100.0 + at_s
        guard.drop(topic, f'bad at {at_s}')
    assert said == [
        'dropped a message on odom: bad at 0.0 (1 dropped in all)',
        'dropped a message on reference: bad at 0.3 (1 dropped in all)',
        # 0.2 and 0.9 were counted, not said; 1.05 is the first a second after 0.0
        'dropped a message on odom: bad at 1.05 (3 dropped since the last report, 4 in all)',
        'dropped a message on odom: bad at 3.0 (2 dropped since the last report, 6 in all)']
    assert guard.dropped == {'odom': 6, 'reference': 1}


def test_the_guard_drops_what_does_not_decode_and_passes_the_rest():
    said, received = [], []
    guard = WireGuard(said.append, now_s=FakeClock())

    def decode(data):
        if data == b'value':
            raise ValueError('value error')
        if data == b'msgs':
            raise MsgsError('msgs error')
        if data == b'rmw':
            raise RuntimeError('failed to deserialize ROS message')   # rclpy's RMWError
        return (len(data), data)

    callback = guard.guard('wind/wrench', decode, lambda *args: received.append(args))
    for data in (b'value', b'ok', b'msgs', b'rmw'):
        callback(data)
    assert received == [(2, b'ok')]
    assert guard.dropped == {'wind/wrench': 3}
    assert said == ['dropped a message on wind/wrench: value error (1 dropped in all)']
    # The node's own error is not a malformed message: it propagates.
    failing = guard.guard('odom', lambda data: (data,), lambda data: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        failing(b'x')


def test_finite_refuses_nan_and_inf_in_any_decoded_array():
    decode = finite(lambda data: (7, np.array(data)), 'actuator_cmd')
    assert decode([1.0, 2.0])[0] == 7
    for values in ([1.0, math.nan], [math.inf]):
        with pytest.raises(ValueError, match='^actuator_cmd carries NaN or inf$'):
            decode(values)


# --- WriterWatch ---------------------------------------------------------------------------

class FakeGraph:
    """Publishers per topic: [(gid, namespace, name)]; counts the name queries."""

    def __init__(self):
        self.writers = {}
        self.queries = 0

    def count(self, topic):
        return len(self.writers.get(topic, []))

    def info(self, topic):
        self.queries += 1
        return list(self.writers.get(topic, []))


PLANT = ([1] * 16, '/vr_uav', 'plant')
INTRUDER = ([2] * 16, '/elsewhere', 'intruder')
UNNAMED = ([3] * 16, UNKNOWN_NAMESPACE, UNKNOWN_NAME)


def watched(graph):
    errors, oks = [], []
    watch = WriterWatch(graph.count, graph.info, errors.append, oks.append)
    watch.watch('/clock', '/vr_uav', 'plant')
    return watch, errors, oks


def test_a_foreign_writer_is_named_once_and_its_leaving_is_said():
    graph = FakeGraph()
    watch, errors, oks = watched(graph)
    graph.writers['/clock'] = [PLANT]
    watch.check()
    assert (errors, oks) == ([], [])
    queries = graph.queries
    watch.check()                       # same count: no name query
    assert graph.queries == queries
    graph.writers['/clock'] = [PLANT, INTRUDER]
    watch.check()
    watch.check()
    assert errors == ["/clock has a foreign writer, /elsewhere/intruder (the graph's writer "
                      "is /vr_uav/plant): a node cannot tell its messages from the graph's, "
                      'rclpy gives no writer per message']
    graph.writers['/clock'] = [PLANT]
    watch.check()
    assert oks == ['/clock: the foreign writer (/elsewhere/intruder) is gone']
    assert len(errors) == 1 and watch.foreign['/clock'] == {}


def test_a_writer_rmw_cannot_name_yet_is_asked_again_before_it_is_called_unnamed():
    graph = FakeGraph()
    watch, errors, _ = watched(graph)
    # The plant, still unnamed at the first look, is named at the second: nothing said.
    graph.writers['/clock'] = [(PLANT[0], UNKNOWN_NAMESPACE, UNKNOWN_NAME)]
    watch.check()
    graph.writers['/clock'] = [PLANT]
    watch.check()
    assert errors == []
    queries = graph.queries
    watch.check()                       # named now: no more name queries
    assert graph.queries == queries
    # A writer that stays unnamed is said at its second look, as an unnamed writer.
    graph.writers['/clock'] = [PLANT, UNNAMED]
    watch.check()
    assert errors == []
    watch.check()
    assert len(errors) == 1 and errors[0].startswith(
        "/clock has a foreign writer, an unnamed writer (the graph's writer is /vr_uav/plant)")


def test_the_only_writer_being_foreign_is_said_too():
    graph = FakeGraph()
    watch, errors, _ = watched(graph)
    graph.writers['/clock'] = [INTRUDER]
    watch.check()
    assert len(errors) == 1 and '/elsewhere/intruder' in errors[0]


# --- WriterStreams -------------------------------------------------------------------------

def test_one_writer_gap_is_its_loss():
    streams = WriterStreams()
    results = [streams.take(sequence)[1:] for sequence in (1, 2, 3, 7, 8)]
    assert results == [(0, True), (0, False), (0, False), (3, False), (0, False)]
    (stream,) = streams.streams
    assert (stream.first, stream.newest, stream.taken, stream.lost) == (1, 8, 5, 3)


def test_interleaved_writers_lose_nothing_and_get_a_stream_each():
    """The graph's writer at #500 on, a foreign one from #1: the old rule (a number that does
    not grow restarts the count) counted ~500 missing messages at every switch."""
    streams = WriterStreams()
    graph, foreign = iter(range(500, 600)), iter(range(1, 40))
    for sequence in itertools.chain.from_iterable(
            (next(graph), next(graph), next(foreign)) for _ in range(39)):
        streams.take(sequence)
    assert [(s.first, s.newest, s.taken, s.lost) for s in streams.streams] == [
        (500, 577, 78, 0), (1, 39, 39, 0)]
    # A real gap is still seen, on the right stream.
    _, lost, started = streams.take(590)
    assert (lost, started) == (12, False) and streams.streams[0].lost == 12


def test_a_restarted_writer_starts_a_stream_and_old_streams_are_forgotten_beyond_the_limit():
    streams = WriterStreams(limit=2)
    for sequence in (1, 2, 3):
        streams.take(sequence)
    assert streams.take(1)[2] is True        # restarted: counts from 1 again
    streams.take(2)
    assert streams.take(1)[2] is True        # a third stream: the least recently used goes
    assert [(s.first, s.newest) for s in streams.streams] == [(1, 2), (1, 1)]


# --- a foreign node on a lockstep run -----------------------------------------------------

DURATION_S = 2.0
PERIOD_NS = 4_000_000           # 250 Hz (paper_6_3)
RUN_TIMEOUT_S = 300.0
ACK_TIMEOUT = Duration(seconds=10)
FIRST_TICKS = 10                # publish once the graph has flown this many ticks
INTRUDER_NS, INTRUDER_NAME = '/elsewhere', 'intruder'
# topic -> the role that reads it in the graph (its drops are said as '<role>: wire')
READERS = {topics.ACTUATOR_CMD: 'plant', topics.WIND_WRENCH: 'plant',
           topics.ODOM: 'controller', topics.REFERENCE: 'controller',
           topics.WRENCH_CMD: 'allocator'}
CLASSES = {topics.ACTUATOR_CMD: JointState, topics.WIND_WRENCH: WrenchStamped,
           topics.ODOM: Odometry, topics.REFERENCE: MultiDOFJointTrajectory,
           topics.WRENCH_CMD: WrenchStamped}
NAN3 = [math.nan] * 3
_DOMAINS = itertools.count(1)


def domain_id():
    return (os.getpid() + 17 * next(_DOMAINS) + 5) % 100 or 96


def malformed_messages(now_ns):
    """{topic: [message or CDR bytes]}: variants that fit each type. Those that decode are
    stamped two ticks back (a tick the graph has flown: stale for its readers, a duplicate
    stamp in the bag); those refused by their content alone carry the newest tick seen."""
    stale_ns = now_ns - 2 * PERIOD_NS
    three = JointState(name=['a', 'b', 'c'], position=[1.0] * 3, velocity=[1.0] * 3,
                       effort=[1.0] * 3)
    three.header.stamp = conv.stamp_to_msg(now_ns)
    empty = JointState()
    empty.header.stamp = conv.stamp_to_msg(now_ns)
    nan4 = np.full(4, math.nan)
    odom_wrong_frame = conv.odom_to_msg(stale_ns, [5, 5, 5], [1, 0, 0, 0], [0] * 3, [0] * 3)
    odom_wrong_frame.header.frame_id = 'map'
    no_point = MultiDOFJointTrajectory(joint_names=[topics.BODY_FRAME])
    no_point.header.stamp = conv.stamp_to_msg(now_ns)
    no_point.header.frame_id = topics.WORLD_FRAME
    reference_wrong_frame = conv.reference_to_msg(stale_ns, [9, 9, 9], [1, 0, 0, 0], [0] * 3,
                                                  [0] * 3, [0] * 3, [0] * 3)
    reference_wrong_frame.header.frame_id = 'map'
    truncated_odom = cdr.encode_odom(now_ns, [0] * 3, [1, 0, 0, 0], [0] * 3, [0] * 3)[:40]
    big_endian_garbage = b'\x00\x00\x00\x00' + b'\xff' * 40
    return {
        topics.ACTUATOR_CMD: [
            three, conv.actuators_to_msg(now_ns, nan4, nan4, nan4, nan4), empty],
        topics.WRENCH_CMD: [
            conv.wrench_to_msg(stale_ns, [1, 2, 70], [0.1] * 3, topics.WORLD_FRAME),
            conv.wrench_to_msg(stale_ns, NAN3, NAN3, topics.BODY_FRAME)],
        topics.ODOM: [
            odom_wrong_frame,
            conv.odom_to_msg(stale_ns, NAN3, [math.nan] * 4, NAN3, NAN3), truncated_odom],
        topics.REFERENCE: [
            no_point, reference_wrong_frame,
            conv.reference_to_msg(stale_ns, NAN3, [1, 0, 0, 0], NAN3, NAN3, NAN3, NAN3)],
        topics.WIND_WRENCH: [
            conv.wrench_to_msg(stale_ns, [50, 0, 0], [0] * 3, topics.BODY_FRAME),
            conv.wrench_to_msg(now_ns, NAN3, NAN3, topics.WORLD_FRAME), big_endian_garbage],
    }


class Intruder:
    """A foreign node on the graph's domain: listens to /clock and /diagnostics; publishes on
    five lockstep topics with the graph's QoS once add_publishers() made its writers.

    Each reader of the graph says a foreign writer once, on a VOLATILE /diagnostics writer:
    the writers are made only once this node's /diagnostics reader has matched the graph's
    (hears_the_graph()), or that status could go out before and be lost.
    """

    def __init__(self, domain):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(INTRUDER_NAME, namespace=INTRUDER_NS,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.publishers = {}
        self.clock_ns = None
        self.statuses = []
        self.published = {}
        self.node.create_subscription(Clock, topics.CLOCK, self._on_clock, LOCKSTEP_QOS)
        self.diagnostics = self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
            QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE))

    def _on_clock(self, msg):
        self.clock_ns = conv.clock_from_msg(msg)

    def _on_diagnostics(self, msg):
        self.statuses += [(s.name, s.level, s.message) for s in msg.status]

    def hears_the_graph(self):
        """The graph ticks (a /clock came: every node is configured, its /diagnostics writers
        made) and this node's /diagnostics reader has matched every one of those writers
        that discovery lists for the graph's nodes, each node having at least one."""
        if self.clock_ns is None:
            return False
        writers = [info for info in self.node.get_publishers_info_by_topic(topics.DIAGNOSTICS)
                   if info.node_name in ROLE_NAMES]
        return ({info.node_name for info in writers} == set(ROLE_NAMES)
                and self.diagnostics.get_publisher_count() >= len(writers))

    def add_publishers(self):
        self.publishers = {topic: self.node.create_publisher(cls, absolute(topic), LOCKSTEP_QOS)
                           for topic, cls in CLASSES.items()}

    def matched(self):
        """Each publisher has the graph's reader and the recorder."""
        return bool(self.publishers) and all(publisher.get_subscription_count() >= 2
                                             for publisher in self.publishers.values())

    def publish_all(self):
        """Every variant on its topic, acknowledged by every reader."""
        for topic, messages in malformed_messages(self.clock_ns).items():
            for message in messages:
                self.publishers[topic].publish(message)
            self.published[topic] = len(messages)
        for topic, publisher in self.publishers.items():
            assert publisher.wait_for_all_acked(ACK_TIMEOUT), f'{topic}: not acknowledged'

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def bringup(out_dir, domain):
    """Start `vr_uav_bringup` on paper_6_3, DURATION_S long, in `domain`; returns the Popen."""
    out_dir.mkdir(parents=True)
    extra = out_dir.parent / f'{out_dir.name}_duration.yaml'
    extra.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'duration_s': DURATION_S}}}),
                     encoding='utf-8')
    # The bring-up and its nodes import this source tree, not an installed copy.
    python_path = os.pathsep.join(filter(None, [str(SOURCE_ROOT), os.environ.get('PYTHONPATH')]))
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PYTHONPATH': python_path}
    command = [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', 'paper_6_3',
               '--params-file', str(extra), '--out', str(out_dir)]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def finished(process):
    _, errors = process.communicate(timeout=RUN_TIMEOUT_S)
    return process.returncode, errors


def intruded_run(out_dir):
    """A bring-up with the Intruder publishing every variant once the graph flies."""
    domain = domain_id()
    intruder = Intruder(domain)
    process = bringup(out_dir, domain)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    try:
        while process.poll() is None and time.monotonic() < deadline:
            intruder.executor.spin_once(timeout_sec=0.01)
            if not intruder.publishers and intruder.hears_the_graph():
                intruder.add_publishers()
            ticking = intruder.clock_ns is not None and intruder.clock_ns >= (
                FIRST_TICKS * PERIOD_NS)
            if not intruder.published and ticking and intruder.matched():
                intruder.publish_all()
        returncode, errors = finished(process)
    finally:
        intruder.close()
        if process.poll() is None:
            process.kill()
    return returncode, errors, intruder


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """The same short lockstep run twice: clean, and with the Intruder."""
    root = tmp_path_factory.mktemp('wire')
    clean = finished(bringup(root / 'clean', domain_id()))
    intruded = intruded_run(root / 'intruded')
    return root, clean, intruded


def metrics_of(run_dir):
    return json.loads((run_dir / 'metrics.json').read_text(encoding='utf-8'))


def test_the_runs_end_by_themselves_and_the_intruder_published_on_every_topic(runs):
    _, (clean_code, clean_errors), (code, errors, intruder) = runs
    assert clean_code == 0, clean_errors
    assert code == 0, errors
    # The metrics step names what it left out; the clean run has nothing to name.
    assert 'metrics.json leaves out' not in clean_errors
    assert ('vr_uav_bringup: metrics.json leaves out messages of the bag that are not one per '
            "tick in stamp order (a foreign writer's, malformed ones, repeated or stale "
            'stamps): ') in errors, errors
    assert f'; {absolute(topics.ODOM)} 2 duplicate stamp, 1 malformed;' in errors, errors
    assert intruder.published == {topic: 3 for topic in CLASSES} | {topics.WRENCH_CMD: 2}, (
        'the run ended before the intruder saw its first ticks and matches')


def test_metrics_equal_those_of_the_clean_run(runs):
    root, _, _ = runs
    clean, intruded = metrics_of(root / 'clean'), metrics_of(root / 'intruded')
    assert clean.pop('skipped_messages') == {}
    skipped = intruded.pop('skipped_messages')
    assert intruded == clean
    # Every foreign message the analysis reads was left out, with its reason, and nothing
    # else: wrench_cmd is not read by the metrics, the allocator refused the foreign ones
    # (no answer on actuator_cmd or allocator/unallocated), and eta_hat (timed by the
    # wrench_cmd published before it) is the controller's alone.
    assert skipped == {
        absolute(topics.ODOM): {'duplicate stamp': 2, 'malformed': 1},
        absolute(topics.REFERENCE): {'duplicate stamp': 2, 'malformed': 1},
        absolute(topics.WIND_WRENCH): {'duplicate stamp': 1, 'malformed': 2},
        absolute(topics.ACTUATOR_CMD): {'malformed': 3}}


def test_no_node_crashed(runs):
    root, _, _ = runs
    for run in ('clean', 'intruded'):
        for log in sorted((root / run / 'logs').glob('*.log')):
            text = log.read_text(encoding='utf-8')
            assert not bad_lines(text), f'{run}/{log.name}: {bad_lines(text)}\n{text[-3000:]}'


def test_every_reader_said_its_drops_and_the_foreign_writer(runs):
    _, _, (_, _, intruder) = runs
    for topic, role in READERS.items():
        said = [message for name, level, message in intruder.statuses
                if name == f'{role}: wire']
        assert any(message.startswith(f'dropped a message on {topic}: ') for message in said), (
            topic, said)
        assert any(message.startswith(
            f'{absolute(topic)} has a foreign writer, {INTRUDER_NS}/{INTRUDER_NAME} ')
            for message in said), (topic, said)
    wire = [(level, message) for name, level, message in intruder.statuses
            if name.endswith(': wire')]
    assert {level for level, message in wire if message.startswith('dropped a message')} == {
        DiagnosticStatus.WARN}
    assert {level for level, message in wire if ' has a foreign writer, ' in message} == {
        DiagnosticStatus.ERROR}


def test_the_recorder_counts_no_false_loss_and_names_each_second_writer(runs):
    root, _, _ = runs
    log = (root / 'intruded' / 'logs' / 'recorder.log').read_text(encoding='utf-8')
    assert 'never received' not in log and 'the bag misses' not in log, log[-3000:]
    closing = next(line for line in log.splitlines() if 'recorded ' in line)
    for topic in CLASSES:
        said = [line for line in log.splitlines()
                if f'{absolute(topic)}: message #1 is not above the newest #' in line]
        assert len(said) == 1 and f'{INTRUDER_NS}/{INTRUDER_NAME}' in said[0], (topic, said)
        assert f'{absolute(topic)} #' in closing.split('more than one writer stream: ')[1], (
            topic, closing)
