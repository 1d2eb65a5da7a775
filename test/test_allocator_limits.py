"""Allocation at and across the limits: continuous, optimal (KKT),
within the limits, and a failed solve gives the safe answer and is counted."""
import math

import numpy as np
import pytest
from scipy import optimize

from vr_uav_control import allocation_qp
from vr_uav_control.allocation_qp import ALPHA, BETA, CEILING, FLOOR, describe_flags
from vr_uav_control.allocator import Allocator
from vr_uav_control.errors import ControlError
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.vehicle import VehicleParams

VEHICLE = VehicleParams()
WEIGHT = VEHICLE.mass_kg * VEHICLE.gravity_mps2
LIMITS = ActuatorParams(thrust_min_n=0.5, thrust_max_n=40.0, tilt_max_rad=math.radians(60.0))
REALISTIC = ActuatorParams(thrust_min_n=0.5, thrust_max_n=35.0,
                           tilt_max_rad=math.radians(45.0))


def _wrench(force, torque=(0.0, 0.0, 0.0)):
    return np.concatenate((np.asarray(force, dtype=float), np.asarray(torque, dtype=float)))


def _lateral(angle_deg, axis):
    """A body force asking every rotor for a tilt of angle_deg (alpha: x, beta: -y)."""
    lateral = WEIGHT * math.tan(math.radians(angle_deg))
    return _wrench((lateral, 0.0, WEIGHT) if axis == 'alpha' else (0.0, -lateral, WEIGHT))


SWEEPS = {
    'beta': [_lateral(b, 'beta') for b in np.arange(55.0, 65.0, 0.02)],
    'alpha': [_lateral(a, 'alpha') for a in np.arange(55.0, 65.0, 0.02)],
    'thrust_ceiling': [_wrench((0.0, 0.0, fz)) for fz in np.arange(140.0, 170.0, 0.05)],
    'thrust_floor': [_wrench((0.0, 0.0, fz)) for fz in np.arange(4.0, 0.5, -0.01)],
    'roll_torque': [_wrench((0, 0, WEIGHT), (t, 0, 0)) for t in np.arange(4.0, 14.0, 0.02)],
    'pitch_torque': [_wrench((0, 0, WEIGHT), (0, t, 0)) for t in np.arange(4.0, 14.0, 0.02)],
    'yaw_torque': [_wrench((0, 0, WEIGHT), (0, 0, t)) for t in np.arange(0.0, 40.0, 0.05)],
    'diagonal_with_yaw': [_wrench((f, f, WEIGHT), (0, 0, 5.0))
                          for f in np.arange(30.0, 120.0, 0.05)],
}


@pytest.mark.parametrize('name', sorted(SWEEPS))
def test_sweeping_through_a_limit_nothing_jumps(name):
    """Consecutive demands |dw| apart: every tilt of a rotor carrying > 1 N moves by at most
    0.5 rad per unit of |dw| (N, N m) and the refused part by at most 5 |dw| (the old SLSQP
    answer jumped 40 deg and 57 N in one 0.2 deg step)."""
    allocator = Allocator(VEHICLE, LIMITS)
    wrenches = np.array(SWEEPS[name])
    results = [allocator.allocate(w[:3], w[3:]) for w in wrenches]
    saturated = np.array([r.saturated for r in results])
    assert 0.2 < saturated.mean() < 1.0, 'the sweep must cross the limit'
    assert allocator.fallbacks == 0
    step = np.linalg.norm(np.diff(wrenches, axis=0), axis=1)
    thrust = np.array([r.thrust_n for r in results])
    tilts = np.array([np.concatenate((r.alpha_rad, r.beta_rad)) for r in results])
    carrying = np.tile(np.minimum(thrust[1:], thrust[:-1]) > 1.0, 2)
    tilt_change = np.where(carrying, np.abs(np.diff(tilts, axis=0)), 0.0).max(axis=1)
    refused = np.array([r.unallocated for r in results])
    refused_change = np.linalg.norm(np.diff(refused, axis=0), axis=1)
    assert np.max(tilt_change / step) <= 0.5
    assert np.max(refused_change / step) <= 5.0


@pytest.mark.parametrize('limits, past_deg', [(LIMITS, 60.1), (LIMITS, 61.0),
                                              (REALISTIC, 45.1)])
def test_beta_just_past_its_limit_is_allocated_at_the_limit(limits, past_deg):
    allocation = Allocator(VEHICLE, limits).allocate(*np.split(_lateral(past_deg, 'beta'), 2))
    limit_deg = math.degrees(limits.tilt_max_rad)
    np.testing.assert_allclose(np.degrees(np.abs(allocation.beta_rad)), limit_deg, atol=0.5)
    assert np.all(np.abs(allocation.beta_rad) <= limits.tilt_max_rad)
    assert np.all(allocation.binding & BETA)
    assert allocation.saturated


