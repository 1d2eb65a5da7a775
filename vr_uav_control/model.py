"""Control-oriented model (Eq. 14) in symmetric form, with the nominal (Table 1) parameters.

q = [p, w]. The paper's M = blkdiag(m I, J T) is not symmetric, so the rotational rows are
premultiplied by T^T (virtual work):

    M = blkdiag(m I3, T^T J T),  G = [0, 0, m g, 0, 0, 0]
    C q_dot = [0; T^T (J T_dot w_dot + omega x J omega)],  omega = T w_dot
    H_L = [F_E; T^T tau_B]   (F_E world force, tau_B body torque)
"""
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vr_uav_control.kinematics import euler_rate_matrix
from vr_uav_sim.lanes import SCALAR, matvec3, matvec3_transposed
from vr_uav_sim.vehicle import VehicleParams


@dataclass(frozen=True)
class ModelTerms:
    """The Eq. 14 terms at one (q, q_dot), and the maps from H_L to a body wrench."""

    mass_kg: float                  # m (translational block of M is m I3)
    rotational_inertia: np.ndarray  # T^T J T (3, 3), the rotational block of M
    bias: np.ndarray                # C q_dot + G (+ nominal W_bar), (6,)
    rotation: np.ndarray            # R_B^E (3, 3)
    euler_rad: np.ndarray           # w = [phi, theta, psi] the terms were evaluated at
    torque_map: np.ndarray          # T^-T (3, 3): tau_B = T^-T H_L[3:]

    @property
    def mass_matrix(self):
        """M = blkdiag(m I3, T^T J T) (6, 6), SPD while cos(theta) != 0."""
        mass_matrix = np.zeros((6, 6))
        mass_matrix[:3, :3] = self.mass_kg * np.eye(3)
        mass_matrix[3:, 3:] = self.rotational_inertia
        return mass_matrix

    @property
    def euler_rate_matrix(self):
        """T(w) of Eq. 4."""
        return euler_rate_matrix(self.euler_rad)

    def apply_mass(self, acceleration):
        """M @ acceleration without forming M."""
        return np.concatenate((self.mass_kg * acceleration[:3],
                               matvec3(self.rotational_inertia.ravel().tolist(),
                                       np.asarray(acceleration[3:]).tolist())))


class TermValues(NamedTuple):
    """The Eq. 14 terms in the form the controller reads every tick (no 6 x 6 arrays)."""

    mass_kg: float                  # m
    rotational_inertia: np.ndarray  # T^T J T (3, 3)
    bias: list                      # C q_dot + G (+ nominal W_bar), 6 floats
    rotation: np.ndarray            # R_B^E (3, 3)
    torque_map: np.ndarray          # T^-T (3, 3)


def inverse_dynamics(terms: TermValues, acceleration):
    """H_L = M acceleration + C q_dot + G (Eq. 14), (6,), from 6 floats (m/s^2, rad/s^2)."""
    return np.array(inverse_dynamics_values(
        terms.mass_kg, terms.rotational_inertia.ravel().tolist(), terms.bias, acceleration))


class NominalModel:
    """Evaluates the Eq. 14 terms at (q, q_dot) for a fixed nominal vehicle."""

    def __init__(self, vehicle: VehicleParams, nominal_disturbance=(0.0,) * 6):
        self.mass_kg = vehicle.mass_kg
        self.inertia = tuple(vehicle.inertia_kg_m2)
        self.gravity = np.array([0.0, 0.0, vehicle.mass_kg * vehicle.gravity_mps2])  # g_P
        self.nominal_disturbance = np.asarray(nominal_disturbance, dtype=float)     # W_bar
        self._gravity_force = float(self.gravity[2])
        self._nominal_disturbance = tuple(self.nominal_disturbance.tolist())

    def constants(self):
        """(m kg, (Jxx, Jyy, Jzz) kg m^2, m g N, W_bar (6)): what `term_lanes` reads."""
        return self.mass_kg, self.inertia, self._gravity_force, self._nominal_disturbance

    def terms(self, q, q_dot):
        """M, C q_dot + G at q (6,) [m, rad], q_dot (6,) [m/s, rad/s] as ModelTerms."""
        values = self.term_values(q.tolist()[3:], q_dot.tolist()[3:])
        return ModelTerms(self.mass_kg, values.rotational_inertia, np.array(values.bias),
                          values.rotation, q[3:], values.torque_map)

    def term_values(self, euler_rad, euler_rate_radps):
        """The Eq. 14 terms at w, w_dot (3 floats each, rad and rad/s) as TermValues."""
        _, inertia, bias, rotation, torque_map = term_lanes(
            SCALAR, self.mass_kg, self.inertia, self._gravity_force,
            self._nominal_disturbance, euler_rad, euler_rate_radps)
        # The three 3 x 3 matrices from one flat array: numpy's cost is per call, not per entry.
        block = np.fromiter((*inertia, *rotation, *torque_map), float, 27).reshape(3, 3, 3)
        return TermValues(self.mass_kg, block[0], bias, block[1], block[2])


