"""Control allocation: body wrench -> per-rotor thrust and tilts, with limits.

With u_i = s_f F_i n_i (rotor i's thrust vector in base_link, N) the body wrench is linear in
u (Eqs. 9, 12): [F_B; tau_B] = W u, W = [I3 ...; S(r_i) + eps_i (s_m / s_f) I3 ...] (6 x 12,
rank 6). Inside the envelope u = W^+ w (W^+ precomputed) and
F_i = |u_i| / s_f, alpha_i = atan2(n_x, n_z), beta_i = asin(-n_y) (Eq. 6).

"Inside" is judged against the same inner approximation of the limits the limited problem uses
(allocation_qp: u_z >= T_min, |u_x| <= tan(alpha_max) u_z, |u_y| <= tan(beta_max) u_z, the
thrust ceiling's polyhedron), so there is one problem and no branch a demand can fall off:
outside it, one strictly convex QP (allocation_qp) minimizes the weighted error
|D (W u - w)|^2 (D = PRIORITY_WEIGHTS: torques first, then vertical force, then lateral force,
so attitude survives saturation) plus a small tie-break eps |u - W^+ w|^2; its answer is W^+ w
where W^+ w is feasible, unique, and continuous in w. A failed, capped or infeasible solve
gives the safe answer (W^+ w clipped into the limits) and is counted (`fallbacks`,
`last_status`). The QUAV has tilts locked at 0: only body-z force and the three torques are
reachable.

`unallocated` = w - W u(actuators): the part of the command the limits refused, computed from
the limited actuator values themselves, so forward(actuators) + unallocated == w exactly.
"""
from dataclasses import dataclass, field
import math

import numpy as np

from vr_uav_control.allocation_qp import (
    AllocationQp,
    inside_lanes,
    limit_rows,
    rate_box_rows,
    tilt_box,
    without_rotors,
)
from vr_uav_control.errors import ControlError
from vr_uav_control.rotor_fault import (
    KEEP_SHARE,
    WINDOW_S,
    RotorFaultDetector,
    check_failed_rotors,
)
from vr_uav_msgs_py.roster import VEHICLE_KINDS
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.lanes import SCALAR, clamp, dot
from vr_uav_sim.vehicle import REACTION_SIGNS, ROTOR_COUNT, VehicleParams, thrust_directions

# Weights of the wrench error when the limits bind: [Fx, Fy, Fz] per N, [tau] per N m. Ours:
# attitude (torque) first, then vertical force, then lateral force.
PRIORITY_WEIGHTS = np.array([1.0, 1.0, 10.0, 100.0, 100.0, 100.0])
FALLBACK = 'fallback: '    # Allocation.status prefix of the safe answer to a failed solve
SATURATION_TOLERANCE = 1e-6  # |unallocated| (N, N m) above which the allocator is saturated
# Singular values of the remaining rotors' W below this share of the largest are axes the set
# cannot reach (given up, never inverted). Measured: one rotor out leaves 0.230 / 1.737 = 0.13,
# a diagonal pair out leaves an exact zero (1e-16).
REACH_RCOND = 1e-6
WRENCH_AXES = ('F_x', 'F_y', 'F_z', 'tau_x', 'tau_y', 'tau_z')


@dataclass(frozen=True)
class Allocation:
    thrust_n: np.ndarray         # (4,) rotor thrust, N (through the nominal s_f)
    alpha_rad: np.ndarray        # (4,) tilt about body y, rad
    beta_rad: np.ndarray         # (4,) tilt about the intermediate x, rad
    unallocated: np.ndarray      # (6,) [force; torque] refused, base_link, N and N m
    binding: np.ndarray = field(default=None)   # (4,) int allocation_qp flags per rotor
    # (None: not judged, i.e. the QUAV or a failed solve)
    status: str = 'exact'        # 'exact' (W^+ w), the QP's status, or 'fallback: <status>'

    @property
    def saturated(self):
        return is_saturated(self.unallocated)


