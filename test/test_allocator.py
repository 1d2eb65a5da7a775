"""Allocation: exact inside the envelope, limits never exceeded, shortfall reported."""
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from vr_uav_control.allocator import PRIORITY_WEIGHTS, Allocator, effectiveness_matrix
from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import rotation_from_euler
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.vehicle import VehicleParams

VEHICLE = VehicleParams()
WEIGHT = VEHICLE.mass_kg * VEHICLE.gravity_mps2
LIMITS = ActuatorParams(thrust_min_n=0.5, thrust_max_n=30.0, tilt_max_rad=math.radians(35.0))


def hover_force(euler_deg):
    return rotation_from_euler(np.radians(euler_deg)).T @ np.array([0.0, 0.0, WEIGHT])


def test_effectiveness_has_rank_six():
    W = effectiveness_matrix(VEHICLE)
    assert W.shape == (6, 12)
    assert np.linalg.matrix_rank(W) == 6


def test_hover_at_15_25_0_gives_the_model_md_tilts():
    allocation = Allocator(VEHICLE, ActuatorParams()).allocate(hover_force((15, 25, 0)),
                                                                np.zeros(3))
    np.testing.assert_allclose(np.degrees(allocation.alpha_rad), -25.8, atol=0.05)
    np.testing.assert_allclose(np.degrees(allocation.beta_rad), -13.6, atol=0.05)
    np.testing.assert_allclose(allocation.thrust_n, VEHICLE.hover_thrust_n, rtol=1e-12)
    assert not allocation.saturated


wrench_inside = st.tuples(*[st.floats(-3.0, 3.0)] * 3, *[st.floats(-0.3, 0.3)] * 3)


@settings(max_examples=200, deadline=None)
@given(wrench_inside)
def test_round_trip_inside_the_envelope(values):
    allocator = Allocator(VEHICLE, LIMITS)
    force = np.array(values[:3]) + hover_force((0, 0, 0))
    torque = np.array(values[3:])
    allocation = allocator.allocate(force, torque)
    assert not allocation.saturated
    produced = allocator.forward(allocation.thrust_n, allocation.alpha_rad, allocation.beta_rad)
    np.testing.assert_allclose(produced, np.concatenate((force, torque)), atol=1e-9)


wrench_any = st.tuples(*[st.floats(-200.0, 200.0)] * 3, *[st.floats(-20.0, 20.0)] * 3)


@settings(max_examples=60, deadline=None)
@given(wrench_any)
def test_limits_hold_and_unallocated_is_the_shortfall(values):
    allocator = Allocator(VEHICLE, LIMITS)
    wrench = np.array(values)
    allocation = allocator.allocate(wrench[:3], wrench[3:])
    assert np.all(allocation.thrust_n >= LIMITS.thrust_min_n)
    assert np.all(allocation.thrust_n <= LIMITS.thrust_max_n)
    assert np.all(np.abs(allocation.alpha_rad) <= LIMITS.tilt_max_rad)
    assert np.all(np.abs(allocation.beta_rad) <= LIMITS.tilt_max_rad)
    produced = allocator.forward(allocation.thrust_n, allocation.alpha_rad, allocation.beta_rad)
    np.testing.assert_allclose(produced + allocation.unallocated, wrench, atol=1e-9)


def test_saturated_allocation_is_the_best_reachable():
    # Ask for a sideways force the 35 deg tilt limit cannot give at hover thrust.
    allocator = Allocator(VEHICLE, LIMITS)
    wrench_force = np.array([0.8 * WEIGHT, 0.0, WEIGHT])
    allocation = allocator.allocate(wrench_force, np.zeros(3))
    assert allocation.saturated
    np.testing.assert_allclose(np.degrees(allocation.alpha_rad), 35.0, atol=1e-6)
    # On the cone X = tan(35 deg) Z the weighted error (X - 0.8 W)^2 + w_z^2 (Z - W)^2 is
    # least at Z = (0.8 t W + w_z^2 W) / (t^2 + w_z^2): the shortfall is what remains.
    t, wz2 = math.tan(math.radians(35.0)), PRIORITY_WEIGHTS[2] ** 2
    best_z = (0.8 * t * WEIGHT + wz2 * WEIGHT) / (t * t + wz2)
    assert allocation.unallocated[0] == pytest.approx(0.8 * WEIGHT - t * best_z, rel=1e-4)
    assert allocation.unallocated[2] == pytest.approx(WEIGHT - best_z, rel=1e-3)
    np.testing.assert_allclose(allocation.unallocated[3:], 0.0, atol=1e-6)


def test_quav_cannot_make_horizontal_force():
    allocator = Allocator(VEHICLE, ActuatorParams(), 'quav')
    allocation = allocator.allocate(np.array([2.0, -1.0, WEIGHT]), np.array([0.01, 0.0, 0.02]))
    np.testing.assert_allclose(allocation.unallocated, [2.0, -1.0, 0.0, 0.0, 0.0, 0.0],
                               atol=1e-12)
    np.testing.assert_array_equal(allocation.alpha_rad, 0.0)


def test_non_finite_wrench_is_refused():
    with pytest.raises(ControlError, match='wrench_cmd must be finite'):
        Allocator(VEHICLE, LIMITS).allocate(np.array([math.nan, 0.0, 0.0]), np.zeros(3))


def test_unknown_vehicle_kind():
    with pytest.raises(ControlError, match='vehicle must be one of vr_uav, quav'):
        Allocator(VEHICLE, LIMITS, 'hexa')
