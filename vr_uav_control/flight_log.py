"""One reader of this project's bags, shared by the metrics, the analysis and the figures.

`load_flight(bag_dir)` returns plain numpy arrays per topic, matched by stamp (integer ns of
sim time), plus the resolved parameters each node described on `description`.
"""
import json

import numpy as np

from vr_uav_control.flight_data import FlightLog, Series
from vr_uav_control.kinematics import euler_from_quaternion
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader


def _pose(msg):
    stamp, position, quaternion, _, _ = conv.odom_from_msg(msg)
    return stamp, np.concatenate((position, euler_from_quaternion(quaternion)))


def _reference(msg):
    stamp, position, quaternion, velocity, _, _, _ = conv.reference_from_msg(msg)
    return stamp, np.concatenate((position, euler_from_quaternion(quaternion), velocity))


def _actuators(msg):
    stamp, thrust, alpha, beta, _ = conv.actuators_from_msg(msg)
    return stamp, np.concatenate((thrust, alpha, beta))


def _wrench(msg):
    stamp, force, torque = conv.wrench_from_msg(msg)
    return stamp, np.concatenate((force, torque))


def _namespace(topic_names):
    for name in topic_names:
        if name.endswith('/' + topics.ODOM):
            return name[:-len(topics.ODOM) - 1] or '/'
    return topics.DEFAULT_NAMESPACE


def load_flight(bag_dir):
    """Read a bag of this project's layout into a FlightLog (BagError if it is not one)."""
    reader = BagReader(bag_dir)
    namespace = _namespace(reader.topics)

    def name(topic):
        return topics.full_name(namespace, topic)

    decoders = {name(topics.ODOM): ('pose', _pose),
                name(topics.REFERENCE): ('reference', _reference),
                name(topics.ACTUATOR_CMD): ('actuators', _actuators),
                name(topics.UNALLOCATED): ('unallocated', _wrench),
                name(topics.WIND_WRENCH): ('wind_wrench', _wrench)}
    rows = {key: ([], []) for key, _ in decoders.values()}
    rows['eta_hat'] = ([], [])
    descriptions = {}
    eta_topic, description_topic = name(topics.ETA_HAT), name(topics.DESCRIPTION)
    wanted = [*decoders, eta_topic, description_topic]
    for topic, log_time_ns, msg in reader.messages([t for t in wanted if t in reader.topics]):
        if topic == description_topic:
            document = json.loads(msg.data)
            descriptions[document.get('node', 'unknown')] = document.get('parameters', {})
        elif topic == eta_topic:
            rows['eta_hat'][0].append(log_time_ns)
            rows['eta_hat'][1].append([msg.data])
        else:
            key, decode = decoders[topic]
            stamp, values = decode(msg)
            rows[key][0].append(stamp)
            rows[key][1].append(values)
    series = {key: _series(*columns) for key, columns in rows.items()}
    actuators = series.pop('actuators')
    return FlightLog(
        str(bag_dir), namespace, descriptions, series['pose'], series['reference'],
        None if actuators is None else Series(actuators.stamp_ns, actuators.values[:, :4]),
        None if actuators is None else Series(actuators.stamp_ns, actuators.values[:, 4:]),
        series['eta_hat'], series['unallocated'], series['wind_wrench'],
        dict(reader.message_counts))


def _series(stamps, values):
    if not stamps:
        return None
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind='stable')
    return Series(np.asarray(stamps, dtype=np.int64)[order], np.asarray(values)[order])
