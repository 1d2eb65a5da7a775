"""`wind_node` (node 'wind'): the disturbance generator of the lockstep graph.

On each /clock stamp t_k it samples the wind model once, at t_k, and publishes wind/wrench
(force N and torque N m about the CoM, `world` axes) and wind/velocity (air velocity m/s,
`world` axes), both stamped t_k: the plant steps only once both have arrived. Stamps are
answered once each, in order (stateful models such as Dryden need every tick).

    ros2 run vr_uav_control wind_node --ros-args --params-file config/vr_uav.yaml
"""
import sys

from geometry_msgs.msg import Vector3Stamped, WrenchStamped

from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS, RoleNode, publish_description, run
from vr_uav_msgs_py.ros_params import declare_parameters
from vr_uav_sim.builders import build_wind


class WindNode(RoleNode):
    """Answers each /clock tick with the wind sample at that stamp."""

    ROLE = 'wind'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        self.wind = build_wind(self.params)
        self._received_ns = -1
        self._pending_ns = []       # stamps held until the output gate opens
        self._wrench_pub = self.create_publisher(WrenchStamped, topics.WIND_WRENCH, LOCKSTEP_QOS)
        self._velocity_pub = self.create_publisher(Vector3Stamped, topics.WIND_VELOCITY,
                                                   LOCKSTEP_QOS)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self.gate_outputs({topics.WIND_WRENCH: self._wrench_pub,
                           topics.WIND_VELOCITY: self._velocity_pub},
                          self.params['wait_for_recorder'], self._answer)
        self.subscribe_clock(self._on_clock)

    def _on_clock(self, stamp_ns):
        if stamp_ns <= self._received_ns:
            return
        self._received_ns = stamp_ns
        self._pending_ns.append(stamp_ns)
        if self.outputs_matched:
            self._answer()

    def _answer(self):
        for stamp_ns in self._pending_ns:
            sample = self.wind.sample(stamp_ns * 1e-9)
            self._wrench_pub.publish(cdr.encode_wrench(
                stamp_ns, sample.force_world_n, sample.torque_world_nm, topics.WORLD_FRAME))
            self._velocity_pub.publish(cdr.encode_vector3(
                stamp_ns, sample.air_velocity_world_mps, topics.WORLD_FRAME))
        self._pending_ns.clear()


def main(args=None):
    return run(WindNode, args)


if __name__ == '__main__':
    sys.exit(main())
