"""Control-oriented model (Eq. 14) in symmetric form, with the nominal (Table 1) parameters.

q = [p, w]. The paper's M = blkdiag(m I, J T) is not symmetric, so the rotational rows are
premultiplied by T^T (virtual work):

    M = blkdiag(m I3, T^T J T),  G = [0, 0, m g, 0, 0, 0]
    C q_dot = [0; T^T (J T_dot w_dot + omega x J omega)],  omega = T w_dot
    H_L = [F_E; T^T tau_B]   (F_E world force, tau_B body torque)
"""
from dataclasses import dataclass

import numpy as np

from vr_uav_control.kinematics import euler_terms
from vr_uav_sim.rotations import cross
from vr_uav_sim.vehicle import VehicleParams


@dataclass(frozen=True)
class ModelTerms:
    """The Eq. 14 terms at one (q, q_dot), and the maps from H_L to a body wrench."""

    mass_kg: float                 # m (translational block of M is m I3)
    rotational_inertia: np.ndarray  # T^T J T (3, 3), the rotational block of M
    bias: np.ndarray               # C q_dot + G (+ nominal W_bar), (6,)
    rotation: np.ndarray           # R_B^E
    euler_rate_matrix: np.ndarray  # T
    euler_rate_inverse: np.ndarray  # T^-1

    @property
    def mass_matrix(self):
        """M = blkdiag(m I3, T^T J T) (6, 6), SPD while cos(theta) != 0."""
        mass_matrix = np.zeros((6, 6))
        mass_matrix[:3, :3] = self.mass_kg * np.eye(3)
        mass_matrix[3:, 3:] = self.rotational_inertia
        return mass_matrix

    def apply_mass(self, acceleration):
        """M @ acceleration without forming M."""
        return np.concatenate((self.mass_kg * acceleration[:3],
                               self.rotational_inertia @ acceleration[3:]))


class NominalModel:
    """Evaluates the Eq. 14 terms at (q, q_dot) for a fixed nominal vehicle."""

    def __init__(self, vehicle: VehicleParams, nominal_disturbance=(0.0,) * 6):
        self.mass_kg = vehicle.mass_kg
        self.inertia = np.asarray(vehicle.inertia_kg_m2)
        self.gravity = np.array([0.0, 0.0, vehicle.mass_kg * vehicle.gravity_mps2])  # g_P
        self.nominal_disturbance = np.asarray(nominal_disturbance, dtype=float)     # W_bar

    def terms(self, q, q_dot):
        euler_rate = q_dot[3:]
        rotation, T, T_dot, T_inverse = euler_terms(q[3:], euler_rate)
        omega = T @ euler_rate                                                    # Eq. 4
        J = self.inertia
        rotational = T.T @ (J * (T_dot @ euler_rate) + cross(omega, J * omega))
        bias = np.concatenate((self.gravity, rotational)) + self.nominal_disturbance
        return ModelTerms(self.mass_kg, T.T @ (J[:, None] * T), bias, rotation, T, T_inverse)


def body_wrench(generalized_input, terms: ModelTerms):
    """(F_B, tau_B) in base_link from H_L = [F_E; T^T tau_B]."""
    force_body = terms.rotation.T @ generalized_input[:3]
    torque_body = terms.euler_rate_inverse.T @ generalized_input[3:]
    return force_body, torque_body


def generalized_input(force_body, torque_body, terms: ModelTerms):
    """H_L = [R F_B; T^T tau_B] (the inverse of `body_wrench`)."""
    return np.concatenate((terms.rotation @ force_body, terms.euler_rate_matrix.T @ torque_body))