_NO_FLAGS = np.zeros(ROTOR_COUNT, dtype=int)   # shared by every exact Allocation: read-only
_NO_FLAGS.setflags(write=False)
_UNKNOWN_FLAGS = np.full(ROTOR_COUNT, -1)   # which limit binds is unknown (degraded fallback)
_UNKNOWN_FLAGS.setflags(write=False)


def judged_failed_sentence(rotors, t_s, capability):
    """The ERROR sentence of rotors newly judged failed at t_s (the allocator node logs and
    publishes it as 'allocator: rotors'; the offline bag carries the same), with the
    allocator's `capability` after their exclusion."""
    return (f'rotor {", ".join(map(str, rotors))} judged failed from actuator_state at '
            f't = {t_s:.3f} s (realized thrust below {KEEP_SHARE:g} of the command for '
            f'{WINDOW_S:g} s): {capability}')


def fallback_sentence(solver_status, stamp_ns, fallbacks):
    """The WARN sentence of a failed limited solve at stamp_ns (the node logs and publishes
    it; the offline bag carries the same)."""
    return (f'allocator QP failed ({solver_status}) at t = {stamp_ns * 1e-9:.3f} s: sent '
            f'W^+ w clipped into the limits ({fallbacks} fallbacks so far)')


def is_saturated(unallocated):
    """max |unallocated| > SATURATION_TOLERANCE for a (6,) [force N; torque N m]; False if any
    entry is NaN, as with numpy's max. Python's max over 6 floats: numpy's reduction costs
    several times more. The controller node judges a received allocator/unallocated with it.
    """
    values = np.asarray(unallocated, dtype=float).tolist()
    return max(map(abs, values)) > SATURATION_TOLERANCE and not any(map(math.isnan, values))


def skew(vector):
    x, y, z = vector
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def effectiveness_matrix(vehicle: VehicleParams):
    """W (6, 12): body wrench per stacked rotor thrust vector u = [u_1; ...; u_4] (N)."""
    ratio = vehicle.torque_coeff / vehicle.thrust_coeff
    blocks = [np.vstack((np.eye(3), skew(position) + sign * ratio * np.eye(3)))
              for position, sign in zip(vehicle.rotor_positions_body_m, REACTION_SIGNS,
                                        strict=True)]
    return np.hstack(blocks)


