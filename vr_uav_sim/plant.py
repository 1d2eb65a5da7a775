"""The truth: 6-DOF rigid body with four two-axis tilting rotors (Eqs. 8-13), fixed-step RK4.

State x (13,): position p (world, m), velocity v (world, m/s), attitude quaternion q
([w, x, y, z], body -> world), body rates omega_B (rad/s). Accessed only through the
`_P, _V, _Q, _W` slices below.

    m p_dd = R sum_i s_f F_i n_i - m g e_z + F_dist                       (Eqs. 8-10)
    J omega_dot = tau_r - omega x J omega + tau_dist                      (Eqs. 11-13)
    tau_r = sum_i (r_i x s_f F_i n_i + eps_i s_m F_i n_i)                 (Eqs. 7, 12)

F_i is the squared rotor speed; the allocator commands thrust in newtons through the nominal
s_f, so F_i = thrust_cmd / s_f,nominal and the true thrust is s_f,true(t) F_i.

RotorParams and GroundParams (vr_uav_sim.rotor_physics) add what a real vector-rotor has:
rotor gyroscopics, spin-up and tilt reactions, motor speed dynamics (the rotor speeds become
four more RK4 states), rotor drag and flapping, and the ground. All off by default: the plant
then takes exactly the path above.

A RotorFault (vr_uav_sim.faults, `faults.*`) multiplies a rotor's realized thrust from its
time on; `rotor_speeds_radps` (actuator_state, ESC telemetry) reports what the rotor makes.
"""
import numpy as np

from vr_uav_sim import rotor_physics
from vr_uav_sim.actuators import ActuatorModel, ActuatorParams
from vr_uav_sim.aero import DragParams, drag_wrench_values
from vr_uav_sim.errors import SimError
from vr_uav_sim.faults import RotorFault
from vr_uav_sim.lanes import SCALAR, matvec3_transposed, rigid_body_rates, rotation_values
from vr_uav_sim.rotor_physics import GroundParams, RotorParams
from vr_uav_sim.sensors import Measurement
from vr_uav_sim.stepping import rotor_speed_radps
from vr_uav_sim.uncertainty import UncertaintyProfile, check_positive, nominal_profile
from vr_uav_sim.vehicle import REACTION_SIGNS, VehicleParams, require_finite

_P, _V, _Q, _W = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)
STATE_SIZE = 13


def initial_state(position_m=(0.0, 0.0, 0.0)):
    """At rest, level, at `position_m` (world)."""
    state = np.zeros(STATE_SIZE)
    state[_P] = position_m
    state[_Q] = (1.0, 0.0, 0.0, 0.0)
    return state


