"""Preemptive goals and look-at targets through real topics: the setpoint node (base config:
mission (0, 0, 0) -> (0, 0, 5) m over 0-8 s) answers this test's /clock ticks one by one,
as in lockstep. A goal mid-mission and a second one during the transition to the first are
flown from the current reference with no step beyond one tick's motion; a look-at target
gives a pose pointing the sensor at it from the standoff; an infeasible one is refused with
the reason; setpoint/status says what is flown, when it was accepted and when reached."""
import math

from conftest import base_parameters
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from test_bad_input import Listener, start, statuses, stop
from test_nodes import set_parameter, spin_for, spin_until
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.kinematics import euler_from_quaternion, quaternion_from_euler
from vr_uav_control.look_at import pointing_error_rad
from vr_uav_control.reference import check_pose, goal_duration
from vr_uav_control.scenario import build_allocator, build_trajectory, geofence
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS
from vr_uav_sim.builders import vehicle

PERIOD_NS = 4_000_000      # 250 Hz, the base config
GOAL_SPACING_S = 0.25      # wall time before each goal: under goal_rate_limit_hz (5 per s)


class Rig:
    """The setpoint node and this test's clock: tick_to() publishes each /clock stamp and
    waits for its reference."""

    def __init__(self, node, executor, process):
        self.node, self.executor, self.process = node, executor, process
        self.references = Listener(node, MultiDOFJointTrajectory, topics.REFERENCE,
                                   LOCKSTEP_QOS).messages
        self.diagnostics = Listener(node, DiagnosticArray, topics.DIAGNOSTICS,
                                    topics.qos_for(topics.DIAGNOSTICS))
        answers, = (sub for sub in node.subscriptions if sub.topic_name == topics.DIAGNOSTICS)
        self.status = Listener(node, DiagnosticArray, topics.SETPOINT_STATUS,
                               topics.qos_for(topics.SETPOINT_STATUS)).messages
        self.goal_pub = node.create_publisher(PoseStamped, topics.SETPOINT,
                                              topics.qos_for(topics.SETPOINT))
        self.look_pub = node.create_publisher(PointStamped, topics.LOOK_AT,
                                              topics.qos_for(topics.LOOK_AT))
        self.clock_pub = node.create_publisher(Clock, topics.CLOCK, LOCKSTEP_QOS)
        spin_until(executor, lambda: all(pub.get_subscription_count() > 0 for pub in (
            self.goal_pub, self.look_pub, self.clock_pub))
            and node.count_publishers(topics.REFERENCE) > 0 and self.status
            and answers.get_publisher_count() > 0)
        self.next_ns = 0

    def tick_to(self, t_s):
        """Publish every stamp up to t_s and wait for each one's reference."""
        while self.next_ns <= round(t_s * 1e9):
            self.clock_pub.publish(conv.clock_to_msg(self.next_ns))
            count = len(self.references)
            spin_until(self.executor, lambda n=count: len(self.references) > n)
            self.next_ns += PERIOD_NS

    def send(self, publisher, msg):
        """Publish a goal and wait for its /diagnostics answer; returns that status."""
        spin_for(self.executor, GOAL_SPACING_S)
        count = len(statuses(self.diagnostics, 'setpoint: goal'))
        publisher.publish(msg)
        spin_until(self.executor,
                   lambda: len(statuses(self.diagnostics, 'setpoint: goal')) > count)
        return statuses(self.diagnostics, 'setpoint: goal')[-1]

    def rows(self):
        """(n, 16): stamp s, position, Euler angles, velocity, Euler rates, acceleration,
        Euler accelerations (unwrapped angles)."""
        rows = []
        for msg in self.references:
            stamp, position, quaternion, velocity, rates, acceleration, accelerations = (
                conv.reference_from_msg(msg))
            rows.append([stamp * 1e-9, *position, *euler_from_quaternion(quaternion),
                         *velocity, *rates, *acceleration, *accelerations])
        rows = np.array(rows)
        rows[:, 4:7] = np.unwrap(rows[:, 4:7], axis=0)
        return rows

    def statuses(self):
        return [conv.setpoint_status_from_msg(msg) for msg in self.status]


