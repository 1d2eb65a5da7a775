"""The 3D scene of a flight as shapes, from numpy state: one ROS-free core that the
visualizer node, the offline runner, `vr_uav_markers` and `vr_uav_render` all share.

Per marker frame (one per 1 / rate_hz of sim time: the first tick at or after each multiple
of the period): the body, the four arms, each rotor disc oriented by its REALIZED tilts
(actuator_state, not the command: the disc's normal is R_B^E n_i(alpha_i, beta_i), Eq. 6),
a thrust arrow per rotor scaled by its thrust, the reference pose as a ghost, the sensor axis
as a ray, the mission's look-at targets (the current one, the last whose window has begun,
highlighted) and the one of
setpoint/status, the wind (air velocity) arrow at the vehicle, a time and wind readout, and
the flown and reference paths (a trail of one point per PATH_SPACING_S).

`Shape` is plain data; `to_marker_array` (vr_uav_control.markers_ros) turns a frame into a
visualization_msgs/MarkerArray in frame `world`, every marker stamped at the frame's sim time.
"""
from collections import deque
from dataclasses import dataclass
import math

import numpy as np

from vr_uav_control.errors import ControlError
from vr_uav_sim.rotations import quaternion_multiply, rotation_from_quaternion
from vr_uav_sim.vehicle import VehicleParams, thrust_directions

DEFAULT_RATE_HZ = 25.0          # Hz, marker frames per second of sim time
MAX_RATE_HZ = 1000.0            # Hz, the parameter's ceiling (at most one frame per tick)
ROTOR_RADIUS_FRACTION = 0.35    # rotor disc radius / arm length; ours (looks, not physics)
DISC_THICKNESS_M = 0.01         # m
THRUST_SCALE_M_PER_N = 0.02     # m of arrow per N of thrust (hover 16.5 N -> 0.33 m)
WIND_SCALE_M_PER_MPS = 0.1      # m of arrow per m/s of air velocity
SENSOR_RAY_M = 1.5              # m, sensor ray length when no look_at.standoff_m is given
TARGET_DIAMETER_M = 0.12        # m
PATH_SPACING_S = 0.2            # s of sim time between two trail points
PATH_POINTS = 600               # trail length (points): 120 s at PATH_SPACING_S
BODY_SIZE_M = (0.18, 0.18, 0.06)  # m, the body box (x, y, z), body axes
ARROW_SHAFT_M = 0.015           # m, arrow shaft diameter
ARROW_HEAD_M = 0.035            # m, arrow head diameter (its length is 1.5 x)

# RGBA of each part.
COLORS = {
    'body': (0.35, 0.35, 0.40, 1.0),
    'arms': (0.15, 0.15, 0.15, 1.0),
    'rotors': (0.20, 0.45, 0.90, 0.6),
    'thrust': (0.90, 0.20, 0.15, 1.0),
    'reference': (0.20, 0.80, 0.30, 0.35),
    'sensor': (1.00, 0.85, 0.10, 1.0),
    'targets': (1.00, 0.55, 0.10, 0.8),
    'active_target': (1.00, 0.10, 0.10, 1.0),
    'status_target': (0.80, 0.20, 0.90, 1.0),
    'wind': (0.10, 0.80, 0.90, 1.0),
    'flown_path': (0.20, 0.45, 0.90, 1.0),
    'reference_path': (0.20, 0.80, 0.30, 0.8),
    'readout': (1.0, 1.0, 1.0, 1.0),
}
IDENTITY_WXYZ = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Shape:
    """One marker: a visualization_msgs/Marker without its header (ROS-free)."""

    ns: str                     # marker namespace (one per part: 'body', 'rotors', ...)
    id: int
    kind: str                   # cube, cylinder, sphere, arrow, sphere_list, line_list,
    #                             line_strip, text (markers_ros.KINDS)
    position_m: tuple = (0.0, 0.0, 0.0)        # world
    quaternion_wxyz: tuple = IDENTITY_WXYZ      # world <- marker
    scale: tuple = (1.0, 1.0, 1.0)              # m (per kind as visualization_msgs says)
    color: tuple = (1.0, 1.0, 1.0, 1.0)         # RGBA in [0, 1]
    points: tuple = ()                          # ((x, y, z), ...) m, world (arrows: 2)
    text: str = ''