class Plant:
    """Integrates the true vehicle one fixed step at a time (RK4, quaternion renormalized)."""

    def __init__(self, vehicle: VehicleParams, *, dt_s=1e-3, vehicle_kind='vr_uav',
                 uncertainty: UncertaintyProfile | None = None,
                 actuators: ActuatorParams | None = None, drag: DragParams | None = None,
                 state=None, rotor: RotorParams | None = None,
                 ground: GroundParams | None = None, fault: RotorFault | None = None):
        self.dt_s = require_finite('plant.dt_s', dt_s, low=0.0, low_open=True)
        self.vehicle = vehicle
        self.uncertainty = uncertainty or nominal_profile(vehicle)
        check_positive(self.uncertainty)
        self.drag = drag or DragParams.zero()
        self.actuators = ActuatorModel(actuators or ActuatorParams(), self.dt_s, vehicle_kind,
                                       initial_thrust_n=0.0)
        state = initial_state() if state is None else np.array(state, dtype=float)
        if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
            raise SimError('plant.state must be 13 finite numbers (p, v, q, omega)')
        self._x = state.tolist()
        self.step_index = 0
        self._ideal_actuators = self.actuators.params.ideal
        self._rotor_positions_list = vehicle.rotor_positions_body_m.tolist()
        self._signs = REACTION_SIGNS.tolist()
        self._inv_nominal_sf = 1.0 / vehicle.thrust_coeff
        self.drag_values = drag_terms(self.drag) if self.drag.enabled else None   # derivative's
        self._gravity_mps2 = vehicle.gravity_mps2
        profile = self.uncertainty
        self._truth_terms = profile.terms()
        self._constant_truth = profile.constant
        self._truth_time = None
        self._truth = self._truth_values(0.0)
        constant = self._truth
        # The truth RK4 reads at t: fixed for a nominal plant (looked up once, not per step).
        self._truth_at = (lambda _t_s: constant) if self._constant_truth else self._truth_values
        self.rotor = rotor or RotorParams()
        self.ground = ground or GroundParams()
        self.physical = self.rotor.enabled
        self.crash = None      # (t_s, touch-down speed m/s) of a crash on the ground
        rotor_params = self.rotor
        self._speed_limits = (rotor_params.speed_min_radps, rotor_params.speed_max_radps)
        self._rotor_values = rotor_params.values()
        self._spins = [-sign for sign in self._signs]   # s_i = -eps_i (rotor_physics)
        start = rotor_physics.speed_command(SCALAR, 0.0, self._inv_nominal_sf,
                                            *self._speed_limits)
        self._speeds = [start] * 4                      # Omega_i, rad/s (physical path)
        self._tilt_rates = ([0.0] * 4, [0.0] * 4)       # last step's alpha, beta rates
        self.fault = fault or RotorFault()
        self._factors = [1.0] * 4     # the fault's thrust multipliers of the latest step

    def set_fault(self, fault: RotorFault):
        """Inject (or clear) a rotor fault; it acts from the next plant step at or after
        fault.at_s (vr_uav_sim.faults)."""
        self.fault = fault
        self._factors = [1.0] * 4

    def _faulted(self, thrust_n):
        """thrust_n (4,) as the rotors make it at this step (the fault's factors)."""
        if not self.fault.enabled:
            return thrust_n
        self._factors = self.fault.factors(self.time_s)
        return thrust_n * np.array(self._factors)

    @property
    def time_s(self):
        return self.step_index * self.dt_s

    @property
    def state(self):
        """x (13,): p, v (world), q [w, x, y, z], omega_B; a copy."""
        return np.array(self._x)

    @property
    def position_m(self):
        return np.array(self._x[_P])

    @property
    def velocity_world_mps(self):
        return np.array(self._x[_V])

    @property
    def quaternion_wxyz(self):
        return np.array(self._x[_Q])

    @property
    def angular_velocity_body_radps(self):
        return np.array(self._x[_W])

    def measurement(self):
        """The true state as an odometry sample (velocity in body axes, REP 105)."""
        x = self._x
        state = np.array(x)   # one array and three views: cheaper than three small arrays
        velocity_body = matvec3_transposed(rotation_values(x[_Q]), x[_V])   # R^T v
        return Measurement(state[_P], state[_Q], np.array(velocity_body), state[_W])

    def step(self, thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad, wind, steps=1):
        """Advance `steps` steps of dt_s under held actuator commands and a held wind sample.

        thrust_cmd_n (4,) N through the nominal s_f; tilts (4,) rad; `wind` has
        force_world_n, torque_world_nm, air_velocity_world_mps (world axes).
        """
        disturbance = (_floats(wind.force_world_n), _floats(wind.torque_world_nm),
                       _floats(wind.air_velocity_world_mps))
        if self.physical or self.ground.enabled:
            for _ in range(steps):
                self._physical_step(thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad, disturbance)
            return
        ideal = self._ideal_actuators and not self.fault.enabled
        actuators = self.actuators
        for index in range(steps):
            if index == 0 or not ideal:
                thrust_n, alpha, beta = actuators.step(thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad)
                rotor_sums = self._rotor_sums(self._faulted(thrust_n), alpha, beta)
            self._rk4(rotor_sums, disturbance)

    def _physical_step(self, thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad, disturbance):
        """One plant step with the rotor physics and/or the ground (rotor_physics)."""
        if self.crash is not None:   # the run is over: the wreck stays where it hit
            self.actuators.step(thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad)
            self.step_index += 1
            return
        start_alpha = self.actuators.alpha_rad.tolist()
        start_beta = self.actuators.beta_rad.tolist()
        thrust_n, alpha, beta = self.actuators.step(thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad)
        thrust_n = self._faulted(thrust_n)
        if self.physical:
            commands, held, self._tilt_rates = physical_inputs(
                SCALAR, self._rotor_positions_list, self._spins, self._inv_nominal_sf,
                self._speed_limits, thrust_n.tolist(), (start_alpha, start_beta),
                (alpha.tolist(), beta.tolist()), self._tilt_rates, self.dt_s)
            if self._rotor_values[2] == 0.0:   # ideal motor: the speed is the command
                self._speeds = list(commands)
            x = rotor_physics.rk4_step(SCALAR, self._x + self._speeds, self.time_s, self.dt_s,
                                       self._truth_at, held, disturbance,
                                       self.drag_values, self._gravity_mps2,
                                       self._rotor_values)
            self._x, self._speeds = x[:STATE_SIZE], x[STATE_SIZE:]
            self.step_index += 1
        else:
            self._rk4(self._rotor_sums(thrust_n, alpha, beta), disturbance)
        if self.ground.enabled:
            self._x, touched, speed = rotor_physics.ground_contact(SCALAR, self._x,
                                                                   self.ground.height_m)
            if touched and speed > self.ground.crash_speed_mps:
                self.crash = (self.time_s, speed)

    @property
    def rotor_speeds_radps(self):
        """Omega_i (4,) rad/s: the motor model's speeds (physical path), else sqrt(F_i) of
        the realized thrust through the nominal s_f."""
        if self.physical:
            return np.array(self._speeds)
        thrust = self.actuators.thrust_n
        if self.fault.enabled:
            thrust = thrust * np.array(self._factors)
        return rotor_speed_radps(thrust, self.vehicle.thrust_coeff)

    def _rotor_sums(self, thrust_n, alpha, beta):
        return rotor_sums(SCALAR, self._rotor_positions_list, self._signs, self._inv_nominal_sf,
                          thrust_n.tolist(), alpha.tolist(), beta.tolist())

    def _rk4(self, rotor_sums, disturbance):
        self._x = rk4_step(SCALAR, self._x, self.time_s, self.dt_s, self._truth_at, rotor_sums,
                           disturbance, self.drag_values, self._gravity_mps2)
        self.step_index += 1

    def _truth_values(self, t_s):
        """[m kg, Jxx, Jyy, Jzz kg m^2, s_f, s_m] at t_s; RK4's two mid-point stages share one
        evaluation. Floats, not TrueParams: it is read four times per step."""
        if t_s != self._truth_time:
            self._truth_time = t_s
            self._truth = [term.at(t_s) for term in self._truth_terms]
        return self._truth

    def energy_j(self):
        """Kinetic + potential energy of the nominal body (for conservation checks), J."""
        mass_kg, jxx, jyy, jzz, _, _ = self._truth
        state = self.state
        velocity, omega = state[_V], state[_W]
        return (0.5 * mass_kg * velocity @ velocity
                + 0.5 * omega @ (np.asarray((jxx, jyy, jzz)) * omega)
                + mass_kg * self.vehicle.gravity_mps2 * state[_P][2])


