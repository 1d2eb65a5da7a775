"""bag_player on a real rclpy graph: every message arrives, byte for byte and in order, with
the recorded timing scaled by --rate; --clock; bad input exits 2 with one sentence."""
import re
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from vr_uav_msgs_py import bag_player, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.bag import BagReader, BagWriter, qos_to_dict
from vr_uav_msgs_py.msg_definitions import message_class

TICKS = 200                 # 2 s at 100 Hz
TICK_NS = 10_000_000
RATE = 5.0
ODOM, ETA, WIND = '/vr_uav/odom', '/vr_uav/controller/eta_hat', '/vr_uav/wind/wrench'
DESCRIPTION = '/vr_uav/description'
TOPICS = ('/clock', ODOM, ETA, WIND, DESCRIPTION)
PLAYER_TIMEOUT_S = 60.0
DELIVERY_TIMEOUT_S = 10.0


def _tick(k):
    stamp = k * TICK_NS
    return [('/clock', conv.clock_to_msg(stamp)),
            (ODOM, conv.odom_to_msg(stamp, [0.01 * k, 0, 1], [1, 0, 0, 0], [k, 0, 0], [0, 0, 0])),
            (ETA, conv.float64_to_msg(0.5 + 0.001 * k)),
            (WIND, conv.wrench_to_msg(stamp, [k, 0, 0], [0, 0, 0.1 * k], 'world'))]


@pytest.fixture(scope='module')
def bag_dir(tmp_path_factory):
    """2 s of 100 Hz on four topics plus three latched descriptions at t = 0 (803 messages)."""
    path = tmp_path_factory.mktemp('player') / 'bag'
    with BagWriter(path) as bag:
        for node in ('plant', 'wind', 'controller'):
            bag.write_msg(DESCRIPTION, conv.description_to_msg({'node': node}), 0)
        for k in range(TICKS):
            for topic, msg in _tick(k):
                bag.write_msg(topic, msg, k * TICK_NS)
    return path


def _sink_qos(topic):
    """Reliable and deep; transient local for the descriptions, as the player offers them."""
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic == DESCRIPTION
                  else DurabilityPolicy.VOLATILE)
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


class Sink:
    """A node in this process, in its own context, recording raw messages per topic."""

    def __init__(self, bag_dir):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('bag_player_test_sink', context=self.context)
        self.received = {topic: [] for topic in TOPICS}
        types = BagReader(bag_dir).topics
        for topic in TOPICS:
            self.node.create_subscription(message_class(types[topic]), topic,
                                          lambda data, t=topic: self._store(t, data),
                                          _sink_qos(topic), raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _store(self, topic, data):
        self.received[topic].append(data)

    def clear(self):
        for topic in TOPICS:
            self.received[topic].clear()

    def wait_for(self, counts):
        deadline = time.monotonic() + DELIVERY_TIMEOUT_S
        while time.monotonic() < deadline and any(
                len(self.received[topic]) < count for topic, count in counts.items()):
            time.sleep(0.05)
        time.sleep(0.2)  # anything beyond the expected count would arrive now

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=5)


@pytest.fixture(scope='module')
def sink(bag_dir):
    receiver = Sink(bag_dir)
    yield receiver
    receiver.close()


def _play(bag_dir, *options):
    return subprocess.run(
        [sys.executable, '-m', 'vr_uav_msgs_py.bag_player', str(bag_dir), *options],
        capture_output=True, text=True, timeout=PLAYER_TIMEOUT_S, check=False)


def _recorded(bag_dir):
    """{topic: [cdr bytes]} in the bag's order."""
    recorded = {topic: [] for topic in TOPICS}
    for topic, _, data in BagReader(bag_dir).raw_messages():
        recorded[topic].append(data)
    return recorded


def _unpadded(data, sent):
    """The received bytes less the 0-3 zero bytes DDS may append to align the payload to 4
    (a String's CDR need not end on a 4-byte boundary)."""
    data = bytes(data)
    extra = data[len(sent):]
    return data[:len(sent)] if len(extra) < 4 and not any(extra) else data


