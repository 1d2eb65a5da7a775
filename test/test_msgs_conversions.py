"""vr_uav_msgs_py: exact message <-> numpy round trips (through CDR) and the topic contract."""
from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics

NS = 1_000_000_000
FINITE = st.floats(allow_nan=False, allow_infinity=False)
# builtin_interfaces/Time.sec is int32.
STAMPS = st.integers(min_value=-(2**31) * NS, max_value=2**31 * NS - 1)
PROPERTY = settings(max_examples=150, deadline=None)


def vectors(size):
    return st.lists(FINITE, min_size=size, max_size=size).map(np.array)


def over_wire(msg):
    """The message as a subscriber gets it: serialized to CDR and back."""
    return deserialize_message(serialize_message(msg), type(msg))


def assert_exact(actual, expected):
    """Bitwise float equality, element by element (also tells 0.0 from -0.0)."""
    assert len(actual) == len(expected)
    for got, want in zip(actual, expected, strict=True):
        assert np.float64(got).tobytes() == np.float64(want).tobytes()


@pytest.mark.parametrize(('stamp_ns', 'sec', 'nanosec'), [
    (0, 0, 0),
    (1_500_000_001, 1, 500_000_001),
    (-1, -1, 999_999_999),
    (2**31 * NS - 1, 2**31 - 1, 999_999_999),
])
def test_stamp_splits_into_sec_and_nanosec(stamp_ns, sec, nanosec):
    time = conv.stamp_to_msg(stamp_ns)
    assert (time.sec, time.nanosec) == (sec, nanosec)


@PROPERTY
@given(STAMPS)
def test_stamp_and_clock_round_trip(stamp_ns):
    assert conv.stamp_from_msg(over_wire(conv.stamp_to_msg(stamp_ns))) == stamp_ns
    assert conv.clock_from_msg(over_wire(conv.clock_to_msg(stamp_ns))) == stamp_ns
    header = conv.wrench_to_msg(stamp_ns, [0, 0, 0], [0, 0, 0], 'world').header
    assert conv.stamp_from_msg(header) == stamp_ns


def test_stamp_accepts_numpy_integers():
    msg = over_wire(conv.clock_to_msg(np.int64(3 * NS + 7)))
    assert (msg.clock.sec, msg.clock.nanosec) == (3, 7)


def test_odom_places_fields_per_rep105():
    msg = conv.odom_to_msg(2 * NS, [1.0, 2.0, 3.0], [0.5, -0.5, 0.25, -0.75],
                           [4.0, 5.0, 6.0], [7.0, 8.0, 9.0])
    assert (msg.header.frame_id, msg.child_frame_id) == ('world', 'base_link')
    orientation = msg.pose.pose.orientation
    assert (orientation.w, orientation.x, orientation.y, orientation.z) == (
        0.5, -0.5, 0.25, -0.75)
    assert msg.pose.pose.position.z == 3.0
    assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (4.0, 9.0)
    assert not any(msg.pose.covariance) and not any(msg.twist.covariance)


@PROPERTY
@given(STAMPS, vectors(3), vectors(4), vectors(3), vectors(3))
def test_odom_round_trip(stamp_ns, position, quaternion, velocity, omega):
    msg = over_wire(conv.odom_to_msg(stamp_ns, position, quaternion, velocity, omega))
    stamp, *arrays = conv.odom_from_msg(msg)
    assert stamp == stamp_ns
    for got, want in zip(arrays, (position, quaternion, velocity, omega), strict=True):
        assert_exact(got, want)


def test_reference_layout():
    msg = conv.reference_to_msg(5, [1, 2, 3], [1, 0, 0, 0], [4, 5, 6], [0.1, 0.2, 0.3],
                                [7, 8, 9], [0.4, 0.5, 0.6])
    assert msg.joint_names == ['base_link']
    assert msg.header.frame_id == 'world'
    assert len(msg.points) == 1
    point = msg.points[0]
    assert (len(point.transforms), len(point.velocities), len(point.accelerations)) == (1, 1, 1)
    assert (point.time_from_start.sec, point.time_from_start.nanosec) == (0, 0)
    assert point.transforms[0].rotation.w == 1.0
    assert point.velocities[0].angular.z == 0.3
    assert point.accelerations[0].linear.x == 7.0


@PROPERTY
@given(STAMPS, st.tuples(vectors(3), vectors(4), vectors(3), vectors(3), vectors(3), vectors(3)))
def test_reference_round_trip(stamp_ns, values):
    stamp, *arrays = conv.reference_from_msg(over_wire(conv.reference_to_msg(stamp_ns, *values)))
    assert stamp == stamp_ns
    for got, want in zip(arrays, values, strict=True):
        assert_exact(got, want)


