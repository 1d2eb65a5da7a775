"""Property tests: finite in, finite out; limits always hold (hypothesis)."""
import math

from conftest import base_parameters
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from vr_uav_control.allocator import Allocator
from vr_uav_control.controllers import Controller, ControllerGains, Reference
from vr_uav_control.model import NominalModel
from vr_uav_msgs_py.params_file import nest
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.vehicle import VehicleParams

VEHICLE = VehicleParams()
# The gains of the base config (config/vr_uav.yaml), their one table.
BASE_GAINS = ControllerGains.from_mapping(nest(base_parameters('controller'), 'gains'))
LIMITS = ActuatorParams(thrust_min_n=0.5, thrust_max_n=40.0, tilt_max_rad=math.radians(60.0))
finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)
pitch = st.floats(-math.radians(79.9), math.radians(79.9))
angle = st.floats(-math.pi, math.pi)
position = st.floats(-1e3, 1e3)
rate = st.floats(-20.0, 20.0)


@settings(max_examples=150, deadline=None)
@given(st.lists(finite, min_size=6, max_size=6))
def test_allocator_is_finite_within_limits_for_any_finite_wrench(values):
    allocator = Allocator(VEHICLE, LIMITS)
    wrench = np.array(values)
    allocation = allocator.allocate(wrench[:3], wrench[3:])
    for array in (allocation.thrust_n, allocation.alpha_rad, allocation.beta_rad,
                  allocation.unallocated):
        assert np.all(np.isfinite(array))
    assert np.all((allocation.thrust_n >= LIMITS.thrust_min_n)
                  & (allocation.thrust_n <= LIMITS.thrust_max_n))
    assert np.all(np.abs(allocation.alpha_rad) <= LIMITS.tilt_max_rad)
    assert np.all(np.abs(allocation.beta_rad) <= LIMITS.tilt_max_rad)
    produced = allocator.forward(allocation.thrust_n, allocation.alpha_rad, allocation.beta_rad)
    np.testing.assert_allclose(produced + allocation.unallocated, wrench,
                               atol=1e-9 * max(1.0, np.max(np.abs(wrench))))


state = st.tuples(position, position, position, angle, pitch, angle,
                  rate, rate, rate, rate, rate, rate)


@settings(max_examples=150, deadline=None)
@given(state, state, st.sampled_from(['arcfc', 'cfc', 'smc']))
def test_controller_is_finite_for_any_finite_state_in_the_envelope(current, desired, kind):
    controller = Controller(kind, NominalModel(VEHICLE), BASE_GAINS, 0.004)
    q, q_dot = np.array(current[:6]), np.array(current[6:])
    reference = Reference(np.array(desired[:6]), np.array(desired[6:]), np.zeros(6))
    for _ in range(3):
        output = controller.update(q, q_dot, reference)
        for array in (output.force_body_n, output.torque_body_nm, output.constraint_error):
            assert np.all(np.isfinite(array))
        assert math.isfinite(output.eta_hat)
        assert 0.0 < controller.eta_hat <= controller.gains.eta_hat_max
