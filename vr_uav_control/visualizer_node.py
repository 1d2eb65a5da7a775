"""`visualizer_node` (node 'visualizer'): the 3D scene of the flight on `markers`
(visualization_msgs/MarkerArray, frame `world`, every marker stamped at its frame's sim time),
`rate_hz` frames per second of sim time (vr_uav_control.markers).

It reads odom, actuator_state (the realized tilts and thrusts), reference and wind/velocity
raw, and builds a frame once all four have come for a stamp at which one falls (the first tick
at or after each 1 / rate_hz), with the geometry, targets and sensor axis of the setpoint's
latched `description` and the look-at target of `setpoint/status`: the offline runner and
`vr_uav_markers` build theirs from the same bytes through the same MarkerFeed. It is no
lockstep role: no node waits for it (a writer's history is kept whether it reads or not), a
late start still gets the publishers' transient-local history (so its frames are the offline
runner's from tick 0), and a message at a stamp where no frame falls is dropped undecoded
(nice 19 by default).

    ros2 run vr_uav_control visualizer_node --ros-args --params-file config/vr_uav.yaml \\
        -r __ns:=/vr_uav
"""
from collections import deque
import functools
import sys

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from vr_uav_control.markers import check_rate
from vr_uav_control.markers_ros import FEED_TOPICS, marker_feed
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.ros_node import RoleNode, publish_description, run
from vr_uav_msgs_py.ros_params import declare_parameters

# Every node's latched description (one per writer) reaches a late reader.
DESCRIPTIONS_QOS = QoSProfile(history=topics.DESCRIPTION_QOS.history, depth=50,
                              reliability=topics.DESCRIPTION_QOS.reliability,
                              durability=topics.DESCRIPTION_QOS.durability)
SETPOINT_ROLE = 'setpoint'
# Input messages kept until the setpoint's description has come (4 s of ticks at 250 Hz).
HELD_MESSAGES = 4000


class VisualizerNode(RoleNode):
    """Marker frames from the graph's topics; publishes, never answers a tick."""

    ROLE = 'visualizer'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        check_rate(self.params['rate_hz'])
        self.feed = None            # until the setpoint's description came
        self._publisher = self.create_publisher(MarkerArray, topics.MARKERS,
                                                topics.qos_for(topics.MARKERS))
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self.create_subscription(String, topics.DESCRIPTION, self._on_description,
                                 DESCRIPTIONS_QOS)
        self.create_subscription(DiagnosticArray, topics.SETPOINT_STATUS, self._on_status,
                                 topics.DESCRIPTION_QOS, raw=True)
        self._status = None
        self._held = deque(maxlen=HELD_MESSAGES)
        self._warned = False
        for topic in FEED_TOPICS:
            self.subscribe_raw(topics.TOPIC_CLASSES[topic], topic, lambda data: (data,),
                               functools.partial(self._on_input, topic))

    def _on_description(self, msg):
        if self.feed is not None:
            return
        try:
            document = conv.description_from_msg(msg)
        except ValueError:
            return
        if not isinstance(document, dict) or document.get('node') != SETPOINT_ROLE:
            return
        self.feed = marker_feed(document.get('parameters', {}), self.params)
        if self._status is not None:
            self.feed.add_status(self._status)
        while self._held:
            self._on_input(*self._held.popleft())

    def _on_status(self, data):
        self._status = data
        if self.feed is not None:
            self.feed.add_status(data)

    def _on_input(self, topic, data):
        if self.feed is None:
            self._held.append((topic, data))
            return
        try:
            frames = self.feed.add(topic, data)
        except (ValueError, RuntimeError, IndexError) as error:   # a foreign malformed message
            if not self._warned:
                self._warned = True
                self.get_logger().warning(f'{topic}: a message that does not decode was '
                                          f'dropped ({error}); later ones are not said')
            return
        for _, array in frames:
            self._publisher.publish(array)


def main(args=None):
    return run(VisualizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
