"""bag_player: republish a recorded bag on the ROS graph with its recorded timing, like
`ros2 bag play`, so RViz, Foxglove or any node can consume a recorded flight.

    bag_player out/latest/6.3_arcfc/bag --rate 2 --clock --topics /vr_uav/odom /vr_uav/reference

- Messages go out raw (the recorded CDR bytes, never deserialized) in log-time order; message k
  is published at wall time start + (log_time_k - log_time_0) / rate. A player that falls
  behind publishes at once, and drops nothing.
- QoS: each topic's first offered profile in the bag's metadata.yaml, else
  `vr_uav_msgs_py.topics.qos_for`. A transient-local topic keeps every recorded message
  (depth >= its message count), so a late subscriber still gets each node's `description`,
  as from the live graph, where each node latches its own.
- `--clock`: rosgraph_msgs/Clock on /clock once per distinct log time, just before the
  messages of that time; the bag's own /clock is then not replayed.
- Before the first message the player waits until every topic it publishes has a subscriber,
  at most `--wait-subscribers` seconds (0: start at once); at the end it waits (at most
  FLUSH_TIMEOUT_S) until reliable subscribers acknowledged everything.
- A folder that is not a bag of this layout, a corrupt file or an unknown --topics name: one
  sentence on stderr, exit code 2.
- SIGINT or SIGTERM stops the playing between two messages (ros_node.STOP: rclpy's own
  handlers would shut the context down under a publish); exit code 0, no flush.
"""
import argparse
from pathlib import Path
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
import yaml

from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import METADATA_FILE, BagReader
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.msg_definitions import message_class
from vr_uav_msgs_py.ros_node import STOP, teardown_deadline

NODE_NAME = 'bag_player'
POLL_S = 0.01           # s, how often the subscriber wait looks at the match counts
STOP_POLL_S = 0.05      # s, longest sleep between two looks at the stop request
FLUSH_TIMEOUT_S = 5.0   # s, longest wait for acknowledgements after the last message
_POLICIES = {'history': HistoryPolicy, 'reliability': ReliabilityPolicy,
             'durability': DurabilityPolicy, 'liveliness': LivelinessPolicy}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def _policy(enum, value):
    """A QoS policy from rosbag2's spelling: a name ('keep_last') or, in old bags, an int."""
    return enum(value) if isinstance(value, int) else enum[str(value).upper()]


def qos_from_dict(profile):
    """QoSProfile of one offered profile as rosbag2 metadata writes it (bag.qos_to_dict)."""
    settings = {name: _policy(enum, profile[name]) for name, enum in _POLICIES.items()}
    for name in _DURATIONS:
        value = profile.get(name, {'sec': 0, 'nsec': 0})
        settings[name] = Duration(seconds=int(value['sec']), nanoseconds=int(value['nsec']))
    return QoSProfile(depth=int(profile['depth']), **settings,
                      avoid_ros_namespace_conventions=bool(
                          profile.get('avoid_ros_namespace_conventions', False)))


def recorded_qos(bag_dir):
    """{topic: QoSProfile} of the first offered profile per topic in metadata.yaml; topics
    whose profiles are absent or unreadable are left out (they get topics.qos_for)."""
    document = yaml.safe_load((bag_dir / METADATA_FILE).read_text(encoding='utf-8'))
    found = {}
    for entry in document['rosbag2_bagfile_information'].get('topics_with_message_count', []):
        metadata = entry.get('topic_metadata', {})
        offered = metadata.get('offered_qos_profiles') or []
        if isinstance(offered, str):  # metadata versions < 9 hold a YAML string
            offered = yaml.safe_load(offered) or []
        try:
            found[metadata['name']] = qos_from_dict(offered[0])
        except (KeyError, IndexError, TypeError, ValueError):
            continue
    return found


def playback_qos(topic, recorded, message_count):
    """The profile `topic` is republished with (see the module docstring)."""
    profile = recorded.get(topic) or topics.qos_for(topic)
    if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        profile = QoSProfile(**{name: getattr(profile, name) for name in (
            'history', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
            'liveliness_lease_duration', 'avoid_ros_namespace_conventions')},
            depth=max(profile.depth, message_count))
    return profile


