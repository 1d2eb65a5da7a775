"""The allocator's limited problem: one strictly convex QP in u = [u_1; ...; u_4] (N, base_link).

    minimize   1/2 |D (W u - w)|^2 + 1/2 eps |u - W^+ w|^2
    subject to, per rotor i:  u_z >= T_min,  |u_x| <= tan(alpha_max) u_z,
               |u_y| <= tan(beta_max) u_z,  n_k . u <= T_max cos(delta)  (k = 1..K)

D = PRIORITY_WEIGHTS (torques, then vertical force, then lateral force). The tie-break
eps |u - W^+ w|^2 makes the Hessian W^T D^2 W + eps I positive definite (W^T D^2 W has rank 6
of 12), so the minimizer is unique and continuous in w; its null-space part is the minimum norm
answer and its row-space part moves the weighted wrench error by O(eps) only. When W^+ w is
feasible both terms vanish there: the QP's answer is W^+ w itself, so the allocator's exact
fast path (W^+ w inside these same constraints) and the QP agree at the boundary.

Every constraint implies the true limit (an inner approximation): with
n = [sin a cos b, -sin b, cos a cos b] (Eq. 6), |u_x| <= tan(alpha_max) u_z is alpha's limit
exactly; |u_y| <= tan(beta_max) u_z gives tan(beta) <= tan(beta_max) cos(alpha) (exact at
alpha = 0; at alpha it allows beta up to atan(tan(beta_max) cos(alpha))); u_z >= T_min implies
|u| >= T_min; the ceiling |u| <= T_max is the polyhedron of K tangent planes with normals n_k
on an (alpha, beta) grid over the tilt range, pulled in to T_max cos(delta), delta the largest
angle between an allowed thrust direction and its nearest normal: no allowed u exceeds T_max,
and the thrust lost is at most T_max (1 - cos(delta)) (at a normal's own direction).
Tilt limits above TILT_CAP_RAD are modelled as TILT_CAP_RAD.

The solver is DAQP (a dual active-set QP solver, PyPI `daqp`): H and the constraints are set
up once per allocator, each solve updates only the linear term and starts from the previous
solve's working set (warm start); its iterations are capped and its exit flag read on every
solve (`QpSolution.status`).
"""
from dataclasses import dataclass
import math

import daqp
import numpy as np

from vr_uav_sim.vehicle import ROTOR_COUNT

TIE_BREAK = 1e-4          # eps of the tie-break, (N m or N)^2 weight per N^2 of u
TILT_CAP_RAD = math.radians(85.0)   # tilt limits above this are modelled as this
CEILING_GRID = 9          # normals per tilt axis of the thrust-ceiling polyhedron (K = 81)
ITERATION_LIMIT = 200     # DAQP iterations per solve (a capped solve is a failure)
PRIMAL_TOLERANCE = 1e-9   # N, DAQP's primal feasibility tolerance
FEASIBILITY_TOLERANCE = 1e-6   # N: a QP answer breaking a constraint by more is a failure
BINDING_TOLERANCE = 1e-6  # N: a constraint with less slack binds (saturation flags)

# Per-rotor saturation flags (PX4 control_allocator_status style), one bit per limit.
FLOOR, CEILING, ALPHA, BETA, RATE = 1, 2, 4, 8, 16
FLAG_NAMES = ((FLOOR, 'thrust floor'), (CEILING, 'thrust ceiling'), (ALPHA, 'alpha'),
              (BETA, 'beta'), (RATE, 'rate'))

DAQP_STATUS = {1: 'optimal', 2: 'soft optimal', -1: 'infeasible', -2: 'cycling',
               -3: 'unbounded', -4: 'iteration limit', -5: 'nonconvex',
               -6: 'overdetermined initial working set'}


@dataclass(frozen=True)
class LimitRows:
    """The constraint rows lower <= A u <= upper of the inner approximation and, per row, the
    rotor and the flag it belongs to."""

    A: np.ndarray        # (m, 12)
    lower: np.ndarray    # (m,) N (-inf: none)
    upper: np.ndarray    # (m,) N (+inf: none)
    rotor: np.ndarray    # (m,) rotor index of each row
    flag: np.ndarray     # (m,) FLOOR, CEILING, ALPHA or BETA
    tan_alpha: float     # tan(alpha_max) of the model
    tan_beta: float      # tan(beta_max) of the model
    thrust_min_n: float  # floor of u_z, N
    ceiling_n: float     # T_max cos(delta), N (inf: no ceiling)
    ceiling_normals: np.ndarray   # (K, 3) unit normals (empty: no ceiling)
    ceiling_loss_deg: float       # delta, deg


