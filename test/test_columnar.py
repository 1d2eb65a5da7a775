"""vr_uav_msgs_py.columnar: numbers read from CDR bytes equal rclpy's, bit for bit."""
import struct
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Transform, Twist, WrenchStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState, RegionOfInterest
from std_msgs import msg as std
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from vr_uav_msgs_py import cdr_layout, columnar
from vr_uav_msgs_py.columnar import extract

BATCH = 200
BENCH = 5000
JOINTS = [f'rotor_{i}' for i in range(8)] + ['tilt_x', 'tilt_y', 'arm_left', 'arm_right']
FINITE = st.floats(allow_nan=False, allow_infinity=False)
TEXT = st.text(st.characters(exclude_categories=('Cs',), exclude_characters='\x00'),
               max_size=12)
PROPERTY = settings(max_examples=60, deadline=None)


def finite(rng, size):
    """Finite float64s from uniformly random bit patterns (tiny, huge, subnormal, -0.0)."""
    values = rng.integers(0, 2**64, size, dtype=np.uint64).view(np.float64)
    values[~np.isfinite(values)] = -0.0
    return values


def stamp(rng):
    """A Time with random int32 seconds and uint32 nanoseconds."""
    return Time(sec=int(rng.integers(-2**31, 2**31)), nanosec=int(rng.integers(0, 2**32)))


def odometry(rng, frame_id='odom'):
    """An Odometry with every number random."""
    msg = Odometry(child_frame_id='base_link')
    msg.header.stamp, msg.header.frame_id = stamp(rng), frame_id
    pose, twist = msg.pose.pose, msg.twist.twist
    pose.position.x, pose.position.y, pose.position.z = finite(rng, 3).tolist()
    q = pose.orientation
    q.x, q.y, q.z, q.w = finite(rng, 4).tolist()
    twist.linear.x, twist.linear.y, twist.linear.z = finite(rng, 3).tolist()
    twist.angular.x, twist.angular.y, twist.angular.z = finite(rng, 3).tolist()
    msg.pose.covariance, msg.twist.covariance = finite(rng, 36), finite(rng, 36)
    return msg


def joint_state(rng, names=JOINTS):
    """A JointState of the given joints with random positions, velocities and efforts."""
    msg = JointState(name=list(names))
    msg.header.stamp, msg.header.frame_id = stamp(rng), 'base_link'
    msg.position, msg.velocity, msg.effort = (finite(rng, len(names)).tolist() for _ in range(3))
    return msg


def twist(rng):
    """A Twist with random numbers."""
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.linear.z = finite(rng, 3).tolist()
    msg.angular.x, msg.angular.y, msg.angular.z = finite(rng, 3).tolist()
    return msg


def trajectory(rng):
    """A one-joint, one-point MultiDOFJointTrajectory with transform, velocity, acceleration."""
    transform = Transform()
    t, r = transform.translation, transform.rotation
    t.x, t.y, t.z = finite(rng, 3).tolist()
    r.x, r.y, r.z, r.w = finite(rng, 4).tolist()
    point = MultiDOFJointTrajectoryPoint(
        transforms=[transform], velocities=[twist(rng)], accelerations=[twist(rng)])
    point.time_from_start.sec, point.time_from_start.nanosec = stamp(rng).sec, 4_000_000
    msg = MultiDOFJointTrajectory(joint_names=['base_link'], points=[point])
    msg.header.stamp, msg.header.frame_id = stamp(rng), 'world'
    return msg


def wrench(rng):
    """A WrenchStamped with random numbers."""
    msg = WrenchStamped()
    msg.header.stamp, msg.header.frame_id = stamp(rng), 'base_link'
    f, m = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, m.x, m.y, m.z = finite(rng, 6).tolist()
    return msg


def multi_array(rng, size=7, labels=('rotor',)):
    """A Float64MultiArray with one dimension per label and `size` random numbers."""
    msg = std.Float64MultiArray(data=finite(rng, size).tolist())
    msg.layout.dim = [std.MultiArrayDimension(label=label, size=size, stride=size)
                      for label in labels]
    msg.layout.data_offset = int(rng.integers(0, 2**32))
    return msg


