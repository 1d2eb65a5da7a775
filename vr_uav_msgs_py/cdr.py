"""The lockstep topics' messages straight to and from their CDR bytes (no rclpy message objects).

Same fields, conventions and results as the `conversions` functions of the same names
(`encode_odom` <-> `conversions.odom_to_msg`, `decode_odom` <-> `conversions.odom_from_msg`,
...): nodes publish these bytes (`Publisher.publish(bytes)`) and subscribe with `raw=True`.
Taking a typed Odometry costs ~50 us in rclpy, building and publishing one ~50 us more; a
publish -> callback -> publish round trip between two processes (EventsExecutor) measured
~670 us with typed messages and ~160 us with bytes here. The graph's speed is this module's
reason to exist.

Wire format: what rmw_fastrtps writes for these types, OMG CDR (XCDR1, "plain CDR"): a 4-byte
encapsulation header (0, 1 = little endian; 0, 0 = big endian; options 0, 0), then the fields
in declaration order, each primitive aligned to its size (at most 8) counted from the end of
that header; strings are a uint32 length including the NUL, the bytes, the NUL; sequences a
uint32 count, then the elements; fixed arrays (covariance) the elements only. Encoders write
little endian, padding zero, and deserialize to the very `conversions` message (test_cdr;
rmw leaves its padding bytes uninitialized, so bytes are compared field by field, not whole).
Decoders read little-endian plain CDR themselves; any other encapsulation (big endian, XCDR2
from another DDS) goes through rclpy's deserializer and the `conversions` function, so every
well-formed message decodes. A truncated buffer raises ValueError, as a malformed message
does in `conversions`.
"""
import functools
import struct

import numpy as np
from rclpy.serialization import deserialize_message

from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.topics import (
    ACTUATOR_CMD,
    BODY_FRAME,
    CLOCK,
    JOINT_NAMES,
    ODOM,
    REFERENCE,
    TOPIC_CLASSES,
    WIND_VELOCITY,
    WORLD_FRAME,
    WRENCH_CMD,
)

NS_PER_S = conv.NS_PER_S
HEADER_LE = b'\x00\x01\x00\x00'  # encapsulation of plain CDR, little endian
_ENCAPSULATION = 4               # bytes before the aligned body
_COVARIANCE = bytes(36 * 8)      # a zero float64[36]
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')    # builtin_interfaces/Time and Duration: int32 sec, uint32 ns
_F64 = np.dtype('<f8')


class _Reader:
    """Position in a little-endian CDR buffer; each read aligns first, as the writer did."""

    __slots__ = ('data', 'pos')

    def __init__(self, data):
        self.data = data
        self.pos = _ENCAPSULATION

    def _take(self, size, align):
        self.pos += -(self.pos - _ENCAPSULATION) % align
        start = self.pos
        self.pos += size
        if self.pos > len(self.data):
            raise ValueError(f'CDR buffer of {len(self.data)} bytes ends inside a field '
                             f'(needed {self.pos})')
        return start

    def stamp_ns(self):
        sec, nanosec = _STAMP.unpack_from(self.data, self._take(8, 4))
        return sec * NS_PER_S + nanosec

    def u32(self):
        return _U32.unpack_from(self.data, self._take(4, 4))[0]

    def string(self):
        length = self.u32()
        if length == 0:     # not written by Fast DDS (it always counts the NUL), but valid
            return ''
        start = self._take(length, 1)
        return bytes(self.data[start:start + length - 1]).decode('utf-8')

    def strings(self):
        return [self.string() for _ in range(self.u32())]

    def skip_string(self):
        """Step over a string (not decoded)."""
        self._take(self.u32(), 1)

    def skip_strings(self):
        """Step over a string[] (not decoded)."""
        for _ in range(self.u32()):
            self.skip_string()

    def skip_doubles(self, count):
        """Step over a float64[count] (not copied)."""
        if count:
            self._take(8 * count, 8)

    def doubles(self, count):
        """float64 array (count,), a fresh copy in native byte order."""
        if count == 0:
            return np.zeros(0)
        start = self._take(8 * count, 8)
        return np.frombuffer(self.data, _F64, count, start).astype(np.float64)

    def double_sequence(self):
        return self.doubles(self.u32())

    def header(self):
        """stamp_ns of a std_msgs/Header; its frame_id is stepped over (the topic fixes it)."""
        stamp_ns = self.stamp_ns()
        self.skip_string()
        return stamp_ns


