"""Is paper_6_3's rotor-out requirement (issue 21) physically achievable? Three rotors, the
reaction-torque ratio c = s_m / s_f of the truth swept over paper_6_3's range [0, 0.2] m
(s_m,u = 3.447e-6 (1 + sin t); nominal c = 0.1 m). Static analysis only (no simulation):

1. Per rotor out and per c: does a hold of hover (and of the manoeuvre's final attitude, roll
   15 / pitch 25 deg) exist within the limits with the true c in W (LP over the allocator's
   inner approximation, thrust floor 0: a rotor may be off)? Its margin: the least max thrust
   (tilt limit held) and the least max tilt (thrust ceiling held), and the torque authority:
   the largest torque the remaining rotors can add about +-x, +-y, +-z and +-the diagonal of
   the two rotors left on the diagonal through the CoM, while holding the force.
2. The allocator uses the nominal c: in its exact region the realized torque is
   tau_cmd + (c - c_nom) E W_nom^+ [F; tau_cmd] (E u = sum_i eps_i u_i): the torque map's gain
   (diagonal, eigenvalues, least eigenvalue of its symmetric part) at c = 0 and 0.2.
3. The least |E u| over the allocations of hover (analytic: m g / sqrt(1 + (2 c / d)^2)) against
   the pseudo-inverse's, and where E u goes when its diagonal component is removed.
4. The critical c below which no allocator (ours: inner approximation; any: the exact tilt box)
   can make torque of one sign about that diagonal, and when paper_6_3's truth is below it.

Why: with rotor k out, its opposite rotor j (same spin sign) is the only one off the diagonal
through the CoM, and E u = +-(F - 2 u_j), so the moment about that diagonal is
d u_j,z - 2 c (a . u_j) + c (a . F) (up to sign). u_j,z >= 0, so with F held it takes both signs
only if 2 c (a . u_j) can exceed d u_j,z within the tilt limits: c > d / (2 max(a . n / n_z)).
Measured 2026-12-22 (40 N / 60 deg): c_crit 0.0408 m (inner cone) / 0.0272 m (exact box);
paper_6_3's truth is below it 1.87 s / 1.51 s of every 2 pi s; the hover's authority about the
diagonal is 0 N m at c <= 0.025, 0.67 at 0.05, 4.32 at 0.1; no torque gain changes sign; the
least |E u| is 46.64 N against the pseudo-inverse's 47.56 N. A rotor that is off (|u| = 0) has no
tilt, so the least max tilt there counts only the rotors that carry thrust.

    .venv/bin/python bench/rotor_out_feasibility.py            # all, about 2 min
    .venv/bin/python bench/rotor_out_feasibility.py critical gain eu   # seconds
"""
import dataclasses
import math
import sys

import numpy as np
from scipy.optimize import linprog

from vr_uav_control.allocation_qp import FLOOR, limit_rows, without_rotors
from vr_uav_control.allocator import effectiveness_matrix
from vr_uav_control.kinematics import rotation_from_euler
from vr_uav_sim.uncertainty import paper_6_3_profile
from vr_uav_sim.vehicle import REACTION_SIGNS, ROTOR_COUNT, VehicleParams

VEHICLE = VehicleParams()
WEIGHT = VEHICLE.mass_kg * VEHICLE.gravity_mps2
C_NOM = VEHICLE.torque_coeff / VEHICLE.thrust_coeff
LIMITS = {'40 N / 60 deg': (40.0, math.radians(60.0)), '35 N / 45 deg': (35.0, math.radians(45.0))}
C_GRID = np.round(np.arange(0.0, 0.2001, 0.025), 3)
ATTITUDES = {'hover': (0.0, 0.0, 0.0), 'roll 15 / pitch 25': (15.0, 25.0, 0.0)}


def W_of(c, out, vehicle=VEHICLE):
    """W (6, 9) of the rotors other than `out` (0-based) for the reaction ratio c (m)."""
    W = effectiveness_matrix(dataclasses.replace(vehicle, torque_coeff=c * vehicle.thrust_coeff))
    return W[:, columns(out)]


def columns(out):
    return [3 * r + k for r in range(ROTOR_COUNT) if r != out for k in range(3)]


