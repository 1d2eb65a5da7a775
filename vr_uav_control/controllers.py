"""ARCFC (Eq. 28), its CFC baseline (P1 + P2) and the paper's SMC baseline (Sec. 6.3).

Servo constraint A q_dot = b (Eq. 15) for tracking: A = I6, b = qd_dot - K (q - qd), so
c = qd_ddot - K (q_dot - qd_dot) (Eq. 16) and lambda = A q_dot - b (Eq. 17). With A = I the
pseudo-inverse form of P1 (Eq. 20) reduces to M c + C q_dot + G + W_bar and
Q = M A^T (A A^T)^-1 P^-1 to M P^-1; `general_constraint_force` keeps the full form so a test
can show the two agree. The uncertainty bound is Pi = eta ||A|| with ||A|| = 1 (Eq. 60).

The QUAV baseline (`vehicle_kind: quav`, Sec. 6.2) flies as a conventional quadrotor: its
thrust is locked to body z, so the force the law asks is turned into a collective thrust
along body z whose world-vertical part is the law's vertical force (`collective_thrust_force`);
the horizontal part is dropped (no tilting rotors to make it), the torques are kept.
"""
from dataclasses import dataclass, fields
import math

import numpy as np

from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import wrap_angle, wrap_angle_value
from vr_uav_control.model import (
    NominalModel,
    body_wrench_values,
    inverse_dynamics_values,
    term_lanes,
)
from vr_uav_msgs_py.parameters import GAINS
from vr_uav_msgs_py.roster import CONTROLLER_KINDS, VEHICLE_KINDS
from vr_uav_sim.lanes import SCALAR, norm
from vr_uav_sim.vehicle import build_dataclass

SIX = 6
MAY_BE_ZERO = frozenset({'smc_phi'})   # Phi = 0 is pure switching SMC; every other gain > 0
GAIN_SPECS = {spec.name.removeprefix('gains.'): spec for spec in GAINS}   # ranges per entry
_IS_ANGLE = (False, False, False, True, True, True)   # q = [p, w]: the Euler part wraps
# QUAV collective thrust: the floor of R[2,2] = cos(roll) cos(pitch) it divides by (ours).
# Past ~84 deg of tilt (or inverted) the thrust stops growing, at 10 x the vertical demand;
# the allocator clips each rotor to its limits anyway.
QUAV_MIN_TILT_COS = 0.1


@dataclass(frozen=True)
class ControllerGains:
    """Design constants. The paper gives none for ARCFC; ours worked in a numpy check. Their
    values live in one table, the base config (config/vr_uav.yaml `gains:`)."""

    K: tuple            # servo-constraint gain (Eq. 15), 6 entries, 1/s
    nu: float           # P2 gain (Eq. 23), 1/s
    P: tuple            # diag of P > 0 (Eq. 21), 6 entries
    sigma1: float       # adaptation gain (Eq. 61)
    sigma2: float       # leakage (Eq. 61), 1/s
    xi: float           # boundary layer of gamma (Eq. 31)
    eta_hat0: float     # initial eta_hat (Eq. 61)
    eta_hat_max: float  # clamp on eta_hat (ours, anti-windup)
    smc_gamma: tuple    # Gamma, Sec. 6.3, 6 entries, 1/s
    smc_xi: tuple       # Xi (switching gain), Sec. 6.3, 6 entries
    smc_phi: tuple      # Phi, Sec. 6.3, 6 entries, 1/s

    def __post_init__(self):
        for field in fields(self):
            value = getattr(self, field.name)
            values = value if isinstance(value, tuple) else (value,)
            if isinstance(value, tuple) and len(values) != SIX:
                raise ControlError(f'gains.{field.name} must have 6 entries (got {len(values)})')
            for entry, number in enumerate(values):
                if not math.isfinite(float(number)):
                    raise ControlError(f'gains.{field.name} must be finite (got {number!r})')
                if field.name in MAY_BE_ZERO:
                    if number < 0.0:
                        raise ControlError(f'gains.{field.name} must be >= 0 (got {number!r})')
                elif not number > 0.0:
                    raise ControlError(f'gains.{field.name} must be > 0 (got {number!r})')
                spec = GAIN_SPECS[field.name]
                if spec.high is not None and number > spec.high:
                    where = f'[{entry}]' if isinstance(value, tuple) else ''
                    raise ControlError(f'gains.{field.name}{where} must be {spec.limit()} '
                                       f'(got {number!r})')
        if self.eta_hat0 > self.eta_hat_max:
            raise ControlError(f'gains.eta_hat0 must be <= eta_hat_max ({self.eta_hat_max}) '
                               f'(got {self.eta_hat0})')
        for name in ('K', 'P', 'smc_gamma', 'smc_xi', 'smc_phi'):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))

    @classmethod
    def from_mapping(cls, mapping):
        return build_dataclass(cls, mapping, 'gains', ControlError)