def test_reference_without_point_is_rejected():
    msg = conv.reference_to_msg(0, [0] * 3, [1, 0, 0, 0], [0] * 3, [0] * 3, [0] * 3, [0] * 3)
    msg.points = []
    with pytest.raises(ValueError, match='no point'):
        conv.reference_from_msg(msg)


@PROPERTY
@given(STAMPS, vectors(3), vectors(3), st.sampled_from(['world', 'base_link']))
def test_wrench_and_vector3_round_trip(stamp_ns, force, torque, frame_id):
    wrench = over_wire(conv.wrench_to_msg(stamp_ns, force, torque, frame_id))
    assert wrench.header.frame_id == frame_id
    stamp, got_force, got_torque = conv.wrench_from_msg(wrench)
    assert stamp == stamp_ns
    assert_exact(got_force, force)
    assert_exact(got_torque, torque)
    vector = over_wire(conv.vector3_to_msg(stamp_ns, force, frame_id))
    assert vector.header.frame_id == frame_id
    stamp, got_vector = conv.vector3_from_msg(vector)
    assert stamp == stamp_ns
    assert_exact(got_vector, force)


def test_actuators_joint_layout():
    msg = conv.actuators_to_msg(9, [1.0, 2.0, 3.0, 4.0], [0.1, 0.2, 0.3, 0.4],
                                [-0.1, -0.2, -0.3, -0.4], [10.0, 20.0, 30.0, 40.0],
                                [[1.5, 2.5, 3.5, 4.5], [-1.5, -2.5, -3.5, -4.5]])
    assert msg.name == topics.JOINT_NAMES
    joints = {name: (msg.position[i], msg.velocity[i], msg.effort[i])
              for i, name in enumerate(msg.name)}
    assert joints['rotor1_spin'] == (0.0, 10.0, 1.0)
    assert joints['rotor4_spin'] == (0.0, 40.0, 4.0)
    assert joints['rotor2_alpha'] == (0.2, 2.5, 0.0)
    assert joints['rotor3_beta'] == (-0.3, -3.5, 0.0)


def test_actuators_without_tilt_rates_report_zero_tilt_velocity():
    msg = conv.actuators_to_msg(0, [1] * 4, [0.1] * 4, [0.2] * 4, [5] * 4)
    assert list(msg.velocity) == [5.0] * 4 + [0.0] * 8


@PROPERTY
@given(STAMPS, vectors(4), vectors(4), vectors(4), vectors(4), st.randoms())
def test_actuators_round_trip_in_any_joint_order(stamp_ns, thrust, alpha, beta, speed, rng):
    msg = over_wire(conv.actuators_to_msg(stamp_ns, thrust, alpha, beta, speed))
    stamp, *arrays = conv.actuators_from_msg(msg)
    assert stamp == stamp_ns
    for got, want in zip(arrays, (thrust, alpha, beta, speed), strict=True):
        assert_exact(got, want)
    order = list(range(len(msg.name)))
    rng.shuffle(order)
    msg.name = [msg.name[i] for i in order]
    for field in ('position', 'velocity', 'effort'):
        setattr(msg, field, [getattr(msg, field)[i] for i in order])
    _, *shuffled = conv.actuators_from_msg(msg)
    for got, want in zip(shuffled, (thrust, alpha, beta, speed), strict=True):
        assert_exact(got, want)


@pytest.mark.parametrize('missing', ['rotor1_spin', 'rotor3_beta', 'rotor4_alpha'])
def test_actuators_missing_joint_is_named(missing):
    msg = conv.actuators_to_msg(0, [1] * 4, [0] * 4, [0] * 4, [1] * 4)
    keep = [i for i, name in enumerate(msg.name) if name != missing]
    msg.name = [msg.name[i] for i in keep]
    for field in ('position', 'velocity', 'effort'):
        setattr(msg, field, [getattr(msg, field)[i] for i in keep])
    with pytest.raises(ValueError, match=f"no joint '{missing}'"):
        conv.actuators_from_msg(msg)


def test_actuators_short_effort_is_rejected():
    msg = conv.actuators_to_msg(0, [1] * 4, [0] * 4, [0] * 4, [1] * 4)
    msg.effort = []
    with pytest.raises(ValueError, match='12 joint names but 0 effort values'):
        conv.actuators_from_msg(msg)


@PROPERTY
@given(FINITE, st.lists(FINITE, max_size=12))
def test_float64_round_trips(value, values):
    assert np.float64(conv.float64_from_msg(over_wire(conv.float64_to_msg(value)))).tobytes() == (
        np.float64(value).tobytes())
    got = conv.float64_array_from_msg(over_wire(conv.float64_array_to_msg(values)))
    assert got.dtype == np.float64
    assert_exact(got, values)


