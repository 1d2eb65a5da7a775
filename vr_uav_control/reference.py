"""References: quintic (minimum-jerk) segments through a sequence of inspection poses, and the
feasibility check a pose must pass before it is flown.

A pose is [x, y, z] (world, m) and [roll, pitch, yaw] (ZYX Euler, rad). Each segment moves the
whole pose from where the reference is at its start time to the target, with zero velocity and
acceleration at the end (quintic with matched start velocity/acceleration, so a goal received
mid-flight replans smoothly).
"""
from dataclasses import dataclass
import math

import numpy as np

from vr_uav_control.controllers import Reference
from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import (
    euler_from_quaternion,
    euler_values,
    quaternion_values,
    rotation_from_euler,
    wrap_angle,
)

PITCH_LIMIT_RAD = math.radians(80.0)   # det T = cos(theta): Eq. 4 is singular at 90 deg


@dataclass(frozen=True)
class QuinticSegment:
    """q(t) on [start_s, end_s]: quintic from (q0, v0, a0) to (q1, 0, 0) per coordinate."""

    start_s: float
    end_s: float
    coefficients: np.ndarray   # (6, 6): row j multiplies tau^j, columns are coordinates

    @classmethod
    def plan(cls, start_s, end_s, q0, v0, a0, q1):
        duration = end_s - start_s
        if not duration > 0.0:
            raise ControlError(f'segment end_s must exceed start_s ({start_s}) (got {end_s})')
        q0, v0, a0, q1 = (np.asarray(v, dtype=float) for v in (q0, v0, a0, q1))
        v0, a0 = v0 * duration, a0 * duration ** 2           # in normalized time tau
        delta = q1 - q0 - v0 - 0.5 * a0
        # Solve the end conditions q(1) = q1, q'(1) = 0, q''(1) = 0 for c3, c4, c5.
        system = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
        rhs = np.stack((delta, -v0 - a0, -a0))
        c3, c4, c5 = np.linalg.solve(system, rhs)
        coefficients = np.stack((q0, v0, 0.5 * a0, c3, c4, c5))
        return cls(float(start_s), float(end_s), coefficients)

    def evaluate(self, t_s):
        """(q, q_dot, q_ddot) at t_s, clamped to the segment's ends."""
        duration = self.end_s - self.start_s
        tau = min(max((t_s - self.start_s) / duration, 0.0), 1.0)
        t2 = tau * tau
        t3 = t2 * tau
        t4 = t3 * tau
        c = self.coefficients
        # ndarray.dot: the BLAS call np.dot makes (same bits) with less call overhead.
        position = np.array((1.0, tau, t2, t3, t4, t4 * tau)).dot(c)
        velocity = np.array((1.0, 2.0 * tau, 3.0 * t2, 4.0 * t3, 5.0 * t4)).dot(c[1:]) / duration
        acceleration = (np.array((2.0, 6.0 * tau, 12.0 * t2, 20.0 * t3)).dot(c[2:])
                        / duration ** 2)
        return position, velocity, acceleration


class Trajectory:
    """Piecewise-quintic reference; holds the last pose after the last segment."""

    def __init__(self, initial_q):
        self.hold_q = np.asarray(initial_q, dtype=float)
        self.segments = []

    def add_segment(self, start_s, end_s, target_q):
        """Append a segment from the reference state at start_s to target_q."""
        q0, v0, a0 = self._state(start_s)
        if self.segments and start_s < self.segments[-1].start_s:
            raise ControlError(f'segment start_s must not precede the previous segment '
                               f'({self.segments[-1].start_s} s) (got {start_s})')
        self.drop_from(start_s)
        self.segments.append(QuinticSegment.plan(start_s, end_s, q0, v0, a0, target_q))

    def preempt(self, start_s, end_s, target_q):
        """Replace everything planned from start_s on by one segment to target_q.

        The segment starts from the reference state (q, q_dot, q_ddot) at start_s, so the
        reference stays C2-continuous whatever was flown or planned: a segment under way is
        cut at start_s, later ones are dropped. Earlier segments stay (samples before
        start_s are unchanged).
        """
        q0, v0, a0 = self._state(start_s)
        segment = QuinticSegment.plan(start_s, end_s, q0, v0, a0, target_q)
        self.drop_from(start_s)
        self.segments.append(segment)

    def drop_from(self, start_s):
        """Drop the segments starting at or after start_s (samples before it unchanged)."""
        self.segments = [s for s in self.segments if s.start_s < start_s]

    def _state(self, t_s):
        for segment in reversed(self.segments):
            if t_s >= segment.start_s:
                return segment.evaluate(t_s)
        return self.hold_q, np.zeros(6), np.zeros(6)

    def sample(self, t_s):
        q, q_dot, q_ddot = self._state(t_s)
        return Reference(q, q_dot, q_ddot)

    @property
    def end_s(self):
        return self.segments[-1].end_s if self.segments else 0.0


