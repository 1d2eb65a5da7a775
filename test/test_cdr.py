"""vr_uav_msgs_py.cdr: the hand-written CDR of the lockstep topics against rclpy's own.

Encoders: rclpy's deserializer reads our bytes back into exactly the `conversions` message
(rmw leaves padding bytes uninitialized, so whole buffers are not comparable). Decoders: on
rclpy-serialized bytes they return bit for bit what the `conversions` decoders return, and
the same ValueError for a malformed message. Other encapsulations go through rclpy.
"""
import struct

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv

NS = 1_000_000_000
FINITE = st.floats(allow_nan=False, allow_infinity=False)
STAMPS = st.integers(min_value=-(2**31) * NS, max_value=2**31 * NS - 1)
FRAMES = st.sampled_from(['', 'world', 'base_link', 'a', 'abc', 'abcdefgh', 'r\u00f6tor'])
PROPERTY = settings(max_examples=100, deadline=None)


def vectors(size):
    return st.lists(FINITE, min_size=size, max_size=size).map(np.array)


def assert_same(actual, expected):
    """Equal decoded tuples: ints equal, arrays bitwise (0.0 vs -0.0 told apart)."""
    assert len(actual) == len(expected)
    for got, want in zip(actual, expected, strict=True):
        if isinstance(want, np.ndarray):
            assert got.dtype == np.float64 and got.shape == want.shape
            assert got.tobytes() == want.tobytes()
        else:
            assert got == want


def check(encoded, msg, decode, from_msg):
    """Our bytes read back by rclpy give `msg`; rclpy's bytes read by us give from_msg(msg)."""
    assert deserialize_message(encoded, type(msg)) == msg
    assert encoded[:4] == cdr.HEADER_LE
    assert_same(decode(serialize_message(msg)), from_msg(msg))
    assert_same(decode(encoded), from_msg(msg))


@PROPERTY
@given(STAMPS)
def test_clock(stamp_ns):
    msg = conv.clock_to_msg(stamp_ns)
    check(cdr.encode_clock(stamp_ns), msg, lambda data: (cdr.decode_clock(data),),
          lambda m: (conv.clock_from_msg(m),))


@PROPERTY
@given(STAMPS, vectors(3), vectors(4), vectors(3), vectors(3))
def test_odom(stamp_ns, position, quaternion, velocity, omega):
    args = (stamp_ns, position, quaternion, velocity, omega)
    check(cdr.encode_odom(*args), conv.odom_to_msg(*args), cdr.decode_odom, conv.odom_from_msg)


@PROPERTY
@given(STAMPS, vectors(3), vectors(4), vectors(3), vectors(3), vectors(3), vectors(3))
def test_reference(stamp_ns, position, quaternion, velocity, rates, acceleration, accel):
    args = (stamp_ns, position, quaternion, velocity, rates, acceleration, accel)
    check(cdr.encode_reference(*args), conv.reference_to_msg(*args), cdr.decode_reference,
          conv.reference_from_msg)


@PROPERTY
@given(STAMPS, vectors(3), vectors(3), FRAMES)
def test_wrench(stamp_ns, force, torque, frame):
    args = (stamp_ns, force, torque, frame)
    check(cdr.encode_wrench(*args), conv.wrench_to_msg(*args), cdr.decode_wrench,
          conv.wrench_from_msg)


@PROPERTY
@given(STAMPS, vectors(3), FRAMES)
def test_vector3(stamp_ns, vector, frame):
    args = (stamp_ns, vector, frame)
    check(cdr.encode_vector3(*args), conv.vector3_to_msg(*args), cdr.decode_vector3,
          conv.vector3_from_msg)


@PROPERTY
@given(STAMPS, vectors(4), vectors(4), vectors(4), vectors(4),
       st.none() | vectors(8).map(lambda rates: rates.reshape(2, 4)))
