"""`vr_uav_markers BAG_DIR OUT_DIR`: a copy of a bag with the 3D markers added (topic
`markers`, as the visualizer and the offline runner write them), so that an older bag, or one
recorded without the visualizer, opens in Foxglove's 3D panel. OUT_DIR is a new bag: the old
one is never written.

    vr_uav_markers out/run/bag out/run/bag_markers [--rate-hz 25]

Every topic is copied as recorded (schema, QoS, log times); a `markers` topic already in the
bag is left out and rebuilt. The frames come from the bag's odom, actuator_state, reference
and wind/velocity through the visualizer's MarkerFeed, with the geometry, targets and sensor
axis of the setpoint's recorded `description`, and the rate of the visualizer's (else
--rate-hz, else 25 Hz). Bad input: one sentence, exit 2.
"""
import argparse
from pathlib import Path
import sys

from vr_uav_control.errors import ControlError
from vr_uav_control.markers_ros import FEED_TOPICS, marker_feed
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader, BagWriter
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.recover import _profiles

PROG = 'vr_uav_markers'


class _Channel:
    def __init__(self, metadata):
        self.metadata = metadata


def bag_namespace(reader, bag_dir):
    """The namespace of the bag's odom topic; MsgsError if it has none."""
    for name in reader.topics:
        if name.endswith('/' + topics.ODOM):
            return name[:-len(topics.ODOM) - 1] or '/'
    raise MsgsError(f'bag {bag_dir} has no odom topic, so it is no vr_uav flight')


def recorded_parameters(reader, namespace, bag_dir):
    """({setpoint parameters}, {visualizer parameters}) of the bag's descriptions."""
    found = {}
    description = topics.full_name(namespace, topics.DESCRIPTION)
    if description in reader.topics:
        for _, _, msg in reader.messages(description):
            try:
                document = conv.description_from_msg(msg)
            except ValueError:
                continue
            if isinstance(document, dict) and isinstance(document.get('parameters'), dict):
                found.setdefault(document.get('node'), document['parameters'])
    if 'setpoint' not in found:
        raise MsgsError(f'bag {bag_dir} has no setpoint description (topic {description}), '
                        'so the vehicle geometry and targets are unknown')
    return found['setpoint'], found.get('visualizer', {})


def add_markers(bag_dir, out_dir, rate_hz=None):
    """Write out_dir: bag_dir's topics plus `markers`; returns the number of frames."""
    reader = BagReader(bag_dir)
    namespace = bag_namespace(reader, bag_dir)
    inputs = {topics.full_name(namespace, topic): topic for topic in FEED_TOPICS}
    missing = [name for name in inputs if name not in reader.topics]
    if missing:
        raise MsgsError(f'bag {bag_dir} lacks {", ".join(missing)}, which the markers need')
    setpoint, visualizer = recorded_parameters(reader, namespace, bag_dir)
    if rate_hz is not None:
        visualizer = {**visualizer, 'rate_hz': rate_hz}
    feed = marker_feed(setpoint, visualizer)
    markers_topic = topics.full_name(namespace, topics.MARKERS)
    status_topic = topics.full_name(namespace, topics.SETPOINT_STATUS)
    frames = 0
    with BagWriter(out_dir) as writer:
        for name, type_name in reader.topics.items():
            if name != markers_topic:
                definition, metadata = reader.channels[name]
                writer.add_topic(name, type_name, _profiles(_Channel(metadata)),
                                 definition=definition,
                                 hash_string=metadata.get('topic_type_hash', ''))
        for name, log_time_ns, data in reader.raw_messages():
            if name == markers_topic:
                continue
            writer.write(name, data, log_time_ns)
            if name == status_topic:
                feed.add_status(data)
            elif name in inputs:
                for stamp_ns, array in feed.add(inputs[name], data):
                    writer.write_msg(markers_topic, array, stamp_ns)
                    frames += 1
    return frames


def main(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    parser.add_argument('bag_dir', metavar='BAG_DIR', type=Path, help='a vr_uav bag')
    parser.add_argument('out_dir', metavar='OUT_DIR', type=Path,
                        help='new bag folder to write (must not exist)')
    parser.add_argument('--rate-hz', type=float, default=None,
                        help="marker frames per second of sim time (default: the bag's "
                        'visualizer rate_hz, else 25)')
    args = parser.parse_args(argv)
    try:
        frames = add_markers(args.bag_dir, args.out_dir, args.rate_hz)
    except (ControlError, MsgsError, ValueError) as error:
        print(f'{PROG}: {error}', file=sys.stderr)
        return 2
    print(f'{PROG}: {args.out_dir}: {frames} marker frames added to a copy of {args.bag_dir}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
