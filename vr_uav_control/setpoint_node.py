"""`setpoint_node` (node 'setpoint'): the inspection-pose manager.

On each /clock stamp t_k it publishes `reference` stamped t_k: the mission trajectory
(scenario.build_mission: quintic segments through `mission.*` poses and the inspection poses
of `targets.*`) sampled at t_k, with Euler rates and accelerations as the angular parts (see
conversions.reference_to_msg).

External goals preempt: a pose on `setpoint` (geometry_msgs/PoseStamped, `world` frame) or a
look-at target on `setpoint/look_at` (geometry_msgs/PointStamped: the manager computes the
inspection pose, look_at.inspection_pose, at `look_at.standoff_m` and `look_at.elevation_deg`,
approached from the horizontal bearing of the reference position to the target) replaces
whatever is planned, at any time: a new quintic from the reference state (q, q_dot, q_ddot)
at the next tick t_{k+1} (Trajectory.preempt: C2-continuous, Euler angles unwrapped to the
nearest turn), timed by goal_speed_mps and goal_turn_rate_dps. Mission segments not reached
by then are dropped, and the accepted sentence (log and /diagnostics 'setpoint: goal', OK)
says how many. A goal is checked first (finite, unit quaternion, |pitch| < 80 deg, inside the
geofence, holdable within the thrust and tilt limits); a refused one is logged (one sentence
naming the field and the limit) and reported on /diagnostics (WARN); the last valid goal
stays. Goals beyond goal_rate_limit_hz in any sliding second of wall time are refused unread
(one log line and one diagnostic per second at most), so a flood cannot starve the tick.

Rotor failures (issue 21): the node reads actuator_cmd, whose 0 N entries are the rotors the
allocator flies without (detected or annunciated; vr_uav_control.mission). When that set
changes at tick k, the plan (the mission poses and targets not yet done, or the goal flown)
is re-checked against the remaining rotors from t_{k+1} on, and a pose they cannot hold is
replaced by the nearest holdable attitude at the same position (mission.MissionManager);
each replacement is one sentence (log WARN, /diagnostics 'setpoint: mission' WARN) and
setpoint/status key/values (`failed_rotors`, `replaced_<i>`). Goals and look-at targets
after the failure are judged against the remaining rotors. In lockstep, tick t_{k+1} is
answered only once actuator_cmd(t_k) is in (the first of a stamp wins; a later /clock means
it is lost, and the tick is answered without it, said once), so the graph re-plans on the
tick the offline runner does.

`setpoint/status` (diagnostic_msgs/DiagnosticArray, one status 'setpoint: status', transient
local, depth 1) says what is flown: published at start (the mission), on each accepted goal
and when the reference reaches it (the first tick at or after the segment's end), with the
goal pose, its sim times (accepted, start, planned end, reached) and the mission poses
dropped; stamped with the sim time of the event.
"""
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
import numpy as np
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.errors import ControlError
from vr_uav_control.look_at import inspection_pose
from vr_uav_control.mission import MissionManager, failed_from_command, recheck_sentences
from vr_uav_control.reference import (
    check_pose,
    goal_duration,
    goal_from_pose,
    reference_to_wire,
    unwrapped_goal,
)
from vr_uav_control.safety import RateLimit
from vr_uav_control.scenario import sensor_axis_param
from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS, Diagnostics, RoleNode, publish_description, run
from vr_uav_msgs_py.ros_params import declare_parameters
from vr_uav_sim.builders import timing, vehicle

FLOOD_REPORT_S = 1.0      # s, at most one refusal line and diagnostic per this, wall
GOAL_STATUS = 'setpoint: goal'
MISSION_STATUS = conv.SETPOINT_MISSION_STATUS_NAME
BEARING_MIN_M = 1e-6      # m, horizontal distance below which a look-at keeps the current yaw


def _seconds(stamp_s):
    return f'{stamp_s:.3f}'


