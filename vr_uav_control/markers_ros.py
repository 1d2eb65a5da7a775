"""markers.Shape frames as visualization_msgs/MarkerArray (the one conversion the visualizer
node, the offline runner and `vr_uav_markers` use), and back (for tests and the renderer).

Every marker of a frame is stamped with the frame's sim time, in frame `world`, lifetime 0
(kept until the next frame replaces it: same namespace and id), ADD.
"""
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from vr_uav_control import markers
from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.conversions import stamp_to_msg
from vr_uav_msgs_py.recording import header_stamp_ns

KINDS = {'arrow': Marker.ARROW, 'cube': Marker.CUBE, 'sphere': Marker.SPHERE,
         'cylinder': Marker.CYLINDER, 'line_strip': Marker.LINE_STRIP,
         'line_list': Marker.LINE_LIST, 'sphere_list': Marker.SPHERE_LIST,
         'text': Marker.TEXT_VIEW_FACING}
KIND_NAMES = {value: name for name, value in KINDS.items()}


def to_marker_array(shapes, stamp_ns, frame_id=topics.WORLD_FRAME):
    """visualization_msgs/MarkerArray of `shapes`, every header (stamp_ns, frame_id)."""
    stamp = stamp_to_msg(stamp_ns)
    markers = []
    for shape in shapes:
        marker = Marker(ns=shape.ns, id=shape.id, type=KINDS[shape.kind], action=Marker.ADD,
                        text=shape.text)
        marker.header.stamp = stamp
        marker.header.frame_id = frame_id
        pose = marker.pose
        pose.position.x, pose.position.y, pose.position.z = shape.position_m
        (pose.orientation.w, pose.orientation.x, pose.orientation.y,
         pose.orientation.z) = shape.quaternion_wxyz
        marker.scale.x, marker.scale.y, marker.scale.z = shape.scale
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = shape.color
        for x, y, z in shape.points:
            point = type(pose.position)()
            point.x, point.y, point.z = x, y, z
            marker.points.append(point)
        markers.append(marker)
    return MarkerArray(markers=markers)


def marker_pose(marker):
    """(position (3,), quaternion wxyz (4,)) of a Marker, as tuples."""
    p, q = marker.pose.position, marker.pose.orientation
    return (p.x, p.y, p.z), (q.w, q.x, q.y, q.z)


def markers_by_key(msg):
    """{(ns, id): Marker} of a MarkerArray."""
    return {(marker.ns, marker.id): marker for marker in msg.markers}


# The lockstep topics a marker frame is built from: every one of them at the frame's stamp.
FEED_TOPICS = (topics.ODOM, topics.ACTUATOR_STATE, topics.REFERENCE, topics.WIND_VELOCITY)
_DECODERS = {topics.ODOM: cdr.decode_odom, topics.ACTUATOR_STATE: cdr.decode_actuators,
             topics.REFERENCE: cdr.decode_reference, topics.WIND_VELOCITY: cdr.decode_vector3}


class MarkerFeed:
    """Marker frames from the graph's messages as CDR bytes: the one code path of the
    visualizer node (its raw subscriptions), the offline runner (the bytes it writes) and
    `vr_uav_markers` (a bag's bytes).

    add(topic, cdr) takes a message of FEED_TOPICS (relative name); once every one of them
    has come for a stamp at which a frame falls (markers.MarkerTrack), it returns
    [(stamp_ns, MarkerArray)]. Stamps complete in order (each topic comes in stamp order);
    a stamp older than the last completed one is dropped. A message at a stamp where no frame
    falls is not decoded (wants). add_status(cdr) takes setpoint/status: its look-at target
    (target_x_m, ...) is shown from the next frame on.
    """

    def __init__(self, config, origin_ns=0):
        self.track = markers.MarkerTrack(config, origin_ns)
        self._pending = {}      # stamp ns -> {topic: decoded}
        self._last_ns = -1
        self._status_target = None

    def wants(self, stamp_ns):
        """True if a message at stamp_ns can be part of a frame."""
        return stamp_ns > self._last_ns and self.track.due(stamp_ns)

    def add(self, topic, data):
        stamp_ns = header_stamp_ns(data)
        if stamp_ns is None or not self.wants(stamp_ns):
            return []
        decoded = _DECODERS[topic](data, topic)
        inputs = self._pending.setdefault(stamp_ns, {})
        inputs[topic] = decoded
        if len(inputs) < len(FEED_TOPICS):
            return []
        for stamp in [stamp for stamp in self._pending if stamp <= stamp_ns]:
            del self._pending[stamp]
        self._last_ns = stamp_ns
        state = frame_state(stamp_ns, inputs, self._status_target)
        return [(stamp_ns, self.emit(self.track.frame(state), stamp_ns, state))]

    def emit(self, shapes, stamp_ns, state):
        """What add() returns per frame: the MarkerArray (a renderer keeps the shapes)."""
        return to_marker_array(shapes, stamp_ns)

    def add_status(self, data):
        try:
            msg = deserialize_message(bytes(data), DiagnosticArray)
            _, _, values = conv.setpoint_status_from_msg(msg)
            target = [float(values[f'target_{axis}_m']) for axis in 'xyz']
        except (IndexError, KeyError, ValueError, RuntimeError):   # none, or not a status
            target = None
        self._status_target = None if target is None else np.array(target)


def frame_state(stamp_ns, inputs, status_target=None):
    """markers.FrameState from the decoded FEED_TOPICS of one stamp."""
    _, position, quaternion, *_ = inputs[topics.ODOM]
    _, thrust, alpha, beta, _ = inputs[topics.ACTUATOR_STATE]
    _, ref_position, ref_quaternion, *_ = inputs[topics.REFERENCE]
    _, air = inputs[topics.WIND_VELOCITY]
    return markers.FrameState(stamp_ns, position, quaternion, thrust, alpha, beta,
                              ref_position, ref_quaternion, air, status_target)


def marker_feed(setpoint_params, visualizer_params):
    """A MarkerFeed from the setpoint's parameters (geometry, targets, sensor axis) and the
    visualizer's (rate_hz; default markers.DEFAULT_RATE_HZ)."""
    rate_hz = visualizer_params.get('rate_hz', markers.DEFAULT_RATE_HZ)
    return MarkerFeed(markers.SceneConfig.from_params(setpoint_params, rate_hz))


def write_frames(bag, namespace, feed, messages):
    """Feed the (relative topic, rclpy msg) of one tick (tick_messages) to `feed`; write the
    frames it returns on `markers` into the BagWriter `bag` at their stamps."""
    for topic, msg in messages:
        if topic in _DECODERS:
            for stamp_ns, array in feed.add(topic, serialize_message(msg)):
                bag.write_msg(topics.full_name(namespace, topics.MARKERS), array, stamp_ns)
