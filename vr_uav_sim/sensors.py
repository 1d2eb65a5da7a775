"""Measurement model: delay (whole plant steps) and seeded Gaussian noise on odometry."""
from collections import deque
from dataclasses import dataclass

import numpy as np

from vr_uav_sim.errors import SimError
from vr_uav_sim.lanes import SCALAR, quaternion_product
from vr_uav_sim.vehicle import build_dataclass, require_finite


@dataclass(frozen=True)
class SensorParams:
    """Odometry error model; all zero = perfect, immediate state feedback (paper)."""

    delay_s: float = 0.0                   # transport + estimation delay, s (whole plant steps)
    position_noise_m: float = 0.0          # 1-sigma per world axis, m
    velocity_noise_mps: float = 0.0        # 1-sigma per body axis, m/s
    attitude_noise_rad: float = 0.0        # 1-sigma small-angle rotation per body axis, rad
    angular_rate_noise_radps: float = 0.0  # 1-sigma per body axis, rad/s

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            require_finite(f'sensors.{name}', getattr(self, name), low=0.0)

    @property
    def perfect(self):
        return all(getattr(self, name) == 0.0 for name in self.__dataclass_fields__)

    @classmethod
    def from_mapping(cls, mapping):
        return build_dataclass(cls, mapping, 'sensors')


@dataclass(frozen=True)
class Measurement:
    """One odometry sample: world position, body->world quaternion, body velocities."""

    position_m: np.ndarray
    quaternion_wxyz: np.ndarray
    velocity_body_mps: np.ndarray
    angular_velocity_body_radps: np.ndarray


class SensorModel:
    """Delays true samples by a whole number of plant steps and adds seeded noise."""

    def __init__(self, params: SensorParams, plant_dt_s, seed):
        steps = params.delay_s / plant_dt_s
        if abs(steps - round(steps)) > 1e-9:
            raise SimError(f'sensors.delay_s must be a multiple of the plant step {plant_dt_s} s '
                           f'(got {params.delay_s})')
        self.params = params
        self._perfect = params.perfect   # params are frozen: evaluate the property once
        self.delay_steps = int(round(steps))   # plant steps between a sample and its use
        self._history = deque(maxlen=self.delay_steps + 1)
        self._rng = np.random.default_rng(seed)

    @property
    def perfect(self):
        """True when measure() returns the true sample unchanged (no delay, no noise)."""
        return self._perfect

    @property
    def oldest(self):
        """The oldest true sample held (what a noiseless measure() returns)."""
        return self._history[0]

    def noise_draws(self, count):
        """(count, 12): the noise of the next `count` measure() calls, drawn ahead from the same
        Generator: attitude (rad), position (m), velocity (m/s), rate (rad/s), 3 each per call,
        in measure()'s order; normal(0, s) is 0 + s * standard_normal on the same stream, bit
        for bit. For the batched engine (vr_uav_control.batch); the model is spent after it."""
        p = self.params
        sigmas = np.repeat((p.attitude_noise_rad, p.position_noise_m, p.velocity_noise_mps,
                            p.angular_rate_noise_radps), 3)
        return 0.0 + sigmas * self._rng.standard_normal((count, 12))

    def push(self, sample: Measurement):
        """Record the true state after each plant step (and once at t = 0)."""
        self._history.append(sample)

    def measure(self):
        """The delayed, noisy sample (the oldest one held before the first delay elapses)."""
        true = self._history[0]
        if self._perfect:
            return true
        p = self.params
        draws = [self._rng.normal(0.0, sigma, 3).tolist()
                 for sigma in (p.attitude_noise_rad, p.position_noise_m, p.velocity_noise_mps,
                               p.angular_rate_noise_radps)]
        position, quaternion, velocity, rate = noisy_values(
            SCALAR, *(v.tolist() for v in (true.position_m, true.quaternion_wxyz,
                                           true.velocity_body_mps,
                                           true.angular_velocity_body_radps)), *draws)
        return Measurement(np.array(position), np.array(quaternion), np.array(velocity),
                           np.array(rate))


def noisy_values(ops, position, quaternion, velocity, rate, rotation_noise, position_noise,
                 velocity_noise, rate_noise):
    """A true sample (3, 4, 3, 3 numbers) with the noise draws added: the attitude turned by
    the small rotation 0.5 * rotation_noise (rad, body axes) and renormalized, the others
    summed. Numbers are floats or lanes (vr_uav_sim.lanes)."""
    half = [0.5 * value for value in rotation_noise]
    qw, qx, qy, qz = quaternion_product(quaternion, (1.0, *half))
    size = ops.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return ([a + b for a, b in zip(position, position_noise, strict=True)],
            (qw / size, qx / size, qy / size, qz / size),
            [a + b for a, b in zip(velocity, velocity_noise, strict=True)],
            [a + b for a, b in zip(rate, rate_noise, strict=True)])