def E_of(out):
    """E (3, 9): E u = sum_i eps_i u_i over the remaining rotors."""
    return np.hstack([REACTION_SIGNS[r] * np.eye(3) for r in range(ROTOR_COUNT) if r != out])


def diagonal(out):
    """Unit axis through the two remaining rotors on the diagonal through the CoM, and the
    third (opposite the lost one, the same spin sign) rotor's index."""
    positions = VEHICLE.rotor_positions_body_m
    opposite = int(np.argmin(positions @ positions[out]))
    pair = [r for r in range(ROTOR_COUNT) if r not in (out, opposite)]
    axis = positions[pair[0]] - positions[pair[1]]
    return axis / np.linalg.norm(axis), opposite


def rows(out, thrust_max, tilt):
    """G u <= h of the inner approximation for the remaining rotors, floor 0 (rotor off ok)."""
    L = without_rotors(limit_rows(0.0, thrust_max, tilt), [out])
    lower = np.where(L.flag == FLOOR, 0.0, L.lower)
    up, low = np.isfinite(L.upper), np.isfinite(lower)
    return np.vstack((L.A[up], -L.A[low])), np.concatenate((L.upper[up], -lower[low]))


def lp(W, w, G, h, objective=None):
    """linprog over u (9): W u = w, G u <= h; min objective . u (0: feasibility)."""
    cost = np.zeros(W.shape[1]) if objective is None else objective
    return linprog(cost, A_ub=G, b_ub=h, A_eq=W, b_eq=w, bounds=[(None, None)] * W.shape[1],
                   method='highs')


def feasible(c, out, force, thrust_max, tilt):
    return lp(W_of(c, out), np.r_[force, 0.0, 0.0, 0.0], *rows(out, thrust_max, tilt)).status == 0


def bisect(ok, low, high, steps=18):
    """Least x in [low, high] with ok(x) (monotone), inf if ok(high) fails."""
    if not ok(high):
        return math.inf
    for _ in range(steps):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if ok(mid) else (mid, high)
    return high


def authority(c, out, force, thrust_max, tilt, vehicle=VEHICLE):
    """{name: largest torque (N m) addable along the direction with the force held and the
    other torque components (in the direction's frame) at 0}."""
    axis, _ = diagonal(out)
    G, h = rows(out, thrust_max, tilt)
    W = W_of(c, out, vehicle)
    result = {}
    for name, e in (('x', np.eye(3)[0]), ('y', np.eye(3)[1]), ('z', np.eye(3)[2]),
                    ('diag', axis)):
        basis = np.linalg.svd(e[None, :])[2]   # rows: e, then two axes orthogonal to e
        for sign in (1.0, -1.0):
            # variables [u (9), s]: W_F u = F, basis[1:] . tau = 0, e . tau = sign * s
            A = np.vstack((np.c_[W[:3], np.zeros(3)], np.c_[basis[1:] @ W[3:], np.zeros(2)],
                           np.r_[sign * (e @ W[3:]), -1.0][None, :]))
            b = np.r_[force, 0.0, 0.0, 0.0]
            res = linprog(np.r_[np.zeros(9), -1.0], A_ub=np.c_[G, np.zeros(len(h))], b_ub=h,
                          A_eq=A, b_eq=b, bounds=[(None, None)] * 9 + [(None, 50.0)],
                          method='highs')
            result[('+' if sign > 0 else '-') + name] = -res.fun if res.status == 0 else math.nan
    return result


def critical_c(out, tilt, exact):
    """c below which the torque about the diagonal has one sign only: the third rotor's
    moment d u_z is cancelled by 2 c (axis . u) at most, so c_crit = d / (2 max axis.u/u_z);
    max over the inner cone (ours) or over the exact tilt box |alpha|, |beta| <= tilt."""
    axis, _ = diagonal(out)
    angles = np.linspace(-tilt, tilt, 601)
    if exact:
        a, b = np.meshgrid(angles, angles)
        n = np.stack((np.sin(a) * np.cos(b), -np.sin(b), np.cos(a) * np.cos(b)), axis=-1)
        ratio = np.abs(n @ axis) / n[..., 2]
    else:   # |u_x|, |u_y| <= tan(tilt) u_z
        t = math.tan(tilt)
        ratio = np.array([abs(axis[0]) * t + abs(axis[1]) * t])
    return VEHICLE.arm_length_m / (2.0 * float(ratio.max()))