def test_every_message_arrives_in_order_byte_for_byte(sink, bag_dir):
    sink.clear()
    result = _play(bag_dir, '--rate', str(RATE), '--wait-subscribers', '20')
    assert result.returncode == 0, result.stderr
    assert 'starting without a subscriber' not in result.stderr
    recorded = _recorded(bag_dir)
    sink.wait_for({topic: len(data) for topic, data in recorded.items()})
    assert {t: len(d) for t, d in sink.received.items()} == {
        '/clock': TICKS, ODOM: TICKS, ETA: TICKS, WIND: TICKS, DESCRIPTION: 3}
    for topic in TOPICS:
        for data, sent in zip(sink.received[topic], recorded[topic], strict=True):
            assert _unpadded(data, sent) == sent, topic
    # The recorded 1.99 s from the first to the last tick, played 5x faster, takes no less.
    played = re.search(r'played 803 messages of 5 topics in ([0-9.]+) s', result.stderr)
    assert played is not None, result.stderr
    assert float(played.group(1)) >= (TICKS - 1) * TICK_NS * 1e-9 / RATE


def test_clock_is_published_from_log_times_and_topics_are_selected(sink, bag_dir):
    sink.clear()
    result = _play(bag_dir, '--rate', '10', '--clock', '--topics', ODOM, WIND,
                   '--wait-subscribers', '20')
    assert result.returncode == 0, result.stderr
    sink.wait_for({'/clock': TICKS, ODOM: TICKS, WIND: TICKS})
    clocks = [conv.clock_from_msg(rclpy.serialization.deserialize_message(data, Clock))
              for data in sink.received['/clock']]
    assert clocks == [k * TICK_NS for k in range(TICKS)]   # once per log time, none from the bag
    assert (len(sink.received[ODOM]), len(sink.received[WIND])) == (TICKS, TICKS)
    assert sink.received[ETA] == [] and sink.received[DESCRIPTION] == []


def test_qos_round_trips_through_the_metadata_spelling():
    for profile in (topics.LOCKSTEP_QOS, topics.DESCRIPTION_QOS, topics.SENSOR_QOS):
        assert bag_player.qos_from_dict(qos_to_dict(profile)) == profile


def test_recorded_qos_is_used_and_latched_topics_keep_every_message(bag_dir):
    recorded = bag_player.recorded_qos(bag_dir)
    assert recorded[ODOM] == topics.LOCKSTEP_QOS
    latched = bag_player.playback_qos(DESCRIPTION, recorded, 3)
    assert (latched.durability, latched.depth) == (DurabilityPolicy.TRANSIENT_LOCAL, 3)


def _one_sentence(capsys):
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith('bag_player: ')
    return lines[0]


def test_a_corrupt_bag_exits_2_with_one_sentence(bag_dir, tmp_path, capsys):
    broken = tmp_path / 'bag'
    broken.mkdir()
    (broken / 'metadata.yaml').write_bytes((bag_dir / 'metadata.yaml').read_bytes())
    (broken / 'bag_0.mcap').write_bytes((bag_dir / 'bag_0.mcap').read_bytes()[:-300])
    assert bag_player.main(['bag_player', str(broken)]) == 2
    assert 'is truncated or corrupt' in _one_sentence(capsys)


def test_a_foreign_folder_exits_2_with_one_sentence(tmp_path, capsys):
    (tmp_path / 'notes.txt').write_text('not a bag')
    assert bag_player.main(['bag_player', str(tmp_path)]) == 2
    assert _one_sentence(capsys) == (f'bag_player: {tmp_path}/metadata.yaml is missing, so '
                                     f'{tmp_path} is not a rosbag2 bag')


def test_an_unknown_topic_exits_2_with_one_sentence(bag_dir, capsys):
    assert bag_player.main(['bag_player', str(bag_dir), '--topics', '/vr_uav/odm']) == 2
    assert _one_sentence(capsys).startswith(
        f"bag_player: topic '/vr_uav/odm' is not in bag {bag_dir} (it has /clock, ")


def test_the_subprocess_exits_2_on_bad_input(tmp_path):
    result = _play(tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().count('\n') == 0 and 'is not a rosbag2 bag' in result.stderr
