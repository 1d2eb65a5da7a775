"""Field mapping between ROS messages and numpy float64 arrays; no rotation math here.

Conventions of every function:
- `stamp_ns`: int, nanoseconds of simulation time, mapped exactly onto builtin_interfaces/Time
  (sec = floor(stamp_ns / 1e9), nanosec in [0, 1e9)); sec is int32, so |stamp| < ~68 years.
- quaternions are [w, x, y, z] arrays (body -> world); messages store them as x, y, z, w.
- positions m, velocities m/s, accelerations m/s^2, angles rad, forces N, torques N m.
- `*_from_msg` return fresh float64 numpy arrays, never views of message memory.
"""
from array import array
import json

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Transform, Twist, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from vr_uav_msgs_py.topics import BODY_FRAME, JOINT_NAMES, ROTOR_COUNT, WORLD_FRAME

NS_PER_S = 1_000_000_000

# Slots of JOINT_NAMES: spins first, then (alpha, beta) per rotor.
_SPIN = slice(0, ROTOR_COUNT)
_ALPHA = slice(ROTOR_COUNT, None, 2)
_BETA = slice(ROTOR_COUNT + 1, None, 2)


def stamp_to_msg(stamp_ns):
    """builtin_interfaces/Time of an integer nanosecond sim time."""
    time = Time()
    _set_stamp(time, stamp_ns)
    return time


def _set_stamp(time, stamp_ns):
    """Fill a builtin_interfaces/Time in place (cheaper than building a new one)."""
    time.sec, time.nanosec = divmod(int(stamp_ns), NS_PER_S)


def stamp_from_msg(header_or_time):
    """Integer nanoseconds of a std_msgs/Header (its stamp) or a builtin_interfaces/Time."""
    time = getattr(header_or_time, 'stamp', header_or_time)
    return time.sec * NS_PER_S + time.nanosec


def clock_to_msg(stamp_ns):
    """rosgraph_msgs/Clock at `stamp_ns`."""
    msg = Clock()
    _set_stamp(msg.clock, stamp_ns)
    return msg


def clock_from_msg(msg):
    """Integer nanoseconds of a rosgraph_msgs/Clock."""
    return stamp_from_msg(msg.clock)


def _set_xyz(target, values):
    target.x, target.y, target.z = values


def _set_quaternion(target, quaternion_wxyz):
    target.w, target.x, target.y, target.z = quaternion_wxyz


def _xyz(source):
    return np.array((source.x, source.y, source.z))


def _wxyz(source):
    return np.array((source.w, source.x, source.y, source.z))


def _floats(values):
    """Python floats of a length-n array-like (the message setters store them as given)."""
    return np.asarray(values, dtype=np.float64).tolist()


def pose_from_msg(msg):
    """(position_m (3,), quaternion_wxyz (4,)) of a geometry_msgs/PoseStamped (e.g. a goal)."""
    return _xyz(msg.pose.position), _wxyz(msg.pose.orientation)


def odom_to_msg(stamp_ns, position_m, quaternion_wxyz, velocity_body_mps,
                angular_velocity_body_radps):
    """nav_msgs/Odometry: pose in 'world', twist in 'base_link' (REP 105), covariances zero.

    position_m (3,) world; quaternion_wxyz (4,) body -> world; velocity_body_mps (3,) and
    angular_velocity_body_radps (3,) in base_link axes.
    """
    msg = Odometry()
    _set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = BODY_FRAME
    pose = msg.pose.pose
    _set_xyz(pose.position, _floats(position_m))
    _set_quaternion(pose.orientation, _floats(quaternion_wxyz))
    twist = msg.twist.twist
    _set_xyz(twist.linear, _floats(velocity_body_mps))
    _set_xyz(twist.angular, _floats(angular_velocity_body_radps))
    return msg


def odom_from_msg(msg):
    """(stamp_ns, position_m (3,), quaternion_wxyz (4,), velocity_body (3,), omega_body (3,))."""
    pose = msg.pose.pose
    twist = msg.twist.twist
    return (stamp_from_msg(msg.header), _xyz(pose.position), _wxyz(pose.orientation),
            _xyz(twist.linear), _xyz(twist.angular))


