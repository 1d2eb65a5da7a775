"""Look-at targets -> inspection poses: where to hold and how to point the sensor at a point.

A target p_t (world, m) is inspected from `standoff_m` along the line of sight
u = [cos(el) cos(az), cos(el) sin(az), sin(el)] (unit, world, from the vehicle to the target;
az = azimuth from +x toward +y, el = elevation of the target above the vehicle's horizon):
position p = p_t - d u. The sensor looks along the body unit vector a (`sensor_axis_body`),
so the attitude must satisfy R a = u. That leaves one free angle phi, a rotation about u:
R(phi) = Rot(u, phi) R0, with R0 the smallest rotation taking a to u (Rodrigues). phi is
chosen to maximize the hold margin (Allocator.hold_margin of the body force R^T [0, 0, m g]
that holding still needs: the share of the tilt and thrust limits left) with |pitch| < 80 deg:
a grid of GRID_STEPS angles over one turn, then a bounded scalar search (Brent) within one
grid step either side of the best. The pose is then checked exactly as an external goal is
(reference.check_pose: geofence, pitch, the allocator's own limits); a target no angle can
inspect is refused with one sentence naming it and why.
"""
from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import minimize_scalar

from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import rotation_from_euler
from vr_uav_control.reference import PITCH_LIMIT_RAD, check_pose

GRID_STEPS = 360             # grid of the free angle over one turn (1 deg)
REFINE_TOLERANCE_RAD = 1e-9  # Brent's tolerance on the free angle
PITCH_PENALTY = 10.0         # score below any margin for |pitch| >= 80 deg (per rad beyond)
AXIS_NORM_TOLERANCE = 1e-6   # |a| below this is no direction


@dataclass(frozen=True)
class Inspection:
    """The pose that inspects one target."""

    target_m: np.ndarray          # (3,) target point, world, m
    standoff_m: float             # m, distance from the vehicle's CoM to the target
    line_of_sight: np.ndarray     # (3,) unit, world, vehicle -> target
    q: np.ndarray                 # (6,) pose [x, y, z (m), roll, pitch, yaw (rad)]
    margin: float                 # hold margin at that pose (Allocator.hold_margin), 1


def line_of_sight(azimuth_rad, elevation_rad):
    """Unit vector, world, from the vehicle to the target."""
    ce = math.cos(elevation_rad)
    return np.array([ce * math.cos(azimuth_rad), ce * math.sin(azimuth_rad),
                     math.sin(elevation_rad)])


def sensor_axis(values):
    """The unit sensor axis (body) of `sensor_axis_body`; ControlError if it is no direction."""
    axis = np.asarray(values, dtype=float)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)):
        raise ControlError(f'sensor_axis_body must be 3 finite numbers (got {list(values)})')
    norm = float(np.linalg.norm(axis))
    if norm < AXIS_NORM_TOLERANCE:
        raise ControlError(f'sensor_axis_body must be a nonzero vector (got {list(values)})')
    return axis / norm