# type, builder, {output name: (path, how to read it from an rclpy message)}
CASES = {
    'odometry': (Odometry, odometry, {
        'sec': ('header.stamp.sec', lambda m: m.header.stamp.sec),
        'nanosec': ('header.stamp.nanosec', lambda m: m.header.stamp.nanosec),
        'x': ('pose.pose.position.x', lambda m: m.pose.pose.position.x),
        'qw': ('pose.pose.orientation.w', lambda m: m.pose.pose.orientation.w),
        'wz': ('twist.twist.angular.z', lambda m: m.twist.twist.angular.z),
        'pose_cov': ('pose.covariance', lambda m: m.pose.covariance),
        'twist_cov_35': ('twist.covariance[35]', lambda m: m.twist.covariance[35]),
    }),
    'joint_state': (JointState, joint_state, {
        'sec': ('header.stamp.sec', lambda m: m.header.stamp.sec),
        'position': ('position', lambda m: m.position),
        'velocity': ('velocity', lambda m: m.velocity),
        'thrust': ('effort', lambda m: m.effort),
        'tilt_x': ('position[8]', lambda m: m.position[8]),
    }),
    'trajectory': (MultiDOFJointTrajectory, trajectory, {
        'nanosec': ('header.stamp.nanosec', lambda m: m.header.stamp.nanosec),
        'tf_x': ('points[0].transforms[0].translation.x',
                 lambda m: m.points[0].transforms[0].translation.x),
        'tf_qw': ('points[0].transforms[0].rotation.w',
                  lambda m: m.points[0].transforms[0].rotation.w),
        'vz': ('points[0].velocities[0].linear.z', lambda m: m.points[0].velocities[0].linear.z),
        'alpha_y': ('points[0].accelerations[0].angular.y',
                    lambda m: m.points[0].accelerations[0].angular.y),
        'tfs': ('points[0].time_from_start.sec', lambda m: m.points[0].time_from_start.sec),
    }),
    'wrench': (WrenchStamped, wrench, {
        'sec': ('header.stamp.sec', lambda m: m.header.stamp.sec),
        'fz': ('wrench.force.z', lambda m: m.wrench.force.z),
        'mx': ('wrench.torque.x', lambda m: m.wrench.torque.x),
    }),
    'float64': (std.Float64, lambda rng: std.Float64(data=float(finite(rng, 1)[0])), {
        'data': ('data', lambda m: m.data),
    }),
    'multi_array': (std.Float64MultiArray, multi_array, {
        'data': ('data', lambda m: m.data),
        'third': ('data[2]', lambda m: m.data[2]),
        'offset': ('layout.data_offset', lambda m: m.layout.data_offset),
        'dim_size': ('layout.dim[0].size', lambda m: m.layout.dim[0].size),
    }),
}


def serialized(messages):
    """CDR bytes of each message, as rclpy (and rosbag2) writes them."""
    return [serialize_message(msg) for msg in messages]


def expected(raw, msg_class, getters):
    """What rclpy's deserialize_message gives for each field: Python numbers, one per message."""
    msgs = [deserialize_message(data, msg_class) for data in raw]
    return {name: [np.asarray(getter(msg)).tolist() for msg in msgs]
            for name, getter in getters.items()}


def assert_exact(got, want):
    """Equal numbers (integers exactly, floats bit for bit: 0.0 is not -0.0)."""
    assert got.keys() == want.keys()
    for name, values in want.items():
        assert got[name].tolist() == values, name
        if got[name].dtype.kind == 'f':
            assert got[name].tobytes() == np.array(values, np.float64).tobytes(), name


def check(raw, msg_class, fields):
    """extract(raw) equals rclpy's values; fields: {name: (path, getter)}."""
    got = extract(raw, msg_class, {name: path for name, (path, _) in fields.items()})
    assert_exact(got, expected(raw, msg_class, {n: g for n, (_, g) in fields.items()}))
    return got