def test_actuators(stamp_ns, thrust, alpha, beta, speed, tilt_rates):
    args = (stamp_ns, thrust, alpha, beta, speed, tilt_rates)
    check(cdr.encode_actuators(*args), conv.actuators_to_msg(*args), cdr.decode_actuators,
          conv.actuators_from_msg)


@PROPERTY
@given(FINITE)
def test_float64(value):
    assert deserialize_message(cdr.encode_float64(value), topics.TOPIC_CLASSES[
        topics.ETA_HAT]) == conv.float64_to_msg(value)


@PROPERTY
@given(st.lists(FINITE, max_size=9).map(np.array))
def test_float64_array(values):
    msg = deserialize_message(cdr.encode_float64_array(values),
                              topics.TOPIC_CLASSES[topics.CONSTRAINT_ERROR])
    assert msg == conv.float64_array_to_msg(values)


def joint_state(names, position, velocity, effort):
    return JointState(name=names, position=position, velocity=velocity, effort=effort)


def test_actuators_by_name_in_any_order_with_extra_joints():
    """A JointState from someone else's node: joints shuffled, one extra, empty strings."""
    rng = np.random.default_rng(3)
    names = list(topics.JOINT_NAMES) + ['gimbal']
    order = rng.permutation(len(names))
    values = [rng.normal(size=len(names)) for _ in range(3)]
    msg = joint_state([names[i] for i in order], *(v[order].tolist() for v in values))
    msg.header.stamp.sec = 7
    assert_same(cdr.decode_actuators(serialize_message(msg)), conv.actuators_from_msg(msg))


@pytest.mark.parametrize(('decode', 'from_msg', 'msg', 'problem'), [
    (cdr.decode_actuators, conv.actuators_from_msg,
     joint_state(list(topics.JOINT_NAMES[1:]), [0.0] * 11, [0.0] * 11, [0.0] * 11),
     "actuator JointState has no joint 'rotor1_spin'"),
    (cdr.decode_actuators, conv.actuators_from_msg,
     joint_state(list(topics.JOINT_NAMES), [0.0] * 12, [], [0.0] * 12),
     'actuator JointState has 12 joint names but 0 velocity values'),
    (cdr.decode_reference, conv.reference_from_msg,
     MultiDOFJointTrajectory(joint_names=['base_link']),
     'reference MultiDOFJointTrajectory has no point'),
    (cdr.decode_reference, conv.reference_from_msg,
     MultiDOFJointTrajectory(joint_names=['base_link'], points=[MultiDOFJointTrajectoryPoint()]),
     'reference point needs one transform, one velocity and one acceleration'),
])
def test_malformed_messages_raise_what_conversions_raises(decode, from_msg, msg, problem):
    for attempt in (lambda: decode(serialize_message(msg)), lambda: from_msg(msg)):
        with pytest.raises(ValueError, match=f'^{problem}$'):
            attempt()


def test_a_reference_of_several_points_decodes_its_first():
    first = conv.reference_to_msg(1, [1.0] * 3, [1.0, 0.0, 0.0, 0.0], *np.ones((4, 3)))
    second = conv.reference_to_msg(2, [2.0] * 3, [0.0, 1.0, 0.0, 0.0], *np.full((4, 3), 2.0))
    first.points.append(second.points[0])
    assert_same(cdr.decode_reference(serialize_message(first)), conv.reference_from_msg(first))


def test_big_endian_goes_through_rclpy():
    """rmw on a big-endian host writes encapsulation 0x0000; rclpy reads it for us."""
    big_endian = b'\x00\x00\x00\x00' + struct.pack('>iI', 12, 345)
    assert deserialize_message(big_endian, Clock).clock.sec == 12  # the oracle reads it so
    assert cdr.decode_clock(big_endian) == 12 * NS + 345


@pytest.mark.parametrize('cut', [0, 3, 11, 30, 700])
def test_a_truncated_buffer_is_a_value_error(cut):
    data = cdr.encode_odom(1, np.zeros(3), [1.0, 0.0, 0.0, 0.0], np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match='CDR buffer of'):
        cdr.decode_odom(data[:cut])
