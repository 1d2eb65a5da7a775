"""Control allocation: body wrench -> per-rotor thrust and tilts, with limits.

With u_i = s_f F_i n_i (rotor i's thrust vector in base_link, N) the body wrench is linear in
u (Eqs. 9, 12): [F_B; tau_B] = W u, W = [I3 ...; S(r_i) + eps_i (s_m / s_f) I3 ...] (6 x 12,
rank 6). Inside the envelope u = W^+ w (W^+ precomputed) and
F_i = |u_i| / s_f, alpha_i = atan2(n_x, n_z), beta_i = asin(-n_y) (Eq. 6).

Outside it, a small convex problem is solved: minimize the weighted error
|D (W u - w)|^2 (D = PRIORITY_WEIGHTS: torques first, then vertical force, then lateral force,
so attitude survives saturation) over the inner
approximation of the limits u_z >= T_min, |u_x| <= tan(alpha_max) u_z,
|u_y| <= sin(beta_max) u_z, |u| <= T_max (each implies the true limit). The QUAV has tilts
locked at 0: only body-z force and the three torques are reachable.

`unallocated` = w - W u(actuators): the part of the command the limits refused, computed from
the limited actuator values themselves, so forward(actuators) + unallocated == w exactly.
"""
from dataclasses import dataclass
import functools
import math

import numpy as np
from scipy.optimize import minimize

try:  # scipy >= 1.16: the C SLSQP step that scipy's own driver loop calls
    from scipy.optimize._slsqplib import slsqp as _slsqp_step
except ImportError:  # pragma: no cover - older scipy: minimize() drives it
    _slsqp_step = None

from vr_uav_control.errors import ControlError
from vr_uav_msgs_py.roster import VEHICLE_KINDS
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.lanes import SCALAR, clamp, dot
from vr_uav_sim.vehicle import REACTION_SIGNS, ROTOR_COUNT, VehicleParams, clip, thrust_directions

# Weights of the wrench error when the limits bind: [Fx, Fy, Fz] per N, [tau] per N m. Ours:
# attitude (torque) first, then vertical force, then lateral force.
PRIORITY_WEIGHTS = np.array([1.0, 1.0, 10.0, 100.0, 100.0, 100.0])
SATURATION_TOLERANCE = 1e-6  # |unallocated| (N, N m) above which the allocator is saturated
SLSQP_MAXITER = 200  # iterations of the limited solve
SLSQP_FTOL = 1e-12   # SLSQP's accuracy target of the limited solve