@pytest.fixture
def deserializations(monkeypatch):
    """The messages columnar deserializes with rclpy (the template, then the fallbacks)."""
    calls = []

    def counting(data, msg_class):
        calls.append(bytes(data))
        return deserialize_message(data, msg_class)

    monkeypatch.setattr(columnar, 'deserialize_message', counting)
    return calls


@pytest.mark.parametrize('case', sorted(CASES))
def test_fields_equal_rclpy(case, deserializations):
    msg_class, build, fields = CASES[case]
    rng = np.random.default_rng(sum(map(ord, case)))
    raw = serialized(build(rng) for _ in range(BATCH))
    got = check(raw, msg_class, fields)
    assert deserializations == raw[:1]  # only the template: every row read with numpy
    assert all(len(values) == BATCH for values in got.values())


def test_dtypes_and_shapes():
    rng = np.random.default_rng(1)
    got = extract(serialized(joint_state(rng) for _ in range(3)), JointState,
                  {'sec': 'header.stamp.sec', 'ns': 'header.stamp.nanosec', 'q': 'position',
                   'q0': 'position[0]'})
    assert {name: (v.dtype, v.shape) for name, v in got.items()} == {
        'sec': (np.int64, (3,)), 'ns': (np.int64, (3,)), 'q': (np.float64, (3, 12)),
        'q0': (np.float64, (3,))}


@pytest.mark.parametrize(('msg_class', 'dtype'), [
    (std.Int8, np.int64), (std.UInt8, np.int64), (std.Int16, np.int64),
    (std.UInt16, np.int64), (std.Int32, np.int64), (std.UInt32, np.int64),
    (std.Int64, np.int64), (std.UInt64, np.uint64), (std.Float32, np.float64),
])
def test_every_numeric_type(msg_class, dtype, deserializations):
    wire = np.dtype(cdr_layout.NUMERIC[msg_class.SLOT_TYPES[0].typename][0])
    rng = np.random.default_rng(wire.itemsize)
    values = np.frombuffer(rng.bytes(BATCH * wire.itemsize), wire)
    if wire.kind == 'f':
        values = np.where(np.isfinite(values), values, np.float32(-0.0))
    raw = serialized(msg_class(data=v.item()) for v in values)
    got = check(raw, msg_class, {'data': ('data', lambda m: m.data)})
    assert got['data'].dtype == dtype
    assert deserializations == raw[:1]


