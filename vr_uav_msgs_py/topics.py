"""Topic names, message types, frames, joint names and QoS profiles of the vr_uav graph.

Names without a leading '/' are relative: they resolve under the node namespace (default
`/vr_uav`), so two vehicles run side by side. `/clock` and `/diagnostics` are global.
"""
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, Float64, Float64MultiArray, String
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

DEFAULT_NAMESPACE = '/vr_uav'

CLOCK = '/clock'
ODOM = 'odom'
SETPOINT = 'setpoint'
LOOK_AT = 'setpoint/look_at'
SETPOINT_STATUS = 'setpoint/status'
REFERENCE = 'reference'
WRENCH_CMD = 'wrench_cmd'
ACTUATOR_CMD = 'actuator_cmd'
ACTUATOR_STATE = 'actuator_state'
WIND_WRENCH = 'wind/wrench'
WIND_VELOCITY = 'wind/velocity'
ETA_HAT = 'controller/eta_hat'
CONSTRAINT_ERROR = 'controller/constraint_error'
UNALLOCATED = 'allocator/unallocated'
DESCRIPTION = 'description'
# The 3D scene (visualization_msgs/MarkerArray, every marker stamped at its frame's sim time):
# the visualizer's output, not a lockstep input (vr_uav_control.markers).
MARKERS = 'markers'
# Once, at the first tick after a crash on the ground (vr_uav_sim.rotor_physics): vector.x =
# crash time s, vector.y = touch-down speed m/s, vector.z = 0.
CRASH = 'plant/crash'
DIAGNOSTICS = '/diagnostics'
# The recorder's "each of my lockstep readers has matched a writer" (an std_msgs/Empty every
# 0.1 s while so; the plant's start gate waits for one when wait_for_recorder). Not recorded.
RECORDER_READY = 'recorder/ready'
RECORDER_READY_CLASS = Empty

# Fixed frame of poses, references, wind; body frame of twists, wrench commands.
WORLD_FRAME = 'world'
BODY_FRAME = 'base_link'

ROTOR_COUNT = 4
SPIN_JOINTS = [f'rotor{i}_spin' for i in range(1, ROTOR_COUNT + 1)]
# Per rotor i the two servo tilts, interleaved: rotor1_alpha, rotor1_beta, rotor2_alpha, ...
TILT_JOINTS = [f'rotor{i}_{axis}' for i in range(1, ROTOR_COUNT + 1) for axis in ('alpha', 'beta')]
# Order of sensor_msgs/JointState on actuator_cmd and actuator_state (12 joints).
JOINT_NAMES = SPIN_JOINTS + TILT_JOINTS

TOPIC_CLASSES = {
    CLOCK: Clock,
    ODOM: Odometry,
    SETPOINT: PoseStamped,
    LOOK_AT: PointStamped,
    SETPOINT_STATUS: DiagnosticArray,
    REFERENCE: MultiDOFJointTrajectory,
    WRENCH_CMD: WrenchStamped,
    ACTUATOR_CMD: JointState,
    ACTUATOR_STATE: JointState,
    WIND_WRENCH: WrenchStamped,
    WIND_VELOCITY: Vector3Stamped,
    ETA_HAT: Float64,
    CONSTRAINT_ERROR: Float64MultiArray,
    UNALLOCATED: WrenchStamped,
    DESCRIPTION: String,
    MARKERS: MarkerArray,
    CRASH: Vector3Stamped,
    DIAGNOSTICS: DiagnosticArray,
}


# Header-less topic -> the stamped topic its node publishes right before it in every tick. The
# recorder logs a message of the former at the stamp of the newest message of the latter
# published before it (same node, same thread: no race); other header-less topics by /clock.
HEADERLESS_COMPANIONS = {ETA_HAT: WRENCH_CMD, CONSTRAINT_ERROR: WRENCH_CMD}


def type_name(msg_class):
    """'pkg/msg/Type' of a generated rclpy message class (e.g. 'nav_msgs/msg/Odometry')."""
    return f"{msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__}"


TOPIC_TYPES = {name: type_name(cls) for name, cls in TOPIC_CLASSES.items()}

# Lockstep traffic: reliable and deep, so no tick is lost while a node is busy.
LOCKSTEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Latched: a late subscriber (recorder, user tool) still gets each node's parameters.
DESCRIPTION_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# rclpy's default publisher profile, for low-rate status topics.
DEFAULT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Realtime mode: newest sample wins, drops are acceptable.
SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

TOPIC_QOS = {name: LOCKSTEP_QOS for name in TOPIC_CLASSES}
TOPIC_QOS[DESCRIPTION] = DESCRIPTION_QOS
TOPIC_QOS[CRASH] = DESCRIPTION_QOS          # latched: sent once
TOPIC_QOS[SETPOINT_STATUS] = DESCRIPTION_QOS    # latched: a late client gets the goal flown
TOPIC_QOS[DIAGNOSTICS] = DEFAULT_QOS
TOPIC_QOS[MARKERS] = DEFAULT_QOS     # a viewer's topic: a slow reader never holds it up


def full_name(namespace, topic):
    """Absolute name of `topic` under `namespace`; a topic starting with '/' is kept as is.

    full_name('/vr_uav', 'odom') == '/vr_uav/odom'; full_name('/', 'odom') == '/odom';
    a namespace without its leading '/' gets one, as `__ns:=` does.
    """
    if topic.startswith('/'):
        return topic
    namespace = namespace.strip('/')
    return f'/{namespace}/{topic}' if namespace else f'/{topic}'


def is_topic(topic, name):
    """True if absolute `topic` is the project's `name` (relative: under any namespace)."""
    return topic == name or topic.endswith('/' + name.lstrip('/'))


def qos_for(topic):
    """The QoS profile this project publishes `topic` with (absolute or relative name).

    A name ending in one of the project's relative names (any namespace) gets that topic's
    profile; any other topic gets DEFAULT_QOS.
    """
    for name, profile in TOPIC_QOS.items():
        if is_topic(topic, name):
            return profile
    return DEFAULT_QOS


# The lockstep graph: (topic, publishing role, subscribing roles); the recorder takes all.
LOCKSTEP_TOPICS = (
    (CLOCK, 'plant', ('wind', 'setpoint')),
    (ODOM, 'plant', ('controller',)),
    (ACTUATOR_STATE, 'plant', ()),
    (WIND_WRENCH, 'wind', ('plant',)),
    (WIND_VELOCITY, 'wind', ('plant',)),
    (REFERENCE, 'setpoint', ('controller',)),
    (WRENCH_CMD, 'controller', ('allocator',)),
    (ETA_HAT, 'controller', ()),
    (CONSTRAINT_ERROR, 'controller', ()),
    (ACTUATOR_CMD, 'allocator', ('plant', 'setpoint')),   # setpoint: the failed set
    (UNALLOCATED, 'allocator', ('controller',)),
)


def lockstep_writer(topic):
    """The role that publishes lockstep `topic` (relative name), or None."""
    return next((writer for name, writer, _ in LOCKSTEP_TOPICS if name == topic), None)


def expected_readers(topic, with_recorder):
    """How many subscriptions a lockstep `topic` (relative name) has in the graph: its
    subscribing roles, plus the recorder when `with_recorder`."""
    subscribers = next(roles for name, _, roles in LOCKSTEP_TOPICS if name == topic)
    return len(subscribers) + (1 if with_recorder else 0)
