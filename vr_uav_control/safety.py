"""Failsafe pieces shared by the nodes and testable without ROS: the hover-hold command, the
controller's divergence check, the reference-jump guard, a wall-clock watchdog and the goal
rate limit. No ROS imports; times are plain seconds from a monotonic clock.

The failsafe everywhere is hover-hold: level attitude, thrust m g (Table 1 mass and gravity),
no torque. As a body wrench (controller): force (0, 0, m g) N in base_link, torque 0. As an
actuator command (allocator, plant): m g / 4 N per rotor, tilts 0. It holds altitude only
while the vehicle is level and is meant to last until data returns, not to fly a mission.
"""
import copy
from dataclasses import dataclass
import math

import numpy as np

from vr_uav_control.controllers import ControlOutput, Reference
from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import wrap_angle, wrap_angle_value
from vr_uav_sim.lanes import norm


def hover_hold_wrench(vehicle):
    """(force_body_n (3,), torque_body_nm (3,)) of the hover-hold failsafe."""
    return (np.array([0.0, 0.0, vehicle.mass_kg * vehicle.gravity_mps2]), np.zeros(3))


@dataclass(frozen=True)
class DivergenceLimits:
    """Bounds past which the controller's output counts as diverged (ours)."""

    force_n: float      # N, |wrench_cmd force|; inf: no limit (base config: divergence.*)
    torque_nm: float    # N m, |wrench_cmd torque|; inf: no limit

    def __post_init__(self):
        for name in ('force_n', 'torque_nm'):
            value = float(getattr(self, name))
            if not value > 0.0:
                raise ControlError(f'divergence.{name} must be > 0 (0 in YAML: no limit) '
                                   f'(got {value})')


def divergence(control: ControlOutput, eta_hat, limits: DivergenceLimits):
    """None when the tick's output and the adaptive state are sane, else one sentence."""
    for name, values in (('wrench_cmd force', control.force_body_n),
                         ('wrench_cmd torque', control.torque_body_nm),
                         ('constraint error lambda', control.constraint_error),
                         ('adaptive estimate eta_hat', eta_hat)):
        if not _finite(values):
            return f'{name} is not finite ({_values(values)})'
    force = _norm(control.force_body_n)
    if force > limits.force_n:
        return (f'|wrench_cmd force| = {force:.4g} N exceeds divergence.force_n = '
                f'{limits.force_n} N')
    torque = _norm(control.torque_body_nm)
    if torque > limits.torque_nm:
        return (f'|wrench_cmd torque| = {torque:.4g} N m exceeds divergence.torque_nm = '
                f'{limits.torque_nm} N m')
    return None


def _values(values):
    return ', '.join(f'{value:.4g}' for value in np.atleast_1d(values))


def non_finite_field(named_arrays):
    """The name of the first (name, array or scalar) pair holding NaN or inf, else None."""
    for name, values in named_arrays:
        if not _finite(values):
            return name
    return None


def _finite(values):
    """True if no element is NaN or inf. On Python floats: numpy's isfinite + all costs
    ~2.5 us per small array, this ~0.4 us, and the controller checks nine arrays a tick."""
    return all(map(math.isfinite, np.ravel(values).tolist()))


def _norm(vector):
    """Euclidean norm of a small float array, summed as the batched engine sums it."""
    return norm(vector.tolist())


class ReferenceGuard:
    """Refuses a reference that jumps from the last accepted one by more than a step per tick.

    While refused, the controller flies a held pose (rates and accelerations zero) that
    slews from the last accepted pose toward the incoming stream at `recovery_speed_mps` and
    `recovery_rate_radps` per Euler angle, so a stream that really moved on (after a network
    gap, a restarted setpoint node) is rejoined smoothly once the held pose comes within one
    step of it. A non-finite reference is refused and does not move the held pose. 0 for a
    step turns its check off.
    """

    def __init__(self, max_step_m, max_step_rad, recovery_speed_mps, recovery_rate_radps,
                 control_dt_s):
        self.max_step_m = max_step_m
        self.max_step_rad = max_step_rad
        self.slew_m = recovery_speed_mps * control_dt_s
        self.slew_rad = recovery_rate_radps * control_dt_s
        self._accepted = None

    def fresh(self, accepted=None):
        """A guard with the same limits whose last accepted reference is `accepted` (None:
        nothing yet); the batched engine resumes a stream with it (batch_inputs)."""
        clone = copy.copy(self)
        clone._accepted = accepted
        return clone

    def check(self, reference: Reference):
        """(reference to fly, None) or (the held pose, reason); (None, reason) before any."""
        reason = self._reason(reference)
        if reason is None:
            self._accepted = reference
            return reference, None
        if self._accepted is None:
            return None, reason
        held = self._accepted.q.copy()
        if np.all(np.isfinite(reference.q)):
            held = self._slewed(held, reference.q)
        zero = np.zeros(6)
        self._accepted = Reference(held, zero, zero.copy())
        return self._accepted, reason

    def _slewed(self, held, target):
        """`held` moved toward `target` by at most one tick of the recovery rates."""
        offset = target[:3] - held[:3]
        distance = float(np.linalg.norm(offset))
        if distance > self.slew_m:
            offset *= self.slew_m / distance
        turn = np.clip(wrap_angle(target[3:] - held[3:]), -self.slew_rad, self.slew_rad)
        return np.concatenate((held[:3] + offset, held[3:] + turn))

    def _reason(self, reference):
        field = non_finite_field((('position and attitude', reference.q),
                                  ('velocity', reference.q_dot),
                                  ('acceleration', reference.q_ddot)))
        if field is not None:
            return f'reference {field} is not finite'
        if self._accepted is None:
            return None
        if self.max_step_m:
            step = _norm(reference.q[:3] - self._accepted.q[:3])
            if step > self.max_step_m:
                return (f'reference position jumped {step:.3f} m in one tick (limit '
                        f'reference_max_step_m = {self.max_step_m} m)')
        if self.max_step_rad:
            # Largest change of one ZYX Euler angle (roll, pitch, yaw; rad), wrapped.
            turn = max(abs(wrap_angle_value(new - old)) for new, old in zip(
                reference.q[3:].tolist(), self._accepted.q[3:].tolist(), strict=True))
            if turn > self.max_step_rad:
                return (f'reference attitude jumped {math.degrees(turn):.2f} deg in one tick '
                        f'(limit reference_max_step_deg = '
                        f'{math.degrees(self.max_step_rad):.2f} deg)')
        return None