def ceiling_polyhedron(tilt_max_rad, grid=CEILING_GRID):
    """(normals (K, 3), delta rad) of the ceiling's tangent planes over tilts up to
    tilt_max_rad about both axes; delta measured on a dense sample of allowed directions."""
    angles = np.linspace(-tilt_max_rad, tilt_max_rad, grid)
    normals = np.array([_direction(a, b) for a in angles for b in angles])
    tan_tilt = math.tan(tilt_max_rad)
    dense = np.linspace(-tan_tilt, tan_tilt, 121)
    p, q = np.meshgrid(dense, dense)   # u_x / u_z, u_y / u_z over the pyramid's cross-section
    directions = np.stack((p.ravel(), q.ravel(), np.ones(p.size)), axis=1)
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    nearest = np.max(directions @ normals.T, axis=1)
    return normals, float(math.acos(min(1.0, float(np.min(nearest)))))


def _direction(alpha, beta):
    return np.array([math.sin(alpha) * math.cos(beta), -math.sin(beta),
                     math.cos(alpha) * math.cos(beta)])


def limit_rows(thrust_min_n, thrust_max_n, tilt_max_rad, grid=CEILING_GRID):
    """The LimitRows of the limits (N, N, rad); the floor is at least 1 mN (a rotor with no
    thrust has no direction); grid: the ceiling's normals per tilt axis."""
    tilt = min(tilt_max_rad, TILT_CAP_RAD)
    tan_tilt = math.tan(tilt)
    t_min = max(thrust_min_n, 1e-3)
    rows, lower, upper, rotor_of, flag_of = [], [], [], [], []

    def add(rotor, coefficients, low, high, flag):
        row = np.zeros(3 * ROTOR_COUNT)
        row[3 * rotor:3 * rotor + 3] = coefficients
        rows.append(row)
        lower.append(low)
        upper.append(high)
        rotor_of.append(rotor)
        flag_of.append(flag)

    normals, delta = (ceiling_polyhedron(tilt, grid) if math.isfinite(thrust_max_n)
                      else (np.zeros((0, 3)), 0.0))
    ceiling = thrust_max_n * math.cos(delta) if math.isfinite(thrust_max_n) else math.inf
    for rotor in range(ROTOR_COUNT):
        add(rotor, (0.0, 0.0, 1.0), t_min, math.inf, FLOOR)
        add(rotor, (1.0, 0.0, -tan_tilt), -math.inf, 0.0, ALPHA)
        add(rotor, (1.0, 0.0, tan_tilt), 0.0, math.inf, ALPHA)
        add(rotor, (0.0, 1.0, -tan_tilt), -math.inf, 0.0, BETA)
        add(rotor, (0.0, 1.0, tan_tilt), 0.0, math.inf, BETA)
        for normal in normals:
            add(rotor, normal, -math.inf, ceiling, CEILING)
    return LimitRows(np.array(rows), np.array(lower), np.array(upper), np.array(rotor_of),
                     np.array(flag_of), tan_tilt, tan_tilt, t_min, ceiling, normals,
                     math.degrees(delta))


def without_rotors(limits: LimitRows, failed):
    """The LimitRows of the rotors not in `failed` (0-based indices), over their columns of u
    only (3 per remaining rotor, in order): the degraded allocator's QP (issue 21)."""
    keep_rows = ~np.isin(limits.rotor, list(failed))
    columns = [3 * r + k for r in range(ROTOR_COUNT) if r not in failed for k in range(3)]
    return LimitRows(limits.A[keep_rows][:, columns], limits.lower[keep_rows],
                     limits.upper[keep_rows], limits.rotor[keep_rows], limits.flag[keep_rows],
                     limits.tan_alpha, limits.tan_beta, limits.thrust_min_n, limits.ceiling_n,
                     limits.ceiling_normals, limits.ceiling_loss_deg)


def inside_lanes(ops, limits: LimitRows, u, thrust, rotors=range(ROTOR_COUNT)):
    """True where u (12 numbers: floats or lanes) satisfies every row of `limits`; thrust:
    the 4 magnitudes |u_i|. Elementwise, the same operations on floats and on lanes (the
    batched engine decides its fast path with it). The ceiling planes are only evaluated
    where |u_i| > the ceiling (n_k . u <= |u_i| otherwise)."""
    inside = True
    tan_alpha, tan_beta = limits.tan_alpha, limits.tan_beta
    for rotor in rotors:
        ux, uy, uz = u[3 * rotor:3 * rotor + 3]
        alpha_room, beta_room = tan_alpha * uz, tan_beta * uz
        inside = inside & (uz >= limits.thrust_min_n) & (ux <= alpha_room) & (
            -ux <= alpha_room) & (uy <= beta_room) & (-uy <= beta_room)
        clear = thrust[rotor] <= limits.ceiling_n
        if not (clear.all() if hasattr(clear, 'all') else clear):
            for nx, ny, nz in limits.ceiling_normals.tolist():
                inside = inside & (clear | (nx * ux + ny * uy + nz * uz <= limits.ceiling_n))
    return inside