class BagPlayer(Node):
    """One publisher per replayed topic (plus /clock with clock=True); `play` sends the bag."""

    def __init__(self, reader, bag_dir, selected, *, rate, clock):
        super().__init__(NODE_NAME)
        self._bag = reader
        self._speed = rate
        recorded = recorded_qos(bag_dir)
        self._replayed = [t for t in selected if not (clock and t == topics.CLOCK)]
        self._topic_publishers = {
            topic: self.create_publisher(
                message_class(reader.topics[topic]), topic,
                playback_qos(topic, recorded, reader.message_counts.get(topic, 0)))
            for topic in self._replayed}
        self._clock_publisher = None
        if clock:
            self._clock_publisher = self.create_publisher(Clock, topics.CLOCK,
                                                          topics.qos_for(topics.CLOCK))

    def _all_publishers(self):
        clock = [self._clock_publisher] if self._clock_publisher is not None else []
        return [*self._topic_publishers.values(), *clock]

    def wait_for_subscribers(self, timeout_s, stopped=lambda: False):
        """Wait until every publisher is matched, at most timeout_s or until stopped() is
        true; the unmatched topics."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self._unmatched() and not stopped():
            time.sleep(POLL_S)
        unmatched = self._unmatched()
        if unmatched and not stopped():
            self.get_logger().warning(f'starting without a subscriber on {", ".join(unmatched)}')
        return unmatched

    def _unmatched(self):
        return [pub.topic_name for pub in self._all_publishers()
                if pub.get_subscription_count() == 0]

    def play(self, stopped=lambda: False):
        """Publish every selected message at its recorded time / rate, until stopped() is
        true (looked at before each message and every STOP_POLL_S of a wait).

        Returns (message count, wall seconds from the first to the last publication)."""
        start_s, first_ns, last_clock_ns, count = time.monotonic(), None, None, 0
        for topic, log_time_ns, data in self._bag.raw_messages(self._replayed):
            first_ns = log_time_ns if first_ns is None else first_ns
            due_s = start_s + (log_time_ns - first_ns) * 1e-9 / self._speed
            while not stopped() and (delay_s := due_s - time.monotonic()) > 0:
                time.sleep(min(delay_s, STOP_POLL_S))
            if stopped() or not self.context.ok():
                break
            if self._clock_publisher is not None and log_time_ns != last_clock_ns:
                self._clock_publisher.publish(conv.clock_to_msg(log_time_ns))
                last_clock_ns = log_time_ns
            self._topic_publishers[topic].publish(data)
            count += 1
        return count, time.monotonic() - start_s

    def flush(self):
        """Wait until reliable subscribers acknowledged every message (FLUSH_TIMEOUT_S)."""
        deadline = time.monotonic() + FLUSH_TIMEOUT_S
        for publisher in self._all_publishers():
            remaining_s = max(deadline - time.monotonic(), 0.0)
            publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining_s * 1e9)))


def _positive(text):
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f'must be > 0 (got {text})')
    return value


def _non_negative(text):
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f'must be >= 0 (got {text})')
    return value


def parse_arguments(argv):
    parser = argparse.ArgumentParser(prog=NODE_NAME, description=__doc__.split('\n')[0])
    parser.add_argument('bag', metavar='BAG_DIR', help='rosbag2 bag folder (metadata.yaml)')
    parser.add_argument('--rate', type=_positive, default=1.0,
                        help='playback speed factor (default 1.0)')
    parser.add_argument('--clock', action='store_true',
                        help='publish /clock from the log times')
    parser.add_argument('--topics', nargs='+', metavar='T', help='replay only these topics')
    parser.add_argument('--wait-subscribers', type=_non_negative, default=5.0, metavar='S',
                        help='longest wait for subscribers before playing, s (default 5)')
    return parser.parse_args(argv)


def open_bag(options):
    """(BagReader, selected topics) of the options; MsgsError on bad input."""
    reader = BagReader(options.bag)
    selected = options.topics or sorted(reader.topics)
    for topic in selected:
        if topic not in reader.topics:
            raise MsgsError(f"topic '{topic}' is not in bag {options.bag} (it has "
                            f"{', '.join(sorted(reader.topics))})")
        message_class(reader.topics[topic])
    return reader, selected


def main(args=None):
    """Play the bag; 0 when played or stopped by SIGINT/SIGTERM, 2 with one sentence for bad
    input. Everything runs in this thread: a stop ends the playing between two messages,
    then the node is destroyed and the context shut down, in that order."""
    options = parse_arguments(remove_ros_args(args if args is not None else sys.argv)[1:])
    try:
        reader, selected = open_bag(options)
    except MsgsError as error:
        print(f'{NODE_NAME}: {error}', file=sys.stderr)
        return 2
    STOP.install()  # from here on, for the rest of the process
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = BagPlayer(reader, Path(options.bag), selected, rate=options.rate,
                         clock=options.clock)
        _play(node, options, len(selected))
    except MsgsError as error:  # a chunk found corrupt while playing
        print(f'{NODE_NAME}: {error}', file=sys.stderr)
        return 2
    finally:
        teardown_deadline()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        STOP.ignore()
    return 0


def _play(node, options, topic_count):
    """Wait for subscribers, play, flush (not after a stop signal) and say what was done."""
    def stopped():
        return STOP.requested

    node.wait_for_subscribers(options.wait_subscribers, stopped)
    count, elapsed_s = node.play(stopped)
    if stopped():
        node.get_logger().info(f'stopped on {STOP.first.name} after {count} messages of '
                               f'{topic_count} topics in {elapsed_s:.3f} s')
        return
    node.flush()
    node.get_logger().info(f'played {count} messages of {topic_count} topics in '
                           f'{elapsed_s:.3f} s')


if __name__ == '__main__':
    sys.exit(main())
