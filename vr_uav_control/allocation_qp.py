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
# N: the least thrust of a rotor that is flown, on every path (QP, fallback clip, QUAV): a
# rotor with no thrust has no direction, and exactly 0 N marks a rotor the allocator flies
# without (vr_uav_control.mission reads the failed set from actuator_cmd's zeros).
THRUST_FLOOR_N = 1e-3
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
    """The LimitRows of the limits (N, N, rad); the floor is at least THRUST_FLOOR_N (a rotor
    with no thrust has no direction); grid: the ceiling's normals per tilt axis."""
    tilt = min(tilt_max_rad, TILT_CAP_RAD)
    tan_tilt = math.tan(tilt)
    t_min = max(thrust_min_n, THRUST_FLOOR_N)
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

    def __init__(self, W, W_pinv, weights, limits: LimitRows, tie_break=TIE_BREAK,
                 rate_rows=False):
        D2 = np.asarray(weights, dtype=float) ** 2
        self.limits = limits
        self.hessian = W.T @ (D2[:, None] * W) + tie_break * np.eye(W.shape[1])
        self.gain = W.T * D2 + tie_break * W_pinv        # f = -gain @ w
        self._model = daqp.Model()
        # With rate_rows: RATE_ROWS rows per rotor after the limits' rows (A_rate u <= b_rate,
        # set per solve by `set_rate_box`; +inf = inactive), the tilt box of `rate_box_rows`.
        count = RATE_ROWS * ROTOR_COUNT if rate_rows else 0
        self.rate_A = np.zeros((count, W.shape[1]))
        self.rate_upper = np.full(count, RATE_INACTIVE)
        self.rate_rotor = np.repeat(np.arange(ROTOR_COUNT), RATE_ROWS)[:count]
        self._rows = np.vstack((limits.A, self.rate_A))
        self._upper = np.concatenate((limits.upper, self.rate_upper))
        self._lower = np.concatenate((limits.lower, np.full(count, -math.inf)))
        self._model.setup(self.hessian, np.zeros(W.shape[1]), self._rows, self._upper.copy(),
                          self._lower.copy(), np.zeros(len(self._rows), dtype=np.int32))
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

    def set_rate_box(self, A_rate, upper):
        """The rate rows of the next solves: A_rate (RATE_ROWS * 4, 12), upper (RATE_ROWS * 4,)
        (RATE_INACTIVE: no box, e.g. the first tick). The DAQP model's A and bounds are updated in
        place; its working set (the warm start) is kept."""
        A_rate = np.asarray(A_rate, dtype=float)
        upper = np.asarray(upper, dtype=float)
        self.rate_A, self.rate_upper = A_rate, upper   # pushed to DAQP by the next solve

    def _push_rate_box(self):
        base = len(self.limits.A)
        if len(self.rate_upper) and not (np.array_equal(self._rows[base:], self.rate_A) and
                                         np.array_equal(self._upper[base:], self.rate_upper)):
            self._rows[base:] = self.rate_A
            self._upper[base:] = self.rate_upper
            self._model.update(A=self._rows, bupper=self._upper, blower=self._lower)

    def rate_slack(self, u):
        """(RATE_ROWS * 4,) b_rate - A_rate u of the rate rows (~RATE_INACTIVE where inactive)."""
        return self.rate_upper - self.rate_A @ u

    def linear_term(self, wrench):
        return -(self.gain @ wrench)

    def solve(self, wrench):
        """QpSolution of the demand `wrench` (6,); after a failure the next solve starts cold."""
        self._push_rate_box()
        self._model.update(f=self.linear_term(wrench))
        x, _, exitflag, info = self._model.solve()
        self.last_iterations = info['iterations']
        status = DAQP_STATUS.get(exitflag, f'exit flag {exitflag}')
        u = np.array(x, dtype=float)
        if exitflag in (1, 2):
            slack = self.slack(u)
            rate_slack = self.rate_slack(u)
            violation = max(_violation(slack), _violation(rate_slack))
            if violation <= FEASIBILITY_TOLERANCE:
                return QpSolution(u, status, int(info['iterations']),
                                  self._flags(slack, rate_slack))
            status = f'{status} but infeasible by {violation:.3g} N'
        self._model.update(sense=self._fresh_sense)
        return QpSolution(None, status, int(info['iterations']), None)

    def slack(self, u):
        """(m',) h - G u of the one-sided rows (N; negative where u breaks a constraint)."""
        return self.h - self.G @ u

    def violation(self, u):
        """Largest constraint violation of u, the rate rows included (N; 0 when feasible, inf
        when u is not finite)."""
        return max(_violation(self.slack(u)), _violation(self.rate_slack(u)))

    def binding(self, u):
        """(4,) int flags of the constraints with less than BINDING_TOLERANCE slack at u."""
        return self._flags(self.slack(u), self.rate_slack(u))

    def constraints(self):
        """(G, h) of every one-sided row in force, the active rate rows included (G u <= h)."""
        active = self.rate_upper < RATE_INACTIVE
        return (np.vstack((self.G, self.rate_A[active])),
                np.concatenate((self.h, self.rate_upper[active])))

    def _flags(self, slack, rate_slack=None):
        tight = (slack < BINDING_TOLERANCE) @ self._membership
        flags = ((tight.reshape(ROTOR_COUNT, -1) > 0) * self._bit_values).sum(axis=1)
        if rate_slack is not None and len(rate_slack):
            rate = np.zeros(ROTOR_COUNT, dtype=bool)
            rate[self.rate_rotor[rate_slack < BINDING_TOLERANCE]] = True
            flags = flags + RATE * rate
        return flags