@dataclass(frozen=True)
class SceneConfig:
    """What does not change during a flight: geometry, targets, marker rate."""

    period_ns: int                  # ns of sim time between two marker frames
    rotor_positions_body_m: np.ndarray   # (4, 3) r_Pi, body FLU axes (Eq. 5)
    rotor_radius_m: float
    sensor_axis_body: np.ndarray    # (3,) unit, base_link
    sensor_ray_m: float
    targets_m: np.ndarray           # (N, 3) mission look-at targets, world
    target_windows_s: np.ndarray    # (N, 2) [start_s, end_s] each target is inspected

    @classmethod
    def from_params(cls, params, rate_hz=DEFAULT_RATE_HZ):
        """From a flat {dotted name: value} table holding the setpoint's parameters
        (vehicle.*, sensor_axis_body, targets.*, look_at.standoff_m; missing: defaults)."""
        rate_hz = check_rate(rate_hz)
        vehicle = VehicleParams(
            arm_length_m=float(params.get('vehicle.arm_length_m', VehicleParams.arm_length_m)),
            rotor_height_m=float(params.get('vehicle.rotor_height_m',
                                            VehicleParams.rotor_height_m)))
        axis = np.asarray(params.get('sensor_axis_body', (1.0, 0.0, 0.0)), dtype=float)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
        if not math.isfinite(norm) or norm == 0.0:
            raise ControlError(f'sensor_axis_body {axis.tolist()} is not a nonzero 3-vector')
        columns = [np.asarray(params.get(f'targets.{name}', ()), dtype=float)
                   for name in ('x_m', 'y_m', 'z_m', 'start_s', 'end_s')]
        count = min(len(column) for column in columns)
        targets = np.stack(columns[:3], axis=-1)[:count] if count else np.zeros((0, 3))
        windows = np.stack(columns[3:], axis=-1)[:count] if count else np.zeros((0, 2))
        return cls(period_ns=period_ns(rate_hz),
                   rotor_positions_body_m=vehicle.rotor_positions_body_m,
                   rotor_radius_m=ROTOR_RADIUS_FRACTION * vehicle.arm_length_m,
                   sensor_axis_body=axis / norm,
                   sensor_ray_m=float(params.get('look_at.standoff_m', SENSOR_RAY_M)),
                   targets_m=targets, target_windows_s=windows)


@dataclass(frozen=True)
class FrameState:
    """The flight at one stamp, as the graph's topics carry it."""

    stamp_ns: int
    position_m: np.ndarray          # (3,) odom pose, world
    quaternion_wxyz: np.ndarray     # (4,) odom attitude, body -> world
    thrust_n: np.ndarray            # (4,) actuator_state (realized)
    alpha_rad: np.ndarray           # (4,) actuator_state (realized)
    beta_rad: np.ndarray            # (4,) actuator_state (realized)
    reference_position_m: np.ndarray   # (3,) reference, world
    reference_quaternion_wxyz: np.ndarray  # (4,)
    air_velocity_world_mps: np.ndarray  # (3,) wind/velocity
    status_target_m: np.ndarray | None = None  # (3,) look-at target of setpoint/status


def check_rate(rate_hz):
    """rate_hz as a float; ControlError (one sentence) outside (0, MAX_RATE_HZ]."""
    rate = float(rate_hz)
    if not (math.isfinite(rate) and 0.0 < rate <= MAX_RATE_HZ):
        raise ControlError(f'rate_hz {rate_hz!r} of the markers must be within (0, '
                           f'{MAX_RATE_HZ}] Hz')
    return rate


def period_ns(rate_hz):
    """ns of sim time between marker frames at rate_hz (rounded to whole ns)."""
    return max(1, round(1e9 / check_rate(rate_hz)))


def rotor_quaternions_body(alpha_rad, beta_rad):
    """(4, 4) wxyz rotations body <- rotor i: R_Y(alpha_i) R_X(beta_i) as active rotations,
    whose z column is the thrust direction n_i of Eq. 6 (vehicle.thrust_directions)."""
    half_a = 0.5 * np.asarray(alpha_rad, dtype=float)
    half_b = 0.5 * np.asarray(beta_rad, dtype=float)
    ca, sa, cb, sb = np.cos(half_a), np.sin(half_a), np.cos(half_b), np.sin(half_b)
    # (ca, 0, sa, 0) (x) (cb, sb, 0, 0)
    return np.stack((ca * cb, ca * sb, sa * cb, -sa * sb), axis=-1)


def disc_normal_world(quaternion_wxyz):
    """The z axis (a disc's normal, an arrow's...) of a marker orientation, world."""
    return rotation_from_quaternion([float(v) for v in quaternion_wxyz])[:, 2]


def _arrow(ns, index, start, vector, color):
    start = np.asarray(start, dtype=float)
    end = start + np.asarray(vector, dtype=float)
    return Shape(ns, index, 'arrow', scale=(ARROW_SHAFT_M, ARROW_HEAD_M, 1.5 * ARROW_HEAD_M),
                 color=color, points=(_point(start), _point(end)))


def _point(values):
    return tuple(float(v) for v in values)