class _Writer:
    """Little-endian CDR body after the encapsulation header; `bytes()` gives the message."""

    __slots__ = ('buffer',)

    def __init__(self):
        self.buffer = bytearray(HEADER_LE)

    def _align(self, align):
        self.buffer += bytes(-(len(self.buffer) - _ENCAPSULATION) % align)

    def stamp(self, stamp_ns):
        self._align(4)
        self.buffer += _STAMP.pack(*divmod(int(stamp_ns), NS_PER_S))

    def u32(self, value):
        self._align(4)
        self.buffer += _U32.pack(value)

    def string(self, text):
        encoded = text.encode('utf-8')
        self.u32(len(encoded) + 1)
        self.buffer += encoded + b'\x00'

    def strings(self, texts):
        self.u32(len(texts))
        for text in texts:
            self.string(text)

    def doubles(self, values):
        """A fixed-size float64 array (no count)."""
        values = np.asarray(values, dtype=_F64).ravel()
        if values.size:
            self._align(8)
            self.buffer += values.tobytes()

    def double_sequence(self, values):
        values = np.asarray(values, dtype=_F64).ravel()
        self.u32(values.size)
        self.doubles(values)

    def header(self, stamp_ns, frame_id):
        self.stamp(stamp_ns)
        self.string(frame_id)

    def __bytes__(self):
        return bytes(self.buffer)


def _reader(data, topic):
    """A _Reader for little-endian plain CDR, else None (rclpy decodes those)."""
    if len(data) < _ENCAPSULATION:
        raise ValueError(f'{topic}: CDR buffer of {len(data)} bytes has no encapsulation header')
    return _Reader(data) if data[:2] == HEADER_LE[:2] else None


def _decoder(default_topic, from_msg):
    """Make a decoder `decode(data, topic=default_topic)` of a function `read(reader)`.

    `read` parses little-endian plain CDR with a _Reader; any other encapsulation goes
    through rclpy's deserializer (the topic's message class) and `from_msg`.
    """
    def wrap(read):
        @functools.wraps(read)
        def decode(data, topic=default_topic):
            reader = _reader(data, topic)
            if reader is None:
                return from_msg(deserialize_message(bytes(data), TOPIC_CLASSES[topic]))
            return read(reader)
        return decode
    return wrap


# --- rosgraph_msgs/Clock ------------------------------------------------------------------

def encode_clock(stamp_ns):
    """conversions.clock_to_msg as CDR bytes."""
    return HEADER_LE + _STAMP.pack(*divmod(int(stamp_ns), NS_PER_S))


@_decoder(CLOCK, conv.clock_from_msg)
def decode_clock(reader):
    """conversions.clock_from_msg of CDR bytes: integer sim ns."""
    return reader.stamp_ns()


# --- nav_msgs/Odometry --------------------------------------------------------------------

def encode_odom(stamp_ns, position_m, quaternion_wxyz, velocity_body_mps,
                angular_velocity_body_radps):
    """conversions.odom_to_msg as CDR bytes (covariances zero)."""
    writer = _Writer()
    writer.header(stamp_ns, WORLD_FRAME)
    writer.string(BODY_FRAME)
    w, x, y, z = np.asarray(quaternion_wxyz, dtype=np.float64)
    writer.doubles(np.concatenate((np.asarray(position_m, dtype=np.float64), (x, y, z, w))))
    writer.buffer += _COVARIANCE
    writer.doubles(np.concatenate((np.asarray(velocity_body_mps, dtype=np.float64),
                                   np.asarray(angular_velocity_body_radps, dtype=np.float64))))
    writer.buffer += _COVARIANCE
    return bytes(writer)


@_decoder(ODOM, conv.odom_from_msg)
def decode_odom(reader):
    """conversions.odom_from_msg of CDR bytes: (stamp_ns, position m world, quaternion_wxyz
    body -> world, velocity m/s base_link, omega rad/s base_link)."""
    stamp_ns = reader.header()
    reader.skip_string()                         # child_frame_id
    pose = reader.doubles(7)                     # position, orientation xyzw
    reader.skip_doubles(36)                      # pose covariance
    twist = reader.doubles(6)                    # linear, angular
    reader.skip_doubles(36)                      # twist covariance: the buffer is whole
    return (stamp_ns, pose[0:3], pose[[6, 3, 4, 5]], twist[0:3], twist[3:6])


# --- trajectory_msgs/MultiDOFJointTrajectory (reference) -------------------------------

def encode_reference(stamp_ns, position_m, quaternion_wxyz, velocity_world_mps,
                     euler_rates_radps, acceleration_world_mps2, euler_accel_radps2):
    """conversions.reference_to_msg as CDR bytes: one joint, one point, time_from_start 0."""
    writer = _Writer()
    writer.header(stamp_ns, WORLD_FRAME)
    writer.strings([BODY_FRAME])
    writer.u32(1)                                # points
    w, x, y, z = np.asarray(quaternion_wxyz, dtype=np.float64)
    writer.u32(1)                                # transforms
    writer.doubles(np.concatenate((np.asarray(position_m, dtype=np.float64), (x, y, z, w))))
    for linear, angular in ((velocity_world_mps, euler_rates_radps),
                            (acceleration_world_mps2, euler_accel_radps2)):
        writer.u32(1)                            # velocities, then accelerations
        writer.doubles(np.concatenate((np.asarray(linear, dtype=np.float64),
                                       np.asarray(angular, dtype=np.float64))))
    writer.stamp(0)                              # time_from_start (Duration: int32, uint32)
    return bytes(writer)