def _twist(linear, angular):
    twist = Twist()
    _set_xyz(twist.linear, _floats(linear))
    _set_xyz(twist.angular, _floats(angular))
    return twist


def reference_to_msg(stamp_ns, position_m, quaternion_wxyz, velocity_world_mps,
                     euler_rates_radps, acceleration_world_mps2, euler_accel_radps2):
    """trajectory_msgs/MultiDOFJointTrajectory: one joint 'base_link', one point at stamp_ns.

    header.frame_id 'world', time_from_start 0. transforms[0] = desired position_m (3,) in
    world and quaternion_wxyz (4,). velocities[0].linear = velocity_world_mps and
    accelerations[0].linear = acceleration_world_mps2, both world axes. The angular parts are
    NOT body rates: velocities[0].angular = Euler-angle rates [roll, pitch, yaw] (rad/s) and
    accelerations[0].angular = their derivatives (rad/s^2), ZYX (yaw-pitch-roll) angles.
    """
    transform = Transform()
    _set_xyz(transform.translation, _floats(position_m))
    _set_quaternion(transform.rotation, _floats(quaternion_wxyz))
    point = MultiDOFJointTrajectoryPoint(
        transforms=[transform],
        velocities=[_twist(velocity_world_mps, euler_rates_radps)],
        accelerations=[_twist(acceleration_world_mps2, euler_accel_radps2)],
        time_from_start=Duration())
    msg = MultiDOFJointTrajectory(joint_names=[BODY_FRAME], points=[point])
    _set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = WORLD_FRAME
    return msg


def reference_from_msg(msg):
    """(stamp_ns, position_m, quaternion_wxyz, velocity_world_mps, euler_rates_radps,
    acceleration_world_mps2, euler_accel_radps2) of the first point, as reference_to_msg.

    Raises ValueError if the message has no point or the point lacks a transform, velocity
    or acceleration.
    """
    if not msg.points:
        raise ValueError('reference MultiDOFJointTrajectory has no point')
    point = msg.points[0]
    if not (point.transforms and point.velocities and point.accelerations):
        raise ValueError(
            'reference point needs one transform, one velocity and one acceleration')
    transform, velocity, acceleration = (
        point.transforms[0], point.velocities[0], point.accelerations[0])
    return (stamp_from_msg(msg.header), _xyz(transform.translation), _wxyz(transform.rotation),
            _xyz(velocity.linear), _xyz(velocity.angular),
            _xyz(acceleration.linear), _xyz(acceleration.angular))


def wrench_to_msg(stamp_ns, force, torque, frame_id):
    """geometry_msgs/WrenchStamped: force (3,) N, torque (3,) N m about the CoM, frame_id axes."""
    msg = WrenchStamped()
    _set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = frame_id
    _set_xyz(msg.wrench.force, _floats(force))
    _set_xyz(msg.wrench.torque, _floats(torque))
    return msg


def wrench_from_msg(msg):
    """(stamp_ns, force (3,) N, torque (3,) N m) of a WrenchStamped; the frame is the header's."""
    return stamp_from_msg(msg.header), _xyz(msg.wrench.force), _xyz(msg.wrench.torque)


def vector3_to_msg(stamp_ns, vec, frame_id):
    """geometry_msgs/Vector3Stamped of vec (3,) in frame_id axes (e.g. wind velocity, m/s)."""
    msg = Vector3Stamped()
    _set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = frame_id
    _set_xyz(msg.vector, _floats(vec))
    return msg


def vector3_from_msg(msg):
    """(stamp_ns, vec (3,)) of a Vector3Stamped."""
    return stamp_from_msg(msg.header), _xyz(msg.vector)


def actuator_fields(thrust_n, alpha_rad, beta_rad, rotor_speed_radps, tilt_rate_radps=None):
    """(position, velocity, effort) float64 arrays (12,) over JOINT_NAMES, as actuators_to_msg
    fills them."""
    position = np.zeros(len(JOINT_NAMES))
    position[_ALPHA] = alpha_rad
    position[_BETA] = beta_rad
    velocity = np.zeros(len(JOINT_NAMES))
    velocity[_SPIN] = rotor_speed_radps
    if tilt_rate_radps is not None:
        velocity[_ALPHA], velocity[_BETA] = tilt_rate_radps
    effort = np.zeros(len(JOINT_NAMES))
    effort[_SPIN] = thrust_n
    return position, velocity, effort


