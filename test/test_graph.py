"""The whole graph, six processes over real DDS, through `vr_uav_bringup`: the full 20 s
paper_6_3 (ARCFC) scenario ends by itself, twice with the same odometry, equal to the offline
runner; the bag is read with `rosbags` (an independent reader); an external goal mid-mission
preempts it and is flown and reached (setpoint/status says when), and malformed or
unreachable ones are refused on /diagnostics while the last valid goal stays."""
import itertools
import json
import os
from pathlib import Path
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock

from vr_uav_control.kinematics import euler_from_quaternion, quaternion_from_euler, wrap_angle
from vr_uav_control.offline import run as run_offline
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.params_file import node_parameters, read_params_files
from vr_uav_sim.builders import timing

SCENARIO = 'paper_6_3'
NAMESPACE = topics.DEFAULT_NAMESPACE
# The topic table of INTERFACES.md: every one is in the bag, with its type and schema.
CONTRACT = {
    '/clock': 'rosgraph_msgs/msg/Clock', 'odom': 'nav_msgs/msg/Odometry',
    'setpoint': 'geometry_msgs/msg/PoseStamped',
    'setpoint/look_at': 'geometry_msgs/msg/PointStamped',
    'setpoint/status': 'diagnostic_msgs/msg/DiagnosticArray',
    'reference': 'trajectory_msgs/msg/MultiDOFJointTrajectory',
    'wrench_cmd': 'geometry_msgs/msg/WrenchStamped', 'actuator_cmd': 'sensor_msgs/msg/JointState',
    'actuator_state': 'sensor_msgs/msg/JointState',
    'wind/wrench': 'geometry_msgs/msg/WrenchStamped',
    'wind/velocity': 'geometry_msgs/msg/Vector3Stamped',
    'controller/eta_hat': 'std_msgs/msg/Float64',
    'controller/constraint_error': 'std_msgs/msg/Float64MultiArray',
    'allocator/unallocated': 'geometry_msgs/msg/WrenchStamped',
    'description': 'std_msgs/msg/String', '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'markers': 'visualization_msgs/msg/MarkerArray',
}
PER_TICK = ('/clock', 'odom', 'reference', 'wrench_cmd', 'actuator_cmd', 'actuator_state',
            'wind/wrench', 'wind/velocity', 'controller/eta_hat', 'controller/constraint_error',
            'allocator/unallocated')
GRAPH_ROLES = {'plant', 'wind', 'setpoint', 'controller', 'allocator'}
RUN_TIMEOUT_S = 600.0
_DOMAINS = itertools.count(1)


def fresh_domain():
    return (os.getpid() + 11 * next(_DOMAINS) + 3) % 100 or 98


