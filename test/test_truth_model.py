"""The truth model's physics beyond Eqs. 6-13 (vr_uav_sim.rotor_physics): rotor gyroscopics,
spin-up and tilt reactions, the motor model on rotor speed, rotor drag, the ground."""
import math

import numpy as np
import pytest

from vr_uav_sim import rotor_physics
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.errors import SimError
from vr_uav_sim.lanes import SCALAR, rotation_values
from vr_uav_sim.plant import Plant, initial_state
from vr_uav_sim.rotor_physics import GroundParams, RotorParams
from vr_uav_sim.vehicle import REACTION_SIGNS, VehicleParams
from vr_uav_sim.wind import WindSample

VEHICLE = VehicleParams()
STILL = WindSample(np.zeros(3), np.zeros(3), np.zeros(3))
ZEROS = np.zeros(4)
I_R = 2.0e-4          # kg m^2 (config/vr_uav.yaml's estimate)
SPINS = (-REACTION_SIGNS).tolist()
POSITIONS = VEHICLE.rotor_positions_body_m.tolist()
TRUTH = (VEHICLE.mass_kg, *VEHICLE.inertia_kg_m2, VEHICLE.thrust_coeff, VEHICLE.torque_coeff)
NONE4 = [0.0] * 4


def _torque(state, speeds, held_tilts, rotor, air=(0.0, 0.0, 0.0)):
    """Body torque of rotor_physics.derivative (J omega_dot + omega x J omega) and body force
    (m a + m g e_z, world axes) at `state` (13) with rotor `speeds` (4)."""
    (a0, b0), rates, accelerations = held_tilts
    held = (POSITIONS, SPINS, list(speeds), (a0, b0), rates, accelerations)
    dx = rotor_physics.derivative(SCALAR, list(state) + list(speeds), 0.0, TRUTH, held,
                                  ((0.0,) * 3, (0.0,) * 3, air), None, VEHICLE.gravity_mps2,
                                  rotor.values())
    j = np.asarray(VEHICLE.inertia_kg_m2)
    omega = np.asarray(state[10:13])
    torque = j * np.asarray(dx[10:13]) + np.cross(omega, j * omega)
    force = VEHICLE.mass_kg * (np.asarray(dx[3:6]) + (0.0, 0.0, VEHICLE.gravity_mps2))
    return torque, force


def _gyroscopic(state, speeds, held_tilts, air=(0.0, 0.0, 0.0)):
    on, _ = _torque(state, speeds, held_tilts, RotorParams(inertia_kg_m2=I_R), air)
    off, _ = _torque(state, speeds, held_tilts, RotorParams(speed_min_radps=1e-9), air)
    return on - off


def test_gyroscopic_torque_of_one_tilting_rotor_is_analytic():
    """Rotor 3 (front-left; eps_3 = +1, so it spins clockwise about n: s_3 = -1) at 692
    rad/s, n = e_z, tilted about the alpha axis e_y at 5 rad/s: n_dot = 5 e_y x e_z = 5 e_x,
    dh/dt = s I_r Omega n_dot, and the body feels -s I_r Omega n_dot: 0.692 N m about +x,
    perpendicular to n and to the tilt axis. Its magnitude is |I_r Omega (n x n_dot)| (the
    tilt axis is n x n_dot)."""
    spin = SPINS[2]
    assert spin == -1.0
    speeds = [0.0, 0.0, 692.0, 0.0]
    rates = ([0.0, 0.0, 5.0, 0.0], NONE4)
    torque = _gyroscopic(initial_state(), speeds, ((NONE4, NONE4), rates, (NONE4, NONE4)))
    n, n_dot = np.array([0.0, 0.0, 1.0]), np.array([5.0, 0.0, 0.0])
    np.testing.assert_allclose(torque, -spin * I_R * 692.0 * n_dot, atol=1e-12)
    magnitude = np.linalg.norm(I_R * 692.0 * np.cross(n, n_dot))
    assert np.linalg.norm(torque) == pytest.approx(magnitude)
    assert np.linalg.norm(torque) == pytest.approx(0.692)
    # A tilted rotor (alpha 0.3, beta -0.2) tilting on both axes: the same law.
    a, b, ra, rb = 0.3, -0.2, 2.0, -3.0
    n = np.array([math.sin(a) * math.cos(b), -math.sin(b), math.cos(a) * math.cos(b)])
    relative = ra * np.array([0.0, 1.0, 0.0]) + rb * np.array([math.cos(a), 0.0, -math.sin(a)])
    tilts = (([0.0, 0.0, a, 0.0], [0.0, 0.0, b, 0.0]),
             ([0.0, 0.0, ra, 0.0], [0.0, 0.0, rb, 0.0]), (NONE4, NONE4))
    torque = _gyroscopic(initial_state(), speeds, tilts)
    np.testing.assert_allclose(torque, -spin * I_R * 692.0 * np.cross(relative, n),
                               atol=1e-12)