@dataclass(frozen=True)
class Allocation:
    thrust_n: np.ndarray         # (4,) rotor thrust, N (through the nominal s_f)
    alpha_rad: np.ndarray        # (4,) tilt about body y, rad
    beta_rad: np.ndarray         # (4,) tilt about the intermediate x, rad
    unallocated: np.ndarray      # (6,) [force; torque] refused, base_link, N and N m

    @property
    def saturated(self):
        return is_saturated(self.unallocated)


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

    def __init__(self, vehicle: VehicleParams, limits: ActuatorParams, vehicle_kind='vr_uav'):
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
        self._tan_alpha = math.tan(min(limits.tilt_max_rad, 0.5 * math.pi - 1e-6))
        self._sin_beta = math.sin(min(limits.tilt_max_rad, 0.5 * math.pi))

    def forward(self, thrust_n, alpha_rad, beta_rad):
        """Body wrench (6,) [F_B; tau_B] produced by actuator values (Eqs. 9, 12)."""
        vectors = thrust_directions(alpha_rad, beta_rad) * np.asarray(thrust_n)[:, None]
        return self.W @ vectors.reshape(-1)

    def allocate(self, force_body_n, torque_body_nm):
        """Actuator commands for a body wrench; non-finite input raises ControlError."""
        wrench = np.concatenate((force_body_n, torque_body_nm))
        if not all(map(math.isfinite, wrench.tolist())):   # 6 floats: cheaper than np.isfinite
            raise ControlError('wrench_cmd must be finite (got NaN or inf)')
        values = wrench.tolist()
        lim = self.limits
        if self.vehicle_kind == 'quav':
            thrust, unallocated = quav_allocation_lanes(SCALAR, self.rows, values,
                                                        lim.thrust_min_n, lim.thrust_max_n)
            zeros = np.zeros(ROTOR_COUNT)
            return Allocation(np.array(thrust), zeros, zeros.copy(), np.array(unallocated))
        u, (thrust, alpha, beta), unallocated = pinv_allocation_lanes(SCALAR, self.rows, values)
        if self._within_limits(thrust, alpha, beta):
            return Allocation(np.array(thrust), np.array(alpha), np.array(beta),
                              np.array(unallocated))
        return self.allocate_limited(wrench, np.array(u))

    def allocate_limited(self, wrench, u):
        """The Allocation of `wrench` (6,) when the pseudo-inverse answer u (12,) breaks a
        limit: the weighted problem of the module docstring, solved for this run alone."""
        thrust, alpha, beta = _actuator_values(self._solve_limited(wrench, u))
        lim = self.limits
        thrust = clip(thrust, lim.thrust_min_n, lim.thrust_max_n)
        alpha = clip(alpha, -lim.tilt_max_rad, lim.tilt_max_rad)
        beta = clip(beta, -lim.tilt_max_rad, lim.tilt_max_rad)
        return Allocation(thrust, alpha, beta, wrench - self.forward(thrust, alpha, beta))

    def hold_margin(self, force_body_n):
        """Smallest share of a limit left when force_body_n (N, base_link) is made with no
        torque by the unlimited allocation (W^+; the QUAV: body z only): negative when a
        limit is broken. Tilts count against min(tilt limit, 90 deg) (rad / rad), thrusts
        against their floor and ceiling in units of the mean rotor thrust |F| / 4 (N / N);
        a QUAV force with a lateral part is short by |lateral| / |F|. Holding still at
        attitude R needs F = R^T [0, 0, m g] (reference.check_pose): look_at maximizes this
        over the free rotation about the sensor axis.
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
            tilts = [abs(angle) for angle in alpha + beta]
        tilt_limit = min(lim.tilt_max_rad, 0.5 * math.pi)
        mean_thrust = scale / ROTOR_COUNT
        margins = [(tilt_limit - max(tilts)) / tilt_limit,
                   (min(thrust) - lim.thrust_min_n) / mean_thrust]
        if math.isfinite(lim.thrust_max_n):
            margins.append((lim.thrust_max_n - max(thrust)) / mean_thrust)
        return min(margins)

    def _within_limits(self, thrust, alpha, beta):
        """True when lists of 4 floats (N, rad, rad) respect every limit."""
        lim = self.limits
        tilt = max(max(alpha), -min(alpha), max(beta), -min(beta))
        return min(thrust) >= lim.thrust_min_n and max(thrust) <= lim.thrust_max_n and (
            tilt <= lim.tilt_max_rad)

    def _solve_limited(self, wrench, start):
        """Weighted least-squares wrench error over the convex inner approximation of the
        limits (SLSQP; only runs when the pseudo-inverse answer breaks a limit)."""
        W = self.W
        weights = PRIORITY_WEIGHTS ** 2
        constraint, constraint_jacobian = self._limit_constraints
        x0 = self._feasible_start(start, max(self.limits.thrust_min_n, 1e-3))

        def objective(u):   # np.sum's own reduction, without its dispatch
            return 0.5 * np.add.reduce(weights * (W @ u - wrench) ** 2)

        def gradient(u):
            return W.T @ (weights * (W @ u - wrench))
        if _slsqp_step is None:
            return minimize(objective, x0, jac=gradient,
                            constraints=[{'type': 'ineq', 'fun': constraint,
                                          'jac': constraint_jacobian}],
                            method='SLSQP', options={'maxiter': SLSQP_MAXITER,
                                                     'ftol': SLSQP_FTOL}).x.reshape(ROTOR_COUNT, 3)
        return slsqp_inequalities(objective, gradient, constraint, constraint_jacobian,
                                  x0).reshape(ROTOR_COUNT, 3)

    @functools.cached_property
    def _limit_constraints(self):
        """(g(u), dg/du) of the inner approximation, g >= 0: per rotor u_z >= T_min,
        |u_x| <= tan(alpha_max) u_z, |u_y| <= sin(beta_max) u_z, then per rotor
        |u|^2 <= T_max^2 when T_max is finite. One constraint function (SLSQP's Python
        wrapper costs per function; the stacked values and rows are the same)."""
        t_min = max(self.limits.thrust_min_n, 1e-3)
        rows, offsets = [], []
        for rotor in range(ROTOR_COUNT):
            x, y, z = 3 * rotor, 3 * rotor + 1, 3 * rotor + 2
            for coefficients, offset in (({z: 1.0}, -t_min),
                                         ({z: self._tan_alpha, x: -1.0}, 0.0),
                                         ({z: self._tan_alpha, x: 1.0}, 0.0),
                                         ({z: self._sin_beta, y: -1.0}, 0.0),
                                         ({z: self._sin_beta, y: 1.0}, 0.0)):
                row = np.zeros(3 * ROTOR_COUNT)
                for index, value in coefficients.items():
                    row[index] = value
                rows.append(row)
                offsets.append(offset)
        A_lin, b_lin = np.array(rows), np.array(offsets)
        if not math.isfinite(self.limits.thrust_max_n):
            return (lambda u: A_lin @ u + b_lin), (lambda u: A_lin)
        t_max_sq = self.limits.thrust_max_n ** 2

        def constraint(u):
            vectors = u.reshape(-1, 3)
            return np.concatenate((A_lin @ u + b_lin,
                                   t_max_sq - np.einsum('ij,ij->i', vectors, vectors)))

        # d|u_i|^2/du: rotor i's row holds -2 u_i in its own three columns
        template = np.vstack((A_lin, np.zeros((ROTOR_COUNT, 3 * ROTOR_COUNT))))
        ball_rows = len(A_lin) + np.repeat(np.arange(ROTOR_COUNT), 3)
        ball_columns = np.arange(3 * ROTOR_COUNT)

        def constraint_jacobian(u):
            jacobian = template.copy()
            jacobian[ball_rows, ball_columns] = -2.0 * u
            return jacobian
        return constraint, constraint_jacobian

    def _feasible_start(self, start, t_min):
        """Every rotor upright at its unconstrained thrust magnitude (inside the limits)."""
        hover = np.zeros((ROTOR_COUNT, 3))
        hover[:, 2] = np.clip(np.linalg.norm(start.reshape(ROTOR_COUNT, 3), axis=1), t_min,
                              min(self.limits.thrust_max_n, 1e9))
        return hover.reshape(-1)


def slsqp_inequalities(objective, gradient, constraint, constraint_jacobian, x0,
                       maxiter=None, ftol=None):
    """x minimizing objective(x) subject to constraint(x) >= 0, from x0: the loop
    of scipy's `_minimize_slsqp` (scipy 1.16+) for this one problem shape (no bounds, no
    equality constraints, no callback), calling the same C step in the same order with the
    same values, so the answer is bit for bit minimize(method='SLSQP')'s (test_allocator
    checks it) without its per-call and per-iteration Python wrappers (~3x their cost).
    maxiter, ftol: SLSQP_MAXITER, SLSQP_FTOL by default."""
    maxiter = SLSQP_MAXITER if maxiter is None else maxiter
    ftol = SLSQP_FTOL if ftol is None else ftol
    x = np.array(x0, dtype=np.float64).reshape(-1)
    n = len(x)
    first_values = constraint(x)
    m = len(first_values)
    state = {'acc': ftol, 'alpha': 0.0, 'f0': 0.0, 'gs': 0.0, 'h1': 0.0, 'h2': 0.0,
             'h3': 0.0, 'h4': 0.0, 't': 0.0, 't0': 0.0, 'tol': 10.0 * ftol, 'exact': 0,
             'inconsistent': 0, 'reset': 0, 'iter': 0, 'itermax': int(maxiter), 'line': 0,
             'm': m, 'meq': 0, 'mode': 0, 'n': n}
    lower, upper = np.full(n, np.nan), np.full(n, np.nan)    # no bounds
    indices = np.zeros(max(m + 2 * n + 2, 1), dtype=np.int32)
    # scipy's worst-case workspace with meq = 0
    buffer = np.zeros(max(n * (n + 1) // 2 + 3 * m * n + 9 * m + 8 * n * n + 35 * n + 28, 1))
    mult = np.zeros(max(1, m + 2 * n + 2))
    fx = objective(x.copy())
    g = np.atleast_1d(gradient(x.copy()))
    C = np.zeros((max(1, m), n), order='F')
    d = np.zeros(max(1, m))
    C[:m, :] = constraint_jacobian(x)
    d[:m] = first_values
    while True:
        _slsqp_step(state, fx, g, C, d, x, mult, lower, upper, buffer, indices)
        if state['mode'] == 1:      # objective and constraints at the new x
            fx = objective(x.copy())
            d[:m] = constraint(x)
        if state['mode'] == -1:     # gradients at the new x
            g = np.atleast_1d(gradient(x.copy()))
            C[:m, :] = constraint_jacobian(x)
        if abs(state['mode']) != 1:
            return x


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


def _actuator_values(vectors):
    """(thrust N, alpha rad, beta rad) arrays (4,) of (4, 3) rotor thrust vectors."""
    thrust, alpha, beta = actuator_lanes(SCALAR, vectors.reshape(-1).tolist())
    return np.array(thrust), np.array(alpha), np.array(beta)
