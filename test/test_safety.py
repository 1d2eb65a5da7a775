"""The failsafe cores (vr_uav_control.safety) without ROS: supervisor, guard, limits."""
import math

from conftest import base_parameters
import numpy as np
import pytest

from vr_uav_control.controllers import Reference
from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import generalized_state
from vr_uav_control.safety import (
    DivergenceLimits,
    RateLimit,
    ReferenceGuard,
    Watchdog,
    hover_hold_wrench,
)
from vr_uav_control.scenario import build_supervised_controller
from vr_uav_sim.builders import vehicle
from vr_uav_sim.stepping import hover_hold_command

WEIGHT_N = 6.73 * 9.8          # Table 1 m g


@pytest.fixture
def params():
    return base_parameters('controller')


def hover_state(z=5.0):
    return generalized_state(np.array([0.0, 0.0, z]), np.array([1.0, 0.0, 0.0, 0.0]),
                             np.zeros(3), np.zeros(3))


def hold(q):
    return Reference(np.asarray(q, dtype=float), np.zeros(6), np.zeros(6))


def test_hover_hold_is_table_1_weight(params):
    force, torque = hover_hold_wrench(vehicle(params))
    np.testing.assert_allclose(force, [0.0, 0.0, WEIGHT_N])
    assert not torque.any()
    thrust, alpha, beta = hover_hold_command(vehicle(params))
    np.testing.assert_allclose(thrust, WEIGHT_N / 4)
    assert not alpha.any() and not beta.any()


def test_a_sane_tick_passes_through_untouched(params):
    supervisor = build_supervised_controller(params)
    twin = build_supervised_controller(params).controller
    q, q_dot = hover_state()
    control, supervision = supervisor.update(q, q_dot, hold([0.1, 0, 5, 0, 0, 0]))
    expected = twin.update(q, q_dot, hold([0.1, 0, 5, 0, 0, 0]))
    assert supervision.reference_reason is None and supervision.fault_reason is None
    np.testing.assert_array_equal(control.force_body_n, expected.force_body_n)
    assert supervisor.controller.eta_hat == twin.eta_hat


def test_non_finite_odom_commands_hover_hold_without_touching_eta(params):
    supervisor = build_supervised_controller(params)
    q, q_dot = hover_state()
    supervisor.update(q, q_dot, hold([1, 0, 5, 0, 0, 0]))
    eta = supervisor.controller.eta_hat
    q[1] = math.nan
    control, supervision = supervisor.update(q, q_dot, hold([1, 0, 5, 0, 0, 0]))
    assert supervision.fault_reason == 'odom position and attitude is not finite'
    np.testing.assert_allclose(control.force_body_n, [0.0, 0.0, WEIGHT_N])
    assert supervisor.controller.eta_hat == eta and not supervision.reset


def test_injected_nan_eta_hat_resets_the_adaptive_law(params):
    supervisor = build_supervised_controller(params)
    q, q_dot = hover_state()
    supervisor.controller.eta_hat = math.nan            # the injected fault
    control, supervision = supervisor.update(q, q_dot, hold([0, 0, 5, 0, 0, 0]))
    assert supervision.reset and 'is not finite' in supervision.fault_reason
    assert supervisor.controller.eta_hat == params['gains.eta_hat0']
    assert np.all(np.isfinite(control.force_body_n)) and control.force_body_n[2] == WEIGHT_N
    # the next tick flies the law again
    control, supervision = supervisor.update(q, q_dot, hold([0, 0, 5, 0, 0, 0]))
    assert supervision.fault_reason is None
    np.testing.assert_allclose(control.force_body_n, [0, 0, WEIGHT_N], atol=1e-9)


def test_an_exploding_output_trips_the_force_limit(params):
    supervisor = build_supervised_controller(params)
    q, q_dot = hover_state()
    q_dot[0] = 1e4                                      # 10 km/s: the state exploded
    reference = hold([0, 0, 5, 0, 0, 0])
    control, supervision = supervisor.update(q, q_dot, reference)
    assert supervision.reset
    assert 'exceeds divergence.force_n = 500.0 N' in supervision.fault_reason
    np.testing.assert_allclose(control.force_body_n, [0.0, 0.0, WEIGHT_N])