def test_at_the_boundary_the_qp_answer_is_the_pseudo_inverse_one():
    """Just inside the envelope the answer is W^+ w exactly; the QP on the same demand (the
    limited solve forced) gives it to 1e-9: the two branches meet."""
    allocator = Allocator(VEHICLE, LIMITS)
    wrench = _lateral(59.999, 'beta')
    exact = allocator.allocate(wrench[:3], wrench[3:])
    assert exact.status == 'exact'
    limited = allocator.allocate_limited(wrench, allocator.W_pinv @ wrench)
    assert limited.status == 'optimal'
    for name in ('thrust_n', 'alpha_rad', 'beta_rad', 'unallocated'):
        np.testing.assert_allclose(getattr(limited, name), getattr(exact, name), atol=1e-9)


def _saturated_demands(count, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (count, 6)) * [80, 80, 90, 12, 12, 12] + [0, 0, WEIGHT,
                                                                            0, 0, 0]


def _kkt_residual(qp, wrench, u):
    """|H u + f + G_a^T lambda| with lambda >= 0 the best multipliers (NNLS) of the rows
    active at u (slack < 1e-7 N): 0 at the QP's minimizer (KKT: stationarity, dual
    feasibility; complementarity holds by construction, primal feasibility is checked)."""
    active = np.flatnonzero(qp.slack(u) < 1e-7)
    gradient = qp.hessian @ u + qp.linear_term(wrench)
    if len(active) == 0:
        return float(np.linalg.norm(gradient))
    _, residual = optimize.nnls(qp.G[active].T, -gradient)
    return residual


@pytest.mark.parametrize('limits', [LIMITS, REALISTIC])
def test_random_saturated_demands_match_an_independent_solver(limits):
    """300 random demands: the QP answer satisfies the KKT conditions (a residual below 1e-9,
    i.e. within 1e-9 / TIE_BREAK = 1e-5 N of the minimizer along the flattest direction), the
    actuator values respect every limit, and produced + unallocated = commanded to 1e-9."""
    allocator = Allocator(VEHICLE, limits)
    saturated = 0
    for wrench in _saturated_demands(300, 7):
        allocation = allocator.allocate(wrench[:3], wrench[3:])
        assert np.all(allocation.thrust_n >= limits.thrust_min_n)
        assert np.all(allocation.thrust_n <= limits.thrust_max_n)
        assert np.all(np.abs(allocation.alpha_rad) <= limits.tilt_max_rad)
        assert np.all(np.abs(allocation.beta_rad) <= limits.tilt_max_rad)
        produced = allocator.forward(allocation.thrust_n, allocation.alpha_rad,
                                     allocation.beta_rad)
        np.testing.assert_allclose(produced + allocation.unallocated, wrench, atol=1e-9)
        if allocation.status == 'exact':
            continue
        saturated += 1
        assert allocation.status == 'optimal'
        u = allocator.qp.solve(wrench).u
        assert allocator.qp.violation(u) <= 1e-9
        assert _kkt_residual(allocator.qp, wrench, u) <= 1e-9
    assert saturated >= 250
    assert allocator.fallbacks == 0


def test_the_warm_start_does_not_change_the_answer():
    """The same demands in another order (another working set to start from): equal to 1e-9."""
    demands = _saturated_demands(100, 3)
    forward = Allocator(VEHICLE, LIMITS)
    backward = Allocator(VEHICLE, LIMITS)
    ours = [forward.allocate(w[:3], w[3:]) for w in demands]
    theirs = [backward.allocate(w[:3], w[3:]) for w in demands[::-1]][::-1]
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_allclose(a.thrust_n, b.thrust_n, atol=1e-9)
        np.testing.assert_allclose(a.alpha_rad, b.alpha_rad, atol=1e-9)
        np.testing.assert_allclose(a.beta_rad, b.beta_rad, atol=1e-9)