def test_body_rate_gyroscopic_torque_is_minus_omega_cross_h():
    state = initial_state()
    state[10:13] = (0.4, -0.7, 0.2)
    speeds = [0.0, 0.0, 600.0, 0.0]   # rotor 3 alone, n = e_z, s_3 = -1
    torque = _gyroscopic(state, speeds, ((NONE4, NONE4), (NONE4, NONE4), (NONE4, NONE4)))
    np.testing.assert_allclose(torque, -np.cross(state[10:13], SPINS[2] * I_R * 600.0
                                                 * np.array([0.0, 0.0, 1.0])), atol=1e-12)


def test_counter_rotating_rotors_tilted_alike_cancel():
    state = initial_state()
    state[10:13] = (0.3, 0.5, -0.2)
    speeds = [692.0] * 4
    tilts = (([0.2] * 4, [-0.1] * 4), ([5.0] * 4, [-2.0] * 4), ([30.0] * 4, [10.0] * 4))
    torque = _gyroscopic(state, speeds, tilts)
    np.testing.assert_allclose(torque, 0.0, atol=1e-12)
    # Tilted differently they do not: rotor 3 alone tilting gives the 0.692 N m above.
    alone = (([0.0] * 4, [0.0] * 4), ([0.0, 0.0, 5.0, 0.0], NONE4), (NONE4, NONE4))
    assert np.linalg.norm(_gyroscopic(initial_state(), speeds, alone)) == pytest.approx(0.692)


def _world_momentum(plant, tilt_inertia):
    """R (J omega + sum_i h_i), world axes: the body's and the rotors' angular momentum."""
    x = plant.state
    omega = x[10:13]
    total = np.asarray(VEHICLE.inertia_kg_m2) * omega
    alpha, beta = plant.actuators.alpha_rad, plant.actuators.beta_rad
    rate_alpha, rate_beta = plant._tilt_rates
    for i in range(4):
        a, b = alpha[i], beta[i]
        n = np.array([math.sin(a) * math.cos(b), -math.sin(b), math.cos(a) * math.cos(b)])
        relative = (rate_alpha[i] * np.array([0.0, 1.0, 0.0])
                    + rate_beta[i] * np.array([math.cos(a), 0.0, -math.sin(a)]))
        total = total + SPINS[i] * I_R * plant.rotor_speeds_radps[i] * n + tilt_inertia * relative
    return np.array(rotation_values(x[6:10])).reshape(3, 3) @ total


