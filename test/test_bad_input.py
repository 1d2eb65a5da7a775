"""Bad input at every entry point, through real topics, parameter calls and command lines:
each gets one sentence naming the field and the limit, a /diagnostics entry where a node is
running, and a safe output (hover-hold, the last valid goal; never a non-finite command)."""
import math
import signal
import subprocess

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from test_nodes import BASE, START_TIMEOUT_S, executable, set_parameter, spin_for, spin_until
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.kinematics import generalized_state, quaternion_from_euler
from vr_uav_control.reference import reference_from_wire
from vr_uav_control.scenario import build_controller
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.params_file import node_parameters, read_params_files
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS

WEIGHT_N = 6.73 * 9.8                   # Table 1 m g
PERIOD_NS = 4_000_000                   # 250 Hz
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def start(exe, *arguments):
    return subprocess.Popen([str(executable(exe)), '--ros-args', '--params-file', str(BASE),
                             *arguments], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def stop(process):
    """SIGINT; the node's whole output once it has exited 0."""
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 0, output
    return output


class Listener:
    """Collects messages of one topic."""

    def __init__(self, node, msg_type, topic, qos):
        self.messages = []
        node.create_subscription(msg_type, topic, self.messages.append, qos)


def statuses(listener, name):
    return [status for msg in listener.messages for status in msg.status if status.name == name]


# --- controller --------------------------------------------------------------------------

def test_controller_answers_bad_odom_jumps_and_divergence_with_hover_hold(probe):
    node, executor = probe
    process = start('arcfc_node')
    wrenches = Listener(node, WrenchStamped, topics.WRENCH_CMD, LOCKSTEP_QOS)
    etas = Listener(node, Float64, topics.ETA_HAT, LOCKSTEP_QOS)
    diagnostics = Listener(node, DiagnosticArray, topics.DIAGNOSTICS,
                           topics.qos_for(topics.DIAGNOSTICS))
    odom_pub = node.create_publisher(Odometry, topics.ODOM, LOCKSTEP_QOS)
    reference_pub = node.create_publisher(MultiDOFJointTrajectory, topics.REFERENCE,
                                          LOCKSTEP_QOS)
    unallocated_pub = node.create_publisher(WrenchStamped, topics.UNALLOCATED, LOCKSTEP_QOS)
    hover = np.array([0.0, 0.0, 5.0])
    ticks = [  # (position, body velocity, reference position)
        (hover, np.zeros(3), hover),                               # 0: sane
        (np.array([math.nan, 0.0, 5.0]), np.zeros(3), hover),      # 1: NaN odom
        (hover, np.zeros(3), hover + [3.0, 0.0, 0.0]),             # 2: reference jumps 3 m
        (hover, np.array([1e4, 0.0, 0.0]), hover),                 # 3: exploding state
        (hover, np.zeros(3), hover),                               # 4: sane again
    ]
    try:
        for index, (position, velocity, reference) in enumerate(ticks):
            stamp_ns = index * PERIOD_NS
            odom_pub.publish(conv.odom_to_msg(stamp_ns, position, LEVEL, velocity, np.zeros(3)))
            reference_pub.publish(conv.reference_to_msg(stamp_ns, reference, LEVEL, *(
                np.zeros(3),) * 4))
            spin_until(executor, lambda n=index + 1: len(wrenches.messages) >= n)
            unallocated_pub.publish(conv.wrench_to_msg(stamp_ns, np.zeros(3), np.zeros(3),
                                                       topics.BODY_FRAME))
        spin_until(executor, lambda: len(statuses(diagnostics, 'controller: fault')) >= 4)
    finally:
        output = stop(process)
    forces = np.array([conv.wrench_from_msg(msg)[1] for msg in wrenches.messages])
    torques = np.array([conv.wrench_from_msg(msg)[2] for msg in wrenches.messages])
    assert np.all(np.isfinite(forces)) and np.all(np.isfinite(torques))
    for index in (1, 3):                                   # the failsafe ticks
        np.testing.assert_allclose(forces[index], [0.0, 0.0, WEIGHT_N])
        assert not torques[index].any()
    # tick 2 flies the held pose, slewed one tick (1 m/s) toward the jumped stream
    base = node_parameters(read_params_files([BASE]), 'controller', '/')
    twin = build_controller(base)
    q, q_dot = generalized_state(hover, LEVEL, np.zeros(3), np.zeros(3))
    twin.update(q, q_dot, reference_from_wire(hover, LEVEL, *(np.zeros(3),) * 4))
    held = reference_from_wire(hover + [0.004, 0.0, 0.0], LEVEL, *(np.zeros(3),) * 4)
    np.testing.assert_allclose(forces[2], twin.update(q, q_dot, held).force_body_n,
                               rtol=1e-12)
    assert etas.messages[3].data == 0.5                    # reset to eta_hat0
    fault = [(s.level, s.message) for s in statuses(diagnostics, 'controller: fault')]
    sane = (DiagnosticStatus.OK, 'controller output is sane again')
    assert fault[:2] == [(DiagnosticStatus.ERROR, 'odom position and attitude is not finite at '
                                                  't = 0.004 s: hover-hold commanded'), sane]
    assert fault[2][0] == DiagnosticStatus.ERROR
    assert fault[2][1].startswith('|wrench_cmd force| = ')
    assert fault[2][1].endswith(' N exceeds divergence.force_n = 500.0 N at t = 0.012 s: '
                                'hover-hold commanded, eta_hat reset to 0.5')
    assert fault[3:] == [sane]
    reference = [(s.level, s.message) for s in statuses(diagnostics, 'controller: reference')]
    assert reference == [
        (DiagnosticStatus.WARN, 'reference position jumped 3.000 m in one tick (limit '
                                'reference_max_step_m = 0.5 m) at t = 0.008 s: holding the '
                                'pose, slewing toward the stream at '
                                'reference_recovery_speed_mps / _rate_dps'),
        (DiagnosticStatus.OK, 'reference accepted again')]
    assert fault[0][1] in output and fault[2][1] in output and reference[0][1] in output


def test_parameters_unknown_or_out_of_range_are_refused_at_run_time(probe):
    node, executor = probe
    process = start('arcfc_node')
    try:
        setter = node.create_client(SetParameters, '/controller/set_parameters')
        for name, value, reason in (
                ('gains.nuu', 1.0, 'Invalid access to undeclared parameter'),  # rclpy's words
                ('reference_max_step_m', 1.0, 'Trying to set a read-only parameter'),
                ('gains.sigma1', -3.0, 'Parameter gains.sigma1 out of range')):
            result = set_parameter(executor, setter, name, value)
            assert not result.successful and reason in result.reason, (name, result.reason)
    finally:
        stop(process)


# --- allocator ---------------------------------------------------------------------------

def test_allocator_never_passes_a_non_finite_wrench_to_the_rotors(probe):
    node, executor = probe
    process = start('allocator_node')
    commands = Listener(node, JointState, topics.ACTUATOR_CMD, LOCKSTEP_QOS)
    # actuator_cmd's second lockstep reader (the setpoint's place): the output gate waits for it
    Listener(node, JointState, topics.ACTUATOR_CMD, LOCKSTEP_QOS)
    Listener(node, WrenchStamped, topics.UNALLOCATED, LOCKSTEP_QOS)
    diagnostics = Listener(node, DiagnosticArray, topics.DIAGNOSTICS,
                           topics.qos_for(topics.DIAGNOSTICS))
    wrench_pub = node.create_publisher(WrenchStamped, topics.WRENCH_CMD, LOCKSTEP_QOS)
    # In lockstep wrench_cmd(t_k) is answered once the plant's actuator_state(t_k) is in (the
    # rotor-failure detector reads it): a healthy hover state at every stamp, as the plant's.
    state_pub = node.create_publisher(JointState, topics.ACTUATOR_STATE, LOCKSTEP_QOS)
    hover = np.full(4, WEIGHT_N / 4)
    wrenches = [np.array([0.0, math.inf, WEIGHT_N]), np.array([math.nan, 0.0, WEIGHT_N]),
                np.array([1.0, 0.0, WEIGHT_N])]
    try:
        spin_until(executor, lambda: wrench_pub.get_subscription_count() > 0
                   and state_pub.get_subscription_count() > 0)
        for index, force in enumerate(wrenches):
            state_pub.publish(conv.actuators_to_msg(index * PERIOD_NS, hover, np.zeros(4),
                                                    np.zeros(4), np.sqrt(hover / 3.447e-5)))
            wrench_pub.publish(conv.wrench_to_msg(index * PERIOD_NS, force, np.zeros(3),
                                                  topics.BODY_FRAME))
            spin_until(executor, lambda n=index + 1: len(commands.messages) >= n)
        spin_until(executor, lambda: len(statuses(diagnostics, 'allocator: wrench_cmd')) >= 2)
    finally:
        output = stop(process)
    decoded = [conv.actuators_from_msg(msg) for msg in commands.messages]
    for _, thrust, alpha, beta, _ in decoded[:2]:
        np.testing.assert_allclose(thrust, WEIGHT_N / 4)
        assert not alpha.any() and not beta.any()
    assert all(np.all(np.isfinite(np.concatenate(values[1:]))) for values in decoded)
    assert np.sum(decoded[2][1]) == pytest.approx(WEIGHT_N, rel=1e-3)
    found = [(s.level, s.message) for s in statuses(diagnostics, 'allocator: wrench_cmd')]
    assert found[0][0] == DiagnosticStatus.ERROR
    assert found[0][1].startswith('wrench_cmd must be finite')
    assert found[0][1].endswith('holding hover thrust 16.489 N per rotor with tilts 0 at '
                                't = 0.000 s')
    assert found[1] == (DiagnosticStatus.OK, 'wrench_cmd is finite again')
    assert found[0][1] in output


# --- setpoint ----------------------------------------------------------------------------

def goal(position, quaternion_wxyz, frame=topics.WORLD_FRAME):
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
    o = msg.pose.orientation
    o.w, o.x, o.y, o.z = (float(v) for v in quaternion_wxyz)
    return msg


BAD_GOALS = [
    (goal([math.inf, 0, 5], LEVEL),
     'goal pose must be finite (got NaN or inf in position or orientation)'),
    (goal([0, 0, 5], [0.0, 0.0, 0.0, 0.0]),
     'goal orientation must be a unit quaternion (norm 0, allowed 1 +- 0.001)'),
    (goal([0, 0, 5], [0.9, 0.1, 0.0, 0.0]),
     'goal orientation must be a unit quaternion (norm 0.905539, allowed 1 +- 0.001)'),
    (goal([60.0, 0, 5], LEVEL),
     'goal x = 60.000 m is outside the geofence [-50.0, 50.0] m'),
    (goal([0, 0, 5], quaternion_from_euler(np.radians([0.0, 82.0, 0.0]))),
     'goal pitch |82.0| deg must stay below 80 deg'),
    (goal([0, 0, 5], quaternion_from_euler(np.radians([65.0, 0.0, 0.0]))),
     'goal attitude (roll 65.0, pitch 0.0, yaw 0.0) deg cannot be held at a fixed position'),
    (goal([0, 0, 5], LEVEL, frame='map'),
     "goal header.frame_id must be 'world' or empty (got 'map')"),
]


@pytest.fixture
def setpoint(probe):
    """(node, executor, process, goal publisher, diagnostics) with sim time at 10 s."""
    node, executor = probe
    process = start('setpoint_node')
    diagnostics = Listener(node, DiagnosticArray, topics.DIAGNOSTICS,
                           topics.qos_for(topics.DIAGNOSTICS))
    Listener(node, MultiDOFJointTrajectory, topics.REFERENCE, LOCKSTEP_QOS)
    goal_pub = node.create_publisher(PoseStamped, topics.SETPOINT, topics.qos_for(
        topics.SETPOINT))
    clock_pub = node.create_publisher(Clock, topics.CLOCK, LOCKSTEP_QOS)
    spin_until(executor, lambda: goal_pub.get_subscription_count() > 0
               and clock_pub.get_subscription_count() > 0)
    clock_pub.publish(conv.clock_to_msg(10_000_000_000))  # after the mission's last segment
    yield node, executor, process, goal_pub, diagnostics
    if process.poll() is None:
        stop(process)


def test_every_malformed_goal_is_refused_with_its_sentence(setpoint):
    node, executor, process, goal_pub, diagnostics = setpoint
    answers = []
    for index, (msg, _) in enumerate(BAD_GOALS):
        goal_pub.publish(msg)
        spin_until(executor, lambda n=index + 1: len(statuses(diagnostics, 'setpoint: goal'))
                   >= n)
        answers = statuses(diagnostics, 'setpoint: goal')
        spin_for(executor, 0.25)   # stay under goal_rate_limit_hz (5 per s)
    output = stop(process)
    assert [s.level for s in answers] == [DiagnosticStatus.WARN] * len(BAD_GOALS)
    for status, (_, sentence) in zip(answers, BAD_GOALS, strict=True):
        assert status.message.startswith('goal refused, the last valid goal stays: ' + sentence)
        assert status.message in output


def test_a_goal_flood_is_cut_at_the_rate_limit(setpoint):
    node, executor, process, goal_pub, diagnostics = setpoint
    for index in range(40):
        goal_pub.publish(goal([0.1 * index, 0.0, 5.0], LEVEL))
    spin_until(executor, lambda: any(s.level == DiagnosticStatus.WARN
                                     for s in statuses(diagnostics, 'setpoint: goal')))
    spin_for(executor, 0.5)     # the rest of the answers
    output = stop(process)
    answers = statuses(diagnostics, 'setpoint: goal')
    accepted = [s for s in answers if s.level == DiagnosticStatus.OK]
    refused = [s for s in answers if s.level == DiagnosticStatus.WARN]
    assert 1 <= len(accepted) <= 5            # goal_rate_limit_hz: 5.0 in the base config
    assert refused[0].message == ('goal refused, the last valid goal stays: more than 5 goals '
                                  'in one second (goal_rate_limit_hz)')
    assert output.count('more than 5 goals in one second') == len(refused)
    assert output.count('goal accepted') == len(accepted)


# --- command lines -----------------------------------------------------------------------

MALFORMED = '/**:\n  ros__parameters:\n    gains:\n      K: [1.0, 2.0\n'


@pytest.mark.parametrize(('exe', 'arguments', 'sentence'), [
    ('arcfc_node', ['--params-file', 'MALFORMED'],
     "is not valid YAML at line 5, column 1: expected ',' or ']', but got '<stream end>' "
     '(while parsing a flow sequence that started at line 4)'),
    ('plant_node', ['--params-file', '/nonexistent/vr_uav.yaml'],
     '--params-file /nonexistent/vr_uav.yaml cannot be read (No such file or directory)'),
    ('arcfc_node', ['-p', 'gains.nuu:=1.0'],
     'unknown parameter gains.nuu given to node controller: no vr_uav node declares it; did '
     'you mean gains.nu?'),
    ('wind_node', ['-p', 'wind.model:=dryden', '-p', 'wind.dryden.wind_sped_20ft_mps:=5.0'],
     'unknown parameter wind.dryden.wind_sped_20ft_mps given to node wind: no vr_uav node '
     'declares it; did you mean wind.dryden.wind_speed_20ft_mps?'),
    ('plant_node', ['-p', 'lost_input_policy:=ignore'],
     "lost_input_policy must be one of continue, abort (got 'ignore')"),
    ('arcfc_node', ['-p', 'divergence.force_n:=-5.0'],
     'divergence.force_n must be >= 0.0 N (got -5.0)'),
])
def test_bad_command_lines_exit_2_with_one_sentence(domain, tmp_path, exe, arguments,
                                                    sentence):
    malformed = tmp_path / 'malformed.yaml'
    malformed.write_text(MALFORMED, encoding='utf-8')
    arguments = [str(malformed) if a == 'MALFORMED' else a for a in arguments]
    result = subprocess.run([str(executable(exe)), '--ros-args', *arguments],
                            capture_output=True, text=True, timeout=START_TIMEOUT_S, check=False)
    output = (result.stdout + result.stderr).strip()
    assert result.returncode == 2, output
    assert 'Traceback' not in output and len(output.splitlines()) == 1, output
    assert output.endswith(sentence), output


def test_a_shared_parameter_of_another_node_is_not_unknown(probe, tmp_path):
    """`/**` files set values for every node: a name some other node declares is fine. (A
    `-p` of another role's parameter is refused instead: test_command_line_params.)"""
    node, executor = probe
    shared = tmp_path / 'shared.yaml'
    shared.write_text('/**:\n  ros__parameters:\n    wind_scale: 2.0\n', encoding='utf-8')
    process = start('allocator_node', '--params-file', str(shared))
    try:
        spin_until(executor, lambda: process.poll() is not None
                   or 'allocator' in node.get_node_names())
        assert process.poll() is None
    finally:
        output = stop(process) if process.poll() is None else process.communicate()[0]
    assert 'unknown parameter' not in output