def physical_inputs(ops, positions, spins, inv_nominal_sf, speed_limits, thrust_n, start_tilts,
                    end_tilts, last_rates, dt_s):
    """(speed commands (4), rotor_physics.derivative's `held`, this step's tilt rates) of one
    plant step: the tilts move linearly from start_tilts to end_tilts ((alpha (4), beta (4))
    rad), their acceleration is the change of rate from last_rates over the step."""
    commands = [rotor_physics.speed_command(ops, thrust, inv_nominal_sf, *speed_limits)
                for thrust in thrust_n]
    inverse_dt = 1.0 / dt_s
    rates = tuple([(end - start) * inverse_dt for start, end in zip(starts, ends, strict=True)]
                  for starts, ends in zip(start_tilts, end_tilts, strict=True))
    accelerations = tuple([(rate - last) * inverse_dt
                           for rate, last in zip(now, before, strict=True)]
                          for now, before in zip(rates, last_rates, strict=True))
    held = (positions, spins, commands, tuple(start_tilts), rates, accelerations)
    return commands, held, rates


def drag_terms(drag: DragParams):
    """(0.5 rho CdA per body axis (3,) N s^2/m^2, centre of pressure (3,) m, enabled None)
    as floats: what `derivative` reads."""
    return tuple(drag.half_rho_cda_body), tuple(drag.center_of_pressure_body_m), None


def rotor_sums(ops, rotor_positions, signs, inv_nominal_sf, thrust_n, alpha, beta):
    """(sum F_i n_i, sum r_i x F_i n_i, sum eps_i F_i n_i), each 3 numbers (Eqs. 6, 9, 12).

    thrust_n, alpha, beta: 4 numbers each (N through the nominal s_f, rad); rotor_positions
    4 x (x, y, z) m, signs the 4 eps_i; numbers are floats or lanes (vr_uav_sim.lanes).
    """
    nx = ny = nz = ax = ay = az = ex = ey = ez = 0.0
    for (rx, ry, rz), sign, thrust, a, b in zip(rotor_positions, signs, thrust_n, alpha, beta,
                                                strict=True):
        rotor_sq_speed = thrust * inv_nominal_sf                                # F_i
        cos_b = ops.cos(b)
        ux = rotor_sq_speed * ops.sin(a) * cos_b                                # F_i n_i
        uy = -rotor_sq_speed * ops.sin(b)
        uz = rotor_sq_speed * ops.cos(a) * cos_b
        nx += ux
        ny += uy
        nz += uz
        ax += ry * uz - rz * uy                                                 # r_i x F_i n_i
        ay += rz * ux - rx * uz
        az += rx * uy - ry * ux
        ex += sign * ux                                                         # eps_i F_i n_i
        ey += sign * uy
        ez += sign * uz
    return (nx, ny, nz), (ax, ay, az), (ex, ey, ez)


