"""Model, kinematics and controllers: general vs reduced forms, adaptation, bad gains."""
from dataclasses import replace
import math

from conftest import base_parameters
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from vr_uav_control import kinematics
from vr_uav_control.controllers import (
    Controller,
    ControllerGains,
    Reference,
    general_constraint_force,
    general_robust_gain,
)
from vr_uav_control.errors import ControlError
from vr_uav_control.model import NominalModel, body_wrench, generalized_input
from vr_uav_msgs_py.params_file import nest
from vr_uav_sim.rotations import rotation_from_quaternion
from vr_uav_sim.vehicle import VehicleParams

VEHICLE = VehicleParams()
# The gains of the base config (config/vr_uav.yaml), their one table.
BASE_GAINS = ControllerGains.from_mapping(nest(base_parameters('controller'), 'gains'))
MODEL = NominalModel(VEHICLE)
HOLD = Reference(np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0]), np.zeros(6), np.zeros(6))

angles = st.floats(-1.2, 1.2)
rates = st.floats(-2.0, 2.0)


@settings(max_examples=100, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(rates, rates, rates))
def test_scalar_model_terms_equal_the_matrix_forms(euler, rate):
    q = np.concatenate(([0.0, 0.0, 0.0], euler))
    terms = MODEL.terms(q, np.concatenate(([0.0, 0.0, 0.0], rate)))
    T = kinematics.euler_rate_matrix(euler)
    T_dot = kinematics.euler_rate_matrix_dot(euler, rate)
    J = np.asarray(VEHICLE.inertia_kg_m2)
    omega = T @ np.asarray(rate)
    np.testing.assert_allclose(terms.rotation, kinematics.rotation_from_euler(euler), atol=1e-14)
    np.testing.assert_allclose(terms.rotational_inertia, T.T @ np.diag(J) @ T, atol=1e-14)
    expected = T.T @ (J * (T_dot @ np.asarray(rate)) + np.cross(omega, J * omega))
    np.testing.assert_allclose(terms.bias[3:], expected, atol=1e-13)
    np.testing.assert_allclose(kinematics.euler_rate_matrix_inverse(euler) @ T, np.eye(3),
                               atol=1e-9)
    np.testing.assert_allclose(terms.torque_map @ T.T, np.eye(3), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.tuples(angles, angles, angles))
def test_quaternion_euler_round_trip(euler):
    rotation = kinematics.rotation_from_euler(euler)
    quaternion = kinematics.quaternion_from_euler(euler)
    np.testing.assert_allclose(rotation_from_quaternion(quaternion), rotation,
                               atol=1e-14)
    np.testing.assert_allclose(kinematics.euler_from_quaternion(quaternion), euler, atol=1e-9)


def test_T_dot_is_the_time_derivative_of_T():
    euler, rate, h = np.array([0.3, -0.4, 1.0]), np.array([0.7, -0.2, 0.5]), 1e-6
    numeric = (kinematics.euler_rate_matrix(euler + h * rate)
               - kinematics.euler_rate_matrix(euler - h * rate)) / (2 * h)
    np.testing.assert_allclose(kinematics.euler_rate_matrix_dot(euler, rate), numeric,
                               atol=1e-8)


@settings(max_examples=50, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(rates, rates, rates))
def test_reduced_P1_and_Q_equal_the_general_forms(euler, rate):
    q = np.concatenate(([1.0, 2.0, 3.0], euler))
    q_dot = np.concatenate(([0.1, -0.2, 0.3], rate))
    terms = MODEL.terms(q, q_dot)
    M = terms.mass_matrix
    np.testing.assert_allclose(M, M.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)
    c = np.array([0.3, -0.1, 0.2, 0.5, -0.4, 0.1])
    reduced = terms.apply_mass(c) + terms.bias
    general = general_constraint_force(M, np.eye(6), c, terms.bias)
    np.testing.assert_allclose(reduced, general, rtol=1e-9, atol=1e-9)
    P = np.diag([1.0, 2.0, 3.0, 1.5, 0.5, 1.0])
    np.testing.assert_allclose(general_robust_gain(M, np.eye(6), P), M @ np.linalg.inv(P),
                               atol=1e-12)