def bringup(out_dir, domain_id, *options):
    """Start `vr_uav_bringup` on paper_6_3 in its own domain; returns the Popen."""
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    command = [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', SCENARIO,
               '--out', str(out_dir), *options]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def finished(process):
    output, errors = process.communicate(timeout=RUN_TIMEOUT_S)
    assert process.returncode == 0, errors
    return json.loads(output)


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Two graph runs of the full scenario (sequential, separate domains)."""
    root = tmp_path_factory.mktemp('graph')
    summaries = {}
    for name in ('a', 'b'):
        summaries[name] = finished(bringup(root / name, fresh_domain()))
    return root, summaries


@pytest.fixture(scope='module')
def offline(runs, tmp_path_factory):
    """The offline runner on the exact parameter files of run a."""
    root, _ = runs
    out = tmp_path_factory.mktemp('offline')
    run_offline(merged_parameters(root / 'a'), out)
    return out


def merged_parameters(run_dir):
    return read_params_files(sorted((run_dir / 'params').glob('*.yaml')))


def tick_count(run_dir):
    return timing(node_parameters(merged_parameters(run_dir), 'plant', NAMESPACE)).tick_count


def read_bag(bag_dir, wanted=()):
    """({absolute topic: (type, schema text, count)}, {topic: [(log time, msg)]}) via rosbags."""
    with AnyReader([Path(bag_dir)]) as reader:
        connections = {c.topic: (c.msgtype, c.msgdef.data, c.msgcount)
                       for c in reader.connections}
        selected = [c for c in reader.connections if c.topic in wanted]
        messages = {topic: [] for topic in wanted}
        for connection, log_time, raw in (reader.messages(selected) if selected else ()):
            messages[connection.topic].append(
                (log_time, reader.deserialize(raw, connection.msgtype)))
    return connections, messages


def odom_rows(bag_dir):
    """(n, 14) stamp s, position, quaternion (x, y, z, w), twist linear, angular."""
    topic = topics.full_name(NAMESPACE, topics.ODOM)
    _, messages = read_bag(bag_dir, [topic])
    rows = []
    for _, msg in messages[topic]:
        pose, twist = msg.pose.pose, msg.twist.twist
        rows.append([msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                     pose.position.x, pose.position.y, pose.position.z,
                     pose.orientation.x, pose.orientation.y, pose.orientation.z,
                     pose.orientation.w, twist.linear.x, twist.linear.y, twist.linear.z,
                     twist.angular.x, twist.angular.y, twist.angular.z])
    return np.array(rows)


def assert_contract(bag_dir, ticks):
    connections, _ = read_bag(bag_dir)
    for topic, msgtype in CONTRACT.items():
        name = topics.full_name(NAMESPACE, topic)
        assert name in connections, name
        recorded_type, schema, count = connections[name]
        assert recorded_type == msgtype
        assert schema.strip(), f'{name} has no schema text'
        if topic in PER_TICK:
            assert count == ticks, (name, count)


def test_graph_runs_end_by_themselves_with_identical_odometry(runs):
    root, summaries = runs
    first, second = odom_rows(root / 'a' / 'bag'), odom_rows(root / 'b' / 'bag')
    ticks = tick_count(root / 'a')
    assert ticks == 5000 and len(first) == ticks
    np.testing.assert_array_equal(first, second)
    assert summaries['a'] == summaries['b']


def test_graph_equals_the_offline_runner(runs, offline):
    root, _ = runs
    graph, lockstep = odom_rows(root / 'a' / 'bag'), odom_rows(offline / 'bag')
    assert graph.shape == lockstep.shape
    np.testing.assert_array_equal(graph[:, 0], lockstep[:, 0])
    assert np.max(np.abs(graph[:, 1:4] - lockstep[:, 1:4])) < 1e-9
    graph_metrics = json.loads((root / 'a' / 'metrics.json').read_text())
    assert graph_metrics == json.loads((offline / 'metrics.json').read_text())


def test_graph_bag_has_every_contract_topic_for_rosbags(runs):
    root, _ = runs
    assert_contract(root / 'a' / 'bag', tick_count(root / 'a'))
    _, messages = read_bag(root / 'a' / 'bag', ['/vr_uav/description'])
    described = {json.loads(msg.data)['node'] for _, msg in messages['/vr_uav/description']}
    assert GRAPH_ROLES <= described


def test_a_failing_node_stops_the_graph_with_one_sentence(tmp_path):
    bad = tmp_path / 'bad_gains.yaml'
    bad.write_text('/**/controller:\n  ros__parameters:\n    gains:\n      K: [1.0, 2.0]\n',
                   encoding='utf-8')
    process = bringup(tmp_path / 'run', fresh_domain(), '--params-file', str(bad))
    _, errors = process.communicate(timeout=RUN_TIMEOUT_S)
    assert process.returncode == 1
    assert errors.strip().splitlines()[-1].startswith(
        'vr_uav_bringup: controller exited with code 2 before the plant finished: [FATAL]')
    assert errors.strip().endswith('gains.K must have 6 entries (got 2)')
    assert not (tmp_path / 'run' / 'metrics.json').exists()


def test_realtime_mode_ends_by_itself(tmp_path):
    """Wall-clock ticks with zero-order hold. How well the graph keeps up depends on the
    machine's load (a backlog left when the plant ends is dropped), so only the plant's own
    topics are counted exactly. Once the plant has stopped, the controller's and allocator's
    stale-input watchdogs command hover-hold until the bring-up stops them: those extra
    wrench_cmd / actuator_cmd messages carry the last tick's stamp and m g. Not at stamp 0:
    while the plant holds tick 0 for the first answers (the wall clock starts only then) the
    watchdogs are not armed yet (safety.Watchdog)."""
    short = tmp_path / 'short.yaml'
    short.write_text('/**:\n  ros__parameters:\n    duration_s: 2.0\n', encoding='utf-8')
    run_dir = tmp_path / 'realtime'
    finished(bringup(run_dir, fresh_domain(), '--mode', 'realtime', '--params-file', str(short)))
    ticks = tick_count(run_dir)
    connections, _ = read_bag(run_dir / 'bag')
    counts = {topic: connections[topics.full_name(NAMESPACE, topic)][2] for topic in PER_TICK}
    plant_topics = ('/clock', 'odom', 'actuator_state')
    assert ticks == 500 and all(counts[topic] == ticks for topic in plant_topics)
    headerless = (topics.ETA_HAT, topics.CONSTRAINT_ERROR)
    assert all(0 < counts[topic] <= ticks for topic in headerless)
    wanted = [topics.full_name(NAMESPACE, topic) for topic in PER_TICK
              if topic != '/clock' and topic not in headerless]
    _, messages = read_bag(run_dir / 'bag', wanted)
    last_ns = (ticks - 1) * timing(node_parameters(merged_parameters(run_dir),
                                                   'plant', NAMESPACE)).period_ns
    weight_n = 6.73 * 9.8     # Table 1 m g
    for topic in wanted:
        stamps = [conv.stamp_from_msg(msg.header) for _, msg in messages[topic]]
        repeated = {stamp for stamp in stamps if stamps.count(stamp) > 1}
        assert all(stamp <= last_ns for stamp in stamps) and 0 < len(set(stamps)) <= ticks
        # the wall clock starts once each plant input has answered tick 0
        if topic.endswith((topics.ACTUATOR_CMD, topics.WIND_WRENCH, topics.WIND_VELOCITY)):
            assert 0 in stamps, topic
        if topic.endswith((topics.WRENCH_CMD, topics.ACTUATOR_CMD, topics.UNALLOCATED)):
            # the watchdogs' hover-hold after the plant stopped
            assert repeated <= {last_ns}, topic
        else:
            assert not repeated, topic
        # at each repeated stamp one message is the tick's own answer (a backlog can make the
        # last one late); the rest are hover-hold
        for again in repeated:
            at_stamp = [msg for stamp, (_, msg) in zip(stamps, messages[topic], strict=True)
                        if stamp == again]
            if topic.endswith(topics.WRENCH_CMD):
                forces = np.array([msg.wrench.force.z for msg in at_stamp])
            elif topic.endswith(topics.ACTUATOR_CMD):
                forces = np.array([float(np.sum(msg.effort[:4])) for msg in at_stamp])
            else:
                continue
            assert np.sum(~np.isclose(forces, weight_n, rtol=1e-9)) <= 1, (topic, again)
    assert 0.0 < json.loads((run_dir / 'metrics.json').read_text())['duration_s'] <= 2.0


# --- external goals ----------------------------------------------------------------------

GOAL_AT_S = 3.0            # mid-mission: it preempts the first segment and drops the second
GOAL = (np.array([10.4, 9.7, 5.3]), np.radians([5.0, 10.0, 20.0]))
REFUSED = [  # (position, Euler angles deg), the phrase of the refusal
    ((np.array([np.nan, 0.0, 5.0]), (0.0, 0.0, 0.0)), 'must be finite'),
    ((np.array([10.0, 10.0, 5.0]), (0.0, 85.0, 0.0)), 'must stay below 80 deg'),
    ((np.array([10.0, 10.0, 5.0]), (70.0, 0.0, 0.0)), 'cannot be held at a fixed position'),
    ((np.array([0.0, np.inf, 5.0]), (0.0, 0.0, 0.0)), 'must be finite'),
    ((np.array([0.0, 0.0, 45.0]), (0.0, 0.0, 0.0)), 'is outside the geofence [0.0, 30.0] m'),
]
GOAL_SPACING_S = 0.25     # wall time between goals: under goal_rate_limit_hz (5 per second)


def goal_msg(position, euler_rad):
    msg = PoseStamped()
    msg.header.frame_id = topics.WORLD_FRAME
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
    w, x, y, z = quaternion_from_euler(euler_rad)
    orientation = msg.pose.orientation
    orientation.w, orientation.x, orientation.y, orientation.z = w, x, y, z
    return msg


class GoalOperator:
    """Sends the goal once sim time passes GOAL_AT_S, then each refused goal in turn, waiting
    for the setpoint's /diagnostics answer to each."""

    def __init__(self, node):
        self.statuses = []
        self.sim_ns = 0
        self._pending = [goal_msg(*GOAL)] + [goal_msg(position, np.radians(euler))
                                             for (position, euler), _ in REFUSED]
        self._answers = 0
        self._sent_s = -np.inf
        self._publisher = node.create_publisher(PoseStamped, f'{NAMESPACE}/{topics.SETPOINT}',
                                                topics.qos_for(topics.SETPOINT))
        node.create_subscription(Clock, topics.CLOCK, self._on_clock, topics.DEFAULT_QOS)
        self._node = node
        self._diagnostics = node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
            topics.qos_for(topics.DIAGNOSTICS))

    def _on_clock(self, msg):
        self.sim_ns = conv.clock_from_msg(msg)

    def _on_diagnostics(self, msg):
        self.statuses += [s for s in msg.status if s.name == 'setpoint: goal']

    def _answers_heard(self):
        """True once the setpoint's /diagnostics writer is among the matched ones (an answer
        published before the match would be lost: at sim t = 3 s the graph may be young)."""
        writers = self._node.get_publishers_info_by_topic(topics.DIAGNOSTICS)
        return (any(info.node_name == 'setpoint' for info in writers)
                and self._diagnostics.get_publisher_count() >= len(writers))

    def step(self):
        """Publish the next goal when it is due and the previous one was answered."""
        due = (self.sim_ns >= GOAL_AT_S * 1e9 and self._publisher.get_subscription_count() > 0
               and time.monotonic() - self._sent_s >= GOAL_SPACING_S
               and self._answers_heard())
        if self._pending and due and len(self.statuses) == self._answers:
            self._publisher.publish(self._pending.pop(0))
            self._sent_s = time.monotonic()
            self._answers += 1