@pytest.mark.parametrize('tilt_inertia, tolerance', [(0.0, 1e-10), (3e-4, 5e-6)])
def test_angular_momentum_of_rotors_and_body_is_conserved(tilt_inertia, tolerance):
    """No external torque (s_f ~ 0, s_m = 0, no gravity, still air): the rotors spin up
    unequally (spin-up reactions), tilt (gyroscopic and assembly reactions) and the body
    tumbles; R (J omega + sum h_i) stays put to integration accuracy: RK4's for the rotors
    (2e-11 relative over 2 s at 1 ms), first order in the step for the tilting assemblies
    (3e-6 at 1 ms, 1.5e-6 at 0.5 ms: their acceleration is the change of the servo's
    per-step rate, spread over the step)."""
    vehicle = VehicleParams(thrust_coeff=1e-18, torque_coeff=0.0, gravity_mps2=0.0)
    rotor = RotorParams(inertia_kg_m2=I_R, tilt_inertia_kg_m2=tilt_inertia,
                        motor_time_constant_s=0.05)
    state = initial_state()
    state[10:13] = (0.5, -0.3, 0.8)
    plant = Plant(vehicle, rotor=rotor, state=state,
                  actuators=ActuatorParams(tilt_bandwidth_hz=2.0))
    before = _world_momentum(plant, tilt_inertia)
    # thrust commands through the tiny s_f: speeds toward 300, 700, 900, 500 rad/s
    thrust = 1e-18 * np.array([300.0, 700.0, 900.0, 500.0]) ** 2
    plant.step(thrust, np.array([0.4, -0.2, 0.3, 0.1]), np.array([-0.3, 0.2, 0.1, 0.4]),
               STILL, steps=2000)
    after = _world_momentum(plant, tilt_inertia)
    assert np.linalg.norm(plant.rotor_speeds_radps - (300.0, 700.0, 900.0, 500.0)) < 1.0
    assert abs(plant.actuators.alpha_rad[0]) > 0.3       # the tilts moved
    assert np.linalg.norm(before) > 0.1
    assert np.linalg.norm(after - before) <= tolerance * np.linalg.norm(before)


def test_a_step_in_commanded_speed_follows_the_motor_time_constant():
    tau = 0.03
    rotor = RotorParams(motor_time_constant_s=tau, speed_max_radps=1100.0)
    plant = Plant(VEHICLE, rotor=rotor, state=initial_state((0.0, 0.0, 100.0)))
    hover = np.full(4, VEHICLE.hover_thrust_n)
    plant.step(hover, ZEROS, ZEROS, STILL, steps=1000)     # settled at hover speed
    low = math.sqrt(VEHICLE.hover_thrust_n / VEHICLE.thrust_coeff)
    np.testing.assert_allclose(plant.rotor_speeds_radps, low, rtol=1e-12)
    for target in (900.0, 300.0):   # a large and a small step; thrust goes with Omega^2
        start = plant.rotor_speeds_radps[0]
        plant.step(np.full(4, VEHICLE.thrust_coeff * target ** 2), ZEROS, ZEROS, STILL,
                   steps=30)
        expected = target + (start - target) * math.exp(-1.0)
        np.testing.assert_allclose(plant.rotor_speeds_radps, expected, rtol=1e-8)
        plant.step(np.full(4, VEHICLE.thrust_coeff * target ** 2), ZEROS, ZEROS, STILL,
                   steps=500)
    # Commands beyond the limit settle on it.
    plant.step(np.full(4, 100.0), ZEROS, ZEROS, STILL, steps=1000)
    np.testing.assert_allclose(plant.rotor_speeds_radps, 1100.0, rtol=1e-9)


def test_speed_limits_sweep_without_a_jump():
    limits = (100.0, 1000.0)
    thrust = np.linspace(0.0, 2 * VEHICLE.thrust_coeff * 1000.0 ** 2, 2001)
    speeds = [rotor_physics.speed_command(SCALAR, t, 1.0 / VEHICLE.thrust_coeff, *limits)
              for t in thrust]
    assert min(speeds) == 100.0 and max(speeds) == 1000.0
    assert np.max(np.abs(np.diff(speeds))) < 5.0


@pytest.mark.parametrize('speed', [1.0, 2.0, 4.0, 8.0])
def test_h_force_is_linear_in_the_in_plane_airspeed(speed):
    """Level, at rest, a horizontal wind of `speed` m/s plus a vertical part (along n: no
    H-force): H = -k_d Omega v_perp per rotor, so the four give 4 k_d Omega v_air."""
    k_d = 4.7e-4
    speeds = [692.0] * 4
    air = (speed * 0.6, speed * 0.8, 3.0)
    held = ((NONE4, NONE4), (NONE4, NONE4), (NONE4, NONE4))
    _, with_drag = _torque(initial_state(), speeds, held, RotorParams(drag_coeff=k_d), air)
    _, without = _torque(initial_state(), speeds, held, RotorParams(speed_min_radps=1e-9), air)
    np.testing.assert_allclose(with_drag - without,
                               4 * k_d * 692.0 * np.array([air[0], air[1], 0.0]), atol=1e-12)