def test_symmetric_model_equals_rigid_body_rotation_dynamics():
    # J omega_dot + omega x J omega = tau with omega = T w_dot: the T^T-premultiplied
    # form must give the same Euler accelerations as the body-frame equations.
    euler, rate = np.array([0.2, 0.3, -0.5]), np.array([0.4, -0.3, 0.8])
    tau = np.array([0.05, -0.02, 0.03])
    q = np.concatenate((np.zeros(3), euler))
    terms = MODEL.terms(q, np.concatenate((np.zeros(3), rate)))
    H = generalized_input(np.zeros(3), tau, terms)
    w_ddot = np.linalg.solve(terms.mass_matrix, H - terms.bias)[3:]
    T = kinematics.euler_rate_matrix(euler)
    T_dot = kinematics.euler_rate_matrix_dot(euler, rate)
    J = np.asarray(VEHICLE.inertia_kg_m2)
    omega = T @ rate
    omega_dot = (tau - np.cross(omega, J * omega)) / J
    np.testing.assert_allclose(T @ w_ddot + T_dot @ rate, omega_dot, atol=1e-12)
    force, torque = body_wrench(H, terms)
    np.testing.assert_allclose(torque, tau, atol=1e-15)


def test_hover_command_is_the_weight_for_every_controller():
    for kind in ('arcfc', 'cfc', 'smc'):
        controller = Controller(kind, MODEL, BASE_GAINS, 0.004)
        output = controller.update(HOLD.q.copy(), np.zeros(6), HOLD)
        np.testing.assert_allclose(output.force_body_n[:2], 0.0, atol=1e-12)
        np.testing.assert_allclose(output.torque_body_nm, 0.0, atol=1e-12)
        expected = VEHICLE.mass_kg * VEHICLE.gravity_mps2
        # SMC's sign(0) = 0, ARCFC's P3 vanishes with lambda: all give exactly the weight.
        assert output.force_body_n[2] == pytest.approx(expected, rel=1e-12)


def test_eta_hat_grows_under_a_constant_error_and_decays_without():
    gains = BASE_GAINS
    controller = Controller('arcfc', MODEL, gains, 0.004)
    displaced = HOLD.q + np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])   # lambda = K e = 0.4 in x
    for _ in range(250):                                             # 1 s
        controller.update(displaced, np.zeros(6), HOLD)
    settled = gains.sigma1 * 0.4 / gains.sigma2                      # eta* of Eq. 61
    expected = settled + (gains.eta_hat0 - settled) * math.exp(-gains.sigma2 * 1.0)
    assert controller.eta_hat == pytest.approx(expected, rel=1e-9)
    peak = controller.eta_hat
    for _ in range(500):                                             # 2 s on target
        controller.update(HOLD.q.copy(), np.zeros(6), HOLD)
    assert controller.eta_hat == pytest.approx(peak * math.exp(-gains.sigma2 * 2.0), rel=1e-9)


def test_saturation_freezes_adaptation_growth():
    controller = Controller('arcfc', MODEL, BASE_GAINS, 0.004)
    displaced = HOLD.q + np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(100):
        controller.update(displaced, np.zeros(6), HOLD, saturated=True)
    assert controller.eta_hat == pytest.approx(0.5 * math.exp(-0.5 * 0.4), rel=1e-9)


