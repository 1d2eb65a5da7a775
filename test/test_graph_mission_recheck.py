"""Issue 21 item 4 through the lockstep graph: the setpoint node learns the failed rotor from
actuator_cmd, replaces the pose under way that three rotors cannot hold (said on the log,
/diagnostics and setpoint/status), refuses a goal the degraded vehicle cannot hold, and the
run equals the offline runner (reference and odometry to 1e-9, the 'setpoint: mission' status
in its bag's messages at the same stamp in the same words)."""
import copy

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from graph_harness import Graph, Probe, absolute
from nav_msgs.msg import Odometry
import numpy as np
from test_graph import fresh_domain
from test_setpoint_goals import pose_goal
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.tick_messages import tick_messages
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.params_file import read_params_files
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS

DURATION_S = 6.0
MISSION = {'mission.start_s': [0.0, 1.0], 'mission.end_s': [1.0, 3.0],
           'mission.x_m': [0.0, 0.0], 'mission.y_m': [0.0, 0.0], 'mission.z_m': [1.0, 1.0],
           'mission.roll_deg': [0.0, 0.0], 'mission.pitch_deg': [0.0, 30.0],
           'mission.yaw_deg': [0.0, 0.0]}
REPLACED = ('mission pose 1 at (0.000, 0.000, 1.000) m, attitude (roll 0.00, pitch 30.00, yaw '
            '0.00) deg, cannot be held with rotor 2 out (from t = 1.552 s): flown at (roll '
            '0.00, pitch 20.58, yaw 0.00) deg instead')


def test_the_graph_re_plans_on_the_offline_runners_tick(tmp_path):
    domain_id = fresh_domain()
    graph = Graph(tmp_path / 'run', domain_id, {
        '*': {'duration_s': DURATION_S}, 'plant': {'faults.rotor': 2, 'faults.at_s': 1.5},
        'setpoint': MISSION})
    probe = Probe(domain_id)
    try:
        references = probe.record(absolute(topics.REFERENCE), MultiDOFJointTrajectory,
                                  LOCKSTEP_QOS)
        odom = probe.record(absolute(topics.ODOM), Odometry, LOCKSTEP_QOS)
        status = probe.record(absolute(topics.SETPOINT_STATUS), DiagnosticArray,
                              topics.qos_for(topics.SETPOINT_STATUS))
        diagnostics = probe.record(absolute(topics.DIAGNOSTICS), DiagnosticArray,
                                   topics.qos_for(topics.DIAGNOSTICS))
        goal_pub = probe.node.create_publisher(PoseStamped, absolute(topics.SETPOINT),
                                               topics.qos_for(topics.SETPOINT))
        graph.start()
        probe.spin_until(lambda: goal_pub.get_subscription_count() > 0,
                         'the setpoint node subscribed to setpoint', graph, ('setpoint',))
        probe.spin_for_log(graph, 'setpoint', REPLACED, ('setpoint', 'plant'))
        # A goal four rotors could hold (test_mission_recheck), judged on three: refused.
        goal_pub.publish(pose_goal([0.0, 0.0, 1.0], [0.0, 30.0, 0.0]))
        probe.spin_for_log(graph, 'setpoint', 'goal refused, the last valid goal stays: goal '
                           'attitude (roll 0.0, pitch 30.0, yaw 0.0) deg cannot be held',
                           ('setpoint', 'plant'))
        ticks = round(DURATION_S * 250)     # spun meanwhile: the readers keep 1000
        probe.spin_until(lambda: len(references) >= ticks and len(odom) >= ticks,
                         f'{ticks} references and odom')
        assert graph.nodes['plant'].process.wait(timeout=60) == 0
        said = mission_statuses(diagnostics)
        assert [level for _, level, _ in said] == [DiagnosticStatus.WARN]
        assert said[0][2].startswith(REPLACED)
        _, _, values = conv.setpoint_status_from_msg(status[-1])
        assert values['failed_rotors'] == '2'
        assert values['replaced_0'].startswith(REPLACED)
        assert abs(float(values['replaced_0_pitch_deg']) - 20.58) < 0.005
    finally:
        probe.close()
        graph.close()
    loop = LockstepLoop(copy.deepcopy(read_params_files(graph.files)), topics.DEFAULT_NAMESPACE)
    offline = {tick.stamp_ns: tick for tick in loop.ticks()}
    assert [r.label for r in loop.mission.replacements] == ['mission pose 1']
    # what the offline bag gets (offline.run writes tick_messages): the graph's status
    assert mission_statuses(msg for tick in offline.values() for topic, msg in
                            tick_messages(tick, 1.0) if topic == topics.DIAGNOSTICS) == said
    assert said[0][0] == round(loop.mission.replacements[0].t_s * 1e9)
    graph_reference = {}
    for msg in references:
        stamp, position, quaternion, *_ = conv.reference_from_msg(msg)
        graph_reference[stamp] = np.concatenate((position, quaternion))
    assert sorted(graph_reference) == sorted(offline)
    worst_reference = max(float(np.max(np.abs(
        graph_reference[stamp] - np.concatenate(tick.reference_wire[:2]))))
        for stamp, tick in offline.items())
    assert worst_reference < 1e-9
    graph_odom = {conv.stamp_from_msg(m.header): np.array(
        [m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]) for m in odom}
    assert sorted(graph_odom) == sorted(offline)
    worst = max(float(np.max(np.abs(graph_odom[stamp] - tick.odometry.position_m)))
                for stamp, tick in offline.items())
    assert worst < 1e-9


def mission_statuses(diagnostics):
    """(stamp ns, level, message) of every 'setpoint: mission' status in DiagnosticArrays."""
    return [(conv.stamp_from_msg(msg.header), status.level, status.message)
            for msg in diagnostics for status in msg.status
            if status.name == conv.SETPOINT_MISSION_STATUS_NAME]