def test_the_binding_limits_per_rotor():
    allocator = Allocator(VEHICLE, LIMITS)
    ceiling = allocator.allocate(np.array([0.0, 0.0, 170.0]), np.zeros(3))
    assert np.all(ceiling.binding == CEILING)
    floor = allocator.allocate(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    assert np.all(floor.binding == FLOOR)
    alpha = allocator.allocate(*np.split(_lateral(62.0, 'alpha'), 2))
    assert np.all(alpha.binding & ALPHA)
    assert describe_flags(floor.binding) == ('rotor 1: thrust floor; rotor 2: thrust floor; '
                                             'rotor 3: thrust floor; rotor 4: thrust floor')
    exact = allocator.allocate(np.array([0.0, 0.0, WEIGHT]), np.zeros(3))
    assert describe_flags(exact.binding) == 'no limit binds'


def test_the_stated_loss_of_the_thrust_ceiling_polyhedron():
    """Thrust straight up reaches T_max cos(delta) and no allowed direction exceeds T_max."""
    allocator = Allocator(VEHICLE, LIMITS)
    rows = allocator.limit_rows
    assert 5.0 < rows.ceiling_loss_deg < 12.0
    up = allocator.allocate(np.array([0.0, 0.0, 200.0]), np.zeros(3))
    assert np.all(up.thrust_n <= LIMITS.thrust_max_n)
    assert np.all(up.thrust_n >= rows.ceiling_n - 1e-6)


class FailingModel:
    """A DAQP model whose every solve stops at its iteration limit."""

    def __init__(self, model):
        self._model = model

    def update(self, **data):
        return self._model.update(**data)

    def solve(self):
        x, fval, _, info = self._model.solve()
        return x, fval, -4, info


def test_a_failed_solve_gives_the_safe_answer_and_is_counted(monkeypatch):
    allocator = Allocator(VEHICLE, LIMITS)
    monkeypatch.setattr(allocator.qp, '_model', FailingModel(allocator.qp._model))
    wrench = _lateral(70.0, 'alpha')
    allocation = allocator.allocate(wrench[:3], wrench[3:])
    assert allocation.status == 'fallback: iteration limit'
    assert allocator.fallbacks == 1 and allocator.last_status == allocation.status
    # The safe answer: W^+ w clipped into the limits (alpha 70 deg -> 60 deg, thrust kept).
    np.testing.assert_allclose(np.degrees(allocation.alpha_rad), 60.0, atol=1e-9)
    assert np.all(allocation.thrust_n <= LIMITS.thrust_max_n)
    produced = allocator.forward(allocation.thrust_n, allocation.alpha_rad, allocation.beta_rad)
    np.testing.assert_allclose(produced + allocation.unallocated, wrench, atol=1e-9)
    allocator.allocate(wrench[:3], wrench[3:])
    assert allocator.fallbacks == 2
    monkeypatch.undo()
    assert allocator.allocate(wrench[:3], wrench[3:]).status == 'optimal'
    assert allocator.fallbacks == 2


def test_a_solve_breaking_a_constraint_is_a_failure(monkeypatch):
    allocator = Allocator(VEHICLE, LIMITS)
    wrench = _lateral(70.0, 'alpha')
    monkeypatch.setattr(allocation_qp, 'FEASIBILITY_TOLERANCE', -1.0)
    allocation = allocator.allocate(wrench[:3], wrench[3:])
    assert allocation.status.startswith('fallback: optimal but infeasible by')
    assert allocator.fallbacks == 1


def test_a_floor_above_the_modelled_ceiling_is_refused():
    limits = ActuatorParams(thrust_min_n=39.5, thrust_max_n=40.0, tilt_max_rad=1.0)
    with pytest.raises(ControlError, match=r'actuators.thrust_min_n must stay below the '
                       r'modelled thrust ceiling T_max cos\(delta\) = 39\.\d+ N '
                       r'\(got 39.5 N\)'):
        Allocator(VEHICLE, limits)


# The servo rate box (paper_6_3_realistic: 300 deg/s at 250 Hz).
RATE = math.radians(300.0)
DT = 0.004
STEP = RATE * DT
REALISTIC_RATE = ActuatorParams(thrust_min_n=0.5, thrust_max_n=35.0,
                                tilt_max_rad=math.radians(45.0), tilt_rate_limit_radps=RATE)


def _tilts(allocation):
    return np.concatenate((allocation.alpha_rad, allocation.beta_rad))


def test_a_far_demand_moves_each_tilt_by_at_most_rate_dt_and_the_rate_flag_binds():
    """From hover, a demand asking 30-40 deg tilts: every call moves each tilt by at most
    r dt (1.2 deg), the first calls by the whole box (alpha exactly, beta within the stated
    0.1 % loss), with the RATE flag on every rotor; the tilts arrive at the demand's answer
    (exact) after the servo could have moved there."""
    allocator = Allocator(VEHICLE, REALISTIC_RATE, control_dt_s=DT)
    previous = _tilts(allocator.allocate(np.array([0.0, 0.0, WEIGHT]), np.zeros(3)))
    far = np.array([0.6 * WEIGHT, -0.5 * WEIGHT, WEIGHT])
    moved = []
    for call in range(60):
        allocation = allocator.allocate(far, np.zeros(3))
        tilts = _tilts(allocation)
        assert np.max(np.abs(tilts - previous)) <= STEP + 1e-12
        moved.append(np.abs(tilts - previous))
        if call < 10:
            assert allocation.status == 'optimal'
            assert np.all(allocation.binding & allocation_qp.RATE)
            np.testing.assert_allclose(moved[-1][:4], STEP, rtol=1e-9)
            assert np.all(moved[-1][4:] >= 0.998 * STEP)
        produced = allocator.forward(allocation.thrust_n, allocation.alpha_rad,
                                     allocation.beta_rad)
        np.testing.assert_allclose(produced + allocation.unallocated, _wrench(far), atol=1e-9)
        previous = tilts
    assert allocation.status == 'exact' and not allocation.saturated
    free = Allocator(VEHICLE, REALISTIC).allocate(far, np.zeros(3))
    np.testing.assert_allclose(_tilts(allocation), _tilts(free), atol=1e-12)
    assert allocator.fallbacks == 0


def test_sweeping_through_the_rate_limit_nothing_jumps():
    """A lateral demand ramped from slow to 3 x faster than the servo (the hover-tilt rate
    crosses r): the tilts stay within r dt of each other per call and change continuously
    with the ramp (no step larger than r dt, no flip of sign), the RATE flag binding only
    once the ramp outruns the servo."""
    allocator = Allocator(VEHICLE, REALISTIC_RATE, control_dt_s=DT)
    angle, previous, rates, bound = math.radians(-38.0), None, [], []
    for k in range(51):
        rate = RATE * 2.5 * k / 50         # the ramp's own tilt rate, rad/s
        angle += rate * DT                 # -38 deg .. +37.5 deg
        wrench = _wrench((WEIGHT * math.tan(angle), 0.0, WEIGHT))
        allocation = allocator.allocate(wrench[:3], wrench[3:])
        tilts = _tilts(allocation)
        if previous is not None:
            assert np.max(np.abs(tilts - previous)) <= STEP + 1e-12
            rates.append(rate)
            bound.append(bool(np.any(allocation.binding & allocation_qp.RATE)))
        previous = tilts
    rates, bound = np.array(rates), np.array(bound)
    assert not bound[rates < 0.95 * RATE].any()
    assert bound[rates > 1.05 * RATE].all()
    assert allocator.fallbacks == 0


def test_without_a_rate_limit_or_a_period_nothing_changes():
    """inf rate (the paper's scenarios) or no period: bit for bit the allocator without a box."""
    demands = _saturated_demands(80, 11)
    reference = Allocator(VEHICLE, REALISTIC)
    others = [Allocator(VEHICLE, REALISTIC, control_dt_s=DT),
              Allocator(VEHICLE, REALISTIC_RATE)]
    for allocator in others:
        assert allocator.tilt_step_rad is None
    for wrench in demands:
        ours = reference.allocate(wrench[:3], wrench[3:])
        for allocator in others:
            theirs = allocator.allocate(wrench[:3], wrench[3:])
            for name in ('thrust_n', 'alpha_rad', 'beta_rad', 'unallocated', 'binding'):
                assert np.array_equal(getattr(ours, name), getattr(theirs, name))


def _kkt_residual_all(qp, wrench, u):
    G, h = qp.constraints()
    active = np.flatnonzero(h - G @ u < 1e-7)
    gradient = qp.hessian @ u + qp.linear_term(wrench)
    if len(active) == 0:
        return float(np.linalg.norm(gradient))
    return optimize.nnls(G[active].T, -gradient)[1]


def test_kkt_holds_with_the_rate_box_and_the_box_is_kept():
    """Random demands in sequence (each one's box around the previous answer): KKT of the QP
    with the box rows, each tilt within r dt of the previous one and within the limits."""
    allocator = Allocator(VEHICLE, REALISTIC_RATE, control_dt_s=DT)
    previous, boxed = None, 0
    tilt_max = REALISTIC_RATE.tilt_max_rad
    for wrench in _saturated_demands(200, 5) * 0.3 + _wrench((0, 0, 0.7 * WEIGHT)):
        allocation = allocator.allocate(wrench[:3], wrench[3:])
        tilts = _tilts(allocation)
        assert np.all(np.abs(tilts) <= tilt_max)
        assert np.all(allocation.thrust_n <= REALISTIC_RATE.thrust_max_n)
        if previous is not None:
            assert np.max(np.abs(tilts - previous)) <= STEP + 1e-12
        previous = tilts
        if allocation.status == 'exact':
            continue
        assert allocation.status == 'optimal'
        u = allocator.qp.solve(wrench).u
        assert allocator.qp.violation(u) <= 1e-9
        assert _kkt_residual_all(allocator.qp, wrench, u) <= 1e-9
        boxed += bool(np.any(allocation.binding & allocation_qp.RATE))
    assert boxed >= 50
    assert allocator.fallbacks == 0


def test_a_failed_solve_keeps_the_rate_box(monkeypatch):
    allocator = Allocator(VEHICLE, REALISTIC_RATE, control_dt_s=DT)
    previous = _tilts(allocator.allocate(np.array([0.0, 0.0, WEIGHT]), np.zeros(3)))
    monkeypatch.setattr(allocator.qp, '_model', FailingModel(allocator.qp._model))
    wrench = _lateral(70.0, 'alpha')
    allocation = allocator.allocate(wrench[:3], wrench[3:])
    assert allocation.status == 'fallback: iteration limit'
    np.testing.assert_allclose(allocation.alpha_rad, STEP, atol=1e-12)
    assert np.max(np.abs(_tilts(allocation) - previous)) <= STEP + 1e-12


def test_the_pose_judgement_ignores_the_rate_box():
    """allocate_static: a far pose judged as held still, the previous command kept."""
    allocator = Allocator(VEHICLE, REALISTIC_RATE, control_dt_s=DT)
    allocator.allocate(np.array([0.0, 0.0, WEIGHT]), np.zeros(3))
    held = allocator.allocate_static(np.array([0.4 * WEIGHT, 0.0, WEIGHT]), np.zeros(3))
    assert held.status == 'exact'
    np.testing.assert_allclose(allocator.previous_tilts[0], 0.0, atol=1e-12)


def test_a_box_at_the_tilt_limit_solves():
    """Demands walking to and along the tilt limits (a box side reaching the limit is left to
    the limit's row): every solve optimal, no fallback (an inactive rate row once broke
    DAQP: NaN with exit flag 1), every tilt within r dt of the previous one."""
    rng = np.random.default_rng(1)
    walk = np.cumsum(rng.normal(0.0, 1.0, (300, 6)) * [6, 6, 3, 0.4, 0.4, 0.4], axis=0)
    walk = np.clip(walk, [-0.8 * WEIGHT] * 2 + [-0.3 * WEIGHT] + [-4] * 3,
                   [0.8 * WEIGHT] * 2 + [0.6 * WEIGHT] + [4] * 3) + _wrench((0, 0, WEIGHT))
    allocator = Allocator(VEHICLE, REALISTIC_RATE, control_dt_s=DT)
    previous, at_limit = None, 0
    for wrench in walk:
        allocation = allocator.allocate(wrench[:3], wrench[3:])
        tilts = _tilts(allocation)
        if previous is not None:
            assert np.max(np.abs(tilts - previous)) <= STEP + 1e-12
        at_limit += bool(np.any(np.abs(tilts) > REALISTIC_RATE.tilt_max_rad - STEP))
        previous = tilts
    assert at_limit >= 20
    assert allocator.fallbacks == 0


def test_only_a_rotor_flown_without_is_commanded_0_n(monkeypatch):
    """With a 0 N thrust floor, every path (QP, fallback clip, QUAV clip) still gives a rotor
    it flies at least THRUST_FLOOR_N, so actuator_cmd's zeros are exactly the failed set
    (vr_uav_control.mission reads them)."""
    limits = ActuatorParams(thrust_min_n=0.0, thrust_max_n=40.0, tilt_max_rad=math.radians(60.0))
    roll = (np.array([0.0, 0.0, 10.0]), np.array([30.0, 0.0, 0.0]))   # wants a rotor below 0
    quav = Allocator(VEHICLE, limits, vehicle_kind='quav').allocate(*roll)
    assert np.min(quav.thrust_n) == allocation_qp.THRUST_FLOOR_N
    failing = Allocator(VEHICLE, limits)
    monkeypatch.setattr(failing.qp, '_model', FailingModel(failing.qp._model))
    clipped = failing.allocate(np.zeros(3), np.zeros(3))   # W^+ w = 0: no thrust at all
    assert clipped.status.startswith('fallback')
    assert np.min(clipped.thrust_n) == allocation_qp.THRUST_FLOOR_N
    for allocator in (Allocator(VEHICLE, limits), Allocator(VEHICLE, limits, 'quav')):
        allocator.set_failed_rotors([2])
        degraded = allocator.allocate(*roll)
        assert degraded.thrust_n[1] == 0.0
        assert np.min(np.delete(degraded.thrust_n, 1)) >= allocation_qp.THRUST_FLOOR_N
