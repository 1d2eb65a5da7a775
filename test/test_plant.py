"""Plant physics: trim, free fall, conservation, actuator dynamics, uncertainty profile."""
import math

import numpy as np
import pytest

from vr_uav_sim.actuators import ActuatorModel, ActuatorParams
from vr_uav_sim.errors import SimError
from vr_uav_sim.plant import Plant, initial_state
from vr_uav_sim.sensors import SensorModel, SensorParams
from vr_uav_sim.uncertainty import paper_6_3_profile
from vr_uav_sim.vehicle import VehicleParams
from vr_uav_sim.wind import NoWind

VEHICLE = VehicleParams()
STILL = NoWind().sample(0.0)
ZEROS = np.zeros(4)


def test_hover_trim_is_an_equilibrium():
    plant = Plant(VEHICLE, state=initial_state((1.0, -2.0, 5.0)))
    hover = np.full(4, VEHICLE.hover_thrust_n)
    plant.step(hover, ZEROS, ZEROS, STILL, steps=2000)
    np.testing.assert_allclose(plant.position_m, (1.0, -2.0, 5.0), atol=1e-9)
    np.testing.assert_allclose(plant.velocity_world_mps, 0.0, atol=1e-9)
    np.testing.assert_allclose(plant.angular_velocity_body_radps, 0.0, atol=1e-9)


def test_hover_per_rotor_matches_model_md():
    # F_i = m g / (4 s_f) = 4.78e5 (rad/s)^2, about 692 rad/s and 16.5 N (MODEL.md).
    rotor_sq_speed = VEHICLE.hover_thrust_n / VEHICLE.thrust_coeff
    assert rotor_sq_speed == pytest.approx(4.78e5, rel=2e-3)
    assert math.sqrt(rotor_sq_speed) == pytest.approx(692.0, abs=1.0)
    assert VEHICLE.hover_thrust_n == pytest.approx(16.49, abs=0.01)


def test_free_fall_is_exact_parabola():
    plant = Plant(VEHICLE, state=initial_state((0.0, 0.0, 100.0)))
    plant.step(ZEROS, ZEROS, ZEROS, STILL, steps=1500)
    t = plant.time_s
    assert plant.position_m[2] == pytest.approx(100.0 - 0.5 * 9.8 * t * t, abs=1e-9)
    assert plant.velocity_world_mps[2] == pytest.approx(-9.8 * t, abs=1e-9)
    np.testing.assert_allclose(plant.position_m[:2], 0.0, atol=1e-12)


def test_energy_is_conserved_without_input_or_wind():
    state = initial_state((0.0, 0.0, 10.0))
    state[3:6] = (1.0, -0.5, 2.0)                 # m/s
    state[10:13] = (0.8, -1.1, 0.6)               # rad/s: tumbling, torque-free
    plant = Plant(VEHICLE, state=state)
    before = plant.energy_j()
    plant.step(ZEROS, ZEROS, ZEROS, STILL, steps=5000)
    assert plant.energy_j() == pytest.approx(before, rel=1e-9)
    # Torque-free: body angular momentum magnitude is conserved too.
    omega = plant.angular_velocity_body_radps
    momentum = np.asarray(VEHICLE.inertia_kg_m2) * omega
    initial = np.asarray(VEHICLE.inertia_kg_m2) * np.array((0.8, -1.1, 0.6))
    assert np.linalg.norm(momentum) == pytest.approx(np.linalg.norm(initial), rel=1e-9)
    assert np.linalg.norm(plant.quaternion_wxyz) == pytest.approx(1.0, abs=1e-12)


