"""The truth: 6-DOF rigid body with four two-axis tilting rotors (Eqs. 8-13), fixed-step RK4.

State x (13,): position p (world, m), velocity v (world, m/s), attitude quaternion q
([w, x, y, z], body -> world), body rates omega_B (rad/s). Accessed only through the
`_P, _V, _Q, _W` slices below.

    m p_dd = R sum_i s_f F_i n_i - m g e_z + F_dist                       (Eqs. 8-10)
    J omega_dot = tau_r - omega x J omega + tau_dist                      (Eqs. 11-13)
    tau_r = sum_i (r_i x s_f F_i n_i + eps_i s_m F_i n_i)                 (Eqs. 7, 12)

F_i is the squared rotor speed; the allocator commands thrust in newtons through the nominal
s_f, so F_i = thrust_cmd / s_f,nominal and the true thrust is s_f,true(t) F_i.
"""
import math

import numpy as np

from vr_uav_sim.actuators import ActuatorModel, ActuatorParams
from vr_uav_sim.aero import DragParams, drag_wrench
from vr_uav_sim.errors import SimError
from vr_uav_sim.rotations import rotation_from_quaternion
from vr_uav_sim.sensors import Measurement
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
                 state=None):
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
        self._drag_enabled = self.drag.enabled
        self._gravity_mps2 = vehicle.gravity_mps2
        profile = self.uncertainty
        self._truth_terms = (profile.mass_kg, profile.jxx, profile.jyy, profile.jzz,
                             profile.thrust_coeff, profile.torque_coeff)
        self._constant_truth = profile.constant
        self._truth_time = None
        self._truth = self._truth_values(0.0)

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
        rotation = rotation_from_quaternion(x[_Q])
        # ndarray.dot: the BLAS call of `@` (same bits) at about half the call overhead.
        return Measurement(state[_P], state[_Q], rotation.T.dot(x[_V]), state[_W])

    def step(self, thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad, wind, steps=1):
        """Advance `steps` steps of dt_s under held actuator commands and a held wind sample.

        thrust_cmd_n (4,) N through the nominal s_f; tilts (4,) rad; `wind` has
        force_world_n, torque_world_nm, air_velocity_world_mps (world axes).
        """
        disturbance = (_floats(wind.force_world_n), _floats(wind.torque_world_nm),
                       np.asarray(wind.air_velocity_world_mps, dtype=float))
        ideal = self._ideal_actuators
        actuators = self.actuators
        for index in range(steps):
            if index == 0 or not ideal:
                thrust_n, alpha, beta = actuators.step(thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad)
                rotor_sums = self._rotor_sums(thrust_n, alpha, beta)
            self._rk4(rotor_sums, disturbance)

    def _rotor_sums(self, thrust_n, alpha, beta):
        """(sum F_i n_i, sum r_i x F_i n_i, sum eps_i F_i n_i), each 3 floats (Eqs. 6, 9, 12).

        Scalar locals, not numpy: four rotors are too few for numpy's per-call cost to pay.
        """
        inv_sf = self._inv_nominal_sf
        nx = ny = nz = ax = ay = az = ex = ey = ez = 0.0
        for (rx, ry, rz), sign, thrust, a, b in zip(self._rotor_positions_list, self._signs,
                                                    thrust_n.tolist(), alpha.tolist(),
                                                    beta.tolist(), strict=True):
            rotor_sq_speed = thrust * inv_sf                                        # F_i
            cos_b = math.cos(b)
            ux = rotor_sq_speed * math.sin(a) * cos_b                               # F_i n_i
            uy = -rotor_sq_speed * math.sin(b)
            uz = rotor_sq_speed * math.cos(a) * cos_b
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

    def _rk4(self, rotor_sums, disturbance):
        t0, h = self.time_s, self.dt_s
        half = 0.5 * h
        x = self._x
        k1 = self._derivative(t0, x, rotor_sums, disturbance)
        k2 = self._derivative(t0 + half, _axpy(x, half, k1), rotor_sums, disturbance)
        k3 = self._derivative(t0 + half, _axpy(x, half, k2), rotor_sums, disturbance)
        k4 = self._derivative(t0 + h, _axpy(x, h, k3), rotor_sums, disturbance)
        sixth = h / 6.0
        x = [a + sixth * (b1 + 2.0 * (b2 + b3) + b4)
             for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
        qw, qx, qy, qz = x[_Q]
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        x[_Q] = (qw / norm, qx / norm, qy / norm, qz / norm)
        self._x = x
        self.step_index += 1

    def _truth_values(self, t_s):
        """[m kg, Jxx, Jyy, Jzz kg m^2, s_f, s_m] at t_s; RK4's two mid-point stages share one
        evaluation. Floats, not TrueParams: it is read four times per step."""
        if t_s != self._truth_time:
            self._truth_time = t_s
            self._truth = [term.at(t_s) for term in self._truth_terms]
        return self._truth

    def _derivative(self, t_s, x, rotor_sums, disturbance):
        """dx/dt (13 floats). Scalar arithmetic: numpy calls on 3-vectors cost more than
        the math itself, and this runs four times per 1 ms step."""
        _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
        truth = self._truth if self._constant_truth else self._truth_values(t_s)
        mass, jx, jy, jz, sf, sm = truth
        (nx, ny, nz), (ax, ay, az), (ex, ey, ez) = rotor_sums
        (dfx, dfy, dfz), (dtx, dty, dtz), air_velocity = disturbance
        # R_B^E of the quaternion.
        r00, r01, r02 = (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz),
                         2 * (qx * qz + qw * qy))
        r10, r11, r12 = (2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz),
                         2 * (qy * qz - qw * qx))
        r20, r21, r22 = (2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx),
                         1 - 2 * (qx * qx + qy * qy))
        fbx, fby, fbz = sf * nx, sf * ny, sf * nz                               # Eq. 9, body
        fx = r00 * fbx + r01 * fby + r02 * fbz + dfx                            # Eq. 8, world
        fy = r10 * fbx + r11 * fby + r12 * fbz + dfy
        fz = r20 * fbx + r21 * fby + r22 * fbz + dfz
        tx = sf * ax + sm * ex + r00 * dtx + r10 * dty + r20 * dtz              # Eq. 12 + R^T tau
        ty = sf * ay + sm * ey + r01 * dtx + r11 * dty + r21 * dtz
        tz = sf * az + sm * ez + r02 * dtx + r12 * dty + r22 * dtz
        if self._drag_enabled:
            rotation = np.array(((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)))
            drag_force, drag_torque = drag_wrench(self.drag, air_velocity,
                                                  np.array((vx, vy, vz)), rotation)
            fx, fy, fz = fx + drag_force[0], fy + drag_force[1], fz + drag_force[2]
            tx, ty, tz = tx + drag_torque[0], ty + drag_torque[1], tz + drag_torque[2]
        return [
            vx, vy, vz,
            fx / mass, fy / mass, fz / mass - self._gravity_mps2,
            0.5 * (-qx * wx - qy * wy - qz * wz), 0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx), 0.5 * (qw * wz + qx * wy - qy * wx),
            (tx - (jz - jy) * wy * wz) / jx,                                    # Eq. 13
            (ty - (jx - jz) * wz * wx) / jy,
            (tz - (jy - jx) * wx * wy) / jz,
        ]

    def energy_j(self):
        """Kinetic + potential energy of the nominal body (for conservation checks), J."""
        mass_kg, jxx, jyy, jzz, _, _ = self._truth
        state = self.state
        velocity, omega = state[_V], state[_W]
        return (0.5 * mass_kg * velocity @ velocity
                + 0.5 * omega @ (np.asarray((jxx, jyy, jzz)) * omega)
                + mass_kg * self.vehicle.gravity_mps2 * state[_P][2])


def _floats(vector):
    """A 3-vector (array or sequence) as a tuple of floats (cheaper than a generator)."""
    return tuple(np.asarray(vector, dtype=float).tolist())


def _axpy(x, scale, k):
    """x + scale * k for lists of floats (an RK4 stage)."""
    return [a + scale * b for a, b in zip(x, k, strict=True)]