def test_a_jumping_reference_is_refused_and_the_held_pose_slews_to_the_stream(params):
    supervisor = build_supervised_controller(params)
    q, q_dot = hover_state()
    supervisor.update(q, q_dot, hold([0, 0, 5, 0, 0, 0]))
    jumped = Reference(np.array([3.0, 0, 5, 0, 0, 0.5]), np.ones(6), np.ones(6))
    control, supervision = supervisor.update(q, q_dot, jumped)
    assert supervision.reference_reason == (
        'reference position jumped 3.000 m in one tick (limit reference_max_step_m = 0.5 m)')
    assert supervision.fault_reason is None
    # flown: the old pose moved one tick at 1 m/s and 10 deg/s toward the stream, at rest
    step = [1.0 * 0.004, 0, 5, 0, 0, math.radians(10.0) * 0.004]
    twin = build_supervised_controller(params)
    twin.update(q, q_dot, hold([0, 0, 5, 0, 0, 0]))
    expected, _ = twin.update(q, q_dot, hold(step))
    np.testing.assert_array_equal(control.force_body_n, expected.force_body_n)
    np.testing.assert_array_equal(control.torque_body_nm, expected.torque_body_nm)
    # a stream that stays there is rejoined once the held pose is within one step of it:
    # (3 - 0.5) m at 0.004 m per tick
    ticks = 1
    while supervision.reference_reason is not None:
        _, supervision = supervisor.update(q, q_dot, jumped)
        ticks += 1
    assert ticks == math.ceil(2.5 / 0.004) + 1


def test_reference_attitude_step_limit():
    guard = ReferenceGuard(0.5, math.radians(10.0), 1.0, math.radians(10.0), 0.004)
    guard.check(hold([0, 0, 5, 0, 0, 3.1]))
    # across the +-pi wrap the step is small
    assert guard.check(hold([0, 0, 5, 0, 0, -3.1]))[1] is None
    flown, reason = guard.check(hold([0, 0, 5, 0, math.radians(15.0), -3.1]))
    assert reason == ('reference attitude jumped 15.00 deg in one tick (limit '
                      'reference_max_step_deg = 10.00 deg)')
    np.testing.assert_allclose(flown.q, [0, 0, 5, 0, math.radians(10.0) * 0.004, -3.1])
    # a non-finite reference does not move the held pose
    flown, reason = guard.check(hold([math.nan, 0, 5, 0, 0, 0]))
    assert reason == 'reference position and attitude is not finite'
    np.testing.assert_allclose(flown.q, [0, 0, 5, 0, math.radians(10.0) * 0.004, -3.1])


def test_a_non_finite_first_reference_gives_the_failsafe(params):
    supervisor = build_supervised_controller(params)
    q, q_dot = hover_state()
    bad = Reference(np.array([math.inf, 0, 5, 0, 0, 0]), np.zeros(6), np.zeros(6))
    control, supervision = supervisor.update(q, q_dot, bad)
    assert supervision.fault_reason == 'reference position and attitude is not finite'
    np.testing.assert_allclose(control.force_body_n, [0.0, 0.0, WEIGHT_N])


def test_divergence_limits_are_validated_and_zero_means_off(params):
    with pytest.raises(ControlError, match=r'divergence.force_n must be > 0 .*\(got -1.0\)'):
        DivergenceLimits(force_n=-1.0, torque_nm=100.0)
    with pytest.raises(ControlError, match='divergence.torque_nm must be > 0'):
        DivergenceLimits(force_n=500.0, torque_nm=math.nan)
    off = build_supervised_controller({**params, 'divergence.force_n': 0.0})
    assert off.limits.force_n == math.inf
    with pytest.raises(ControlError, match='reference_max_step_m must be'):
        build_supervised_controller({**params, 'reference_max_step_m': -1.0})


def test_watchdog_and_rate_limit():
    dog = Watchdog(0.5)
    assert not dog.expired(100.0)              # never fed: start-up is not a fault
    dog.feed(100.0, 0)
    dog.feed(100.2, 0)                         # tick 0 again (a hover-hold answer)
    assert not dog.expired(102.0)              # the first stamp only: the graph starting
    dog.feed(102.0, 4_000_000)                 # armed at the first later stamp
    assert not dog.expired(102.5) and dog.expired(102.51)
    dog.feed(103.0, 4_000_000)                 # armed, a repeated stamp feeds it too
    assert not dog.expired(103.5) and dog.expired(103.51)
    restarted = Watchdog(0.5)                  # a node started mid-run: arms at its 2nd
    restarted.feed(10.0, 7_000_000_000)
    restarted.feed(10.004, 7_004_000_000)
    assert restarted.expired(10.505)
    limit = RateLimit(3)
    assert [limit.allow(t) for t in (0.0, 0.1, 0.2, 0.3, 0.99, 1.05)] == [
        True, True, True, False, False, True]
    assert all(RateLimit(0).allow(0.0) for _ in range(100))
