"""One reader of this project's bags, shared by the metrics, the analysis and the figures.

`load_flight(bag_dir)` returns plain numpy arrays per topic, matched by stamp (integer ns of
sim time), plus the resolved parameters each node described on `description`.

The bag holds what was on the wire, foreign and malformed messages too (any node on the
domain may publish on the graph's topics). Only the graph's own stream of each topic is read,
by what a lockstep topic is: one message per tick from one writer, stamps strictly growing.
Per topic, in the bag's write order (the order the recorder took them, each writer's in its
publication order), a message is skipped, with a count per topic and reason
(FlightLog.skipped, reported in metrics.json):
  - 'malformed': it does not deserialize, a field the analysis reads is missing, a sequence
    has another length than most messages' (columnar.extract_valid), an actuator_cmd does
    not carry the graph's twelve joints (cdr.decode_actuators, as the plant reads it), or an
    input of the plant (actuator_cmd, wind/wrench) carries NaN or inf, which the plant refuses
    and the graph's writers never send;
  - of the rest, the graph's stream is the longest run of strictly growing stamps in write
    order (of several such runs, the earliest-written: graph_stream); a message outside it
    is a 'duplicate stamp' if the run has its stamp (the first written wins, as in the
    nodes' stamp books), else 'out of order' (stale, stamped ahead, a restarted writer's
    backlog).
Limits: frames are not checked (the nodes ignore them too); a foreign message stamped between
two of the graph's consecutive ticks, or at a tick and written before the graph's own
message of it, cannot be told from the graph's in a bag and is read.
"""
import bisect
import json

import numpy as np

from vr_uav_control.flight_data import FlightLog, Series, pose_rows, reference_rows
from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.bag import BagReader
from vr_uav_msgs_py.columnar import extract_valid
from vr_uav_msgs_py.msg_definitions import message_class
from vr_uav_msgs_py.wire_guard import MALFORMED

MALFORMED_REASON = 'malformed'
DUPLICATE_REASON = 'duplicate stamp'
ORDER_REASON = 'out of order'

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
    topics.UNALLOCATED: {**_STAMP, **{axis: f'wrench.{kind}.{axis[-1]}' for kind, axes in (
        ('force', ('fx', 'fy', 'fz')), ('torque', ('tx', 'ty', 'tz'))) for axis in axes}},
    topics.ETA_HAT: {'data': 'data'},
}
_FIELDS[topics.WIND_WRENCH] = _FIELDS[topics.UNALLOCATED]
_FIELDS[topics.CRASH] = {**_STAMP, **{axis: f'vector.{axis}' for axis in 'xyz'}}
_READ = (*_FIELDS, topics.ACTUATOR_CMD)
# Topics whose reader (the plant) refuses a non-finite message (wire_guard.finite).
_FINITE = (topics.ACTUATOR_CMD, topics.WIND_WRENCH)


def _stamps(columns):
    return columns['sec'] * 1_000_000_000 + columns['nanosec']


def _wrench(columns):
    return np.column_stack([columns[k] for k in ('fx', 'fy', 'fz', 'tx', 'ty', 'tz')])


_BUILDS = {topics.ODOM: pose_rows, topics.REFERENCE: reference_rows, topics.UNALLOCATED: _wrench,
           topics.WIND_WRENCH: _wrench, topics.ETA_HAT: lambda columns: columns['data'][:, None],
           topics.CRASH: lambda columns: np.column_stack([columns[k] for k in 'xyz'])}


def _namespace(topic_names):
    for name in topic_names:
        if name.endswith('/' + topics.ODOM):
            return name[:-len(topics.ODOM) - 1] or '/'
    return topics.DEFAULT_NAMESPACE


def _longest_increasing(values):
    """Positions of the longest strictly increasing subsequence of `values` (n,), ascending;
    of several, the one of the earliest positions (the earliest-written messages win).

    O(n log n): the longest run starting at each position (patience sorting from the end),
    then the first position that can still start a run of the length left, in order.
    """
    values = values.tolist()
    tails, starting = [], [0] * len(values)
    for position in range(len(values) - 1, -1, -1):
        length = bisect.bisect_left(tails, -values[position])
        if length == len(tails):
            tails.append(-values[position])
        else:
            tails[length] = -values[position]
        starting[position] = length + 1
    run, left, last = [], len(tails), None
    for position, value in enumerate(values):
        if left and starting[position] == left and (last is None or value > last):
            run.append(position)
            left, last = left - 1, value
    return np.array(run, dtype=np.int64)