def below_windows(c_crit, duration_s=12.0, dt=1e-3):
    """Intervals of t in [0, duration] where paper_6_3's truth has s_m / s_f < c_crit."""
    profile = paper_6_3_profile()
    t = np.arange(0.0, duration_s, dt)
    c = np.array([profile.torque_coeff.at(s) / profile.thrust_coeff.at(s) for s in t])
    below = c < c_crit
    edges = np.flatnonzero(np.diff(below.astype(int))) + 1
    bounds = np.r_[0, edges, len(t)]
    return [(t[i], t[j - 1]) for i, j in zip(bounds[:-1], bounds[1:], strict=True) if below[i]]


def section_critical():
    print('\n# 4. critical c (one-signed torque about the remaining diagonal below it)')
    for label, (_, tilt) in LIMITS.items():
        for exact in (False, True):
            c_crit = critical_c(0, tilt, exact)
            windows = ', '.join(f'{a:.2f}-{b:.2f} s' for a, b in below_windows(c_crit))
            print(f'{label}, {"exact tilt box (any allocator)" if exact else "inner cone (ours)"}'
                  f': c_crit = {c_crit:.4f} m = {c_crit / C_NOM:.3f} c_nom (swing amplitude '
                  f'{1 - c_crit / C_NOM:.2f} reaches it); paper_6_3 truth below it at {windows}')
    for height in (0.0, 0.05):
        vehicle = dataclasses.replace(VEHICLE, rotor_height_m=height)
        auth = authority(0.0, 0, np.array([0.0, 0.0, WEIGHT]), 40.0, math.radians(60.0),
                         vehicle)
        print(f'rotor plane {height:.2f} m above the CoM (all four at one height: their lateral '
              f'forces sum to the held F), c = 0, rotor 1 out, hover, 40 N / 60 deg: torque '
              f'authority -diag {auth["-diag"]:.2f} N m, +diag {auth["+diag"]:.2f} N m')


def section_holds():
    print('\n# 1. holds with the true c in W (LP, inner approximation, floor 0)')
    for att_name, euler in ATTITUDES.items():
        force = rotation_from_euler(np.radians(euler)).T @ np.array([0.0, 0.0, WEIGHT])
        for out in range(ROTOR_COUNT):
            for label, (thrust_max, tilt) in LIMITS.items():
                print(f'{att_name}, rotor {out + 1} out, {label}:')
                for c in C_GRID:
                    exists = feasible(c, out, force, thrust_max, tilt)
                    min_thrust = bisect(lambda x, k=(c, out, force), t=tilt: feasible(*k, x, t),
                                        0.0, 120.0)
                    min_tilt = bisect(lambda x, k=(c, out, force, thrust_max): feasible(*k, x),
                                      0.0, math.radians(85.0))
                    auth = authority(c, out, force, thrust_max, tilt) if exists else {}
                    weakest = min(auth, key=auth.get) if auth else '-'
                    auth_text = (' '.join(f'{k} {v:.2f}' for k, v in auth.items())
                                 if auth else '-')
                    print(f'  c {c:.3f}: hold {"exists" if exists else "NONE"}; least max '
                          f'thrust {min_thrust:.1f} N (tilt held); least max tilt '
                          f'{math.degrees(min_tilt):.1f} deg (thrust held); torque authority '
                          f'N m [{auth_text}], weakest {weakest}', flush=True)
            if att_name == 'hover' and out > 0:
                print('  (rotors 3, 4 mirror rotors 1, 2 at hover)')
                break


