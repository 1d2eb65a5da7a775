"""Actuator dynamics (Remark 2 made concrete): rotor lag, tilt servo bandwidth and rate
limit, thrust and tilt limits, and the QUAV's locked tilts.

All effects are off by default (paper scenarios: ideal actuators). Each is exactly
discretized over the plant step, so the behaviour does not depend on the step size beyond
the zero-order hold of the command.
"""
from dataclasses import dataclass
import math

import numpy as np

from vr_uav_msgs_py.roster import VEHICLE_KINDS
from vr_uav_sim.errors import SimError
from vr_uav_sim.vehicle import ROTOR_COUNT, build_dataclass, clip, require_finite


@dataclass(frozen=True)
class ActuatorParams:
    """Limits and dynamics; 0 time constant / inf bandwidth / inf rate = ideal."""

    rotor_time_constant_s: float = 0.0     # first-order lag of rotor thrust, s (0: ideal)
    tilt_bandwidth_hz: float = math.inf    # first-order tilt servo bandwidth, Hz (inf: ideal)
    tilt_rate_limit_radps: float = math.inf  # servo slew limit, rad/s (inf: none)
    thrust_min_n: float = 0.0              # per-rotor thrust floor, N (rotors cannot push)
    thrust_max_n: float = math.inf         # per-rotor thrust ceiling, N
    tilt_max_rad: float = math.inf         # |alpha_i|, |beta_i| mechanical stop, rad

    def __post_init__(self):
        require_finite('actuators.rotor_time_constant_s', self.rotor_time_constant_s, low=0.0)
        _positive_or_inf('actuators.tilt_bandwidth_hz', self.tilt_bandwidth_hz)
        _positive_or_inf('actuators.tilt_rate_limit_radps', self.tilt_rate_limit_radps)
        require_finite('actuators.thrust_min_n', self.thrust_min_n, low=0.0)
        _positive_or_inf('actuators.thrust_max_n', self.thrust_max_n)
        _positive_or_inf('actuators.tilt_max_rad', self.tilt_max_rad)
        if self.thrust_max_n <= self.thrust_min_n:
            raise SimError(f'actuators.thrust_max_n must exceed thrust_min_n '
                         f'({self.thrust_min_n}) (got {self.thrust_max_n})')

    @property
    def ideal(self):
        return (self.rotor_time_constant_s == 0.0 and math.isinf(self.tilt_bandwidth_hz)
                and math.isinf(self.tilt_rate_limit_radps))

    @classmethod
    def from_mapping(cls, mapping):
        return build_dataclass(cls, mapping, 'actuators')


def _limit(values, low, high):
    """clip(values, low, high) as a new float array.

    Inside the limits (strictly, so signed zeros and NaN follow numpy) this is a copy: two
    Python comparisons on four floats cost less than numpy's two ufunc calls at 1 kHz.
    """
    values = np.asarray(values, dtype=float)
    listed = values.tolist()
    if low < min(listed) and max(listed) < high:
        return values.copy()
    return clip(values, low, high)


def _positive_or_inf(name, value):
    if not (math.isinf(value) and value > 0):
        require_finite(name, value, low=0.0, low_open=True)


class ActuatorModel:
    """Realized thrust (N) and tilts (rad) that follow the commands, one plant step at a time."""

    def __init__(self, params: ActuatorParams, dt_s, vehicle_kind='vr_uav',
                 initial_thrust_n=0.0):
        if vehicle_kind not in VEHICLE_KINDS:
            raise SimError(f'vehicle must be one of {", ".join(VEHICLE_KINDS)} '
                         f'(got {vehicle_kind!r})')
        self.params = params
        self.locked_tilts = vehicle_kind == 'quav'
        # Per plant step: 1 - exp(-dt / tau) (1), 1 - exp(-2 pi f dt) (1), slew limit (rad).
        self.rotor_blend = (1.0 if params.rotor_time_constant_s == 0.0
                            else -math.expm1(-dt_s / params.rotor_time_constant_s))
        self.tilt_blend = (1.0 if math.isinf(params.tilt_bandwidth_hz)
                           else -math.expm1(-2.0 * math.pi * params.tilt_bandwidth_hz * dt_s))
        self.tilt_step_max_rad = params.tilt_rate_limit_radps * dt_s
        self.thrust_n = np.full(ROTOR_COUNT, float(initial_thrust_n))
        self.alpha_rad = np.zeros(ROTOR_COUNT)
        self.beta_rad = np.zeros(ROTOR_COUNT)
        self.tilt_rate_radps = np.zeros((2, ROTOR_COUNT))
        self._dt_s = dt_s
        self._ideal = params.ideal

    def step(self, thrust_cmd_n, alpha_cmd_rad, beta_cmd_rad):
        """Advance one plant step toward the commands; returns (thrust_n, alpha, beta)."""
        limits = self.params
        thrust_target = _limit(thrust_cmd_n, limits.thrust_min_n, limits.thrust_max_n)
        if self._ideal:
            self.thrust_n = thrust_target
            if not self.locked_tilts:
                self.alpha_rad = _limit(alpha_cmd_rad, -limits.tilt_max_rad, limits.tilt_max_rad)
                self.beta_rad = _limit(beta_cmd_rad, -limits.tilt_max_rad, limits.tilt_max_rad)
            return self.thrust_n, self.alpha_rad, self.beta_rad
        self.thrust_n = rotor_lag(self.thrust_n, thrust_target, self.rotor_blend)
        if not self.locked_tilts:
            self.alpha_rad, rate_alpha = self._servo(self.alpha_rad, alpha_cmd_rad)
            self.beta_rad, rate_beta = self._servo(self.beta_rad, beta_cmd_rad)
            self.tilt_rate_radps = np.stack((rate_alpha, rate_beta))
        return self.thrust_n, self.alpha_rad, self.beta_rad

    def _servo(self, angle, command):
        return servo(angle, command, self.params.tilt_max_rad, self.tilt_blend,
                     self.tilt_step_max_rad, self._dt_s)


def rotor_lag(thrust_n, target_n, blend):
    """One plant step of the first-order rotor lag: blend = 1 - exp(-dt / tau). Arrays of any
    shape (one run's (4,), a batch's (N, 4)), parameters broadcast."""
    return thrust_n + blend * (target_n - thrust_n)


def servo(angle_rad, command_rad, tilt_max_rad, blend, step_max_rad, dt_s):
    """One plant step of a tilt servo: first order toward the command clipped to the stop
    (blend = 1 - exp(-2 pi f dt)), slew-limited to step_max per step; (angle, rate rad/s)."""
    target = clip(command_rad, -tilt_max_rad, tilt_max_rad)
    change = clip(blend * (target - angle_rad), -step_max_rad, step_max_rad)
    return angle_rad + change, change / dt_s