class Allocator:
    """Maps (F_B, tau_B) to actuator commands within `limits`; see the module docstring."""

    def __init__(self, vehicle: VehicleParams, limits: ActuatorParams, vehicle_kind='vr_uav',
                 control_dt_s=None):
        if vehicle_kind not in VEHICLE_KINDS:
            raise ControlError(f'vehicle must be one of {", ".join(VEHICLE_KINDS)} '
                               f'(got {vehicle_kind!r})')
        self.vehicle_kind = vehicle_kind
        self.limits = limits
        self.W = effectiveness_matrix(vehicle)
        self.W_pinv = np.linalg.pinv(self.W)
        # QUAV: u_i = T_i e_z, so the reachable rows are F_z, tau_x, tau_y, tau_z.
        self._quav_map = self.W[:, 2::3]
        self._quav_inverse = np.linalg.inv(self._quav_map[2:])
        self.rows = AllocationRows(self.W_pinv.tolist(), self.W.tolist(),
                                   self._quav_inverse.tolist(), self._quav_map.tolist())
        self.limit_rows = limit_rows(limits.thrust_min_n, limits.thrust_max_n,
                                     limits.tilt_max_rad)
        if self.limit_rows.thrust_min_n >= self.limit_rows.ceiling_n:
            raise ControlError('actuators.thrust_min_n must stay below the modelled thrust '
                               f'ceiling T_max cos(delta) = {self.limit_rows.ceiling_n:.3f} N '
                               f'(got {limits.thrust_min_n} N)')
        # Servo rate box: with a finite tilt rate limit and a known control period, each tilt
        # stays within rate * dt of the previous commanded tilt (this allocator's own output).
        self.tilt_step_rad = (limits.tilt_rate_limit_radps * control_dt_s
                              if control_dt_s is not None and vehicle_kind == 'vr_uav'
                              and math.isfinite(limits.tilt_rate_limit_radps) else None)
        self.qp = AllocationQp(self.W, self.W_pinv, PRIORITY_WEIGHTS, self.limit_rows,
                               rate_rows=self.tilt_step_rad is not None)
        self.previous_tilts = None    # (alpha, beta) (4,) each of the previous command, rad
        self._no_box = (self.qp.rate_A, self.qp.rate_upper)   # the rate rows, all inactive
        self.fallbacks = 0            # limited solves that gave the safe answer
        self.last_status = 'exact'    # the latest allocate()'s status (Allocation.status)
        self._vehicle = vehicle
        self._healthy = (self.W_pinv, self.rows, self.qp)
        self.failed_rotors = ()       # 1-based rotors out of the allocation (issue 21)
        self.lost_axes = ()           # wrench axes the remaining rotors cannot reach
        self.capability = 'all four rotors'   # one sentence of what the vehicle can still do
        self.detector = None          # RotorFaultDetector once `enable_detection` ran
        self.detected = []            # [(t_s, rotor)] of detections
        self.last_thrust_n = None     # the previous allocate()'s thrust command (N)

    def enable_detection(self, control_dt_s):
        """Judge rotors from actuator_state in `observe` (vr_uav_control.rotor_fault)."""
        self.detector = RotorFaultDetector(self._vehicle.thrust_coeff, control_dt_s)

    def observe(self, t_s, rotor_speed_radps):
        """Tick t_s's realized rotor speeds (actuator_state) against the previous command:
        the rotors newly judged failed (1-based, tuple), already excluded from W."""
        if self.detector is None or self.last_thrust_n is None:
            return ()
        new = self.detector.update(self.last_thrust_n, rotor_speed_radps)
        if not new.any():
            return ()
        rotors = tuple(int(i) + 1 for i in np.flatnonzero(new))
        self.detected += [(t_s, rotor) for rotor in rotors]
        self.set_failed_rotors(sorted(set(self.failed_rotors) | set(rotors)))
        return rotors

    def set_failed_rotors(self, rotors):
        """Fly without `rotors` (1-based; () = all four): their columns out of W (thrust 0),
        the rank and conditioning of the rest checked (an axis they cannot reach is named in
        `lost_axes` and given up, never a near-singular inverse), the QP's limits unchanged
        for the others. Bad entries raise ControlError (one sentence)."""
        rotors = check_failed_rotors(rotors, ControlError)
        self.failed_rotors = rotors
        if self.detector is not None:
            self.detector.reset([r in rotors for r in range(1, ROTOR_COUNT + 1)])
        if not rotors:
            self.W_pinv, self.rows, self.qp = self._healthy
            self.lost_axes, self.capability = (), 'all four rotors'
            return
        failed = [r - 1 for r in rotors]
        columns = [3 * r + k for r in range(ROTOR_COUNT) if r not in failed for k in range(3)]
        W_rest = self.W[:, columns]
        U, singular, _ = np.linalg.svd(W_rest) if columns else (np.eye(6), np.zeros(0), None)
        top = singular[0] if len(singular) else 0.0
        reached = int(np.sum(singular > REACH_RCOND * top)) if len(singular) else 0
        lost = U[:, reached:]
        self.lost_axes = tuple(sorted({WRENCH_AXES[int(np.argmax(np.abs(lost[:, j])))]
                                       for j in range(lost.shape[1])}))
        pinv = np.zeros((3 * ROTOR_COUNT, 6))
        if columns:
            pinv[columns] = np.linalg.pinv(W_rest, rcond=REACH_RCOND)
        quav_inverse = np.linalg.pinv(self._quav_map[2:] * np.array(
            [0.0 if r in failed else 1.0 for r in range(ROTOR_COUNT)]), rcond=REACH_RCOND)
        self.W_pinv = pinv
        self.rows = AllocationRows(pinv.tolist(), self.W.tolist(), quav_inverse.tolist(),
                                   self._quav_map.tolist())
        self._columns = columns
        self.qp = (AllocationQp(W_rest, pinv[columns], PRIORITY_WEIGHTS,
                                without_rotors(self.limit_rows, failed)) if columns else None)
        self.capability = self._capability(reached)
        if self.vehicle_kind == 'quav':   # tilts locked: F_z and the torques from 4 thrusts
            kept = [r for r in range(ROTOR_COUNT) if r not in failed]
            U4, s4, _ = np.linalg.svd(self._quav_map[2:, kept]) if kept else (
                np.eye(4), np.zeros(0), None)
            rank4 = int(np.sum(s4 > REACH_RCOND * s4[0])) if len(s4) else 0
            self.lost_axes = tuple(sorted({WRENCH_AXES[2 + int(np.argmax(np.abs(U4[:, j])))]
                                           for j in range(rank4, 4)}))
            self.capability = (f'rotors {", ".join(map(str, rotors))} out (QUAV, tilts '
                               f'locked): rank {rank4} of 4 (F_z, tau_x, tau_y, tau_z); cannot '
                               f'make {" / ".join(self.lost_axes)} (given up)')

    def _capability(self, reached):
        """One sentence: what the remaining rotors can no longer do (from W and the limits)."""
        parts = [f'rotors {", ".join(map(str, self.failed_rotors))} out: rank {reached} of 6']
        if self.lost_axes:
            parts.append(f'cannot make {" / ".join(self.lost_axes)} (given up)')
        weight = self._vehicle.mass_kg * self._vehicle.gravity_mps2
        thrust, alpha, beta = _vector_values(self.W_pinv @ np.array([0, 0, weight, 0, 0, 0]))
        lim = self.limits
        hover_tilt = float(max(np.abs(alpha).max(), np.abs(beta).max())) if len(alpha) else 0.0
        worst = float(max(thrust)) if len(thrust) else 0.0
        if worst > lim.thrust_max_n or hover_tilt > lim.tilt_max_rad:
            parts.append(f'cannot hover level within the limits (needs {worst:.1f} N per '
                         f'rotor against {lim.thrust_max_n:.1f} N, tilt '
                         f'{math.degrees(hover_tilt):.1f} deg against '
                         f'{math.degrees(lim.tilt_max_rad):.1f} deg): best effort by priority')
        else:
            parts.append(f'hovers level at up to {worst:.1f} N per rotor, tilt '
                         f'{math.degrees(hover_tilt):.1f} deg')
        return '; '.join(parts)

    def hover_hold(self):
        """(thrust N, alpha, beta rad; (4,) each) of level hover (m g, no torque) on the
        rotors that remain (the failsafe): m g / 4, tilts 0 with all four; else the
        minimum-norm answer of the remaining rotors (failed rotors 0 thrust)."""
        weight = self._vehicle.mass_kg * self._vehicle.gravity_mps2
        if not self.failed_rotors:
            return (np.full(ROTOR_COUNT, self._vehicle.hover_thrust_n), np.zeros(ROTOR_COUNT),
                    np.zeros(ROTOR_COUNT))
        u = self.W_pinv @ np.array([0.0, 0.0, weight, 0.0, 0.0, 0.0])
        thrust, alpha, beta = _vector_values(u)
        lim = self.limits
        return (np.minimum(thrust, lim.thrust_max_n), np.clip(alpha, -lim.tilt_max_rad,
                                                          lim.tilt_max_rad),
                np.clip(beta, -lim.tilt_max_rad, lim.tilt_max_rad))

    def allocate_static(self, force_body_n, torque_body_nm):
        """allocate() with no rate box and without touching the previous command: the
        feasibility judgement of a pose held still (reference.check_pose)."""
        previous, self.previous_tilts = self.previous_tilts, None
        try:
            return self.allocate(force_body_n, torque_body_nm)
        finally:
            self.previous_tilts = previous

    def forward(self, thrust_n, alpha_rad, beta_rad):
        """Body wrench (6,) [F_B; tau_B] produced by actuator values (Eqs. 9, 12)."""
        vectors = thrust_directions(alpha_rad, beta_rad) * np.asarray(thrust_n)[:, None]
        return self.W @ vectors.reshape(-1)

    def allocate(self, force_body_n, torque_body_nm):
        """Actuator commands for a body wrench; non-finite input raises ControlError."""
        allocation = self._allocate(force_body_n, torque_body_nm)
        self.last_thrust_n = allocation.thrust_n
        if self.tilt_step_rad is not None:
            self.previous_tilts = (allocation.alpha_rad, allocation.beta_rad)
        return allocation

    def _allocate(self, force_body_n, torque_body_nm):
        wrench = np.concatenate((force_body_n, torque_body_nm))
        if not all(map(math.isfinite, wrench.tolist())):   # 6 floats: cheaper than np.isfinite
            raise ControlError('wrench_cmd must be finite (got NaN or inf)')
        values = wrench.tolist()
        lim = self.limits
        if self.vehicle_kind == 'quav':
            thrust, unallocated = quav_allocation_lanes(SCALAR, self.rows, values,
                                                        self.limit_rows.thrust_min_n,
                                                        lim.thrust_max_n)
            zeros = np.zeros(ROTOR_COUNT)
            if self.failed_rotors:
                thrust = np.array(thrust)
                thrust[[r - 1 for r in self.failed_rotors]] = 0.0
                return Allocation(thrust, zeros, zeros.copy(),
                                  wrench - self.forward(thrust, zeros, zeros))
            return Allocation(np.array(thrust), zeros, zeros.copy(), np.array(unallocated))
        u, (thrust, alpha, beta), unallocated = pinv_allocation_lanes(SCALAR, self.rows, values)
        if self.failed_rotors:
            return self._allocate_degraded(wrench, u, thrust, alpha, beta, unallocated)
        boxed = self.tilt_step_rad is not None and self.previous_tilts is not None
        if self.tilt_step_rad is not None:   # the box of this tick (none on the first)
            self.qp.set_rate_box(*(rate_box_rows(*self.previous_tilts, self.tilt_step_rad,
                                                 lim.tilt_max_rad, alpha) if boxed
                                   else self._no_box))
        if inside_lanes(SCALAR, self.limit_rows, u, thrust) and (
                not boxed or bool(np.all(self.qp.rate_slack(np.array(u)) >= 0.0))):
            self.last_status = 'exact'
            return Allocation(np.array(thrust), np.array(alpha), np.array(beta),
                              np.array(unallocated), _NO_FLAGS, 'exact')
        return self.allocate_limited(wrench, np.array(u))

    def allocate_limited(self, wrench, u):
        """The Allocation of `wrench` (6,) when the pseudo-inverse answer u (12,) breaks a
        limit: the QP of allocation_qp, warm-started from this allocator's previous limited
        solve; a failed solve gives u clipped into the limits (counted in `fallbacks`). Lists
        of floats throughout (numpy's dispatch would cost more than the arithmetic)."""
        solution = self.qp.solve(wrench)
        if solution.u is None:
            self.fallbacks += 1
            status = FALLBACK + solution.status
            vectors = u
        else:
            status = solution.status
            vectors = solution.u
        thrust, alpha, beta = actuator_lanes(SCALAR, vectors.tolist())
        lim = self.limits
        tilt_max = lim.tilt_max_rad
        floor = self.limit_rows.thrust_min_n     # >= THRUST_FLOOR_N: 0 N means failed
        thrust = [min(max(value, floor), lim.thrust_max_n) for value in thrust]
        alpha = [min(max(value, -tilt_max), tilt_max) for value in alpha]
        beta = [min(max(value, -tilt_max), tilt_max) for value in beta]
        if self.tilt_step_rad is not None and self.previous_tilts is not None:
            (a_lo, a_hi), (b_lo, b_hi) = tilt_box(*self.previous_tilts, self.tilt_step_rad,
                                                  tilt_max)   # the fallback keeps it too
            alpha = [min(max(value, lo), hi) for value, lo, hi in
                     zip(alpha, a_lo.tolist(), a_hi.tolist(), strict=True)]
            beta = [min(max(value, lo), hi) for value, lo, hi in
                    zip(beta, b_lo.tolist(), b_hi.tolist(), strict=True)]
        limited = rotor_vectors(thrust, alpha, beta)
        unallocated = [w - dot(row, limited)
                       for w, row in zip(wrench.tolist(), self.rows.effectiveness, strict=True)]
        self.last_status = status
        return Allocation(np.array(thrust), np.array(alpha), np.array(beta),
                          np.array(unallocated), solution.binding, status)

    def _allocate_degraded(self, wrench, u, thrust, alpha, beta, unallocated):
        """allocate() with failed rotors: W^+ of the remaining rotors where it is inside
        their limits (an unreachable axis stays unallocated), else their QP; failed rotors
        get 0 thrust and tilts 0."""
        failed = [r - 1 for r in self.failed_rotors]
        remaining = [r for r in range(ROTOR_COUNT) if r not in failed]
        zero_failed = np.ones(ROTOR_COUNT)
        zero_failed[failed] = 0.0
        if not remaining:
            zeros = np.zeros(ROTOR_COUNT)
            return Allocation(zeros, zeros.copy(), zeros.copy(), wrench.copy(), _UNKNOWN_FLAGS,
                              'no rotor left')
        if inside_lanes(SCALAR, self.limit_rows, u, thrust, remaining):
            self.last_status = 'exact'
            return Allocation(np.array(thrust) * zero_failed, np.array(alpha) * zero_failed,
                              np.array(beta) * zero_failed, np.array(unallocated), _NO_FLAGS,
                              'exact')
        solution = self.qp.solve(wrench)
        if solution.u is None:
            self.fallbacks += 1
            status = FALLBACK + solution.status
            vectors = np.array(u)
        else:
            status = solution.status
            vectors = np.zeros(3 * ROTOR_COUNT)
            vectors[self._columns] = solution.u
        thrust, alpha, beta = _vector_values(vectors)
        lim = self.limits
        thrust = np.clip(thrust, self.limit_rows.thrust_min_n, lim.thrust_max_n) * zero_failed
        alpha = np.clip(alpha, -lim.tilt_max_rad, lim.tilt_max_rad) * zero_failed
        beta = np.clip(beta, -lim.tilt_max_rad, lim.tilt_max_rad) * zero_failed
        self.last_status = status
        binding = _UNKNOWN_FLAGS if solution.u is None else solution.binding
        return Allocation(thrust, alpha, beta, wrench - self.forward(thrust, alpha, beta),
                          binding, status)

    def hold_margin(self, force_body_n):
        """Smallest share of a limit left when force_body_n (N, base_link) is made with no
        torque by the unlimited allocation (W^+; the QUAV: body z only): negative when a
        limit is broken. Tilts count against min(tilt limit, 90 deg) (rad / rad), thrusts
        against their floor and ceiling in units of the mean rotor thrust |F| / 4 (N / N);
        a QUAV force with a lateral part is short by |lateral| / |F|. Holding still at
        attitude R needs F = R^T [0, 0, m g] (reference.check_pose): look_at maximizes this
        over the free rotation about the sensor axis. With failed rotors: judged on the rotors
        that remain (their W^+; the mean over their count).
        """
        force = np.asarray(force_body_n, dtype=float)
        scale = max(float(np.linalg.norm(force)), 1e-12)
        lim = self.limits
        if self.vehicle_kind == 'quav':
            lateral = float(np.linalg.norm(force[:2]))
            if lateral > SATURATION_TOLERANCE:
                return -lateral / scale
            thrust = (self._quav_inverse @ np.concatenate((force[2:], np.zeros(3)))).tolist()
            tilts = [0.0]
        else:
            u = self.W_pinv[:, :3].dot(force)
            thrust, alpha, beta = actuator_lanes(SCALAR, u.tolist())
            if self.failed_rotors:   # judged on the rotors that remain (W^+ of them)
                kept = [r for r in range(ROTOR_COUNT) if r + 1 not in self.failed_rotors]
                thrust, alpha, beta = ([values[r] for r in kept] for values in
                                       (thrust, alpha, beta))
            tilts = [abs(angle) for angle in alpha + beta] or [0.0]
            thrust = thrust or [0.0]
        tilt_limit = min(lim.tilt_max_rad, 0.5 * math.pi)
        mean_thrust = scale / max(1, ROTOR_COUNT - len(self.failed_rotors))
        margins = [(tilt_limit - max(tilts)) / tilt_limit,
                   (min(thrust) - lim.thrust_min_n) / mean_thrust]
        if math.isfinite(lim.thrust_max_n):
            margins.append((lim.thrust_max_n - max(thrust)) / mean_thrust)
        return min(margins)