def frame_shapes(config, state, flown_path=(), reference_path=()):
    """[Shape] of one frame (pure): see the module docstring."""
    position = np.asarray(state.position_m, dtype=float)
    quaternion = [float(v) for v in state.quaternion_wxyz]
    rotation = rotation_from_quaternion(quaternion)
    rotors_world = position + config.rotor_positions_body_m @ rotation.T
    directions_world = thrust_directions(np.asarray(state.alpha_rad, dtype=float),
                                         np.asarray(state.beta_rad, dtype=float)) @ rotation.T
    rotor_quaternions = rotor_quaternions_body(state.alpha_rad, state.beta_rad)
    shapes = [
        Shape('body', 0, 'cube', _point(position), tuple(quaternion), BODY_SIZE_M,
              COLORS['body']),
        Shape('arms', 0, 'line_list', scale=(0.02, 0.0, 0.0), color=COLORS['arms'],
              points=tuple(p for rotor in rotors_world for p in (_point(position),
                                                                 _point(rotor)))),
    ]
    diameter = 2.0 * config.rotor_radius_m
    for i in range(len(rotors_world)):
        shapes.append(Shape('rotors', i, 'cylinder', _point(rotors_world[i]),
                            _point(quaternion_multiply(quaternion, rotor_quaternions[i])),
                            (diameter, diameter, DISC_THICKNESS_M), COLORS['rotors']))
    for i in range(len(rotors_world)):
        shapes.append(_arrow('thrust', i, rotors_world[i], directions_world[i]
                             * float(state.thrust_n[i]) * THRUST_SCALE_M_PER_N,
                             COLORS['thrust']))
    shapes.append(Shape('reference', 0, 'cube', _point(state.reference_position_m),
                        _point(state.reference_quaternion_wxyz), BODY_SIZE_M,
                        COLORS['reference']))
    shapes.append(_arrow('sensor', 0, position, rotation @ config.sensor_axis_body
                         * config.sensor_ray_m, COLORS['sensor']))
    # The current target: the last whose window has begun (flown to over [start_s, end_s],
    # then held until the next one begins).
    t_s = state.stamp_ns * 1e-9
    begun = np.flatnonzero(config.target_windows_s[:, 0] <= t_s)
    active = np.arange(len(config.targets_m)) == (begun[-1] if len(begun) else -1)
    idle = tuple(_point(p) for p, on in zip(config.targets_m, active, strict=True) if not on)
    hot = tuple(_point(p) for p, on in zip(config.targets_m, active, strict=True) if on)
    size = (TARGET_DIAMETER_M,) * 3
    shapes.append(Shape('targets', 0, 'sphere_list', scale=size, color=COLORS['targets'],
                        points=idle))
    shapes.append(Shape('targets', 1, 'sphere_list', scale=tuple(1.5 * s for s in size),
                        color=COLORS['active_target'], points=hot))
    status = () if state.status_target_m is None else (_point(state.status_target_m),)
    shapes.append(Shape('targets', 2, 'sphere_list', scale=tuple(1.5 * s for s in size),
                        color=COLORS['status_target'], points=status))
    air = np.asarray(state.air_velocity_world_mps, dtype=float)
    shapes.append(_arrow('wind', 0, position, air * WIND_SCALE_M_PER_MPS, COLORS['wind']))
    shapes.append(Shape('readout', 0, 'text', _point(position + (0.0, 0.0, 0.4)),
                        scale=(0.0, 0.0, 0.12), color=COLORS['readout'],
                        text=readout(state.stamp_ns, air)))
    shapes.append(Shape('paths', 0, 'line_strip', scale=(0.015, 0.0, 0.0),
                        color=COLORS['flown_path'], points=tuple(flown_path)))
    shapes.append(Shape('paths', 1, 'line_strip', scale=(0.01, 0.0, 0.0),
                        color=COLORS['reference_path'], points=tuple(reference_path)))
    return shapes


def readout(stamp_ns, air_velocity_world_mps):
    """'t = 12.34 s  wind 3.2 m/s' (sim time and air speed)."""
    speed = float(np.linalg.norm(air_velocity_world_mps))
    return f't = {stamp_ns * 1e-9:.2f} s  wind {speed:.1f} m/s'


class MarkerTrack:
    """The frames of one flight, fed one FrameState per tick in stamp order: `due(stamp)` says
    whether a frame falls at that tick, `frame(state)` returns its shapes and advances.

    A frame falls at the first tick at or after each origin + k period (origin 0 but for a
    renderer's --start); the trails take
    a point at the first frame at or after each multiple of PATH_SPACING_S. Deterministic in
    the stamps alone, so the graph's visualizer and the offline runner give the same frames.
    """

    def __init__(self, config, origin_ns=0):
        self.config = config
        self._origin_ns = origin_ns     # the first frame's time; then every period
        self._next_due_ns = origin_ns
        self._next_point_ns = 0
        self._spacing_ns = round(PATH_SPACING_S * 1e9)
        self._flown = deque(maxlen=PATH_POINTS)
        self._reference = deque(maxlen=PATH_POINTS)

    def due(self, stamp_ns):
        return stamp_ns >= self._next_due_ns

    def frame(self, state):
        stamp = state.stamp_ns
        period = self.config.period_ns
        self._next_due_ns = self._origin_ns + ((stamp - self._origin_ns) // period + 1) * period
        if stamp >= self._next_point_ns:
            self._next_point_ns = (stamp // self._spacing_ns + 1) * self._spacing_ns
            self._flown.append(_point(state.position_m))
            self._reference.append(_point(state.reference_position_m))
        # The trail, then where the vehicle and the reference are now.
        return frame_shapes(self.config, state,
                            (*self._flown, _point(state.position_m)),
                            (*self._reference, _point(state.reference_position_m)))