def test_external_goals_are_flown_and_bad_ones_refused(tmp_path):
    domain_id = fresh_domain()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('test_operator', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    operator = GoalOperator(node)
    process = bringup(tmp_path / 'goal', domain_id)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    try:
        while process.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            operator.step()
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    finished(process)
    levels = [status.level for status in operator.statuses]
    assert levels == [DiagnosticStatus.OK] + [DiagnosticStatus.WARN] * len(REFUSED)
    assert operator.statuses[0].message.endswith(
        'the rest of the mission is dropped (2 of its 2 poses not reached yet)')
    for status, (_, phrase) in zip(operator.statuses[1:], REFUSED, strict=True):
        assert phrase in status.message and 'the last valid goal stays' in status.message
    assert_goal_reached(tmp_path / 'goal')


def assert_goal_reached(run_dir):
    """The vehicle ends within 1 cm and 0.2 deg of the goal; the reference still holds it."""
    bag = run_dir / 'bag'
    assert_contract(bag, tick_count(run_dir))
    last = odom_rows(bag)[-1]
    position, quaternion_wxyz = last[1:4], np.concatenate((last[7:8], last[4:7]))
    target_position, target_euler = GOAL
    assert np.linalg.norm(position - target_position) < 0.01
    attitude_error = wrap_angle(euler_from_quaternion(quaternion_wxyz) - target_euler)
    assert np.degrees(np.max(np.abs(attitude_error))) < 0.2
    reference = topics.full_name(NAMESPACE, topics.REFERENCE)
    _, messages = read_bag(bag, [reference, topics.DIAGNOSTICS])
    held = messages[reference][-1][1].points[0].transforms[0].translation
    command = topics.full_name(NAMESPACE, topics.ACTUATOR_CMD)
    _, commands = read_bag(bag, [command])
    values = np.array([[*msg.position, *msg.velocity, *msg.effort]
                       for _, msg in commands[command]])
    assert values.shape[0] == tick_count(run_dir) and np.all(np.isfinite(values))
    np.testing.assert_allclose((held.x, held.y, held.z), target_position, atol=1e-12)
    assert len(messages[topics.DIAGNOSTICS]) == 1 + len(REFUSED)
    # setpoint/status in the bag: the mission, then the goal flown, then the goal reached
    status_topic = topics.full_name(NAMESPACE, topics.SETPOINT_STATUS)
    _, found = read_bag(bag, [status_topic])
    states = [{pair.key: pair.value for pair in msg.status[0].values}
              for _, msg in found[status_topic]]
    assert [(s['source'], s['state']) for s in states] == [
        ('mission', 'flying'), ('goal', 'flying'), ('goal', 'reached')]
    flying, reached = states[1], states[2]
    assert GOAL_AT_S <= float(flying['accepted_s']) < GOAL_AT_S + 1.0   # sim time
    assert float(flying['start_s']) == pytest.approx(float(flying['accepted_s']) + 0.004,
                                                     abs=1e-6)
    assert 0.0 <= float(reached['reached_s']) - float(reached['planned_end_s']) <= 0.004 + 1e-6
    assert float(reached['reached_s']) < 20.0 - 2.0       # reached, then held >= 2 s
    np.testing.assert_allclose([float(reached[f'goal_{n}']) for n in ('x_m', 'y_m', 'z_m')],
                               target_position, atol=1e-6)
    assert flying['dropped_mission_poses'] == '2'