def derivative(ops, x, truth, rotor_sums, disturbance, drag, gravity_mps2):
    """dx/dt (13 numbers) of the state x (13 numbers) under the true parameters
    truth = (m kg, Jxx, Jyy, Jzz kg m^2, s_f, s_m), the held rotor sums, the wind
    disturbance (force world N, torque world N m, air velocity world m/s; 3 numbers each)
    and drag (drag_terms(...) or None; in a batch its `enabled` lanes say which runs have
    drag). Eqs. 8-13, written out in scalars."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
    mass, jx, jy, jz, sf, sm = truth
    (nx, ny, nz), (ax, ay, az), (ex, ey, ez) = rotor_sums
    (dfx, dfy, dfz), (dtx, dty, dtz), air_velocity = disturbance
    rotation = rotation_values((qw, qx, qy, qz))                                # R_B^E
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    fbx, fby, fbz = sf * nx, sf * ny, sf * nz                                   # Eq. 9, body
    fx = r00 * fbx + r01 * fby + r02 * fbz + dfx                                # Eq. 8, world
    fy = r10 * fbx + r11 * fby + r12 * fbz + dfy
    fz = r20 * fbx + r21 * fby + r22 * fbz + dfz
    tx = sf * ax + sm * ex + r00 * dtx + r10 * dty + r20 * dtz                  # Eq. 12 + R^T tau
    ty = sf * ay + sm * ey + r01 * dtx + r11 * dty + r21 * dtz
    tz = sf * az + sm * ez + r02 * dtx + r12 * dty + r22 * dtz
    if drag is not None:
        coefficients, centre, enabled = drag
        force, torque = drag_wrench_values(ops, (coefficients, centre), air_velocity,
                                           (vx, vy, vz), rotation)
        with_drag = [a + b for a, b in zip((fx, fy, fz, tx, ty, tz), (*force, *torque),
                                           strict=True)]
        if enabled is not None:   # lanes: only the runs that have drag
            with_drag = [ops.select(enabled, a, b) for a, b in zip(
                with_drag, (fx, fy, fz, tx, ty, tz), strict=True)]
        fx, fy, fz, tx, ty, tz = with_drag
    return rigid_body_rates(x, (fx, fy, fz), (tx, ty, tz), mass, (jx, jy, jz), gravity_mps2)


def rk4_step(ops, x, t0_s, h_s, truth_at, rotor_sums, disturbance, drag, gravity_mps2):
    """x (13 numbers) after one RK4 step of h_s from t0_s, quaternion renormalized;
    truth_at(t_s) gives the true parameters (see `derivative`)."""
    half = 0.5 * h_s
    k1 = derivative(ops, x, truth_at(t0_s), rotor_sums, disturbance, drag, gravity_mps2)
    middle = truth_at(t0_s + half)
    k2 = derivative(ops, _axpy(x, half, k1), middle, rotor_sums, disturbance, drag,
                    gravity_mps2)
    k3 = derivative(ops, _axpy(x, half, k2), middle, rotor_sums, disturbance, drag,
                    gravity_mps2)
    k4 = derivative(ops, _axpy(x, h_s, k3), truth_at(t0_s + h_s), rotor_sums, disturbance,
                    drag, gravity_mps2)
    sixth = h_s / 6.0
    x = [a + sixth * (b1 + 2.0 * (b2 + b3) + b4)
         for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
    qw, qx, qy, qz = x[_Q]
    norm = ops.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    x[_Q] = (qw / norm, qx / norm, qy / norm, qz / norm)
    return x


def _floats(vector):
    """A 3-vector (array or sequence) as a tuple of floats (cheaper than a generator)."""
    return tuple(np.asarray(vector, dtype=float).tolist())


def _axpy(x, scale, k):
    """x + scale * k for lists of floats (an RK4 stage)."""
    return [a + scale * b for a, b in zip(x, k, strict=True)]