@pytest.fixture
def rig(probe):
    node, executor = probe
    process = start('setpoint_node')
    yield Rig(node, executor, process)
    if process.poll() is None:
        stop(process)


def pose_goal(position, euler_deg):
    msg = PoseStamped()
    msg.header.frame_id = topics.WORLD_FRAME
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, position)
    w, x, y, z = quaternion_from_euler(np.radians(euler_deg))
    o = msg.pose.orientation
    o.w, o.x, o.y, o.z = w, x, y, z
    return msg


def point(position):
    msg = PointStamped()
    msg.header.frame_id = topics.WORLD_FRAME
    msg.point.x, msg.point.y, msg.point.z = map(float, position)
    return msg


def assert_continuous_at(rows, switch_s):
    """At the first tick of the new segment, the step of the reference (pose, rates,
    accelerations) is no larger than one tick's motion of the plans either side of it."""
    k = int(np.argmin(np.abs(rows[:, 0] - switch_s)))
    assert abs(rows[k, 0] - switch_s) < 1e-9
    steps = np.abs(np.diff(rows[:, 1:], axis=0))     # steps[i] = row i+1 - row i
    at_switch, neighbours = steps[k - 1], np.maximum(steps[k - 2], steps[k])
    for name, columns in (('pose', slice(0, 6)), ('velocity', slice(6, 12)),
                          ('acceleration', slice(12, 18))):
        assert np.all(at_switch[columns] <= 1.5 * neighbours[columns] + 1e-9), (
            name, at_switch[columns], neighbours[columns])


def test_goals_preempt_the_mission_and_each_other_continuously(rig):
    rig.tick_to(3.0)                                  # mid-mission: climbing at ~0.9 m/s
    first = rig.send(rig.goal_pub, pose_goal([2.0, 1.0, 4.0], [0.0, 0.0, 30.0]))
    rig.tick_to(4.0)                                  # during the transition to it
    goal = ([-1.0, 2.0, 6.0], [10.0, 0.0, -20.0])
    second = rig.send(rig.goal_pub, pose_goal(*goal))
    assert (first.level, second.level) == (DiagnosticStatus.OK, DiagnosticStatus.OK)
    assert first.message.startswith('goal accepted: position (2.000, 1.000, 4.000) m')
    params = base_parameters('setpoint', '/')
    mission_q = build_trajectory(params)[0].sample(3.004).q
    first_end = 3.004 + goal_duration(mission_q, np.array([2.0, 1.0, 4.0, 0.0, 0.0,
                                                           math.radians(30.0)]), 1.0,
                                      math.radians(10.0))
    assert first.message.endswith(f'flown from t = 3.004 s to {first_end:.3f} s; the rest of '
                                  'the mission is dropped (1 of its 1 poses not reached yet)')
    assert 'flown from t = 4.004 s' in second.message and 'dropped' not in second.message
    end_s = float(second.message.split(' s to ')[1].split(' s')[0])
    rig.tick_to(end_s + 0.1)
    rows = rig.rows()
    assert np.max(np.abs(rows[750, 7:10])) > 0.5    # it was moving when the goal came
    assert_continuous_at(rows, 3.004)
    assert_continuous_at(rows, 4.004)
    last = rows[-1]
    np.testing.assert_allclose(last[1:4], goal[0], atol=1e-9)
    np.testing.assert_allclose(np.degrees(last[4:7]), goal[1], atol=1e-7)
    np.testing.assert_allclose(last[7:], 0.0, atol=1e-9)
    # setpoint/status: the mission, goal 1, goal 2, goal 2 reached (the status is latched)
    found = rig.statuses()
    assert [(values['source'], values['state']) for _, _, values in found] == [
        ('mission', 'flying'), ('goal', 'flying'), ('goal', 'flying'), ('goal', 'reached')]
    stamp_ns, message, reached = found[-1]
    assert reached['accepted_s'] == '4.000' and reached['start_s'] == '4.004'
    assert float(reached['planned_end_s']) == pytest.approx(end_s, abs=1e-3)
    assert 0.0 <= float(reached['reached_s']) - end_s < PERIOD_NS * 1e-9 + 1e-3
    assert stamp_ns * 1e-9 == pytest.approx(float(reached['reached_s']), abs=1e-9)
    assert message == f'the goal was reached at t = {reached["reached_s"]} s'
    assert [float(reached[f'goal_{n}']) for n in ('x_m', 'y_m', 'z_m')] == goal[0]
    assert found[1][2]['dropped_mission_poses'] == '1'
    assert found[2][2]['dropped_mission_poses'] == '0'


