"""One reader of this project's bags, shared by the metrics, the analysis and the figures.

`load_flight(bag_dir)` returns plain numpy arrays per topic, matched by stamp (integer ns of
sim time), plus the resolved parameters each node described on `description`.
"""
import json

import numpy as np

from vr_uav_control.flight_data import FlightLog, Series
from vr_uav_control.kinematics import euler_from_quaternion
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader, message_class
from vr_uav_msgs_py.columnar import extract
from vr_uav_msgs_py.errors import MsgsError

# Numeric fields read straight from the CDR bytes (vr_uav_msgs_py.columnar), per topic.
_STAMP = {'sec': 'header.stamp.sec', 'nanosec': 'header.stamp.nanosec'}
_FIELDS = {
    topics.ODOM: {**_STAMP, **{name: f'pose.pose.{path}' for name, path in (
        ('x', 'position.x'), ('y', 'position.y'), ('z', 'position.z'), ('qw', 'orientation.w'),
        ('qx', 'orientation.x'), ('qy', 'orientation.y'), ('qz', 'orientation.z'))}},
    topics.REFERENCE: {**_STAMP, **{name: f'points[0].{path}' for name, path in (
        ('x', 'transforms[0].translation.x'), ('y', 'transforms[0].translation.y'),
        ('z', 'transforms[0].translation.z'), ('qw', 'transforms[0].rotation.w'),
        ('qx', 'transforms[0].rotation.x'), ('qy', 'transforms[0].rotation.y'),
        ('qz', 'transforms[0].rotation.z'), ('vx', 'velocities[0].linear.x'),
        ('vy', 'velocities[0].linear.y'), ('vz', 'velocities[0].linear.z'))}},
    topics.ACTUATOR_CMD: {**_STAMP, 'effort': 'effort', 'position': 'position'},
    topics.UNALLOCATED: {**_STAMP, **{axis: f'wrench.{kind}.{axis[-1]}' for kind, axes in (
        ('force', ('fx', 'fy', 'fz')), ('torque', ('tx', 'ty', 'tz'))) for axis in axes}},
    topics.ETA_HAT: {'data': 'data'},
}
_FIELDS[topics.WIND_WRENCH] = _FIELDS[topics.UNALLOCATED]


def _stamps(columns):
    return columns['sec'] * 1_000_000_000 + columns['nanosec']


def _euler(columns):
    quaternions = np.stack([columns[k] for k in ('qw', 'qx', 'qy', 'qz')], axis=1)
    return np.array([euler_from_quaternion(q) for q in quaternions]).reshape(-1, 3)


def _pose(columns):
    return np.column_stack((columns['x'], columns['y'], columns['z'], _euler(columns)))


def _reference(columns):
    return np.column_stack((_pose(columns), columns['vx'], columns['vy'], columns['vz']))


def _wrench(columns):
    return np.column_stack([columns[k] for k in ('fx', 'fy', 'fz', 'tx', 'ty', 'tz')])


def _namespace(topic_names):
    for name in topic_names:
        if name.endswith('/' + topics.ODOM):
            return name[:-len(topics.ODOM) - 1] or '/'
    return topics.DEFAULT_NAMESPACE


def _joint_slices(reader, topic, bag_dir):
    """Indices of thrust (spin effort) and tilts (alpha, beta position) in the joint arrays.

    Every JointState of one topic carries the same joints in the same order (the first
    message's order is used for all of them).
    """
    _, _, first = next(reader.messages(topic))
    order = {name: index for index, name in enumerate(first.name)}
    try:
        spin = [order[name] for name in topics.SPIN_JOINTS]
        alpha = [order[f'rotor{i}_alpha'] for i in range(1, topics.ROTOR_COUNT + 1)]
        beta = [order[f'rotor{i}_beta'] for i in range(1, topics.ROTOR_COUNT + 1)]
    except KeyError as missing:
        raise MsgsError(f'{topic} in {bag_dir} has no joint {missing}') from None
    return spin, alpha + beta


def load_flight(bag_dir):
    """Read a bag of this project's layout into a FlightLog (MsgsError if it is not one)."""
    reader = BagReader(bag_dir)
    namespace = _namespace(reader.topics)
    present = {topic: topics.full_name(namespace, topic) for topic in _FIELDS}
    present = {topic: name for topic, name in present.items() if name in reader.topics}
    raw = {name: [] for name in present.values()}
    log_times = {name: [] for name in present.values()}
    for name, log_time_ns, data in reader.raw_messages(list(raw), log_time_order=False):
        raw[name].append(data)
        log_times[name].append(log_time_ns)
    columns = {}
    for topic, name in present.items():
        try:
            columns[topic] = extract(raw[name], message_class(reader.topics[name]),
                                     _FIELDS[topic])
        except ValueError as error:
            raise MsgsError(f'{name} in {bag_dir} does not decode: {error}') from None
    series = {}
    for topic, build in ((topics.ODOM, _pose), (topics.REFERENCE, _reference),
                         (topics.UNALLOCATED, _wrench), (topics.WIND_WRENCH, _wrench)):
        if topic in columns:
            series[topic] = _series(_stamps(columns[topic]), build(columns[topic]))
    if topics.ETA_HAT in columns:
        series[topics.ETA_HAT] = _series(np.asarray(log_times[present[topics.ETA_HAT]]),
                                         columns[topics.ETA_HAT]['data'][:, None])
    thrust = tilt = None
    if topics.ACTUATOR_CMD in columns and raw[present[topics.ACTUATOR_CMD]]:
        spin, tilts = _joint_slices(reader, present[topics.ACTUATOR_CMD], bag_dir)
        actuators = columns[topics.ACTUATOR_CMD]
        stamps = _stamps(actuators)
        thrust = _series(stamps, actuators['effort'][:, spin])
        tilt = _series(stamps, actuators['position'][:, tilts])
    return FlightLog(str(bag_dir), namespace, _descriptions(reader, namespace),
                     series.get(topics.ODOM), series.get(topics.REFERENCE), thrust, tilt,
                     series.get(topics.ETA_HAT), series.get(topics.UNALLOCATED),
                     series.get(topics.WIND_WRENCH), dict(reader.message_counts))


def _descriptions(reader, namespace):
    """node name -> resolved parameters, from the `description` messages (JSON)."""
    topic = topics.full_name(namespace, topics.DESCRIPTION)
    if topic not in reader.topics:
        return {}
    descriptions = {}
    for _, _, msg in reader.messages(topic):
        document = json.loads(msg.data)
        descriptions[document.get('node', 'unknown')] = document.get('parameters', {})
    return descriptions


def _series(stamps, values):
    """Series sorted by stamp (stable), or None when the topic had no message."""
    if len(stamps) == 0:
        return None
    stamps = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(stamps, kind='stable')
    return Series(stamps[order], np.asarray(values)[order])