@dataclass(frozen=True)
class AllocationRows:
    """The allocator's matrices as nested lists of numbers (floats, or lanes in the batched
    engine), read row by row by the shared allocation functions."""

    pinv: list         # W^+ (12 x 6)
    effectiveness: list  # W (6 x 12)
    quav_inverse: list   # inverse of W's F_z, tau rows at zero tilt (4 x 4)
    quav_map: list       # W's columns of u_i = T_i e_z (6 x 4)


def pinv_allocation_lanes(ops, rows: AllocationRows, wrench):
    """u = W^+ w (12 numbers), its (thrust, alpha, beta) (4 numbers each; the inverse of
    Eq. 6) and unallocated = w - W u (6), on numbers (floats or lanes)."""
    u = [dot(row, wrench) for row in rows.pinv]
    unallocated = [w - dot(row, u) for w, row in zip(wrench, rows.effectiveness, strict=True)]
    return u, actuator_lanes(ops, u), unallocated


def quav_allocation_lanes(ops, rows: AllocationRows, wrench, thrust_min_n, thrust_max_n):
    """QUAV (tilts locked at 0): thrusts (4) solving the F_z and torque rows, clipped to the
    limits, and the unallocated wrench (6)."""
    thrust = [ops.minimum(ops.maximum(dot(row, wrench[2:]), thrust_min_n), thrust_max_n)
              for row in rows.quav_inverse]
    unallocated = [w - dot(row, thrust) for w, row in zip(wrench, rows.quav_map, strict=True)]
    return thrust, unallocated