def section_gain():
    print('\n# 2. realized/commanded torque map with the nominal-c pseudo-inverse (exact region)')
    hover = np.array([0.0, 0.0, WEIGHT, 0.0, 0.0, 0.0])
    for out in range(ROTOR_COUNT):
        pinv = np.linalg.pinv(W_of(C_NOM, out))
        M = E_of(out) @ pinv[:, 3:]
        axis, _ = diagonal(out)
        parts = []
        for c in (0.0, 0.2):
            gain = np.eye(3) + (c - C_NOM) * M
            sym = np.linalg.eigvalsh(0.5 * (gain + gain.T)).min()
            parts.append(f'c {c:.1f}: diag {np.round(np.diag(gain), 3).tolist()}, diagonal-axis '
                         f'{axis @ gain @ axis:.3f}, eig {np.round(np.linalg.eigvals(gain), 3)}, '
                         f'least sym eig {sym:.3f}')
        flip = [-1.0 / lam.real for lam in np.linalg.eigvals(M)]
        print(f'rotor {out + 1} out: E W+_tau eig {np.round(np.linalg.eigvals(M), 3)} 1/m; '
              f'offset E u_hover {np.round(E_of(out) @ pinv @ hover, 2).tolist()} N; '
              + '; '.join(parts) + f'; a gain reaches 0 only at c - c_nom = '
              f'{np.round(flip, 3).tolist()} m')
    print('\n# 2b. the nominal-c allocator with perfect integral action: u = W_nom^+ v, '
          'W_true u = hover (unique); its max tilt / thrust vs the true c, and the least true c '
          'whose u is inside the limits')
    for out in (0, 1):
        pinv = np.linalg.pinv(W_of(C_NOM, out))
        for label, (thrust_max, tilt) in LIMITS.items():
            G, h = rows(out, thrust_max, tilt)

            def inside(c, pinv=pinv, G=G, h=h, out=out):
                u = pinv @ np.linalg.solve(W_of(c, out) @ pinv, hover)
                return bool(np.all(G @ u <= h + 1e-9)), u
            cells = []
            for c in C_GRID:
                ok, u = inside(c)
                vectors = u.reshape(3, 3)
                thrust = np.linalg.norm(vectors, axis=1)
                tilt_deg = np.degrees(np.max(np.abs(np.arctan2(vectors[:, :2], vectors[:, 2:]))))
                cells.append(f'{c:.3f}: {thrust.max():.1f} N / {tilt_deg:.1f} deg'
                             f'{"" if ok else " (out)"}')
            least = bisect(lambda c: inside(c)[0], 0.0, C_NOM)
            print(f'rotor {out + 1} out, {label}: least c {least:.4f} m; ' + ', '.join(cells))


def section_min_eu():
    hover = np.array([0.0, 0.0, WEIGHT, 0.0, 0.0, 0.0])
    print('\n# 3. least |E u| over the hover allocations (nominal c, unlimited)')
    for out in range(ROTOR_COUNT):
        W = W_of(C_NOM, out)
        E = E_of(out)
        u0 = np.linalg.pinv(W) @ hover
        null = np.linalg.svd(W)[2][6:].T
        u_min = u0 + null @ np.linalg.lstsq(E @ null, -E @ u0, rcond=None)[0]
        axis, opposite = diagonal(out)
        # the allocation with no diagonal component of E u: the opposite rotor off
        row = axis @ E @ null
        u_diag = u0 - null @ row * (axis @ E @ u0) / (row @ row)
        kept = [r for r in range(ROTOR_COUNT) if r != out]
        opposite_u = np.linalg.norm(u_diag.reshape(3, 3)[kept.index(opposite)])
        print(f'rotor {out + 1} out: pinv |E u| {np.linalg.norm(E @ u0):.2f} N '
              f'{np.round(E @ u0, 2)}'
              f'; least {np.linalg.norm(E @ u_min):.2f} N {np.round(E @ u_min, 2)} '
              f'({100 * (1 - np.linalg.norm(E @ u_min) / np.linalg.norm(E @ u0)):.1f} % less; '
              f'analytic m g / sqrt(1 + (2 c / d)^2) = '
              f'{WEIGHT / math.hypot(1.0, 2 * C_NOM / VEHICLE.arm_length_m):.2f} N); '
              f'with axis . E u = 0: E u {np.round(E @ u_diag, 2)} N, rotor {opposite + 1} '
              f'|u| {opposite_u:.2f} N (off)')


SECTIONS = {'critical': section_critical, 'holds': section_holds, 'gain': section_gain,
            'eu': section_min_eu}


def main(argv):
    print(f'nominal c = s_m / s_f = {C_NOM:.3f} m, d = {VEHICLE.arm_length_m} m, m g = '
          f'{WEIGHT:.2f} N; paper_6_3 truth c in [0, {2 * C_NOM:.3f}] m')
    for name in argv or SECTIONS:
        SECTIONS[name]()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