def actuators_to_msg(stamp_ns, thrust_n, alpha_rad, beta_rad, rotor_speed_radps,
                     tilt_rate_radps=None):
    """sensor_msgs/JointState over JOINT_NAMES for 4 rotors (each argument shape (4,)).

    rotorI_spin: position 0, velocity = rotor speed (rad/s), effort = thrust (N).
    rotorI_alpha / rotorI_beta: position = tilt angle (rad), velocity = tilt rate (rad/s) or 0,
    effort 0. tilt_rate_radps is None or shape (2, 4): (alpha rates, beta rates).
    """
    position, velocity, effort = actuator_fields(thrust_n, alpha_rad, beta_rad,
                                                 rotor_speed_radps, tilt_rate_radps)
    msg = JointState(name=list(JOINT_NAMES))
    _set_stamp(msg.header.stamp, stamp_ns)
    msg.position = array('d', position.tobytes())
    msg.velocity = array('d', velocity.tobytes())
    msg.effort = array('d', effort.tobytes())
    return msg


def _joint_order(names):
    """Indices of JOINT_NAMES in `names`; ValueError naming the first missing joint."""
    if names == JOINT_NAMES:
        return None
    index = {name: i for i, name in enumerate(names)}
    for joint in JOINT_NAMES:
        if joint not in index:
            raise ValueError(f"actuator JointState has no joint '{joint}'")
    return [index[joint] for joint in JOINT_NAMES]


def _joint_values(values, field, count, order):
    if len(values) != count:
        raise ValueError(
            f'actuator JointState has {count} joint names but {len(values)} {field} values')
    out = np.frombuffer(values, dtype=np.float64)
    return out.copy() if order is None else out[order]


def actuator_values(stamp_ns, names, position, velocity, effort):
    """actuators_from_msg's result from a JointState's fields (float64 buffers)."""
    order = _joint_order(names)
    count = len(names)
    position = _joint_values(position, 'position', count, order)
    velocity = _joint_values(velocity, 'velocity', count, order)
    effort = _joint_values(effort, 'effort', count, order)
    return stamp_ns, effort[_SPIN], position[_ALPHA], position[_BETA], velocity[_SPIN]


def actuators_from_msg(msg):
    """(stamp_ns, thrust_n (4,), alpha_rad (4,), beta_rad (4,), rotor_speed_radps (4,)).

    Joints are looked up by name, in any order; extra joints are ignored. Raises ValueError
    naming a missing joint, or when position/velocity/effort do not match the names in length.
    """
    return actuator_values(stamp_from_msg(msg.header), msg.name, msg.position, msg.velocity,
                           msg.effort)


def float64_to_msg(value):
    """std_msgs/Float64 of a scalar (e.g. controller/eta_hat)."""
    return Float64(data=float(value))


def float64_from_msg(msg):
    """Python float of a std_msgs/Float64."""
    return msg.data


def float64_array_to_msg(values):
    """std_msgs/Float64MultiArray holding values (n,) flat; the layout is left empty (1-D)."""
    return Float64MultiArray(data=array('d', np.asarray(values, dtype=np.float64).tobytes()))


def float64_array_from_msg(msg):
    """float64 array (n,) of a std_msgs/Float64MultiArray's data."""
    return np.array(msg.data, dtype=np.float64)


def description_to_msg(description):
    """std_msgs/String holding a JSON object (keys sorted) of a node's resolved parameters."""
    return String(data=json.dumps(description, sort_keys=True))


def description_from_msg(msg):
    """The dict a description_to_msg String carries."""
    return json.loads(msg.data)


def point_from_msg(msg):
    """position_m (3,) of a geometry_msgs/PointStamped (e.g. a look-at target)."""
    return _xyz(msg.point)


SETPOINT_STATUS_NAME = 'setpoint: status'