def actuator_lanes(ops, u):
    """(thrust N, alpha rad, beta rad), 4 numbers each, of the stacked rotor thrust vectors u
    (12 numbers): the inverse of Eq. 6. A vector pointing down (u_z <= 0) gives
    |alpha| > 90 deg, which every limit refuses."""
    thrust, alpha, beta = [], [], []
    for rotor in range(ROTOR_COUNT):
        ux, uy, uz = u[3 * rotor:3 * rotor + 3]
        magnitude = ops.sqrt(ux * ux + uy * uy + uz * uz)
        thrust.append(magnitude)
        alpha.append(ops.atan2(ux, uz))
        beta.append(ops.asin(clamp(ops, -uy / ops.maximum(magnitude, 1e-12), -1.0, 1.0)))
    return thrust, alpha, beta


def rotor_vectors(thrust, alpha, beta):
    """u (12 floats) of lists of 4 thrusts (N) and tilts (rad): T_i n_i (Eq. 6, as
    vehicle.thrust_directions)."""
    u = []
    for magnitude, a, b in zip(thrust, alpha, beta, strict=True):
        cos_beta = math.cos(b)
        u += [magnitude * math.sin(a) * cos_beta, -magnitude * math.sin(b),
              magnitude * math.cos(a) * cos_beta]
    return u


def _vector_values(vectors):
    """(thrust N, alpha rad, beta rad) arrays (4,) of the stacked rotor vectors (12,)."""
    thrust, alpha, beta = actuator_lanes(SCALAR, np.asarray(vectors, dtype=float).tolist())
    return np.array(thrust), np.array(alpha), np.array(beta)