@dataclass(frozen=True)
class Reference:
    """Desired generalized coordinates and their derivatives (world position, ZYX Euler)."""

    q: np.ndarray        # (6,) [p (m), w (rad)]
    q_dot: np.ndarray    # (6,) m/s, rad/s (Euler rates)
    q_ddot: np.ndarray   # (6,) m/s^2, rad/s^2


@dataclass(frozen=True)
class ControlOutput:
    force_body_n: np.ndarray       # (3,) commanded force, base_link
    torque_body_nm: np.ndarray     # (3,) commanded torque about the CoM, base_link
    generalized_input: np.ndarray  # (6,) H_L = [F_E; T^T tau_B]
    constraint_error: np.ndarray   # (6,) lambda (Eq. 17)
    eta_hat: float                 # adaptive estimate used this tick (Eq. 61)


def tracking_error(q, reference: Reference):
    """E = q - qd with the Euler part wrapped to [-pi, pi)."""
    error = q - reference.q
    error[3:] = wrap_angle(error[3:])
    return error


def _floats(vector):
    """A vector (array or sequence) as a list of floats."""
    return np.asarray(vector, dtype=float).tolist()


def general_constraint_force(mass_matrix, A, c, bias):
    """P1 = M^(1/2) (A M^(-1/2))^+ [c + A M^-1 bias] (Eq. 20), via eigh of the SPD M."""
    eigenvalues, eigenvectors = np.linalg.eigh(mass_matrix)
    m_half = (eigenvectors * np.sqrt(eigenvalues)) @ eigenvectors.T
    m_inv_half = (eigenvectors / np.sqrt(eigenvalues)) @ eigenvectors.T
    return m_half @ np.linalg.pinv(A @ m_inv_half) @ (c + A @ np.linalg.solve(mass_matrix, bias))


def general_robust_gain(mass_matrix, A, P):
    """Q = M A^T (A A^T)^-1 P^-1 (Eqs. 23, 29)."""
    return mass_matrix @ A.T @ np.linalg.inv(A @ A.T) @ np.linalg.inv(P)


class Controller:
    """One of ARCFC, CFC or SMC over the nominal model; call `update` once per control tick."""

    def __init__(self, kind, model: NominalModel, gains: ControllerGains, control_dt_s,
                 vehicle_kind='vr_uav'):
        if kind not in CONTROLLER_KINDS:
            raise ControlError(f'controller must be one of {", ".join(CONTROLLER_KINDS)} '
                               f'(got {kind!r})')
        if vehicle_kind not in VEHICLE_KINDS:
            raise ControlError(f'vehicle_kind must be one of {", ".join(VEHICLE_KINDS)} '
                               f'(got {vehicle_kind!r})')
        if not (math.isfinite(control_dt_s) and control_dt_s > 0.0):
            raise ControlError(f'control period must be > 0 s (got {control_dt_s!r})')
        self.kind = kind
        self.vehicle_kind = vehicle_kind
        self.model = model
        self.control_dt_s = float(control_dt_s)
        self.set_gains(gains)
        self.eta_hat = gains.eta_hat0

    def set_gains(self, gains: ControllerGains):
        """Swap gains at run time (eta_hat is kept)."""
        self.gains = gains
        self.law = LawConstants.from_gains(gains, self.control_dt_s)

    def reset_adaptation(self):
        self.eta_hat = self.gains.eta_hat0

    def update(self, q, q_dot, reference: Reference, saturated=False):
        """Control input for state q (6,) [m, rad], q_dot (6,) [m/s, rad/s]; `saturated`
        freezes eta_hat growth.

        The law runs on Python floats through the shared functions below (the batched engine
        runs the same ones on lanes), so every number is the one a batch lane gives.
        """
        law = self.law
        q_values, q_dot_values = q.tolist(), q_dot.tolist()
        reference_q_ddot = _floats(reference.q_ddot)
        error, error_rate, constraint_error, c = servo_terms(
            q_values, q_dot_values, _floats(reference.q), _floats(reference.q_dot),
            reference_q_ddot, law.K)
        mass, inertia, bias, rotation, torque_map = term_lanes(
            SCALAR, *self.model.constants(), q_values[3:], q_dot_values[3:])
        if self.kind == 'smc':
            acceleration = smc_acceleration(SCALAR, law, reference_q_ddot, error,
                                            error_rate)
        else:
            acceleration = constraint_following_acceleration(
                SCALAR, law, self.kind == 'arcfc', c, constraint_error, self.eta_hat)
        command = inverse_dynamics_values(mass, inertia, bias, acceleration)   # P1, Eq. 20
        eta_used = self.eta_hat
        if self.kind == 'arcfc':
            self.eta_hat = adapted_eta(SCALAR, law, constraint_error, self.eta_hat, saturated)
        force_body, torque_body = body_wrench_values(command, rotation, torque_map)
        if self.vehicle_kind == 'quav':
            force_body = collective_thrust_force(SCALAR, command, rotation)
        return ControlOutput(np.array(force_body), np.array(torque_body), np.array(command),
                             np.array(constraint_error), eta_used)