def check_pose(position_m, euler_rad, allocator, vehicle, geofence=None, what='goal'):
    """None if the pose can be held at rest, else one sentence saying why not (about `what`).

    Holding still at attitude w needs body force R^T [0, 0, m g] and no torque; the tilt and
    thrust limits must allow it, and |pitch| must stay below 80 deg (T of Eq. 4 is singular
    at 90 deg). `geofence` is ((x_min, y_min, z_min), (x_max, y_max, z_max)) in metres.
    """
    values = np.concatenate((position_m, euler_rad))
    if not np.all(np.isfinite(values)):
        return f'{what} pose must be finite (got NaN or inf)'
    pitch = euler_rad[1]
    if abs(pitch) >= PITCH_LIMIT_RAD:
        return (f'{what} pitch |{math.degrees(pitch):.1f}| deg must stay below 80 deg '
                '(the Euler-rate map of Eq. 4 is singular at 90 deg)')
    if geofence is not None:
        low, high = (np.asarray(corner, dtype=float) for corner in geofence)
        for axis, value, lo, hi in zip('xyz', position_m, low, high, strict=True):
            if not lo <= value <= hi:
                return f'{what} {axis} = {value:.3f} m is outside the geofence [{lo}, {hi}] m'
    weight = np.array([0.0, 0.0, vehicle.mass_kg * vehicle.gravity_mps2])
    force_body = rotation_from_euler(euler_rad).T @ weight
    allocation = allocator.allocate_static(force_body, np.zeros(3))
    if allocation.saturated:
        tilt = math.degrees(float(np.max(np.abs(np.concatenate(
            (allocation.alpha_rad, allocation.beta_rad))))))
        return (f'{what} attitude (roll {math.degrees(euler_rad[0]):.1f}, pitch '
                f'{math.degrees(euler_rad[1]):.1f}, yaw {math.degrees(euler_rad[2]):.1f}) deg '
                f'cannot be held at a fixed position: it needs tilts beyond the '
                f'{math.degrees(allocator.limits.tilt_max_rad):.1f} deg limit or thrust '
                f'outside [{allocator.limits.thrust_min_n}, {allocator.limits.thrust_max_n}] N '
                f'(best reachable uses {tilt:.1f} deg)')
    return None


def reference_to_wire(reference: Reference):
    """The `reference` topic's fields: (position, quaternion_wxyz, velocity_world,
    euler_rates, acceleration_world, euler_accelerations)."""
    quaternion = np.array(quaternion_values(np.asarray(reference.q, dtype=float).tolist()[3:]))
    return (reference.q[:3], quaternion, reference.q_dot[:3],
            reference.q_dot[3:], reference.q_ddot[:3], reference.q_ddot[3:])


def reference_from_wire(position, quaternion_wxyz, velocity, euler_rates, acceleration,
                        euler_accelerations):
    """Inverse of `reference_to_wire`; both the graph and the offline loop pass through it."""
    euler = euler_values(np.asarray(quaternion_wxyz, dtype=float).tolist())
    q = np.array((*np.asarray(position, dtype=float).tolist(), *euler))
    return Reference(q, np.concatenate((velocity, euler_rates)),
                     np.concatenate((acceleration, euler_accelerations)))


QUATERNION_NORM_TOLERANCE = 1e-3   # |‖q‖ - 1| accepted on an incoming goal
MIN_GOAL_DURATION_S = 1.0          # shortest transition planned to an external goal


def goal_from_pose(position_m, quaternion_wxyz):
    """(q (6,), None) for a goal pose, or (None, reason) when it is malformed."""
    values = np.concatenate((position_m, quaternion_wxyz))
    if not np.all(np.isfinite(values)):
        return None, 'goal pose must be finite (got NaN or inf in position or orientation)'
    norm = float(np.linalg.norm(quaternion_wxyz))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return None, (f'goal orientation must be a unit quaternion (norm {norm:.6g}, allowed '
                      f'1 +- {QUATERNION_NORM_TOLERANCE})')
    euler = euler_from_quaternion(np.asarray(quaternion_wxyz) / norm)
    return np.concatenate((position_m, euler)), None


def goal_duration(current_q, goal_q, speed_mps, turn_rate_radps):
    """Transition time to a goal: distance / speed or largest angle / rate, >= 1 s."""
    distance = float(np.linalg.norm(goal_q[:3] - current_q[:3]))
    turn = float(np.max(np.abs(wrap_angle(goal_q[3:] - current_q[3:]))))
    return max(distance / speed_mps, turn / turn_rate_radps, MIN_GOAL_DURATION_S)


def unwrapped_goal(current_q, goal_q):
    """goal_q with its Euler angles moved to the nearest turn from current_q (no 2 pi spins)."""
    goal = np.array(goal_q, dtype=float)
    goal[3:] = current_q[3:] + wrap_angle(goal[3:] - current_q[3:])
    return goal