class Watchdog:
    """Wall-clock freshness of one input: expired once `timeout_s` passed since the last feed.

    It arms at the first message stamped after the first stamp fed; before that it never
    expires: start-up is not a fault. A realtime plant holds tick 0 until every input has
    answered it (plant_node), so the wait after the first stamp is the graph starting, not an
    outage (a late wind answer once made both watchdogs command hover-hold at tick 0).
    """

    def __init__(self, timeout_s):
        self.timeout_s = timeout_s
        self.last_s = None          # wall s of the last feed once armed; None before
        self._first_ns = None       # the first stamp fed, ns

    def feed(self, now_s, stamp_ns):
        """A message stamped stamp_ns (ns, sim time) arrived at now_s (wall s)."""
        if self._first_ns is None:
            self._first_ns = stamp_ns
        if self.last_s is not None or stamp_ns > self._first_ns:
            self.last_s = now_s

    def expired(self, now_s):
        return self.last_s is not None and now_s - self.last_s > self.timeout_s

    def age_s(self, now_s):
        """Seconds since the last feed (the watchdog has been fed: see expired)."""
        return now_s - self.last_s


class RateLimit:
    """At most `max_per_s` events in any sliding second (0: unlimited)."""

    def __init__(self, max_per_s):
        self.max_per_s = max_per_s
        self._times = []

    def allow(self, now_s):
        if not self.max_per_s:
            return True
        self._times = [t for t in self._times if now_s - t < 1.0]
        if len(self._times) >= self.max_per_s:
            return False
        self._times.append(now_s)
        return True


@dataclass(frozen=True)
class Supervision:
    """What the supervisor did this tick: reasons are None when all was well."""

    reference_reason: str | None = None   # the reference was refused (held pose flown)
    fault_reason: str | None = None       # state or output unusable: failsafe commanded
    reset: bool = False                   # the adaptive law was reset to eta_hat0


class SupervisedController:
    """A Controller behind the checks of issue 5; the offline loop and arcfc_node share it.

    Per tick: a non-finite measured state commands the failsafe without running the law (its
    adaptive state stays clean); a refused reference (ReferenceGuard) is replaced by a hold of
    the last accepted pose; an output or adaptive state that diverged (`divergence`) resets
    the adaptive law to eta_hat0 and commands the failsafe. The published output is always
    finite.
    """

    def __init__(self, controller, vehicle, limits: DivergenceLimits, guard: ReferenceGuard):
        self.controller = controller
        self.limits = limits
        self.guard = guard
        self.failsafe_wrench = hover_hold_wrench(vehicle)

    def update(self, q, q_dot, reference: Reference, saturated=False):
        """(ControlOutput, Supervision) for the generalized state q = [position m, world;
        ZYX Euler angles rad] (6,) and its rate q_dot (m/s, rad/s), as generalized_state
        gives them (Eqs. 2, 4), and the wire reference."""
        field = non_finite_field((('position and attitude', q), ('velocity', q_dot)))
        if field is not None:
            return self._failsafe(), Supervision(fault_reason=f'odom {field} is not finite')
        flown, reference_reason = self.guard.check(reference)
        if flown is None:
            return self._failsafe(), Supervision(reference_reason, reference_reason)
        control = self.controller.update(q, q_dot, flown, saturated)
        reason = divergence(control, self.controller.eta_hat, self.limits)
        if reason is None:
            return control, Supervision(reference_reason)
        self.controller.reset_adaptation()
        return self._failsafe(), Supervision(reference_reason, reason, reset=True)

    def _failsafe(self):
        force, torque = self.failsafe_wrench
        return ControlOutput(force.copy(), torque.copy(), np.zeros(6), np.zeros(6),
                             self.controller.eta_hat)