def rotation_about(axis, angle_rad):
    """Rot(axis, angle) (3, 3) for a unit axis (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle_rad) * k + (1.0 - math.cos(angle_rad)) * (k @ k)


def smallest_rotation(a, u):
    """R0 (3, 3) with R0 a = u for unit vectors: about a x u by the angle between them."""
    cross = np.cross(a, u)
    sine, cosine = float(np.linalg.norm(cross)), float(np.dot(a, u))
    if sine < 1e-12:
        if cosine > 0.0:
            return np.eye(3)
        helper = np.eye(3)[int(np.argmin(np.abs(a)))]      # a = -u: half a turn about any
        normal = np.cross(a, helper)                          # axis normal to a
        return rotation_about(normal / np.linalg.norm(normal), math.pi)
    return rotation_about(cross / sine, math.atan2(sine, cosine))


def euler_from_rotation(rotation):
    """[roll, pitch, yaw] (rad) of R = Rz Ry Rx (Eq. 3), pitch in [-90, 90] deg."""
    roll = math.atan2(rotation[2, 1], rotation[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, rotation[2, 0])))
    yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    return np.array([roll, pitch, yaw])


def _describe(target_m, standoff_m, azimuth_rad, elevation_rad):
    x, y, z = target_m
    return (f'look-at target ({x:.3f}, {y:.3f}, {z:.3f}) m from {standoff_m:g} m at azimuth '
            f'{math.degrees(azimuth_rad):.1f} deg, elevation {math.degrees(elevation_rad):.1f} '
            'deg')


def inspection_pose(target_m, standoff_m, azimuth_rad, elevation_rad, axis_body, allocator,
                    vehicle, geofence=None):
    """The Inspection of a target (see the module docstring); ControlError (one sentence
    naming the target and why) when no rotation about the sensor axis gives a holdable pose,
    or the position breaks the geofence."""
    target = np.asarray(target_m, dtype=float)
    what = _describe(target, standoff_m, azimuth_rad, elevation_rad) if np.all(
        np.isfinite(target)) else 'look-at target'
    values = [*target.tolist(), standoff_m, azimuth_rad, elevation_rad]
    if not all(math.isfinite(v) for v in values):
        raise ControlError(f'{what} must be finite (got {values})')
    if not standoff_m > 0.0:
        raise ControlError(f'{what}: the standoff must be > 0 m (got {standoff_m})')
    axis = sensor_axis(axis_body)
    sight = line_of_sight(azimuth_rad, elevation_rad)
    position = target - standoff_m * sight
    base = smallest_rotation(axis, sight)
    weight = np.array([0.0, 0.0, vehicle.mass_kg * vehicle.gravity_mps2])

    def attitude(phi):
        return rotation_about(sight, phi) @ base

    def score(phi):
        rotation = attitude(phi)
        pitch = -math.asin(max(-1.0, min(1.0, rotation[2, 0])))
        excess = abs(pitch) - PITCH_LIMIT_RAD
        if excess >= 0.0:
            return -PITCH_PENALTY * (1.0 + excess)
        return allocator.hold_margin(rotation.T @ weight)

    step = 2.0 * math.pi / GRID_STEPS
    grid = [-math.pi + step * index for index in range(GRID_STEPS)]
    scores = [score(phi) for phi in grid]
    best = grid[int(np.argmax(scores))]
    refined = minimize_scalar(lambda phi: -score(phi), bounds=(best - step, best + step),
                              method='bounded', options={'xatol': REFINE_TOLERANCE_RAD})
    if -refined.fun > max(scores):
        best = float(refined.x)
    margin = score(best)
    euler = euler_from_rotation(attitude(best))
    if margin < 0.0:
        raise ControlError(_infeasible(what, margin, euler, allocator))
    reason = check_pose(position, euler, allocator, vehicle, geofence, what='its inspection')
    if reason is not None:
        raise ControlError(f'{what} cannot be inspected: {reason}')
    return Inspection(target, float(standoff_m), sight, np.concatenate((position, euler)),
                      float(margin))


def _infeasible(what, margin, euler, allocator):
    if margin <= -PITCH_PENALTY:
        return (f'{what} cannot be inspected: every rotation about the sensor axis needs '
                '|pitch| >= 80 deg (the Euler-rate map of Eq. 4 is singular at 90 deg)')
    lim = allocator.limits
    return (f'{what} cannot be inspected: no rotation about the sensor axis can be held at a '
            f'fixed position within the {math.degrees(lim.tilt_max_rad):.1f} deg tilt and '
            f'[{lim.thrust_min_n}, {lim.thrust_max_n}] N thrust limits (the best attitude, '
            f'roll {math.degrees(euler[0]):.1f}, pitch {math.degrees(euler[1]):.1f}, yaw '
            f'{math.degrees(euler[2]):.1f} deg, is short by {-100.0 * margin:.1f} % of a limit)')


def pointing_error_rad(q, target_m, axis_body):
    """Angle (rad) between the sensor axis at pose q and the line from q's position to the
    target."""
    axis = sensor_axis(axis_body)
    looking = rotation_from_euler(q[3:]) @ axis
    sight = np.asarray(target_m, dtype=float) - np.asarray(q[:3], dtype=float)
    cosine = float(np.dot(looking, sight) / np.linalg.norm(sight))
    return math.acos(max(-1.0, min(1.0, cosine)))
