"""Nodes one at a time, over real DDS: started as `ros2 run` resolves them, they appear in the
graph and describe their resolved parameters; a bad config exits 2 with one sentence; gains
change at run time through the standard SetParameters service and the core uses them."""
import math
from pathlib import Path
import signal
import subprocess
import time

from ament_index_python.packages import get_package_prefix
from conftest import answered, thread_nice_values
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.kinematics import generalized_state, quaternion_from_euler
from vr_uav_control.reference import reference_from_wire
from vr_uav_control.scenario import build_controller
from vr_uav_msgs_py import cdr, parameters, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.params_file import description, node_parameters, read_params_files
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS, SIM_CLOCK_QOS, RoleNode

BASE = Path(__file__).resolve().parent.parent / 'config' / 'vr_uav.yaml'
START_TIMEOUT_S = 90.0   # a node imports scipy; CI machines are slow


def executable(name):
    """The file `ros2 run vr_uav_control <name>` runs."""
    return Path(get_package_prefix('vr_uav_control')) / 'lib' / 'vr_uav_control' / name


def start_controller(*overrides):
    """arcfc_node with the base config and `-p` overrides, no namespace."""
    return subprocess.Popen(
        [str(executable('arcfc_node')), '--ros-args', '--params-file', str(BASE),
         *(arg for override in overrides for arg in ('-p', override))],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stopped(process):
    """SIGINT, then exit 0 (with its output as the message)."""
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 0, output


@pytest.fixture
def controller(domain):
    """arcfc_node with the base config, no namespace; stopped with SIGINT."""
    process = start_controller()
    yield process
    stopped(process)


@pytest.mark.parametrize(('name', 'override', 'nice'), [
    ('wind_node', [], 19),                    # config/vr_uav.yaml: off the odom -> ... chain
    ('arcfc_node', ['-p', 'controller:nice:=7'], 7),  # 0 in the config and the process
])
def test_the_callback_thread_runs_at_the_configured_nice(probe, name, override, nice):
    """The thread running the callbacks gets `nice`, never the DDS threads."""
    node, executor = probe
    received = []
    node.create_subscription(String, topics.DESCRIPTION, received.append,
                             topics.DESCRIPTION_QOS)
    process = subprocess.Popen(
        [str(executable(name)), '--ros-args', '--params-file', str(BASE), *override],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        spin_until(executor, lambda: received)      # configured: the priority is set next
        deadline = time.monotonic() + 10.0
        while thread_nice_values(process.pid)[process.pid] != nice:
            assert time.monotonic() < deadline, thread_nice_values(process.pid)
            time.sleep(0.05)
        values = thread_nice_values(process.pid)
    finally:
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=30)
    assert process.returncode == 0, output
    del values[process.pid]
    # The DDS threads started before keep 0; the EventsExecutor's own threads, started
    # after, inherit the callback thread's value.
    assert sum(value == 0 for value in values.values()) >= 3
    assert set(values.values()) <= {0, nice}


def test_the_node_clock_follows_clock_through_one_raw_subscription(domain):
    """use_sim_time: RoleNode.follow_sim_clock swaps rclpy's typed TimeSource subscription for
    one raw reader; the node's clock still reads the newest /clock."""
    rclpy.init(domain_id=domain)
    try:
        follower = type('ClockFollower', (RoleNode,), {'ROLE': 'clock_follower'})()
        follower.set_parameters([Parameter('use_sim_time', value=True)])
        follower.follow_sim_clock()
        publisher = follower.create_publisher(Clock, topics.CLOCK, SIM_CLOCK_QOS)
        executor = SingleThreadedExecutor()
        executor.add_node(follower)
        raw = [subscription.raw for subscription in follower.subscriptions
               if subscription.topic_name == topics.CLOCK]
        for stamp_ns in (1_000_000_007, 2_500_000_000):
            deadline = time.monotonic() + 10.0
            while follower.get_clock().now().nanoseconds != stamp_ns:
                assert time.monotonic() < deadline, follower.get_clock().now()
                publisher.publish(cdr.encode_clock(stamp_ns))
                executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        follower.destroy_node()
    finally:
        rclpy.try_shutdown()
    assert raw == [True]


def spin_for(executor, seconds):
    """Serve callbacks for `seconds` of wall time (spin_once alone returns at the first)."""
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        executor.spin_once(timeout_sec=left)


def spin_until(executor, condition, timeout_s=START_TIMEOUT_S):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, 'timed out'
        executor.spin_once(timeout_sec=0.05)


def call(executor, client, request, timeout_s=60.0):
    """The service's response (conftest.answered: resent until one is answered)."""
    assert client.wait_for_service(timeout_sec=START_TIMEOUT_S)
    return answered(executor, lambda: client.call_async(request), timeout_s)


def test_controller_runs_as_ros2_run_does_and_describes_itself(probe, controller):
    node, executor = probe
    received = []
    node.create_subscription(String, topics.DESCRIPTION, received.append,
                             topics.DESCRIPTION_QOS)
    spin_until(executor, lambda: received and (
        'controller', '/') in node.get_node_names_and_namespaces())
    base = node_parameters(read_params_files([BASE]), 'controller', '/')
    resolved = {spec.name: base.get(spec.name, spec.default) for spec in parameters.CONTROLLER}
    assert conv.description_from_msg(received[0]) == description(
        'controller', {**resolved, 'use_sim_time': base['use_sim_time']})
    assert set(resolved) - set(base) == {'wait_for_recorder'}
    assert base['gains.nu'] == 5.0 and base['vehicle.mass_kg'] == 6.73  # the test's premise


BAD_GAINS = '/**/controller:\n  ros__parameters:\n    gains:\n      K: [1.0, 2.0]\n'


@pytest.mark.parametrize(('exe', 'arguments', 'sentence'), [
    ('arcfc_node', ['-p', 'gains.nu:=-1.0'],
     'gains.nu must be within [0.0, 100.0] 1/s (got -1.0)'),
    ('arcfc_node', ['-p', 'gains.nu:=.nan'],
     'gains.nu must be a finite number within [0.0, 100.0] 1/s (got nan)'),
    ('arcfc_node', ['-p', 'gains.nu:=0.0'], 'gains.nu must be > 0 (got 0.0)'),
    ('arcfc_node', ['--params-file', str(BASE), '--params-file', 'BAD_GAINS'],
     'gains.K must have 6 entries (got 2)'),
    ('arcfc_node', ['-p', 'controller:=pid'],
     "controller must be one of arcfc, cfc, smc (got 'pid')"),
    ('plant_node', ['-p', 'duration_s:=4'],
     'duration_s must be a floating-point number (write 1.0, not 1) (got 4, integer)'),
    ('plant_node', ['-p', 'sensors.delay_s:=0.0015'],
     'sensors.delay_s must be a multiple of the plant step 0.001 s (got 0.0015)'),
    ('wind_node', ['-p', 'wind.model:=storm'],
     'wind.model must be one of none, paper_profile, constant, dryden, gust, composite '
     "(got 'storm')"),
    ('allocator_node', ['-p', 'actuators.tilt_max_deg:=120.0'],
     'actuators.tilt_max_deg must be within [0.0, 90.0] deg (got 120.0)'),
    ('setpoint_node', ['-p', 'mission.x_m:=[1.0, 2.0]'],
     'mission.* columns must all have the same length'),
])
def test_a_bad_config_exits_2_with_one_sentence(domain, tmp_path, exe, arguments, sentence):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(BAD_GAINS, encoding='utf-8')
    arguments = [str(bad) if argument == 'BAD_GAINS' else argument for argument in arguments]
    result = subprocess.run([str(executable(exe)), '--ros-args', *arguments],
                            capture_output=True, text=True, timeout=START_TIMEOUT_S, check=False)
    output = result.stdout + result.stderr
    logged = [line for line in output.splitlines() if line.startswith('[')]  # rcutils lines
    assert result.returncode == 2, output
    assert 'Traceback' not in output
    assert len(logged) == 1 and logged[0].startswith('[FATAL]') and sentence in logged[0], output


def set_parameter(executor, client, name, value):
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return call(executor, client, request).results[0]


def test_gains_change_at_run_time_and_bad_gains_are_refused(probe, controller):
    node, executor = probe
    setter = node.create_client(SetParameters, '/controller/set_parameters')
    getter = node.create_client(GetParameters, '/controller/get_parameters')
    assert set_parameter(executor, setter, 'gains.nu', 7.5).successful
    refused = [
        ('gains.nu', 0.0, 'gains.nu must be > 0 (got 0.0)'),
        ('gains.eta_hat0', 500.0, 'gains.eta_hat0 must be <= eta_hat_max (100.0) (got 500.0)'),
        ('gains.K', [1.0, 2.0], 'gains.K must have 6 entries (got 2)'),
        ('gains.nu', -1.0, 'Parameter gains.nu out of range'),
        ('gains.nu', math.nan, 'Parameter gains.nu out of range'),
        ('vehicle.mass_kg', 7.0, 'Trying to set a read-only parameter: vehicle.mass_kg.'),
    ]
    for name, value, reason in refused:
        result = set_parameter(executor, setter, name, value)
        assert not result.successful and result.reason.startswith(reason), result.reason
    values = call(executor, getter, GetParameters.Request(names=['gains.nu'])).values
    assert (values[0].type, values[0].double_value) == (ParameterType.PARAMETER_DOUBLE, 7.5)
    assert_controller_uses(node, executor, {'gains.nu': 7.5})


def test_a_realtime_controller_advertises_its_outputs_once_its_inputs_have_writers(probe):
    """Its volatile odom and reference readers must have matched (their side) before the
    plant, which waits to see a wrench_cmd writer, sends tick 0; then tick 0 is the core's
    answer, not the odom watchdog's hover-hold (odom_timeout_s set past the test)."""
    node, executor = probe
    process = start_controller('mode:=realtime', 'odom_timeout_s:=600.0')
    try:
        subscribed = lambda topic: node.count_subscribers(topic) >= 1  # noqa: E731
        spin_until(executor, lambda: subscribed('/odom') and subscribed('/reference')
                   and subscribed('/allocator/unallocated'))
        # Advertised eagerly, wrench_cmd would have been made before these readers; a second
        # of discovery would see it.
        spin_for(executor, 1.0)
        assert node.count_publishers('/wrench_cmd') == 0, 'no writers yet'
        odom_pub = node.create_publisher(Odometry, topics.ODOM, LOCKSTEP_QOS)
        spin_until(executor, lambda: odom_pub.get_subscription_count() >= 1)
        spin_for(executor, 1.0)
        assert node.count_publishers('/wrench_cmd') == 0, 'an odom writer only'
        reference_pub = node.create_publisher(MultiDOFJointTrajectory, topics.REFERENCE,
                                              LOCKSTEP_QOS)
        spin_until(executor, lambda: node.count_publishers('/wrench_cmd') >= 1
                   and reference_pub.get_subscription_count() >= 1)
        assert_controller_uses(node, executor, {}, (odom_pub, reference_pub))
    finally:
        stopped(process)


def assert_controller_uses(node, executor, gains, writers=None):
    """Tick 0 through the node equals the core with `gains` (and differs without them, if
    any), sent on `writers` (odom, reference; default: new ones)."""
    stamp_ns = 0
    odometry = (np.array([0.3, -0.2, 0.1]), quaternion_from_euler([0.05, -0.02, 0.3]),
                np.array([0.2, 0.1, -0.1]), np.array([0.01, 0.02, -0.03]))
    wire = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3),
            np.zeros(3), np.zeros(3))
    wrenches = []
    node.create_subscription(WrenchStamped, topics.WRENCH_CMD, wrenches.append, LOCKSTEP_QOS)
    odom_pub, reference_pub = writers or (
        node.create_publisher(Odometry, topics.ODOM, LOCKSTEP_QOS),
        node.create_publisher(MultiDOFJointTrajectory, topics.REFERENCE, LOCKSTEP_QOS))
    odom_pub.publish(conv.odom_to_msg(stamp_ns, *odometry))
    reference_pub.publish(conv.reference_to_msg(stamp_ns, *wire))
    spin_until(executor, lambda: wrenches)
    stamp, force, torque = conv.wrench_from_msg(wrenches[0])
    base = node_parameters(read_params_files([BASE]), 'controller', '/')
    q, q_dot = generalized_state(*odometry)
    reference = reference_from_wire(*wire)
    expected = build_controller({**base, **gains}).update(q, q_dot, reference, False)
    unchanged = build_controller(base).update(q, q_dot, reference, False)
    assert stamp == stamp_ns
    np.testing.assert_array_equal(np.concatenate((force, torque)), np.concatenate(
        (expected.force_body_n, expected.torque_body_nm)))
    if gains:
        assert not np.array_equal(force, unchanged.force_body_n)