@dataclass(frozen=True)
class LawConstants:
    """The numbers one control law reads every tick, from ControllerGains and the control
    period: floats for one run, or lanes (one entry per run) in the batched engine."""

    K: tuple            # 6, 1/s (Eq. 15)
    p_inv: tuple        # 6, diag of P^-1 (Eq. 21)
    nu: float           # 1/s (Eq. 23)
    xi: float           # boundary layer of gamma (Eq. 31)
    sigma1: float       # adaptation gain (Eq. 61)
    sigma2: float       # leakage, 1/s (Eq. 61)
    leak: float         # exp(-sigma2 dt), 1
    eta_hat_max: float  # anti-windup clamp
    smc_gamma: tuple    # 6, 1/s (Sec. 6.3)
    smc_xi: tuple       # 6
    smc_phi: tuple      # 6, 1/s

    @classmethod
    def from_gains(cls, gains: ControllerGains, control_dt_s):
        return cls(gains.K, tuple(1.0 / p for p in gains.P), gains.nu, gains.xi, gains.sigma1,
                   gains.sigma2, math.exp(-gains.sigma2 * control_dt_s), gains.eta_hat_max,
                   gains.smc_gamma, gains.smc_xi, gains.smc_phi)


def servo_terms(q, q_dot, reference_q, reference_q_dot, reference_q_ddot, K):
    """(E, E_dot, lambda = E_dot + K E (Eq. 17), c = qd_ddot - K E_dot (Eq. 16)), each 6
    numbers, from q, q_dot and the reference (6 numbers each); E as in `tracking_error`."""
    error, error_rate, constraint_error, c = [], [], [], []
    for value, rate, desired, desired_rate, desired_acceleration, k, wraps in zip(
            q, q_dot, reference_q, reference_q_dot, reference_q_ddot, K, _IS_ANGLE,
            strict=True):
        e = wrap_angle_value(value - desired) if wraps else value - desired
        e_dot = rate - desired_rate
        error.append(e)
        error_rate.append(e_dot)
        constraint_error.append(e_dot + k * e)
        c.append(desired_acceleration - k * e_dot)
    return error, error_rate, constraint_error, c


def collective_thrust_force(ops, generalized_input, rotation):
    """The QUAV's body force (0, 0, T), 3 numbers, for H_L (6) and R_B^E (9, row-major): the
    collective thrust T along body z whose world-vertical part T R[2,2] is the law's vertical
    force F_E,z = H_L[2] (R[2,2] floored at QUAV_MIN_TILT_COS). A conventional quadrotor holds
    altitude this way while its attitude is commanded, and drifts with the horizontal part
    T (R[0,2], R[1,2]), which it cannot choose."""
    thrust = generalized_input[2] / ops.maximum(rotation[8], QUAV_MIN_TILT_COS)
    return 0.0, 0.0, thrust


def constraint_following_acceleration(ops, law: LawConstants, adaptive, c, constraint_error,
                                      eta_hat):
    """c - P^-1 (nu lambda + gamma mu Pi) (6 numbers): P1's acceleration with P2 (Eq. 23)
    and, when `adaptive` (ARCFC), P3 (Eq. 29) with the bound Pi = eta_hat (Eq. 60)."""
    nu = law.nu
    if not adaptive:
        return [a - p * (nu * value)
                for a, p, value in zip(c, law.p_inv, constraint_error, strict=True)]
    bound = eta_hat                                                            # Pi, Eq. 60
    mu = [value * bound for value in constraint_error]                         # Eq. 30
    gamma = 1.0 / ops.maximum(norm(mu, ops), law.xi)     # Eq. 31: 1/||mu|| or 1/xi inside xi
    scale = gamma * bound                                    # gamma mu Pi = scale mu
    return [a - p * (nu * value + scale * m)
            for a, p, value, m in zip(c, law.p_inv, constraint_error, mu, strict=True)]


def adapted_eta(ops, law: LawConstants, constraint_error, eta_hat, saturated):
    """eta_hat after one tick of eta_hat_dot = sigma1 ||A|| ||lambda|| - sigma2 eta_hat
    (Eq. 61), exact over dt, clamped to eta_hat_max; the growth term is dropped while the
    allocator reports saturation (anti-windup)."""
    growth = ops.select(saturated, 0.0, law.sigma1 * norm(constraint_error, ops))
    settled = growth / law.sigma2
    return ops.minimum(settled + (eta_hat - settled) * law.leak, law.eta_hat_max)


def smc_acceleration(ops, law: LawConstants, reference_q_ddot, error, error_rate):
    """qd_ddot - Gamma E_dot - Xi sign(S) - Phi S with S = Gamma E + E_dot (Sec. 6.3), the
    acceleration of H = M [...] + C q_dot + G; 6 numbers."""
    acceleration = []
    for desired, e, e_dot, gamma, xi, phi in zip(reference_q_ddot, error, error_rate,
                                                 law.smc_gamma, law.smc_xi, law.smc_phi,
                                                 strict=True):
        surface = gamma * e + e_dot                                            # S
        acceleration.append(desired - gamma * e_dot - xi * ops.sign(surface) - phi * surface)
    return acceleration
