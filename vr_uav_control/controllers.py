"""ARCFC (Eq. 28), its CFC baseline (P1 + P2) and the paper's SMC baseline (Sec. 6.3).

Servo constraint A q_dot = b (Eq. 15) for tracking: A = I6, b = qd_dot - K (q - qd), so
c = qd_ddot - K (q_dot - qd_dot) (Eq. 16) and lambda = A q_dot - b (Eq. 17). With A = I the
pseudo-inverse form of P1 (Eq. 20) reduces to M c + C q_dot + G + W_bar and
Q = M A^T (A A^T)^-1 P^-1 to M P^-1; `general_constraint_force` keeps the full form so a test
can show the two agree. The uncertainty bound is Pi = eta ||A|| with ||A|| = 1 (Eq. 60).
"""
from dataclasses import dataclass, fields
import math

import numpy as np

from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import wrap_angle, wrap_angle_value
from vr_uav_control.model import (
    ModelTerms,
    NominalModel,
    body_wrench,
    inverse_dynamics,
)
from vr_uav_msgs_py.roster import CONTROLLER_KINDS
from vr_uav_sim.vehicle import build_dataclass

SIX = 6
MAY_BE_ZERO = frozenset({'smc_phi'})   # Phi = 0 is pure switching SMC; every other gain > 0
_IS_ANGLE = (False, False, False, True, True, True)   # q = [p, w]: the Euler part wraps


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
            for number in values:
                if not math.isfinite(float(number)):
                    raise ControlError(f'gains.{field.name} must be finite (got {number!r})')
                if field.name in MAY_BE_ZERO:
                    if number < 0.0:
                        raise ControlError(f'gains.{field.name} must be >= 0 (got {number!r})')
                elif not number > 0.0:
                    raise ControlError(f'gains.{field.name} must be > 0 (got {number!r})')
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

    def __init__(self, kind, model: NominalModel, gains: ControllerGains, control_dt_s):
        if kind not in CONTROLLER_KINDS:
            raise ControlError(f'controller must be one of {", ".join(CONTROLLER_KINDS)} '
                               f'(got {kind!r})')
        if not (math.isfinite(control_dt_s) and control_dt_s > 0.0):
            raise ControlError(f'control period must be > 0 s (got {control_dt_s!r})')
        self.kind = kind
        self.model = model
        self.control_dt_s = float(control_dt_s)
        self.set_gains(gains)
        self.eta_hat = gains.eta_hat0

    def set_gains(self, gains: ControllerGains):
        """Swap gains at run time (eta_hat is kept)."""
        self.gains = gains
        self._K = gains.K
        self._p_inv = tuple(1.0 / p for p in gains.P)
        self._leak = math.exp(-gains.sigma2 * self.control_dt_s)

    def reset_adaptation(self):
        self.eta_hat = self.gains.eta_hat0

    def update(self, q, q_dot, reference: Reference, saturated=False):
        """Control input for state q (6,) [m, rad], q_dot (6,) [m/s, rad/s]; `saturated`
        freezes eta_hat growth.

        Entry-wise arithmetic runs in one pass over the six axes on Python floats (numpy's
        per-call cost exceeds the work on 6-vectors); matrix products and norms stay numpy
        calls, so every number is the one the vector form gives, bit for bit.
        """
        q_values, q_dot_values = q.tolist(), q_dot.tolist()
        error, error_rate, constraint_error, c = self._servo_terms(q_values, q_dot_values,
                                                                   reference)
        lambda_vector = np.array(constraint_error)
        if self.kind == 'smc':
            terms = self.model.terms(q, q_dot)
            command = self._smc(terms, reference, np.array(error), np.array(error_rate))
        else:
            terms = self.model.term_values(q_values[3:], q_dot_values[3:])
            acceleration = self._constraint_following_acceleration(c, constraint_error)
            command = inverse_dynamics(terms, acceleration)                  # P1, Eq. 20
        eta_used = self.eta_hat
        if self.kind == 'arcfc':
            self._adapt(lambda_vector, saturated)
        force_body, torque_body = body_wrench(command, terms)
        return ControlOutput(force_body, torque_body, command, lambda_vector, eta_used)

    def _servo_terms(self, q_values, q_dot_values, reference):
        """(E, E_dot, lambda = E_dot + K E (Eq. 17), c = qd_ddot - K E_dot (Eq. 16)), each a
        list of 6 floats, from q and q_dot (6 floats each); E as in `tracking_error`."""
        error, error_rate, constraint_error, c = [], [], [], []
        for value, rate, desired, desired_rate, desired_acceleration, k, wraps in zip(
                q_values, q_dot_values, _floats(reference.q), _floats(reference.q_dot),
                _floats(reference.q_ddot), self._K, _IS_ANGLE, strict=True):
            e = wrap_angle_value(value - desired) if wraps else value - desired
            e_dot = rate - desired_rate
            error.append(e)
            error_rate.append(e_dot)
            constraint_error.append(e_dot + k * e)
            c.append(desired_acceleration - k * e_dot)
        return error, error_rate, constraint_error, c

    def _constraint_following_acceleration(self, c, constraint_error):
        """c - P^-1 (nu lambda + gamma mu Pi) (6 floats): P1's acceleration with P2 (Eq. 23)
        and, for ARCFC, P3 (Eq. 29); c and lambda are lists of 6 floats."""
        nu = self.gains.nu
        if self.kind != 'arcfc':
            return [a - p * (nu * value)
                    for a, p, value in zip(c, self._p_inv, constraint_error, strict=True)]
        bound = self.eta_hat                                                   # Pi, Eq. 60
        mu = [value * bound for value in constraint_error]                     # Eq. 30
        mu_vector = np.array(mu)
        mu_norm = math.sqrt(mu_vector.dot(mu_vector))
        gamma = 1.0 / mu_norm if mu_norm > self.gains.xi else 1.0 / self.gains.xi  # Eq. 31
        scale = gamma * bound                                    # gamma mu Pi = scale mu
        return [a - p * (nu * value + scale * m)
                for a, p, value, m in zip(c, self._p_inv, constraint_error, mu, strict=True)]

    def _adapt(self, constraint_error, saturated):
        """eta_hat_dot = sigma1 ||A|| ||lambda|| - sigma2 eta_hat (Eq. 61), exact over dt.

        While the allocator reports saturation the growth term is dropped (anti-windup).
        """
        growth = 0.0 if saturated else self.gains.sigma1 * math.sqrt(
            constraint_error.dot(constraint_error))
        settled = growth / self.gains.sigma2
        self.eta_hat = min(settled + (self.eta_hat - settled) * self._leak,
                           self.gains.eta_hat_max)

    def _smc(self, terms: ModelTerms, reference, error, error_rate):
        """H = M [qd_ddot - Gamma E_dot - Xi sign(S) - Phi S] + C q_dot + G (Sec. 6.3)."""
        g = self.gains
        surface = np.asarray(g.smc_gamma) * error + error_rate                # S
        acceleration = (reference.q_ddot - np.asarray(g.smc_gamma) * error_rate
                        - np.asarray(g.smc_xi) * np.sign(surface)
                        - np.asarray(g.smc_phi) * surface)
        return terms.apply_mass(acceleration) + terms.bias