def test_flapping_moment_is_minus_k_flap_omega_v_cross_n():
    k_flap = 1e-4
    held = ((NONE4, NONE4), (NONE4, NONE4), (NONE4, NONE4))
    speeds = [500.0] * 4
    air = (2.0, -1.0, 0.0)
    on, _ = _torque(initial_state(), speeds, held, RotorParams(flap_coeff=k_flap), air)
    off, _ = _torque(initial_state(), speeds, held, RotorParams(speed_min_radps=1e-9), air)
    hub = -np.asarray(air)        # the hubs move through the air at -v_air
    expected = 4 * -k_flap * 500.0 * np.cross(hub, (0.0, 0.0, 1.0))
    np.testing.assert_allclose(on - off, expected, atol=1e-12)


GROUND = GroundParams(enabled=True, height_m=0.0, crash_speed_mps=2.0)


def test_the_vehicle_rests_on_the_ground_at_zero_thrust():
    plant = Plant(VEHICLE, ground=GROUND)
    plant.step(ZEROS, ZEROS, ZEROS, STILL, steps=2000)
    assert plant.position_m[2] == 0.0 and np.all(plant.velocity_world_mps == 0.0)
    assert plant.crash is None


@pytest.mark.parametrize('ratio', [0.98, 0.995, 0.9999, 1.0001, 1.005, 1.02])
def test_lift_off_exactly_when_thrust_exceeds_weight(ratio):
    plant = Plant(VEHICLE, ground=GROUND)
    plant.step(np.full(4, ratio * VEHICLE.hover_thrust_n), ZEROS, ZEROS, STILL, steps=1000)
    height = plant.position_m[2]
    if ratio < 1.0:
        assert height == 0.0
    else:   # z = (ratio - 1) g t^2 / 2 after t = 1 s: no jump at the limit
        assert height == pytest.approx(0.5 * (ratio - 1.0) * 9.8, rel=1e-3)


def test_lift_off_with_the_motor_model_and_rotor_physics():
    rotor = RotorParams(inertia_kg_m2=I_R, motor_time_constant_s=0.03, drag_coeff=4.7e-4)
    plant = Plant(VEHICLE, ground=GROUND, rotor=rotor)
    plant.step(np.full(4, 1.05 * VEHICLE.hover_thrust_n), ZEROS, ZEROS, STILL, steps=1000)
    assert 0.1 < plant.position_m[2] < 0.5 * 0.05 * 9.8
    assert plant.crash is None


@pytest.mark.parametrize('height, crashed', [(0.1, False), (0.2, False), (0.21, True),
                                             (1.0, True)])
def test_a_fast_touch_down_is_a_crash(height, crashed):
    plant = Plant(VEHICLE, ground=GROUND, state=initial_state((0.0, 0.0, height)))
    plant.step(ZEROS, ZEROS, ZEROS, STILL, steps=1000)
    impact = math.sqrt(2 * 9.8 * height)         # 2 m/s is a 0.204 m drop
    assert (plant.crash is not None) == crashed
    if crashed:
        t_s, speed = plant.crash
        assert speed == pytest.approx(impact, abs=0.01)
        assert t_s == pytest.approx(math.sqrt(2 * height / 9.8), abs=0.0011)
        frozen = plant.state
        plant.step(np.full(4, 30.0), ZEROS, ZEROS, STILL, steps=100)   # the run is over
        np.testing.assert_array_equal(plant.state, frozen)
    assert plant.position_m[2] == 0.0


def test_off_by_default_and_bad_values_name_the_parameter():
    assert not RotorParams().enabled and not GroundParams().enabled
    with pytest.raises(SimError, match='rotor.inertia_kg_m2 must be >= 0'):
        RotorParams(inertia_kg_m2=-1.0)
    with pytest.raises(SimError, match='rotor.speed_max_radps must exceed'):
        RotorParams(speed_min_radps=100.0, speed_max_radps=50.0)
    with pytest.raises(SimError, match='ground.crash_speed_mps must be > 0'):
        GroundParams(crash_speed_mps=0.0)
