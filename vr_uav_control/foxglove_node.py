"""`foxglove_node` (node 'foxglove'): the graph live in Foxglove, over its WebSocket protocol
(the foxglove-sdk server, subprotocol foxglove.sdk.v1 in foxglove-sdk 0.30).

Each forwarded topic is one channel with a `ros2msg` schema (the message definition the bags
carry, vr_uav_msgs_py.msg_definitions) and `cdr` messages: the bytes as they were on the wire
(raw subscriptions, nothing decoded or re-encoded), logged at their sim-time stamp. The
server's time follows /clock (broadcast_time), so Foxglove's clock is sim time. The advertised
topics follow the graph: every DISCOVERY_S (wall) a topic of `topics` that has a publisher is
advertised and subscribed; one whose last publisher left is unadvertised. It works the same
beside bag_player (a bag replayed into Foxglove).

One channel is derived, not forwarded: `<namespace>/tf` (foxglove.FrameTransforms) with the
transform world -> base_link of each odom message (its pose, its stamp), so that Foxglove's 3D
panel can follow the vehicle (config/foxglove_layout.json follows base_link). The graph has no
tf2_msgs (not on the registry this package installs from), so bags carry no transforms: a bag
opened as a file shows the markers in `world`, without following.

Parameters: `address` (default 127.0.0.1), `port` (8765; 0 = any free port), `topics` (unset:
every vr_uav topic of the namespace, /clock and /diagnostics). The server is unauthenticated:
keep it on loopback and reach it over SSH (`ssh -L 8765:127.0.0.1:8765 HOST`).

    ros2 run vr_uav_control foxglove_node --ros-args -r __ns:=/vr_uav
"""
import functools
import sys

import foxglove
from foxglove import Channel, Schema
from foxglove.channels import FrameTransformsChannel
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
from foxglove.websocket import Capability
from rclpy.qos import QoSProfile, ReliabilityPolicy

from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py.msg_definitions import message_class, message_definition
from vr_uav_msgs_py.recording import header_stamp_ns, is_stamped, stamp_offset
from vr_uav_msgs_py.ros_node import SIM_CLOCK_QOS, RoleNode, publish_description, run
from vr_uav_msgs_py.ros_params import declare_parameters

DISCOVERY_S = 0.5       # s wall, between two looks at the graph's topics
SERVER_NAME = 'vr_uav'
LIVE_DEPTH = 100        # reader history of a forwarded lockstep topic (best effort)
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
TF_TOPIC = 'tf'         # the derived world -> base_link channel, under the namespace


def default_topics(namespace):
    """Every vr_uav topic under `namespace` (/clock and /diagnostics are global)."""
    return [topics.full_name(namespace, name) for name in topics.TOPIC_CLASSES]


def live_qos(topic):
    """A viewer's profile: latched topics as offered (a late client gets them), the rest best
    effort (no writer ever waits for the viewer)."""
    offered = topics.qos_for(topic)
    if offered.durability == topics.DESCRIPTION_QOS.durability:
        return QoSProfile(history=offered.history, depth=50, reliability=offered.reliability,
                          durability=offered.durability)
    return QoSProfile(history=offered.history, depth=LIVE_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=offered.durability)


def body_transform(stamp_ns, position_m, quaternion_wxyz):
    """foxglove FrameTransforms world -> base_link of an odom pose at stamp_ns."""
    w, x, y, z = (float(v) for v in quaternion_wxyz)
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return FrameTransforms(transforms=[FrameTransform(
        timestamp=Timestamp(sec, nsec), parent_frame_id=topics.WORLD_FRAME,
        child_frame_id=topics.BODY_FRAME,
        translation=Vector3(x=float(position_m[0]), y=float(position_m[1]),
                            z=float(position_m[2])),
        rotation=Quaternion(x=x, y=y, z=z, w=w))])


def ros2msg_schema(type_name):
    """The foxglove Schema of 'pkg/msg/Type': name and ros2msg text as a bag carries them."""
    return Schema(name=type_name, encoding=SCHEMA_ENCODING,
                  data=message_definition(type_name).encode())


class FoxgloveNode(RoleNode):
    """Forwards the graph's topics raw to a Foxglove WebSocket server."""

    ROLE = 'foxglove'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        namespace = self.get_namespace()
        listed = self.params.get('topics') or default_topics(namespace)
        self._wanted = list(dict.fromkeys(topics.full_name(namespace, t) for t in listed))
        self._latest_clock_ns = 0
        self._forwarded = {}    # topic -> (Channel, subscription)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self.server = foxglove.start_server(
            name=SERVER_NAME, host=self.params['address'], port=self.params['port'],
            capabilities=[Capability.Time])
        self.get_logger().info(
            f"serving the graph on ws://{self.params['address']}:{self.server.port} "
            '(Foxglove: Open connection, Foxglove WebSocket; unauthenticated)')
        self.create_subscription(topics.TOPIC_CLASSES[topics.CLOCK], topics.CLOCK,
                                 self._on_clock, SIM_CLOCK_QOS, raw=True)
        self._tf = FrameTransformsChannel(topics.full_name(namespace, TF_TOPIC))
        self._odom = topics.full_name(namespace, topics.ODOM)
        self._discover()
        self.wall_timer(DISCOVERY_S, self._discover)

    def _on_clock(self, data):
        stamp_ns = header_stamp_ns(data)
        if stamp_ns is not None:
            self._latest_clock_ns = stamp_ns
            self.server.broadcast_time(stamp_ns)

    def _discover(self):
        """Advertise the wanted topics that have a publisher; unadvertise the others."""
        types = dict(self.get_topic_names_and_types())
        for topic in self._wanted:
            published = topic in types and self.count_publishers(topic) > 0
            if published and topic not in self._forwarded:
                self._forward(topic, types[topic][0])
            elif not published and topic in self._forwarded:
                channel, subscription = self._forwarded.pop(topic)
                self.destroy_subscription(subscription)
                channel.close()

    def _forward(self, topic, type_name):
        try:
            msg_class = message_class(type_name)
            schema = ros2msg_schema(type_name)
        except ValueError as error:     # a type this install does not know
            self.get_logger().warning(f'{topic} is not forwarded: {error}')
            self._wanted.remove(topic)
            return
        channel = Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING)
        offset = stamp_offset(msg_class) if is_stamped(msg_class) else None
        subscription = self.create_subscription(
            msg_class, topic, functools.partial(self._on_message, channel, offset),
            live_qos(topic), raw=True)
        self._forwarded[topic] = (channel, subscription)

    def _on_message(self, channel, offset, data):
        stamp_ns = None if offset is None else header_stamp_ns(data, offset)
        channel.log(bytes(data), log_time=self._latest_clock_ns if stamp_ns is None
                    else stamp_ns)
        if channel.topic() == self._odom:
            try:
                self._tf.log(body_transform(*cdr.decode_odom(data)[:3]), log_time=stamp_ns)
            except ValueError:      # a malformed odom: forwarded as it was, no transform
                pass

    def destroy_node(self):
        server = getattr(self, 'server', None)
        if server is not None:
            server.stop()
        return super().destroy_node()


def main(args=None):
    return run(FoxgloveNode, args)


if __name__ == '__main__':
    sys.exit(main())