def test_a_look_at_target_is_inspected_and_an_infeasible_one_refused(rig, conftest_params):
    setter = rig.node.create_client(SetParameters, '/setpoint/set_parameters')
    for name, value in (('look_at.standoff_m', 2.0), ('look_at.elevation_deg', -20.0)):
        assert set_parameter(rig.executor, setter, name, value).successful
    rig.tick_to(9.0)                                  # the mission holds (0, 0, 5) m
    target = np.array([1.5, 1.0, 4.2])
    answer = rig.send(rig.look_pub, point(target))
    assert answer.level == DiagnosticStatus.OK, answer.message
    assert answer.message.startswith('look-at target (1.500, 1.000, 4.200) m accepted from 2 m')
    end_s = float(answer.message.split(' s to ')[1].split(' s')[0])
    rig.tick_to(end_s + 0.1)
    last = rig.rows()[-1]
    q = last[1:7]
    assert math.degrees(pointing_error_rad(q, target, (1.0, 0.0, 0.0))) < 0.5
    assert abs(np.linalg.norm(target - q[:3]) - 2.0) < 0.01
    allocator = build_allocator(conftest_params)
    assert check_pose(q[:3], q[3:], allocator, vehicle(conftest_params),
                      geofence(conftest_params)) is None
    bearing = math.degrees(math.atan2(1.0, 1.5))     # approached from where it was
    np.testing.assert_allclose(np.degrees(q[3:]), [0.0, 20.0, bearing], atol=1e-6)
    _, _, values = rig.statuses()[-1]
    assert (values['source'], values['state']) == ('look_at', 'reached')
    assert float(values['standoff_m']) == 2.0 and float(values['target_z_m']) == 4.2
    # 70 deg below the horizon: the +x sensor would need 70 deg of tilt (limit 60 deg)
    assert set_parameter(rig.executor, setter, 'look_at.elevation_deg', -70.0).successful
    refused = rig.send(rig.look_pub, point([0.0, 3.0, 1.0]))
    assert refused.level == DiagnosticStatus.WARN
    assert refused.message.startswith(
        'look-at target refused, the last valid goal stays: look-at target (0.000, 3.000, '
        '1.000) m from 2 m at azimuth ')
    assert 'cannot be inspected: no rotation about the sensor axis can be held at a fixed ' \
           'position within the 60.0 deg tilt' in refused.message
    malformed = rig.send(rig.look_pub, point([math.nan, 0.0, 5.0]))
    assert malformed.message == ('look-at target refused, the last valid goal stays: look-at '
                                 'target must be finite (got [nan, 0.0, 5.0])')
    foreign = point([1.0, 1.0, 4.0])
    foreign.header.frame_id = 'map'
    assert rig.send(rig.look_pub, foreign).message == (
        "look-at target refused, the last valid goal stays: look-at target header.frame_id "
        "must be 'world' or empty (got 'map')")
    rig.tick_to(end_s + 0.5)
    np.testing.assert_allclose(rig.rows()[-1][1:7], q, atol=1e-12)   # the last goal stays
    output = stop(rig.process)
    assert refused.message in output


@pytest.fixture
def conftest_params():
    return base_parameters('setpoint', '/')