class SetpointNode(RoleNode):
    """Mission + external goals -> one `reference` per /clock tick."""

    ROLE = 'setpoint'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        self.timing = timing(self.params)
        self.vehicle = vehicle(self.params)
        self.plan = MissionManager(self.params)
        self.allocator = self.plan.allocator      # its failed set follows actuator_cmd
        self.geofence = self.plan.geofence
        self.sensor_axis = sensor_axis_param(self.params)
        self.trajectory, self._mission = self.plan.trajectory, self.plan.mission
        for warning in self.plan.warnings:
            self.get_logger().warn(warning)
        self._lockstep = self.params['mode'] == 'lockstep'
        self._failed = {}              # lockstep: actuator_cmd stamp -> its failed set
        self._newest_failed = None     # realtime: the newest actuator_cmd's failed set
        self._answered_ns = None       # the last tick answered
        self._newest_clock_ns = -1
        self._lost_said = False
        self._mission_left = True      # False once a goal has dropped the rest of the mission
        self._next_stamp_ns = 0        # the tick answered next; a goal starts there
        self._goal_rate = RateLimit(self.params['goal_rate_limit_hz'])
        self._flood_report = RateLimit(1.0 / FLOOD_REPORT_S)
        self._pending_ns = []          # stamps held until the output gate opens
        self._reference_pub = self.create_publisher(MultiDOFJointTrajectory, topics.REFERENCE,
                                                    LOCKSTEP_QOS)
        self._status_pub = self.create_publisher(DiagnosticArray, topics.SETPOINT_STATUS,
                                                 topics.qos_for(topics.SETPOINT_STATUS))
        self._diagnostics = Diagnostics(self, GOAL_STATUS)
        self._mission_diagnostics = Diagnostics(self, MISSION_STATUS)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self._status = self._mission_status()
        self._reach_ns = (math.ceil(max(item.end_s for item in self._mission) * 1e9 - 0.5)
                          if self._mission else None)
        self._publish_status(0)
        self.gate_outputs({topics.REFERENCE: self._reference_pub},
                          self.params['wait_for_recorder'], self._answer)
        self._command_sub = self.subscribe_raw(JointState, topics.ACTUATOR_CMD,
                                               cdr.decode_actuators, self._on_command)
        self.subscribe_clock(self._on_clock)
        self.create_subscription(PoseStamped, topics.SETPOINT, self._on_goal,
                                 topics.qos_for(topics.SETPOINT))
        self.create_subscription(PointStamped, topics.LOOK_AT, self._on_look_at,
                                 topics.qos_for(topics.LOOK_AT))

    def _on_clock(self, stamp_ns):
        self._newest_clock_ns = max(self._newest_clock_ns, stamp_ns)
        if stamp_ns < self._next_stamp_ns:
            return
        self._next_stamp_ns = stamp_ns + self.timing.period_ns
        self._pending_ns.append(stamp_ns)
        if self.outputs_matched:
            self._answer()

    def _on_command(self, stamp_ns, thrust, alpha, beta, speed):
        """actuator_cmd(t_k): its 0 N rotors are the allocator's failed set at tick k."""
        failed = failed_from_command(thrust)
        if not self._lockstep:
            self._newest_failed = failed
            return
        if self._answered_ns is not None and stamp_ns < self._answered_ns:
            return                                 # a tick already answered (stale, replayed)
        self._failed.setdefault(stamp_ns, failed)  # the first of a stamp wins
        if self._pending_ns and self.outputs_matched:
            self._answer()

    def _learn(self, stamp_ns):
        """The failed set to fly t_k = stamp_ns with; False: wait for actuator_cmd(t_k-1)."""
        if not self._lockstep:
            failed, self._newest_failed = self._newest_failed, None
        elif self._answered_ns is None:
            failed = None               # the first tick this node answers: no command before
        else:
            previous_ns = stamp_ns - self.timing.period_ns
            failed = self._failed.pop(previous_ns, None)
            for old in [s for s in self._failed if s < previous_ns]:
                del self._failed[old]
            if failed is None:
                # Waits while an allocator writes actuator_cmd (in the lockstep graph it has
                # matched before tick 0) and /clock has not moved on; a setpoint node without
                # an allocator (a test's clock) answers at once.
                writer = self._command_sub.get_publisher_count() > 0
                if writer and self._newest_clock_ns <= stamp_ns:
                    return False
                if writer and not self._lost_said:
                    self._lost_said = True
                    self.get_logger().warn(
                        f'no actuator_cmd of t = {previous_ns * 1e-9:.3f} s before /clock moved '
                        f'on: t = {stamp_ns * 1e-9:.3f} s answered without it (said once)')
        if failed is not None and failed != self.plan.failed_rotors:
            self._recheck(failed, stamp_ns)
        return True

    def _recheck(self, failed, stamp_ns):
        """The plan re-checked against the rotors that remain, from t_k = stamp_ns."""
        t_s = stamp_ns * 1e-9
        replacements = self.plan.learn_failed(failed, t_s)
        self._status['failed_rotors'] = ', '.join(map(str, failed)) or 'none'
        for warn, sentence in recheck_sentences(failed, t_s, replacements):
            if warn:    # rclpy: one log call site, one severity
                self.get_logger().warn(sentence)
                self._mission_diagnostics.report(Diagnostics.WARN, sentence, stamp_ns)
            else:
                self.get_logger().info(sentence)
                self._mission_diagnostics.report(Diagnostics.OK, sentence, stamp_ns)
        for index, replacement in enumerate(replacements, start=len(
                [k for k in self._status if k.startswith('replaced_') and k[9:].isdigit()])):
            self._status.update(replacement.values(index))
        # re-planned: a pose flown differs from the one planned (not when kept, with
        # mission_feasibility: warn, or already level and refused)
        if (any(not np.array_equal(r.flown_q, r.planned_q) for r in replacements)
                and self.plan.items):
            last = max(self.plan.items, key=lambda item: item.end_s)
            self._status.update(self._pose_values(last.q))
            self._status['planned_end_s'] = _seconds(last.end_s)
            if self._status['state'] == 'reached':
                self._status['state'] = 'flying'
                self._status['reached_s'] = ''
            self._reach_ns = math.ceil(last.end_s * 1e9 - 0.5)
        self._publish_status(stamp_ns)

    def _answer(self):
        while self._pending_ns:
            stamp_ns = self._pending_ns[0]
            if not self._learn(stamp_ns):
                return                  # actuator_cmd of the tick before is not in yet
            self._pending_ns.pop(0)
            self._answered_ns = stamp_ns
            wire = reference_to_wire(self.trajectory.sample(stamp_ns * 1e-9))
            self._reference_pub.publish(cdr.encode_reference(stamp_ns, *wire))
            if self._reach_ns is not None and stamp_ns >= self._reach_ns:
                self._reach_ns = None
                self._status['state'] = 'reached'
                self._status['reached_s'] = _seconds(stamp_ns * 1e-9)
                self._publish_status(stamp_ns)

    # --- goals ------------------------------------------------------------------------------

    def _allowed(self, what):
        """False (and at most one refusal per FLOOD_REPORT_S) beyond goal_rate_limit_hz."""
        now_s = time.monotonic()
        if self._goal_rate.allow(now_s):
            return True
        if self._flood_report.allow(now_s):
            sentence = (f'{what} refused, the last valid goal stays: more than '
                        f'{self.params["goal_rate_limit_hz"]:g} goals in one second '
                        '(goal_rate_limit_hz)')
            self.get_logger().warn(sentence)
            self._diagnostics.report(Diagnostics.WARN, sentence)
        return False

    def _handle(self, what, plan, msg):
        if not self._allowed('goal'):
            return
        try:
            frame = msg.header.frame_id
            if frame not in ('', topics.WORLD_FRAME):
                raise ControlError(f"{what} header.frame_id must be '{topics.WORLD_FRAME}' or "
                                   f'empty (got {frame!r})')
            accepted = plan(msg)
        except ControlError as error:
            sentence = f'{what} refused, the last valid goal stays: {error}'
            self.get_logger().warn(sentence)
            self._diagnostics.report(Diagnostics.WARN, sentence)
            return
        self.get_logger().info(accepted)
        self._diagnostics.report(Diagnostics.OK, accepted)

    def _on_goal(self, msg):
        self._handle('goal', self._plan_goal, msg)

    def _on_look_at(self, msg):
        self._handle('look-at target', self._plan_look_at, msg)

    def _plan_goal(self, msg):
        """Preempt with the goal pose and return a sentence saying so; ControlError if
        refused."""
        goal_q, reason = goal_from_pose(*conv.pose_from_msg(msg))
        if reason is None:
            reason = check_pose(goal_q[:3], goal_q[3:], self.allocator, self.vehicle,
                                self.geofence)
        if reason is not None:
            raise ControlError(reason)
        return self._preempt(goal_q, 'goal', 'goal accepted', {})

    def _plan_look_at(self, msg):
        """Preempt with the inspection pose of a look-at target; ControlError if refused."""
        target = conv.point_from_msg(msg)
        if not np.all(np.isfinite(target)):
            raise ControlError(f'look-at target must be finite (got {target.tolist()})')
        current_q = self.trajectory.sample(self._next_stamp_ns * 1e-9).q
        offset = target[:2] - current_q[:2]
        azimuth = (math.atan2(offset[1], offset[0]) if np.linalg.norm(offset) > BEARING_MIN_M
                   else float(current_q[5]))
        standoff = self.get_parameter('look_at.standoff_m').value
        elevation = math.radians(self.get_parameter('look_at.elevation_deg').value)
        inspection = inspection_pose(target, standoff, azimuth, elevation, self.sensor_axis,
                                     self.allocator, self.vehicle, self.geofence)
        x, y, z = target
        extra = {'target_x_m': x, 'target_y_m': y, 'target_z_m': z, 'standoff_m': standoff,
                 'azimuth_deg': math.degrees(azimuth),
                 'elevation_deg': math.degrees(elevation),
                 'hold_margin': inspection.margin}
        return self._preempt(inspection.q, 'look_at',
                             f'look-at target ({x:.3f}, {y:.3f}, {z:.3f}) m accepted from '
                             f'{standoff:g} m', extra)

    def _preempt(self, goal_q, source, opening, extra):
        """Plan goal_q from the reference state at the next tick, dropping what is planned;
        publish the status; return the accepted sentence."""
        start_s = self._next_stamp_ns * 1e-9
        current_q = self.trajectory.sample(start_s).q
        target_q = unwrapped_goal(current_q, goal_q)
        duration_s = goal_duration(current_q, target_q, self.params['goal_speed_mps'],
                                   math.radians(self.params['goal_turn_rate_dps']))
        end_s = start_s + duration_s
        self.plan.fly_goal(start_s, end_s, target_q, f'the {source.replace("_", "-")}')
        dropped = (sum(1 for item in self._mission if item.end_s > start_s)
                   if self._mission_left else 0)
        self._mission_left = False
        accepted_s = self.get_clock().now().nanoseconds * 1e-9
        self._status = {'state': 'flying', 'source': source,
                        **self._pose_values(goal_q), 'accepted_s': _seconds(accepted_s),
                        'start_s': _seconds(start_s), 'planned_end_s': _seconds(end_s),
                        'reached_s': '', 'dropped_mission_poses': dropped,
                        **{key: f'{value:.6g}' for key, value in extra.items()}}
        if self.plan.failed_rotors:
            self._status['failed_rotors'] = ', '.join(map(str, self.plan.failed_rotors))
        self._reach_ns = math.ceil(end_s * 1e9 - 0.5)
        self._publish_status(self._next_stamp_ns)
        x, y, z = goal_q[:3]
        roll, pitch, yaw = (math.degrees(angle) for angle in goal_q[3:])
        sentence = (f'{opening}: position ({x:.3f}, {y:.3f}, {z:.3f}) m, attitude (roll '
                    f'{roll:.2f}, pitch {pitch:.2f}, yaw {yaw:.2f}) deg, flown from t = '
                    f'{start_s:.3f} s to {end_s:.3f} s')
        if dropped:
            sentence += (f'; the rest of the mission is dropped ({dropped} of its '
                         f'{len(self._mission)} poses not reached yet)')
        return sentence

    # --- status -----------------------------------------------------------------------------

    @staticmethod
    def _pose_values(q):
        names = ('x_m', 'y_m', 'z_m', 'roll_deg', 'pitch_deg', 'yaw_deg')
        values = [*q[:3], *np.degrees(q[3:])]
        return {f'goal_{name}': f'{value:.6f}' for name, value in zip(names, values,
                                                                     strict=True)}

    def _mission_status(self):
        """The status at start: the mission's last pose, or the start pose held."""
        if self._mission:
            last = max(self._mission, key=lambda item: item.end_s)
            end_s = max(item.end_s for item in self._mission)
            goal_q, state = last.q, 'flying'
        else:
            goal_q, end_s, state = self.trajectory.sample(0.0).q, 0.0, 'reached'
        return {'state': state, 'source': 'mission', **self._pose_values(goal_q),
                'accepted_s': _seconds(0.0), 'start_s': _seconds(0.0),
                'planned_end_s': _seconds(end_s), 'reached_s': '' if self._mission else
                _seconds(0.0), 'dropped_mission_poses': 0,
                'mission_poses': len(self._mission)}

    def _publish_status(self, stamp_ns):
        status = self._status
        what = 'the mission' if status['source'] == 'mission' else f'the {status["source"]}'
        if status['state'] == 'reached':
            message = f'{what} was reached at t = {status["reached_s"]} s'
        else:
            message = (f'flying {what}: planned to reach it at t = {status["planned_end_s"]} '
                       's')
        self._status_pub.publish(conv.setpoint_status_to_msg(
            stamp_ns, message, status, self.get_namespace()))
        if status['state'] == 'reached' or status['source'] != 'mission':
            self.get_logger().info(f'status: {message}')


def main(args=None):
    return run(SetpointNode, args)


if __name__ == '__main__':
    sys.exit(main())