def graph_stream(stamps):
    """The messages of one lockstep topic that are its writer's stream (module docstring):
    the longest run of strictly growing stamps in write order, of several the earliest-written
    (so of two messages of one stamp the first wins, and one stamped ahead does not take the
    stamp from the graph's own message).

    stamps: (n,) int ns in the bag's write order. Returns (kept positions (k,) ascending,
    {reason: count} of the others: 'duplicate stamp' if a kept message has its stamp, else
    'out of order').
    """
    stamps = np.asarray(stamps, dtype=np.int64)
    if stamps.size < 2 or np.all(np.diff(stamps) > 0):
        return np.arange(stamps.size), {}
    kept = _longest_increasing(stamps)
    left = np.setdiff1d(np.arange(stamps.size), kept, assume_unique=True)
    duplicates = int(np.isin(stamps[left], stamps[kept]).sum())
    return kept, _nonzero({DUPLICATE_REASON: duplicates, ORDER_REASON: left.size - duplicates})


def _nonzero(counts):
    return {reason: count for reason, count in counts.items() if count}


def _actuators(raw):
    """(stamps (n,), [thrust (n, 4) N, tilts (n, 8) alpha then beta rad, rotor speeds (n, 4)
    rad/s]) of the actuator_cmd messages that decode, joints found by name as the plant does."""
    rows = []
    for data in raw:
        try:
            stamp_ns, thrust, alpha, beta, speed = cdr.decode_actuators(data)
        except MALFORMED:
            continue
        rows.append((stamp_ns, thrust, np.concatenate((alpha, beta)), speed))
    stamps = np.array([row[0] for row in rows], dtype=np.int64)
    rotors = topics.ROTOR_COUNT
    return stamps, [np.array([row[i] for row in rows]).reshape(len(rows), width)
                    for i, width in ((1, rotors), (2, 2 * rotors), (3, rotors))]


def _topic_series(topic, msg_type, raw, log_times):
    """([Series or None, ...], {reason: count} skipped) of one topic's messages (write order):
    actuator_cmd gives thrust and tilts, any other topic its one series."""
    if topic == topics.ACTUATOR_CMD:
        stamps, values = _actuators(raw)
    else:
        columns, kept, _ = extract_valid(raw, message_class(msg_type), _FIELDS[topic])
        stamps = (np.asarray(log_times, dtype=np.int64)[kept] if topic == topics.ETA_HAT
                  else _stamps(columns))
        values = [_BUILDS[topic](columns)]
    if topic in _FINITE:
        finite = np.all([np.isfinite(value).all(axis=1) for value in values], axis=0)
        stamps, values = stamps[finite], [value[finite] for value in values]
    stream, skipped = graph_stream(stamps)
    skipped = _nonzero({MALFORMED_REASON: len(raw) - len(stamps), **skipped})
    return [_series(stamps[stream], value[stream]) for value in values[:2]], skipped


def load_flight(bag_dir):
    """Read a bag of this project's layout into a FlightLog (MsgsError if it is not one);
    only each topic's graph stream (module docstring)."""
    reader = BagReader(bag_dir)
    namespace = _namespace(reader.topics)
    present = {topic: topics.full_name(namespace, topic) for topic in _READ}
    present = {topic: name for topic, name in present.items() if name in reader.topics}
    raw = {name: [] for name in present.values()}
    log_times = {name: [] for name in present.values()}
    for name, log_time_ns, data in reader.raw_messages(list(raw), log_time_order=False):
        raw[name].append(data)
        log_times[name].append(log_time_ns)
    series, skipped = {}, {}
    for topic, name in present.items():
        series[topic], dropped = _topic_series(topic, reader.topics[name], raw[name],
                                               log_times[name])
        if dropped:
            skipped[name] = dropped
    thrust, tilt = series.get(topics.ACTUATOR_CMD, (None, None))
    one = {topic: found[0] for topic, found in series.items()}
    return FlightLog(str(bag_dir), namespace, _descriptions(reader, namespace),
                     one.get(topics.ODOM), one.get(topics.REFERENCE), thrust, tilt,
                     one.get(topics.ETA_HAT), one.get(topics.UNALLOCATED),
                     one.get(topics.WIND_WRENCH), dict(reader.message_counts), skipped,
                     crash=one.get(topics.CRASH),
                     allocator_fallbacks=_allocator_fallbacks(reader, namespace))


def _allocator_fallbacks(reader, namespace):
    """The allocator's count of failed limited solves (its /diagnostics WARN statuses of
    this namespace; the largest count reported), 0 when it reported none."""
    if topics.DIAGNOSTICS not in reader.topics:
        return 0
    return max((conv.allocator_fallbacks_from_msg(msg, namespace)
                for _, _, msg in reader.messages(topics.DIAGNOSTICS)), default=0)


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