def test_arcfc_robust_term_pushes_against_the_error():
    arcfc = Controller('arcfc', MODEL, BASE_GAINS, 0.004)
    cfc = Controller('cfc', MODEL, BASE_GAINS, 0.004)
    displaced = HOLD.q + np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    extra = (arcfc.update(displaced, np.zeros(6), HOLD).generalized_input
             - cfc.update(displaced, np.zeros(6), HOLD).generalized_input)
    # ||mu|| = eta_hat ||lambda|| = 0.5 * 0.2 > xi: P3 = -M eta_hat lambda / ||lambda||.
    np.testing.assert_allclose(extra, [0.0, -VEHICLE.mass_kg * 0.5, 0.0, 0.0, 0.0, 0.0],
                               atol=1e-12)


def test_quav_flies_the_collective_thrust_that_gives_the_vertical_force_asked():
    """The QUAV baseline: body force (0, 0, T) with (R F_B)_z = the law's F_E,z (its
    world-vertical force), the law's torques unchanged, the horizontal force given up."""
    tilted = np.array([1.0, -2.0, 5.0, math.radians(15.0), math.radians(25.0), 0.3])
    rates = np.array([0.4, -0.2, 0.1, 0.05, -0.1, 0.02])
    for kind in ('arcfc', 'cfc', 'smc'):
        vr_uav = Controller(kind, MODEL, BASE_GAINS, 0.004)
        quav = Controller(kind, MODEL, BASE_GAINS, 0.004, vehicle_kind='quav')
        asked = vr_uav.update(tilted, rates, HOLD)
        flown = quav.update(tilted, rates, HOLD)
        rotation = kinematics.rotation_from_euler(tilted[3:])
        world = rotation @ flown.force_body_n
        assert flown.force_body_n[:2].tolist() == [0.0, 0.0]
        assert world[2] == pytest.approx(asked.generalized_input[2], rel=1e-12)
        assert flown.force_body_n[2] == pytest.approx(
            asked.generalized_input[2] / (math.cos(tilted[3]) * math.cos(tilted[4])), rel=1e-12)
        # The horizontal force it gets is the tilt's T (R[0,2], R[1,2]), not the one asked.
        assert np.hypot(*(world[:2] - asked.generalized_input[:2])) > 10.0
        np.testing.assert_array_equal(flown.torque_body_nm, asked.torque_body_nm)
        np.testing.assert_array_equal(flown.generalized_input, asked.generalized_input)
    # Past 84 deg of tilt (R[2,2] < 0.1) the thrust stops growing: 10 x the vertical force.
    on_edge = Controller('cfc', MODEL, BASE_GAINS, 0.004, vehicle_kind='quav')
    edge = np.array([0.0, 0.0, 5.0, math.radians(89.0), 0.0, 0.0])
    output = on_edge.update(edge, np.zeros(6), HOLD)
    assert output.force_body_n[2] == pytest.approx(10.0 * output.generalized_input[2])
    with pytest.raises(ControlError, match='vehicle_kind must be one of vr_uav, quav'):
        Controller('cfc', MODEL, BASE_GAINS, 0.004, vehicle_kind='hexa')


@pytest.mark.parametrize('field, value, needle', [
    ('nu', math.nan, 'gains.nu must be finite'),
    ('sigma1', -1.0, 'gains.sigma1 must be > 0'),
    ('K', (1.0, 2.0), 'gains.K must have 6 entries'),
    ('xi', 0.0, 'gains.xi must be > 0'),
    ('xi', 1.5, r'gains.xi must be within \[0.0, 1.0\] 1 \(got 1.5\)'),
    ('K', (2.0, 2.0, 2.0, 5.0, 60.0, 5.0), r'gains.K\[4\] must be within \[0.0, 50.0\] 1/s'),
])
def test_bad_gains_name_the_parameter(field, value, needle):
    with pytest.raises(ControlError, match=needle):
        replace(BASE_GAINS, **{field: value})


def test_unknown_gain_and_controller():
    with pytest.raises(ControlError, match='gains.kp is not a known parameter'):
        ControllerGains.from_mapping({'kp': 1.0})
    with pytest.raises(ControlError, match='controller must be one of arcfc, cfc, smc'):
        Controller('pid', MODEL, BASE_GAINS, 0.004)