def test_tilted_thrust_accelerates_sideways():
    plant = Plant(VEHICLE)
    alpha = np.full(4, math.radians(10.0))
    thrust = np.full(4, VEHICLE.hover_thrust_n / math.cos(math.radians(10.0)))
    plant.step(thrust, alpha, ZEROS, STILL, steps=100)
    # Vertical force balances gravity; horizontal acceleration m g tan(10 deg) / m along +x.
    expected = 9.8 * math.tan(math.radians(10.0))
    assert plant.velocity_world_mps[0] == pytest.approx(expected * plant.time_s, rel=1e-6)
    assert plant.velocity_world_mps[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(plant.angular_velocity_body_radps, 0.0, atol=1e-12)


def test_quav_locks_tilts():
    plant = Plant(VEHICLE, vehicle_kind='quav')
    plant.step(np.full(4, VEHICLE.hover_thrust_n), np.full(4, 0.3), np.full(4, -0.2), STILL)
    np.testing.assert_array_equal(plant.actuators.alpha_rad, 0.0)
    np.testing.assert_array_equal(plant.actuators.beta_rad, 0.0)
    assert plant.velocity_world_mps[0] == pytest.approx(0.0, abs=1e-15)


def test_rotor_lag_is_first_order_and_step_size_free():
    params = ActuatorParams(rotor_time_constant_s=0.05)
    coarse = ActuatorModel(params, 0.002)
    fine = ActuatorModel(params, 0.001)
    for _ in range(50):
        coarse.step(np.full(4, 10.0), ZEROS, ZEROS)
    for _ in range(100):
        fine.step(np.full(4, 10.0), ZEROS, ZEROS)
    expected = 10.0 * (1.0 - math.exp(-0.1 / 0.05))
    np.testing.assert_allclose(coarse.thrust_n, expected, rtol=1e-12)
    np.testing.assert_allclose(fine.thrust_n, expected, rtol=1e-12)


def test_tilt_rate_limit_and_stop():
    params = ActuatorParams(tilt_rate_limit_radps=1.0, tilt_max_rad=0.5)
    model = ActuatorModel(params, 0.001)
    model.step(ZEROS, np.full(4, 2.0), np.full(4, -2.0))
    np.testing.assert_allclose(model.alpha_rad, 0.001)
    np.testing.assert_allclose(model.beta_rad, -0.001)
    for _ in range(2000):
        model.step(ZEROS, np.full(4, 2.0), np.full(4, -2.0))
    np.testing.assert_allclose(model.alpha_rad, 0.5)
    np.testing.assert_allclose(model.beta_rad, -0.5)


def test_thrust_limits_clip():
    model = ActuatorModel(ActuatorParams(thrust_min_n=1.0, thrust_max_n=20.0), 0.001)
    thrust, _, _ = model.step(np.array([-5.0, 0.5, 10.0, 50.0]), ZEROS, ZEROS)
    np.testing.assert_array_equal(thrust, [1.0, 1.0, 10.0, 20.0])


def test_paper_6_3_profile_values():
    truth = paper_6_3_profile().at(1.3)
    assert truth.mass_kg == pytest.approx(6.73 + 0.2 * math.sin(2.6))
    assert truth.inertia_kg_m2[0] == pytest.approx(0.153 + 0.003 * math.sin(3.9 + 20.0))
    assert truth.torque_coeff == pytest.approx(3.447e-6 * (1.0 + math.sin(1.3)))
    assert truth.thrust_coeff == pytest.approx(3.447e-5 + 3.447e-7 * math.sin(1.3 + 45.0))


def test_sensor_delay_in_whole_steps_and_noise_statistics():
    model = SensorModel(SensorParams(delay_s=0.003, position_noise_m=0.01), 0.001, seed=7)
    plant = Plant(VEHICLE, state=initial_state((0.0, 0.0, 100.0)))
    model.push(plant.measurement())
    samples, truth = [], []
    for _ in range(4000):
        plant.step(ZEROS, ZEROS, ZEROS, STILL)
        model.push(plant.measurement())
        truth.append(plant.position_m[2])
        samples.append(model.measure().position_m[2])
    error = np.array(samples[3:]) - np.array(truth[:-3])   # three steps late
    assert np.std(error) == pytest.approx(0.01, rel=0.05)
    assert abs(np.mean(error)) < 0.001


@pytest.mark.parametrize('field, value, needle', [
    ('mass_kg', -1.0, 'vehicle.mass_kg must be > 0'),
    ('mass_kg', math.nan, 'vehicle.mass_kg must be a finite number'),
    ('arm_length_m', 0.0, 'vehicle.arm_length_m must be > 0'),
    ('thrust_coeff', math.inf, 'vehicle.thrust_coeff must be a finite number'),
])
def test_bad_vehicle_parameters_name_the_parameter(field, value, needle):
    with pytest.raises(SimError, match=needle):
        VehicleParams(**{field: value})
    assert issubclass(SimError, ValueError)


def test_bad_plant_step_and_delay():
    with pytest.raises(SimError, match='plant.dt_s must be > 0'):
        Plant(VEHICLE, dt_s=0.0)
    with pytest.raises(SimError, match='sensors.delay_s must be a multiple of the plant step'):
        SensorModel(SensorParams(delay_s=0.0025), 0.001, seed=0)