def _violation(slack):
    if not len(slack):
        return 0.0
    worst = -float(np.min(slack))
    return max(0.0, worst) if math.isfinite(worst) else math.inf


RATE_ROWS = 4   # per rotor: alpha <= hi, alpha >= lo, beta <= hi, beta >= lo
# N: the bound of an inactive rate row (a finite stand-in for +inf: DAQP 0.11 answers NaN with
# exit flag 1 after an update that puts +inf in a general row's bound; |u| <= T_max << this)
RATE_INACTIVE = 1e9


def tilt_box(prev_alpha, prev_beta, step_rad, tilt_max_rad):
    """((4,) lo, (4,) hi) of alpha and of beta: [prev - step, prev + step] intersected with
    the tilt limits (rad)."""
    prev_alpha, prev_beta = np.asarray(prev_alpha, float), np.asarray(prev_beta, float)
    return ((np.maximum(prev_alpha - step_rad, -tilt_max_rad),
             np.minimum(prev_alpha + step_rad, tilt_max_rad)),
            (np.maximum(prev_beta - step_rad, -tilt_max_rad),
             np.minimum(prev_beta + step_rad, tilt_max_rad)))


def rate_box_rows(prev_alpha, prev_beta, step_rad, tilt_max_rad, toward_alpha=None):
    """(A_rate (16, 12), upper (16,)) of the servo rate box around the previous commanded
    tilts (rad, (4,) each): per rotor RATE_ROWS rows A_rate u <= 0 that imply
    alpha in [lo, hi] and beta in [lo, hi] of `tilt_box`; a side the tilt limit already bounds
    (the box reaches the limit) is left to the limit's own row (RATE_INACTIVE).

    alpha (exact): with u_z > 0, lo <= alpha <= hi is tan(lo) u_z <= u_x <= tan(hi) u_z.
    beta (inner): with n = [sin a cos b, -sin b, cos a cos b] (Eq. 6), v = (u_x, u_z) has
    |v| = T cos b and -u_y = T sin b, so beta <= b_hi is -u_y <= tan(b_hi) |v| and
    beta >= b_lo is u_y + tan(b_lo) |v| <= 0. |v| is replaced by a linear bound on the side
    that keeps the row safe: |v| >= n_0 . v with n_0 = (sin a_0, cos a_0) for any a_0 (exact
    at alpha = a_0; a_0 = `toward_alpha`, the pseudo-inverse answer's alpha, clipped into the
    alpha box, else the previous alpha), and |v| <= n_c . v / cos(w) for alpha in the box
    [a_c - w, a_c + w] (where tan(b) has the other sign). The loss: tan(b) may reach
    tan(b_hi) cos(alpha - a_0) (cos(alpha - a_0) >= cos(2 step): at most 0.09 % of tan(b) at
    300 deg/s, 4 ms; 0 where alpha ends at a_0, e.g. a demand beyond the box) or
    tan(b_hi) cos(alpha - a_c) / cos(w) on the other side (at most 1 - cos(step), 0.02 %)."""
    tilt = min(tilt_max_rad, TILT_CAP_RAD)
    (a_lo, a_hi), (b_lo, b_hi) = tilt_box(prev_alpha, prev_beta, step_rad, tilt)
    A = np.zeros((RATE_ROWS * ROTOR_COUNT, 3 * ROTOR_COUNT))
    upper = np.zeros(RATE_ROWS * ROTOR_COUNT)
    for rotor in range(ROTOR_COUNT):
        r, c = RATE_ROWS * rotor, 3 * rotor
        a_p = float(prev_alpha[rotor] if toward_alpha is None else
                    min(max(toward_alpha[rotor], a_lo[rotor]), a_hi[rotor]))
        center, half = 0.5 * (a_lo[rotor] + a_hi[rotor]), 0.5 * (a_hi[rotor] - a_lo[rotor])
        tangent = (math.sin(a_p), math.cos(a_p))
        outer = (math.sin(center) / math.cos(half), math.cos(center) / math.cos(half))
        A[r, c:c + 3] = (1.0, 0.0, -math.tan(a_hi[rotor]))       # alpha <= hi
        A[r + 1, c:c + 3] = (-1.0, 0.0, math.tan(a_lo[rotor]))   # alpha >= lo
        t = math.tan(b_hi[rotor])                                # beta <= hi
        sx, sz = tangent if t >= 0.0 else outer
        A[r + 2, c:c + 3] = (-t * sx, -1.0, -t * sz)
        t = math.tan(b_lo[rotor])                                # beta >= lo
        sx, sz = tangent if t <= 0.0 else outer
        A[r + 3, c:c + 3] = (t * sx, 1.0, t * sz)
        upper[r:r + 4] = [RATE_INACTIVE if a_hi[rotor] >= tilt else 0.0,
                          RATE_INACTIVE if a_lo[rotor] <= -tilt else 0.0,
                          RATE_INACTIVE if b_hi[rotor] >= tilt else 0.0,
                          RATE_INACTIVE if b_lo[rotor] <= -tilt else 0.0]
    return A, upper


def describe_flags(flags):
    """'rotor 1: alpha + thrust ceiling; rotor 3: beta' (or 'no limit binds') of (4,) flags."""
    parts = []
    for rotor, value in enumerate(flags, start=1):
        names = [name for bit, name in FLAG_NAMES if int(value) & bit]
        if names:
            parts.append(f'rotor {rotor}: {" + ".join(names)}')
    return '; '.join(parts) if parts else 'no limit binds'