def test_integer_arrays_and_bools_in_the_layout():
    rng = np.random.default_rng(5)
    rois = [RegionOfInterest(x_offset=int(x), height=int(x // 3), do_rectify=bool(x % 2))
            for x in rng.integers(0, 2**32, BATCH)]
    check(serialized(rois), RegionOfInterest, {
        'x': ('x_offset', lambda m: m.x_offset), 'h': ('height', lambda m: m.height)})
    arrays = [std.Int32MultiArray(data=rng.integers(-2**31, 2**31, 5).tolist())
              for _ in range(BATCH)]
    check(serialized(arrays), std.Int32MultiArray, {
        'data': ('data', lambda m: m.data), 'd2': ('data[2]', lambda m: m.data[2])})


@PROPERTY
@given(frame_id=TEXT, child=TEXT, numbers=st.lists(st.tuples(FINITE, FINITE, FINITE),
                                                  min_size=1, max_size=12))
def test_odometry_any_frames_and_values(frame_id, child, numbers):
    msgs = []
    for x, vz, cov in numbers:
        msg = Odometry(child_frame_id=child)
        msg.header.frame_id = frame_id
        msg.pose.pose.position.x, msg.twist.twist.linear.z = x, vz
        msg.pose.covariance[7] = cov
        msgs.append(msg)
    check(serialized(msgs), Odometry, {
        'x': ('pose.pose.position.x', lambda m: m.pose.pose.position.x),
        'vz': ('twist.twist.linear.z', lambda m: m.twist.twist.linear.z),
        'cov': ('pose.covariance', lambda m: m.pose.covariance)})


@PROPERTY
@given(names=st.lists(TEXT, max_size=14), data=st.data())
def test_joint_state_any_joints_and_values(names, data):
    rows = data.draw(st.lists(st.lists(FINITE, min_size=3 * len(names), max_size=3 * len(names)),
                              min_size=1, max_size=8))
    msgs = [JointState(name=names, position=row[0::3], velocity=row[1::3], effort=row[2::3])
            for row in rows]
    check(serialized(msgs), JointState, {
        'q': ('position', lambda m: m.position), 'tau': ('effort', lambda m: m.effort)})


def test_other_frame_ids_get_their_own_layout(deserializations):
    rng = np.random.default_rng(7)
    msgs = [odometry(rng) for _ in range(BATCH)]
    msgs[37].header.frame_id = 'odom_after_reset'
    msgs[0].child_frame_id = 'base_link_frd'  # same total length (padding), other offsets
    raw = serialized(msgs)
    assert len(raw[0]) == len(raw[1]) != len(raw[37])
    check(raw, Odometry, CASES['odometry'][2])
    assert deserializations == [raw[0], raw[1], raw[37]]  # three templates, no fallback


def test_too_many_layouts_go_through_rclpy(deserializations):
    rng = np.random.default_rng(10)
    msgs = [odometry(rng, 'odom' + '_' * (i % 25)) for i in range(BATCH)]
    raw = serialized(msgs)
    check(raw, Odometry, CASES['odometry'][2])
    layouts = columnar._MAX_LAYOUTS  # of 25 frame ids, 8 messages each
    assert len(deserializations) == layouts + BATCH - layouts * BATCH // 25


def test_same_length_other_layout_is_detected(deserializations):
    rng = np.random.default_rng(8)
    msgs = [multi_array(rng, 4, ['abcdefgh']) for _ in range(BATCH)]
    msgs[5::50] = [multi_array(rng, 7, []) for _ in msgs[5::50]]  # data_offset moves
    raw = serialized(msgs)
    assert len(set(map(len, raw))) == 1
    check(raw, std.Float64MultiArray, {
        'offset': ('layout.data_offset', lambda m: m.layout.data_offset),
        'first': ('data[0]', lambda m: m.data[0]),
        'last': ('data[3]', lambda m: m.data[3])})
    assert deserializations == [raw[0], raw[5]]  # two layouts


def test_big_endian_cdr_goes_through_rclpy(deserializations):
    values = [1.5, -2.0e300, 5e-324]
    raw = [b'\x00\x00\x00\x00' + struct.pack('>d', v) for v in values]
    assert extract(raw, std.Float64, {'v': 'data'})['v'].tolist() == values
    assert deserializations == raw  # no template: every message through rclpy


def test_sequence_length_must_agree():
    rng = np.random.default_rng(9)
    raw = serialized([joint_state(rng), joint_state(rng, JOINTS[:11])])
    assert extract(raw, JointState, {'q3': 'position[3]'})['q3'].shape == (2,)
    with pytest.raises(ValueError, match=r"'thrust' \('effort'\) has 12 elements in message 0 "
                                         'and 11 in message 1'):
        extract(raw, JointState, {'thrust': 'effort'})


def test_extract_valid_keeps_the_messages_that_fit_and_says_why_the_others_do_not():
    """A foreign writer's messages among one writer's: other joint counts, none, bytes rclpy
    cannot read, a cut message. The rest reads as extract() reads it alone."""
    rng = np.random.default_rng(12)
    good = [joint_state(rng) for _ in range(6)]
    garbage = b'\x00\x00\x00\x00' + b'\xff' * 40       # big endian, not a JointState
    raw = serialized(good[:2]) + serialized([joint_state(rng, JOINTS[:3]), JointState()]) + [
        garbage, serialize_message(good[0])[:30]] + serialized(good[2:])
    fields = {'sec': 'header.stamp.sec', 'thrust': 'effort', 'q0': 'position[0]'}
    columns, kept, skipped = columnar.extract_valid(raw, JointState, fields)
    assert kept.tolist() == [0, 1, 6, 7, 8, 9]
    assert sorted(skipped) == [2, 3, 4, 5]
    assert skipped[2] == "field 'thrust' ('effort') has 3 elements where most messages have 12"
    assert skipped[3] == ("field 'q0' ('position[0]'): 'position' has 0 elements, index 0 is "
                          'out of range in message 3')
    for index in (4, 5):
        assert skipped[index].startswith(f'message {index} cannot be deserialized as '
                                         'JointState')
    alone = extract(serialized(good), JointState, fields)
    assert_exact(columns, {name: values.tolist() for name, values in alone.items()})
    with pytest.raises(ValueError, match='out of range in message 3'):
        extract(raw, JointState, fields)     # the strict reader still refuses the batch


def test_extract_valid_of_nothing_that_fits():
    columns, kept, skipped = columnar.extract_valid(
        [b'\x00\x01\x00\x00', b'\x00\x01'], JointState, {'thrust': 'effort'})
    assert kept.size == 0 and sorted(skipped) == [0, 1]
    assert columns['thrust'].shape == (0, 0)


def test_empty_batch():
    got = extract([], Odometry, {'x': 'pose.pose.position.x', 'cov': 'pose.covariance',
                                 'sec': 'header.stamp.sec'})
    assert {name: (v.dtype, v.shape) for name, v in got.items()} == {
        'x': (np.float64, (0,)), 'cov': (np.float64, (0, 36)), 'sec': (np.int64, (0,))}
    tf_x = 'points[0].transforms[0].translation.x'
    assert extract([], MultiDOFJointTrajectory, {'tf_x': tf_x})['tf_x'].shape == (0,)
    with pytest.raises(ValueError, match="'thrust' \\('effort'\\) is a sequence"):
        extract([], JointState, {'thrust': 'effort'})


@pytest.mark.parametrize(('path', 'problem'), [
    ('pose.pose.position.w', "Point has no field 'w'"),
    ('header.frame_id', 'not a numeric field'),
    ('pose.pose', 'not a numeric field'),
    ('pose.covariance.x', "'covariance' in path 'pose.covariance.x' is a sequence"),
    ('pose[0].pose', "'pose' in path 'pose\\[0\\].pose' is not a sequence"),
    ('pose..x', "'' in path 'pose..x' is not NAME"),
])
def test_bad_paths(path, problem):
    with pytest.raises(ValueError, match=problem):
        extract([serialize_message(Odometry())], Odometry, {'f': path})


def test_index_out_of_range():
    raw = serialized([JointState(position=[1.0, 2.0])])
    with pytest.raises(ValueError, match="'position' has 2 elements, index 2 is out of range"):
        extract(raw, JointState, {'q': 'position[2]'})


def test_not_a_message_class():
    with pytest.raises(ValueError, match='not a ROS message class'):
        extract([b'\x00\x01\x00\x00'], dict, {'x': 'x'})


@pytest.mark.parametrize('case', ['odometry', 'joint_state'])
def test_speed_against_deserialize_message(case):
    """Reports (does not assert) the time for one 20 s, 250 Hz topic."""
    msg_class, build, fields = CASES[case]
    rng = np.random.default_rng(11)
    raw = serialized(build(rng) for _ in range(BENCH))
    paths = {name: path for name, (path, _) in fields.items()}
    start = time.perf_counter()
    got = extract(raw, msg_class, paths)
    fast = time.perf_counter() - start
    start = time.perf_counter()
    for data in raw:
        deserialize_message(data, msg_class)
    slow = time.perf_counter() - start
    assert_exact(got, expected(raw, msg_class, {n: g for n, (_, g) in fields.items()}))
    print(f'\n{msg_class.__name__} x {BENCH}, {len(fields)} fields: extract {fast * 1e3:.1f} ms, '
          f'deserialize_message alone {slow * 1e3:.0f} ms ({slow / BENCH * 1e6:.0f} us/msg), '
          f'speed-up {slow / fast:.0f}x')
