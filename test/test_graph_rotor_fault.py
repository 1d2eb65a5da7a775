"""Issue 21 through the graph (lockstep): a rotor fault in the truth is detected by the
allocator node from actuator_state and flown through, equal to the offline runner (odometry
to 1e-9, metrics.json equal); a fault injected and an annunciated failed_rotors set at run
time through the parameter service take effect (the annunciated set reaches the setpoint's
mission re-check too)."""
import copy
import json
import os
from pathlib import Path
import re
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticStatus
from graph_harness import Graph, Probe, absolute
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from test_graph import finished, fresh_domain, merged_parameters, odom_rows
from test_nodes import call

from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import run as run_offline
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader
from vr_uav_msgs_py.params_file import read_params_files
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS

FAULT = """/**:
  ros__parameters:
    duration_s: 3.0
/**/plant:
  ros__parameters:
    faults:
      rotor: 2
      at_s: 1.5
"""


def bringup(out_dir, extra_yaml):
    extra = out_dir.parent / f'{out_dir.name}_extra.yaml'
    extra.write_text(extra_yaml, encoding='utf-8')
    env = {**os.environ, 'ROS_DOMAIN_ID': str(fresh_domain()),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    command = [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', 'paper_6_3',
               '--params-file', str(extra), '--out', str(out_dir)]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def test_graph_fault_run_equals_the_offline_runner(tmp_path):
    graph_dir = tmp_path / 'graph'
    finished(bringup(graph_dir, FAULT))
    offline_dir = tmp_path / 'offline'
    run_offline(merged_parameters(graph_dir), offline_dir)
    graph, lockstep = odom_rows(graph_dir / 'bag'), odom_rows(offline_dir / 'bag')
    assert graph.shape == lockstep.shape
    np.testing.assert_array_equal(graph[:, 0], lockstep[:, 0])
    assert np.max(np.abs(graph[:, 1:4] - lockstep[:, 1:4])) < 1e-9
    metrics = json.loads((graph_dir / 'metrics.json').read_text())
    assert metrics == json.loads((offline_dir / 'metrics.json').read_text())
    assert metrics['rotor_fault_s'] == 1.5
    assert 1.5 < metrics['rotor_fault_detected_s'] <= 1.75
    assert max(metrics['max_position_error_after_fault_m']) < 0.05
    # The detection's 'allocator: rotors' ERROR: in both bags, at the same stamp, same words.
    judged = [rotor_statuses(d / 'bag') for d in (graph_dir, offline_dir)]
    assert judged[0] == judged[1]
    assert len(judged[0]) == 1
    stamp_ns, level, message = judged[0][0]
    assert stamp_ns == round(metrics['rotor_fault_detected_s'] * 1e9)
    assert level == DiagnosticStatus.ERROR
    assert message.startswith(f'rotor 2 judged failed from actuator_state at t = '
                              f'{metrics["rotor_fault_detected_s"]:.3f} s'), message


def rotor_statuses(bag_dir):
    """(stamp ns, level, message) of every 'allocator: rotors' status in a bag."""
    reader = BagReader(bag_dir)
    return [(conv.stamp_from_msg(msg.header.stamp), status.level, status.message)
            for _, _, msg in reader.messages(topics.DIAGNOSTICS) for status in msg.status
            if status.name == conv.ALLOCATOR_ROTORS_STATUS_NAME]


def test_run_time_injection_and_annunciation_through_the_parameter_service(tmp_path):
    domain_id = fresh_domain()
    graph = Graph(tmp_path / 'run', domain_id, {'*': {'duration_s': 3.0},
                                                'plant': {'uncertainty_profile': 'none'}})
    probe = Probe(domain_id)
    try:
        commands = probe.record(absolute(topics.ACTUATOR_CMD), JointState, LOCKSTEP_QOS)
        odom = probe.record(absolute(topics.ODOM), Odometry, LOCKSTEP_QOS)
        graph.start()
        plant = probe.node.create_client(SetParameters, absolute('plant/set_parameters'))
        allocator = probe.node.create_client(SetParameters,
                                             absolute('allocator/set_parameters'))

        def set_(client, name, value):
            typed = (Parameter(name, Parameter.Type.INTEGER_ARRAY, value) if value == []
                     else Parameter(name, value=value))   # an empty list has no type
            request = SetParameters.Request(parameters=[typed.to_parameter_msg()])
            return call(probe.executor, client, request).results[0]

        def stamps():
            return [conv.actuators_from_msg(msg) for msg in commands]

        def until(t_s):
            probe.spin_until(lambda: commands and stamps()[-1][0] >= t_s * 1e9,
                             f'actuator_cmd at {t_s} s', graph, ('plant', 'allocator'))

        until(0.5)
        for name, value in (('failed_rotors', [5]), ('failed_rotors', [2, 2])):
            refused = set_(allocator, name, value)
            assert not refused.successful and refused.reason.startswith('failed_rotors')
        for name, value in (('faults.rotor', 7), ('faults.thrust_fraction', 1.5)):
            assert not set_(plant, name, value).successful
        assert set_(allocator, 'failed_rotors', [4]).successful     # annunciated
        probe.spin_for_log(graph, 'allocator', 'failed_rotors set to [4] after t = ')
        # The annunciated set reaches the setpoint's re-check through actuator_cmd (0 N):
        # paper_6_3's pose 1 (roll 15, pitch 25 deg) cannot be held without rotor 4.
        probe.spin_for_log(graph, 'setpoint', 'mission pose 1 at (10.000, 10.000, 5.000) m, '
                           'attitude (roll 15.00, pitch 25.00, yaw 0.00) deg, cannot be held '
                           'with rotor 4 out')
        set_at = float(re.search(r'failed_rotors set to \[4\] after t = ([0-9.]+) s',
                                 graph.log('allocator')).group(1))
        until(set_at + 0.1)
        zero = [s for s, thrust, *_ in stamps() if thrust[3] == 0.0]
        assert abs(zero[0] * 1e-9 - (set_at + 0.004)) < 1e-6    # the next tick
        assert set_(allocator, 'failed_rotors', []).successful       # all four again
        probe.spin_for_log(graph, 'allocator', 'failed_rotors set to [] after t = ')
        until(1.5)
        assert set_(plant, 'faults.rotor', 3).successful            # total loss, now
        probe.spin_for_log(graph, 'allocator', 'rotor 3 judged failed from actuator_state')
        detected = float(re.search(r'rotor 3 judged failed from actuator_state at t = '
                                   r'([0-9.]+) s', graph.log('allocator')).group(1))
        injected = float(re.search(r'rotor fault set at t = ([0-9.]+) s',
                                   graph.log('plant')).group(1))
        assert 0.0 < detected - injected <= 0.1
        until(2.996)
        assert graph.nodes['plant'].process.wait(timeout=60) == 0
    finally:
        probe.close()
        graph.close()
    # Flown through: the odometry stays within centimetres of the same run without faults.
    merged = read_params_files(graph.files)
    reference = {tick.stamp_ns: tick.odometry.position_m
                 for tick in LockstepLoop(copy.deepcopy(merged), topics.DEFAULT_NAMESPACE).ticks()}
    worst = max(float(np.max(np.abs(np.array([m.pose.pose.position.x, m.pose.pose.position.y,
                                                m.pose.pose.position.z])
                                      - reference[conv.stamp_from_msg(m.header)])))
                for m in odom if conv.stamp_from_msg(m.header) in reference)
    assert worst < 0.05