DESCRIPTIONS = st.recursive(
    st.none() | st.booleans() | st.integers() | FINITE | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
    max_leaves=20)


@PROPERTY
@given(st.dictionaries(st.text(), DESCRIPTIONS, max_size=6))
def test_description_round_trip(description):
    assert conv.description_from_msg(over_wire(conv.description_to_msg(description))) == (
        description)


def test_description_keys_are_sorted():
    assert conv.description_to_msg({'b': 1, 'a': {'d': 2, 'c': 3}}).data == (
        '{"a": {"c": 3, "d": 2}, "b": 1}')


def test_topic_types_follow_interfaces_table():
    assert topics.TOPIC_TYPES == {
        '/clock': 'rosgraph_msgs/msg/Clock',
        'odom': 'nav_msgs/msg/Odometry',
        'setpoint': 'geometry_msgs/msg/PoseStamped',
        'setpoint/look_at': 'geometry_msgs/msg/PointStamped',
        'setpoint/status': 'diagnostic_msgs/msg/DiagnosticArray',
        'reference': 'trajectory_msgs/msg/MultiDOFJointTrajectory',
        'wrench_cmd': 'geometry_msgs/msg/WrenchStamped',
        'actuator_cmd': 'sensor_msgs/msg/JointState',
        'actuator_state': 'sensor_msgs/msg/JointState',
        'wind/wrench': 'geometry_msgs/msg/WrenchStamped',
        'wind/velocity': 'geometry_msgs/msg/Vector3Stamped',
        'controller/eta_hat': 'std_msgs/msg/Float64',
        'controller/constraint_error': 'std_msgs/msg/Float64MultiArray',
        'allocator/unallocated': 'geometry_msgs/msg/WrenchStamped',
        'description': 'std_msgs/msg/String',
        'plant/crash': 'geometry_msgs/msg/Vector3Stamped',
        '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    }
    assert set(topics.TOPIC_CLASSES) == set(topics.TOPIC_TYPES) == set(topics.TOPIC_QOS)


def test_joint_names():
    assert topics.JOINT_NAMES == [
        'rotor1_spin', 'rotor2_spin', 'rotor3_spin', 'rotor4_spin',
        'rotor1_alpha', 'rotor1_beta', 'rotor2_alpha', 'rotor2_beta',
        'rotor3_alpha', 'rotor3_beta', 'rotor4_alpha', 'rotor4_beta']


def test_qos_profiles():
    lockstep, latched = topics.LOCKSTEP_QOS, topics.DESCRIPTION_QOS
    assert (lockstep.history, lockstep.depth, lockstep.reliability, lockstep.durability) == (
        HistoryPolicy.KEEP_LAST, 1000, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert (latched.depth, latched.reliability, latched.durability) == (
        1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    assert topics.qos_for('/uav2/description') is latched
    assert topics.qos_for('/vr_uav/setpoint/status') is latched   # the goal flown, latched
    assert topics.qos_for('/vr_uav/setpoint/look_at') is lockstep
    assert topics.qos_for('/vr_uav/wind/wrench') is lockstep
    assert topics.qos_for('/diagnostics') is topics.DEFAULT_QOS
    assert topics.qos_for('/vr_uav/not_ours') is topics.DEFAULT_QOS


@pytest.mark.parametrize(('namespace', 'topic', 'expected'), [
    ('/vr_uav', 'odom', '/vr_uav/odom'),
    ('/uav2/', 'wind/wrench', '/uav2/wind/wrench'),
    ('uav2', 'odom', '/uav2/odom'),
    ('/', 'odom', '/odom'),
    ('', 'odom', '/odom'),
    ('/vr_uav', '/clock', '/clock'),
])
def test_full_name(namespace, topic, expected):
    assert topics.full_name(namespace, topic) == expected


def test_pose_stamped_goal_fields_map_to_position_and_wxyz():
    msg = PoseStamped()
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 1.5, -2.0, 3.25
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = 0.1, 0.2, 0.3, 0.9
    position, quaternion = conv.pose_from_msg(msg)
    assert position.tolist() == [1.5, -2.0, 3.25]
    assert quaternion.tolist() == [0.9, 0.1, 0.2, 0.3]


def test_setpoint_status_round_trip():
    msg = over_wire(conv.setpoint_status_to_msg(
        4_004_000_000, 'flying the goal: planned to reach it at t = 5.940 s',
        {'state': 'flying', 'dropped_mission_poses': 1}, '/vr_uav'))
    assert conv.setpoint_status_from_msg(msg) == (
        4_004_000_000, 'flying the goal: planned to reach it at t = 5.940 s',
        {'state': 'flying', 'dropped_mission_poses': '1'})
    assert msg.status[0].name == 'setpoint: status' and msg.status[0].hardware_id == '/vr_uav'