def term_lanes(ops, mass_kg, inertia, gravity_force_n, nominal_disturbance, euler_rad,
               euler_rate_radps):
    """The Eq. 14 terms on numbers (floats, or lanes of vr_uav_sim.lanes): (m, T^T J T as 9
    numbers row-major, C q_dot + G + W_bar as 6, R_B^E as 9, T^-T as 9).

    inertia (Jxx, Jyy, Jzz) kg m^2, gravity_force_n = m g, nominal_disturbance W_bar (6),
    euler_rad w and euler_rate_radps w_dot (3 each). The products T^T J T and
    T^T (J T_dot w_dot + omega x J omega) are expanded by hand from T and dT/dt of Eq. 4
    (kinematics.euler_rate_matrix[_dot]); a test checks them against the matrix forms.
    """
    phi, theta, psi = euler_rad
    phi_dot, theta_dot, psi_dot = euler_rate_radps
    sf, cf = ops.sin(phi), ops.cos(phi)
    st, ct = ops.sin(theta), ops.cos(theta)
    sp, cp = ops.sin(psi), ops.cos(psi)
    jx, jy, jz = inertia
    # omega = T w_dot (Eq. 4) and T_dot w_dot.
    wx = phi_dot - st * psi_dot
    wy = cf * theta_dot + sf * ct * psi_dot
    wz = -sf * theta_dot + cf * ct * psi_dot
    dx = -ct * theta_dot * psi_dot
    dy = -sf * phi_dot * theta_dot + (cf * ct * phi_dot - sf * st * theta_dot) * psi_dot
    dz = -cf * phi_dot * theta_dot + (-sf * ct * phi_dot - cf * st * theta_dot) * psi_dot
    # v = J T_dot w_dot + omega x J omega, then T^T v.
    vx = jx * dx + (jz - jy) * wy * wz
    vy = jy * dy + (jx - jz) * wz * wx
    vz = jz * dz + (jy - jx) * wx * wy
    # C q_dot + G, plus the nominal W_bar entry by entry.
    w0, w1, w2, w3, w4, w5 = nominal_disturbance
    bias = [0.0 + w0, 0.0 + w1, gravity_force_n + w2, vx + w3,
            (cf * vy - sf * vz) + w4, (-st * vx + sf * ct * vy + cf * ct * vz) + w5]
    m13 = -jx * st
    m23 = (jy - jz) * sf * cf * ct
    m22 = jy * cf * cf + jz * sf * sf
    m33 = jx * st * st + (jy * sf * sf + jz * cf * cf) * ct * ct
    sec, tt = 1.0 / ct, st / ct
    inertia_block = (jx, 0.0, m13, 0.0, m22, m23, m13, m23, m33)                # T^T J T
    rotation = (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp,        # Eq. 3
                ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp,
                -st, sf * ct, cf * ct)
    torque_map = (1.0, 0.0, 0.0, sf * tt, cf, sf * sec, cf * tt, -sf, cf * sec)  # T^-T
    return mass_kg, inertia_block, bias, rotation, torque_map


def inverse_dynamics_values(mass_kg, inertia_block, bias, acceleration):
    """H_L = M acceleration + C q_dot + G (Eq. 14) as 6 numbers; inertia_block is T^T J T as
    9 numbers, bias and acceleration 6 each (m/s^2, rad/s^2)."""
    ax, ay, az, p, q, r = acceleration
    tx, ty, tz = matvec3(inertia_block, (p, q, r))
    bx, by, bz, bp, bq, br = bias
    return (mass_kg * ax + bx, mass_kg * ay + by, mass_kg * az + bz, tx + bp, ty + bq, tz + br)


def body_wrench_values(generalized_input, rotation, torque_map):
    """(F_B, tau_B), 3 numbers each, from H_L (6): F_B = R^T H_L[:3], tau_B = T^-T H_L[3:]."""
    return (matvec3_transposed(rotation, generalized_input[:3]),
            matvec3(torque_map, generalized_input[3:]))


def body_wrench(generalized_input, terms: ModelTerms | TermValues):
    """(F_B, tau_B) in base_link from H_L = [F_E; T^T tau_B] (tau_B = T^-T H_L[3:]).

    The products are written out (`body_wrench_values`), as the batched engine computes them.
    """
    force, torque = body_wrench_values(np.asarray(generalized_input, dtype=float).tolist(),
                                       terms.rotation.ravel().tolist(),
                                       terms.torque_map.ravel().tolist())
    return np.array(force), np.array(torque)


def generalized_input(force_body, torque_body, terms: ModelTerms):
    """H_L = [R F_B; T^T tau_B] (the inverse of `body_wrench`)."""
    return np.concatenate((terms.rotation @ force_body, terms.euler_rate_matrix.T @ torque_body))