def setpoint_status_to_msg(stamp_ns, message, values, hardware_id=''):
    """diagnostic_msgs/DiagnosticArray stamped stamp_ns holding one OK status named
    SETPOINT_STATUS_NAME: `message` (a sentence) and `values` ({key: str}) as key/values."""
    status = DiagnosticStatus(level=DiagnosticStatus.OK, name=SETPOINT_STATUS_NAME,
                              message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=key, value=str(value))
                                      for key, value in values.items()])
    msg = DiagnosticArray(status=[status])
    _set_stamp(msg.header.stamp, stamp_ns)
    return msg


def setpoint_status_from_msg(msg):
    """(stamp_ns, message, {key: str}) of a setpoint_status_to_msg message."""
    status = msg.status[0]
    return (stamp_from_msg(msg.header), status.message,
            {pair.key: pair.value for pair in status.values})


SETPOINT_MISSION_STATUS_NAME = 'setpoint: mission'


def setpoint_mission_to_msg(stamp_ns, warn, message, hardware_id=''):
    """DiagnosticArray stamped stamp_ns with one status SETPOINT_MISSION_STATUS_NAME, WARN (a
    pose replaced) or OK (every pose stays holdable): the setpoint manager's re-check of its
    plan after the failed rotors changed (`message`, a sentence)."""
    status = DiagnosticStatus(level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK,
                              name=SETPOINT_MISSION_STATUS_NAME, message=message,
                              hardware_id=hardware_id)
    msg = DiagnosticArray(status=[status])
    _set_stamp(msg.header.stamp, stamp_ns)
    return msg


ALLOCATOR_SOLVER_STATUS_NAME = 'allocator: solver'
ALLOCATOR_ROTORS_STATUS_NAME = 'allocator: rotors'
ALLOCATOR_SATURATION_STATUS_NAME = 'allocator: saturation'


def allocator_fallback_to_msg(stamp_ns, message, solver_status, fallbacks, hardware_id=''):
    """DiagnosticArray stamped stamp_ns with one WARN status ALLOCATOR_SOLVER_STATUS_NAME: a
    limited solve failed (`message`, a sentence); key/values `solver_status` and
    `allocator_fallbacks` (the allocator's count so far)."""
    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name=ALLOCATOR_SOLVER_STATUS_NAME,
                              message=message, hardware_id=hardware_id,
                              values=[KeyValue(key='solver_status', value=solver_status),
                                      KeyValue(key='allocator_fallbacks', value=str(fallbacks))])
    msg = DiagnosticArray(status=[status])
    _set_stamp(msg.header.stamp, stamp_ns)
    return msg


def allocator_rotors_to_msg(stamp_ns, message, hardware_id=''):
    """DiagnosticArray stamped stamp_ns with one ERROR status ALLOCATOR_ROTORS_STATUS_NAME:
    rotors newly judged failed (`message`, a sentence), as the allocator node reports it."""
    status = DiagnosticStatus(level=DiagnosticStatus.ERROR, name=ALLOCATOR_ROTORS_STATUS_NAME,
                              message=message, hardware_id=hardware_id)
    msg = DiagnosticArray(status=[status])
    _set_stamp(msg.header.stamp, stamp_ns)
    return msg


def allocator_saturation_to_msg(stamp_ns, message, rotor_limits, hardware_id=''):
    """DiagnosticArray stamped stamp_ns with one OK status ALLOCATOR_SATURATION_STATUS_NAME
    (PX4 control_allocator_status style): `message` (a sentence) and one key/value per rotor,
    `rotor_1` ... `rotor_4`, naming the limits that bind ('' when none)."""
    status = DiagnosticStatus(level=DiagnosticStatus.OK, name=ALLOCATOR_SATURATION_STATUS_NAME,
                              message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=f'rotor_{index}', value=limits)
                                      for index, limits in enumerate(rotor_limits, start=1)])
    msg = DiagnosticArray(status=[status])
    _set_stamp(msg.header.stamp, stamp_ns)
    return msg


def allocator_fallbacks_from_msg(msg, hardware_id):
    """The largest `allocator_fallbacks` count in the ALLOCATOR_SOLVER_STATUS_NAME statuses of
    hardware_id (a namespace) in a DiagnosticArray, or 0."""
    counts = [int(pair.value) for status in msg.status
              if status.name == ALLOCATOR_SOLVER_STATUS_NAME and status.hardware_id == hardware_id
              for pair in status.values if pair.key == 'allocator_fallbacks']
    return max(counts, default=0)