@dataclass(frozen=True)
class QpSolution:
    u: np.ndarray      # (12,) N, the answer (None when the solve failed)
    status: str        # DAQP's exit status in words ('optimal', 'iteration limit', ...)
    iterations: int
    binding: np.ndarray   # (4,) int flags of the limits that bind per rotor (None: failed)


class AllocationQp:
    """The QP of the module docstring for one allocator: weights D (6,), W (6, 12), W^+
    (12, 6), LimitRows; `solve(w)` warm-starts from the previous solve."""

    def __init__(self, W, W_pinv, weights, limits: LimitRows, tie_break=TIE_BREAK):
        D2 = np.asarray(weights, dtype=float) ** 2
        self.limits = limits
        self.hessian = W.T @ (D2[:, None] * W) + tie_break * np.eye(W.shape[1])
        self.gain = W.T * D2 + tie_break * W_pinv        # f = -gain @ w
        self._model = daqp.Model()
        self._rows = limits.A
        self._model.setup(self.hessian, np.zeros(W.shape[1]), limits.A, limits.upper.copy(),
                          limits.lower.copy(), np.zeros(len(limits.A), dtype=np.int32))
        self._model.settings = {'iter_limit': ITERATION_LIMIT, 'primal_tol': PRIMAL_TOLERANCE,
                                'eps_prox': 0.0}   # H is positive definite: no proximal term
        self._fresh_sense = np.zeros(len(limits.A), dtype=np.int32)
        self.last_iterations = 0   # DAQP iterations of the latest solve
        # The rows one-sided, G u <= h (a lower bound negated; public for an independent
        # solver of the same problem): one product gives every slack.
        upper, lower = np.isfinite(limits.upper), np.isfinite(limits.lower)
        self.G = np.vstack((limits.A[upper], -limits.A[lower]))
        self.h = np.concatenate((limits.upper[upper], -limits.lower[lower]))
        rotor = np.concatenate((limits.rotor[upper], limits.rotor[lower]))
        flag = np.concatenate((limits.flag[upper], limits.flag[lower]))
        # Per row, its flag in its rotor's place: the flags of a set of rows are an OR, here
        # a sum of distinct bits after the per-(rotor, flag) any().
        bits = [bit for bit, _ in FLAG_NAMES]
        self._membership = np.zeros((len(self.h), ROTOR_COUNT * len(bits)))
        self._membership[np.arange(len(self.h)), rotor * len(bits) + [
            bits.index(value) for value in flag]] = 1.0
        self._bit_values = np.array(bits * ROTOR_COUNT).reshape(ROTOR_COUNT, len(bits))

    def linear_term(self, wrench):
        return -(self.gain @ wrench)

    def solve(self, wrench):
        """QpSolution of the demand `wrench` (6,); after a failure the next solve starts cold."""
        self._model.update(f=self.linear_term(wrench))
        x, _, exitflag, info = self._model.solve()
        self.last_iterations = info['iterations']
        status = DAQP_STATUS.get(exitflag, f'exit flag {exitflag}')
        u = np.array(x, dtype=float)
        if exitflag in (1, 2):
            slack = self.slack(u)
            violation = _violation(slack)
            if violation <= FEASIBILITY_TOLERANCE:
                return QpSolution(u, status, int(info['iterations']), self._flags(slack))
            status = f'{status} but infeasible by {violation:.3g} N'
        self._model.update(sense=self._fresh_sense)
        return QpSolution(None, status, int(info['iterations']), None)

    def slack(self, u):
        """(m',) h - G u of the one-sided rows (N; negative where u breaks a constraint)."""
        return self.h - self.G @ u

    def violation(self, u):
        """Largest constraint violation of u (N; 0 when feasible, inf when u is not finite)."""
        return _violation(self.slack(u))

    def binding(self, u):
        """(4,) int flags of the constraints with less than BINDING_TOLERANCE slack at u."""
        return self._flags(self.slack(u))

    def _flags(self, slack):
        tight = (slack < BINDING_TOLERANCE) @ self._membership
        return ((tight.reshape(ROTOR_COUNT, -1) > 0) * self._bit_values).sum(axis=1)


def _violation(slack):
    worst = -float(np.min(slack))
    return max(0.0, worst) if math.isfinite(worst) else math.inf


def describe_flags(flags):
    """'rotor 1: alpha + thrust ceiling; rotor 3: beta' (or 'no limit binds') of (4,) flags."""
    parts = []
    for rotor, value in enumerate(flags, start=1):
        names = [name for bit, name in FLAG_NAMES if int(value) & bit]
        if names:
            parts.append(f'rotor {rotor}: {" + ".join(names)}')
    return '; '.join(parts) if parts else 'no limit binds'