@_decoder(REFERENCE, conv.reference_from_msg)
def decode_reference(reader):
    """conversions.reference_from_msg of CDR bytes (the first point): (stamp_ns, position m,
    quaternion_wxyz, velocity m/s, Euler rates rad/s, acceleration m/s^2, Euler accelerations
    rad/s^2), world axes, ZYX angles; ValueError as there."""
    stamp_ns = reader.header()
    reader.skip_strings()                        # joint_names
    if reader.u32() == 0:
        raise ValueError('reference MultiDOFJointTrajectory has no point')
    counts, fields = [], []
    for size in (7, 6, 6):                       # transforms, velocities, accelerations
        count = reader.u32()
        counts.append(count)
        values = reader.doubles(size * count)
        fields.append(values[:size])
    if not all(counts):
        raise ValueError(
            'reference point needs one transform, one velocity and one acceleration')
    transform, velocity, acceleration = fields
    return (stamp_ns, transform[0:3], transform[[6, 3, 4, 5]], velocity[0:3], velocity[3:6],
            acceleration[0:3], acceleration[3:6])


# --- geometry_msgs/WrenchStamped, Vector3Stamped ------------------------------------------

def encode_wrench(stamp_ns, force, torque, frame_id):
    """conversions.wrench_to_msg as CDR bytes: force (3,) N, torque (3,) N m, frame_id axes."""
    writer = _Writer()
    writer.header(stamp_ns, frame_id)
    writer.doubles(np.concatenate((np.asarray(force, dtype=np.float64),
                                   np.asarray(torque, dtype=np.float64))))
    return bytes(writer)


@_decoder(WRENCH_CMD, conv.wrench_from_msg)
def decode_wrench(reader):
    """conversions.wrench_from_msg of CDR bytes: (stamp_ns, force (3,) N, torque (3,) N m) in
    the header's frame (base_link on wrench_cmd and allocator/unallocated, world on
    wind/wrench)."""
    stamp_ns = reader.header()
    values = reader.doubles(6)
    return stamp_ns, values[0:3], values[3:6]


def encode_vector3(stamp_ns, vec, frame_id):
    """conversions.vector3_to_msg as CDR bytes: vec (3,) in frame_id axes (e.g. wind m/s)."""
    writer = _Writer()
    writer.header(stamp_ns, frame_id)
    writer.doubles(vec)
    return bytes(writer)


@_decoder(WIND_VELOCITY, conv.vector3_from_msg)
def decode_vector3(reader):
    """conversions.vector3_from_msg of CDR bytes: (stamp_ns, vec (3,)) in the header's frame
    (wind/velocity: air velocity m/s, world)."""
    stamp_ns = reader.header()
    return stamp_ns, reader.doubles(3)


# --- sensor_msgs/JointState (actuator_cmd, actuator_state) -------------------------------

def encode_actuators(stamp_ns, thrust_n, alpha_rad, beta_rad, rotor_speed_radps,
                     tilt_rate_radps=None):
    """conversions.actuators_to_msg as CDR bytes (JOINT_NAMES order)."""
    position, velocity, effort = conv.actuator_fields(thrust_n, alpha_rad, beta_rad,
                                                      rotor_speed_radps, tilt_rate_radps)
    writer = _Writer()
    writer.header(stamp_ns, '')
    writer.strings(JOINT_NAMES)
    for values in (position, velocity, effort):
        writer.double_sequence(values)
    return bytes(writer)


@_decoder(ACTUATOR_CMD, conv.actuators_from_msg)
def decode_actuators(reader):
    """conversions.actuators_from_msg of CDR bytes; joints by name, ValueError as there."""
    stamp_ns = reader.header()
    names = reader.strings()
    position, velocity, effort = (reader.double_sequence() for _ in range(3))
    return conv.actuator_values(stamp_ns, names, position, velocity, effort)


# --- std_msgs/Float64, Float64MultiArray (header-less controller outputs) ---------------

def encode_float64(value):
    """conversions.float64_to_msg as CDR bytes."""
    writer = _Writer()
    writer.doubles([float(value)])
    return bytes(writer)


def encode_float64_array(values):
    """conversions.float64_array_to_msg as CDR bytes (empty layout, data flat)."""
    writer = _Writer()
    writer.u32(0)                                # layout.dim
    writer.u32(0)                                # layout.data_offset
    writer.double_sequence(values)
    return bytes(writer)
