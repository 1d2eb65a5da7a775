"""Arrays of one recorded flight (filled by `flight_log.load_flight` from a bag)."""
from dataclasses import dataclass, field

import numpy as np

from vr_uav_control.kinematics import euler_lanes
from vr_uav_sim.lanes import LANES


@dataclass(frozen=True)
class Series:
    """Samples of one topic: stamps (n,) int ns and values (n, ...) float64."""

    stamp_ns: np.ndarray
    values: np.ndarray

    @property
    def time_s(self):
        return self.stamp_ns * 1e-9

    def __len__(self):
        return len(self.stamp_ns)


@dataclass(frozen=True)
class FlightLog:
    """Everything the metrics and figures need from one bag; absent topics are None."""

    bag_dir: str
    namespace: str
    descriptions: dict            # node name -> {parameter: value}
    pose: Series | None = None    # odom: [x, y, z, roll, pitch, yaw] (m, rad)
    reference: Series | None = None   # reference: [x, y, z, roll, pitch, yaw, vx, vy, vz]
    thrust_cmd: Series | None = None  # actuator_cmd: thrust (4) N
    tilt_cmd: Series | None = None    # actuator_cmd: alpha (4), beta (4) rad
    eta_hat: Series | None = None     # controller/eta_hat
    unallocated: Series | None = None  # allocator/unallocated: force (3), torque (3)
    wind_wrench: Series | None = None  # wind/wrench: force (3) N, torque (3) N m, world
    counts: dict = field(default_factory=dict)  # topic -> message count
    # absolute topic name -> {reason: messages left out} (a bag's foreign or malformed ones)
    skipped: dict = field(default_factory=dict)
    crash: Series | None = None       # plant/crash: [crash s, touch-down speed m/s, 0]
    allocator_fallbacks: int = 0   # limited solves that failed (the allocator's safe answer)

    def parameter(self, name, default=None, node=None):
        """A resolved parameter from the description of `node` (or any node)."""
        nodes = [node] if node else sorted(self.descriptions)
        for candidate in nodes:
            params = self.descriptions.get(candidate, {})
            if name in params:
                return params[name]
        return default


def _euler(columns):
    """(n, 3) roll, pitch, yaw of the quaternion columns (kinematics.euler_lanes on lanes)."""
    return np.column_stack(euler_lanes(LANES, [np.asarray(columns[k], dtype=float)
                                               for k in ('qw', 'qx', 'qy', 'qz')]))


def pose_rows(columns):
    """odom rows [x, y, z, roll, pitch, yaw] (n, 6) from columns x, y, z, qw, qx, qy, qz."""
    return np.column_stack((columns['x'], columns['y'], columns['z'], _euler(columns)))


def reference_rows(columns):
    """reference rows (n, 9): pose_rows plus vx, vy, vz."""
    return np.column_stack((pose_rows(columns), columns['vx'], columns['vy'], columns['vz']))
