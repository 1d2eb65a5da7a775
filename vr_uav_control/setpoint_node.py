"""`setpoint_node` (node 'setpoint'): the inspection-pose manager.

On each /clock stamp t_k it publishes `reference` stamped t_k: the mission trajectory
(scenario.build_trajectory, quintic segments through `mission.*`) sampled at t_k, with Euler
rates and accelerations as the angular parts (see conversions.reference_to_msg).

External goals arrive on `setpoint` (geometry_msgs/PoseStamped, `world` frame). A goal is
checked (finite, unit quaternion, |pitch| < 80 deg, inside the geofence, holdable within the
thrust and tilt limits) and then flown as a new segment starting from the reference state at
the next tick, timed by goal_speed_mps and goal_turn_rate_dps. A refused goal is logged (one
sentence naming the field and the limit) and reported on /diagnostics ('setpoint: goal',
WARN); the last valid goal stays. An accepted one is reported at level OK. Goals beyond
goal_rate_limit_hz in any sliding second of wall time are refused unread (one log line and
one diagnostic per second at most), so a flood cannot starve the tick.
"""
import math
import sys
import time

from geometry_msgs.msg import PoseStamped
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.errors import ControlError
from vr_uav_control.reference import (
    check_pose,
    goal_duration,
    goal_from_pose,
    reference_to_wire,
    unwrapped_goal,
)
from vr_uav_control.safety import RateLimit
from vr_uav_control.scenario import build_allocator, build_trajectory, geofence
from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS, Diagnostics, RoleNode, publish_description, run
from vr_uav_msgs_py.ros_params import declare_parameters
from vr_uav_sim.builders import timing, vehicle

FLOOD_REPORT_S = 1.0      # s, at most one refusal line and diagnostic per this, wall
GOAL_STATUS = 'setpoint: goal'


class SetpointNode(RoleNode):
    """Mission + external goals -> one `reference` per /clock tick."""

    ROLE = 'setpoint'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        self.timing = timing(self.params)
        self.vehicle = vehicle(self.params)
        self.allocator = build_allocator(self.params)
        self.geofence = geofence(self.params)
        self.trajectory, warnings = build_trajectory(self.params, self.allocator)
        for warning in warnings:
            self.get_logger().warn(warning)
        self._next_stamp_ns = 0        # the tick answered next; a goal starts there
        self._goal_rate = RateLimit(self.params['goal_rate_limit_hz'])
        self._flood_report = RateLimit(1.0 / FLOOD_REPORT_S)
        self._pending_ns = []          # stamps held until the output gate opens
        self._reference_pub = self.create_publisher(MultiDOFJointTrajectory, topics.REFERENCE,
                                                    LOCKSTEP_QOS)
        self._diagnostics = Diagnostics(self, GOAL_STATUS)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self.gate_outputs({topics.REFERENCE: self._reference_pub},
                          self.params['wait_for_recorder'], self._answer)
        self.subscribe_clock(self._on_clock)
        self.create_subscription(PoseStamped, topics.SETPOINT, self._on_goal,
                                 topics.qos_for(topics.SETPOINT))

    def _on_clock(self, stamp_ns):
        if stamp_ns < self._next_stamp_ns:
            return
        self._next_stamp_ns = stamp_ns + self.timing.period_ns
        self._pending_ns.append(stamp_ns)
        if self.outputs_matched:
            self._answer()

    def _answer(self):
        for stamp_ns in self._pending_ns:
            wire = reference_to_wire(self.trajectory.sample(stamp_ns * 1e-9))
            self._reference_pub.publish(cdr.encode_reference(stamp_ns, *wire))
        self._pending_ns.clear()

    def _on_goal(self, msg):
        now_s = time.monotonic()
        if not self._goal_rate.allow(now_s):
            if self._flood_report.allow(now_s):
                sentence = ('goal refused, the last valid goal stays: more than '
                            f'{self.params["goal_rate_limit_hz"]:g} goals in one second '
                            '(goal_rate_limit_hz)')
                self.get_logger().warn(sentence)
                self._diagnostics.report(Diagnostics.WARN, sentence)
            return
        try:
            accepted = self._plan_goal(msg)
        except ControlError as error:
            sentence = f'goal refused, the last valid goal stays: {error}'
            self.get_logger().warn(sentence)
            self._diagnostics.report(Diagnostics.WARN, sentence)
            return
        self.get_logger().info(accepted)
        self._diagnostics.report(Diagnostics.OK, accepted)

    def _plan_goal(self, msg):
        """Add the goal's segment and return a sentence saying so; ControlError if refused."""
        frame = msg.header.frame_id
        if frame not in ('', topics.WORLD_FRAME):
            raise ControlError(f"goal header.frame_id must be '{topics.WORLD_FRAME}' or empty "
                               f'(got {frame!r})')
        goal_q, reason = goal_from_pose(*conv.pose_from_msg(msg))
        if reason is None:
            reason = check_pose(goal_q[:3], goal_q[3:], self.allocator, self.vehicle,
                                self.geofence)
        if reason is not None:
            raise ControlError(reason)
        start_s = self._next_stamp_ns * 1e-9
        current_q = self.trajectory.sample(start_s).q
        target_q = unwrapped_goal(current_q, goal_q)
        duration_s = goal_duration(current_q, target_q, self.params['goal_speed_mps'],
                                   math.radians(self.params['goal_turn_rate_dps']))
        self.trajectory.add_segment(start_s, start_s + duration_s, target_q)
        return self._accepted_sentence(goal_q, start_s, start_s + duration_s)

    @staticmethod
    def _accepted_sentence(goal_q, start_s, end_s):
        x, y, z = goal_q[:3]
        roll, pitch, yaw = (math.degrees(angle) for angle in goal_q[3:])
        return (f'goal accepted: position ({x:.3f}, {y:.3f}, {z:.3f}) m, attitude (roll '
                f'{roll:.2f}, pitch {pitch:.2f}, yaw {yaw:.2f}) deg, flown from t = '
                f'{start_s:.3f} s to {end_s:.3f} s')


def main(args=None):
    return run(SetpointNode, args)


if __name__ == '__main__':
    sys.exit(main())
