"""Wind models: the paper's Fig. 9 disturbance profile and physical wind (Dryden, gusts).

Every model has `sample(t_s) -> WindSample`, called once per control tick at t = k dt.
A sample carries a direct disturbance wrench (world axes, about the CoM) and the air
velocity (world axes) that the plant turns into drag (`vr_uav_sim.aero`). World frame: z up.
Arrays in a sample may be shared and read-only: copy before modifying them.
"""
from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import Protocol

import numpy as np

from vr_uav_sim.errors import SimError
from vr_uav_sim.vehicle import require_vector3

TIME_TOLERANCE_S = 1e-9  # a stateful model accepts t within this of the next k dt

Seed = int | np.random.SeedSequence


def readonly(values) -> np.ndarray:
    """`values` as a read-only float64 array."""
    array = np.array(values, dtype=np.float64)
    array.flags.writeable = False
    return array


ZERO3 = readonly((0.0, 0.0, 0.0))


@dataclass(frozen=True, eq=False)
class WindSample:
    """What the wind does at one instant (all float64 arrays of shape (3,))."""

    force_world_n: np.ndarray  # direct disturbance force, world axes, N
    torque_world_nm: np.ndarray  # direct disturbance torque about the CoM, world axes, N m
    air_velocity_world_mps: np.ndarray  # air velocity, world axes, m/s (drag input)


NO_WIND = WindSample(ZERO3, ZERO3, ZERO3)


class WindModel(Protocol):
    def sample(self, t_s: float) -> WindSample:
        """The wind at time t_s = k dt (s)."""


def checked_number(name, value, low=None, strict=False, high=None, low_name=None) -> float:
    """`value` as a finite float within the limits, else SimError naming `name`."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SimError(f'{name} must be a number (got {value!r})') from None
    if not math.isfinite(number):
        raise SimError(f'{name} must be a finite number (got {value!r})')
    limit = f'{low_name} = {low}' if low_name else f'{low}'
    if low is not None and (number < low or (strict and number == low)):
        raise SimError(f'{name} must be {">" if strict else ">="} {limit} (got {number})')
    if high is not None and number > high:
        raise SimError(f'{name} must be <= {high} (got {number})')
    return number


def set_field(obj, name, value) -> None:
    """Set a field of a frozen dataclass (its __post_init__ normalizing a value)."""
    object.__setattr__(obj, name, value)


def check_seed(name, seed: Seed) -> Seed:
    is_int = isinstance(seed, int | np.integer) and not isinstance(seed, bool)
    if not (isinstance(seed, np.random.SeedSequence) or (is_int and seed >= 0)):
        raise SimError(f'{name} must be an integer >= 0 or a SeedSequence (got {seed!r})')
    return seed


def seeded_generator(name, seed: Seed) -> np.random.Generator:
    """The Generator of `seed` (checked: SimError naming `name`)."""
    return np.random.default_rng(check_seed(name, seed))


class NoWind:
    """Still air, no disturbance."""

    def sample(self, t_s: float) -> WindSample:
        return NO_WIND

    def rows(self, times_s) -> np.ndarray:
        """(T, 9) zeros: see PaperWindProfile.rows."""
        return np.zeros((len(times_s), 9))


class ConstantWind:
    """Uniform steady air velocity `velocity_world_mps` (3,), world axes, m/s; no wrench."""

    def __init__(self, velocity_world_mps):
        velocity = require_vector3('wind.constant.velocity_world_mps', velocity_world_mps)
        self._sample = WindSample(ZERO3, ZERO3, readonly(velocity))

    def sample(self, t_s: float) -> WindSample:
        return self._sample


# --- Paper profile (Fig. 9) -------------------------------------------------------------

_PAPER = 'wind.paper_profile'
_SINES_PER_CHANNEL = 4  # sinusoids summed per force/torque channel for the oscillation


@dataclass(frozen=True)
class PaperWindParams:
    """Fig. 9: smooth ramp, hold, smooth decay of a world-axes wrench, with oscillations.

    The paper prints no magnitudes; the defaults are plausible for the 6.73 kg vehicle.
    """

    peak_force_n: tuple[float, float, float] = (5.0, 3.5, 1.0)  # world axes, N
    peak_torque_nm: tuple[float, float, float] = (0.12, 0.12, 0.05)  # world axes, N m
    ramp_start_s: float = 1.0  # envelope leaves 0, s
    ramp_end_s: float = 4.0  # envelope reaches 1, s
    hold_end_s: float = 14.0  # envelope starts to decay, s
    decay_end_s: float = 18.0  # envelope back at 0, s
    turbulence_fraction: float = 0.15  # peak oscillation as a fraction of the envelope, 1
    turbulence_band_hz: tuple[float, float] = (0.3, 3.0)  # oscillation frequencies, Hz
    scale: float = 1.0  # multiplies the whole wrench (the scenario sweeps it), 1

    def __post_init__(self):
        set_field(self, 'peak_force_n',
                  require_vector3(f'{_PAPER}.peak_force_n', self.peak_force_n))
        set_field(self, 'peak_torque_nm',
                  require_vector3(f'{_PAPER}.peak_torque_nm', self.peak_torque_nm))
        times = ('ramp_start_s', 'ramp_end_s', 'hold_end_s', 'decay_end_s')
        low, low_name = 0.0, None  # each time >= the one before it
        for name in times:
            strict = name in ('ramp_end_s', 'decay_end_s')  # a C1 ramp needs a length
            low = checked_number(f'{_PAPER}.{name}', getattr(self, name), low=low, strict=strict,
                          low_name=low_name)
            set_field(self, name, low)
            low_name = name
        fraction = checked_number(f'{_PAPER}.turbulence_fraction', self.turbulence_fraction, 0.0,
                           high=1.0)
        set_field(self, 'turbulence_fraction', fraction)
        set_field(self, 'turbulence_band_hz', _band(f'{_PAPER}.turbulence_band_hz',
                                                    self.turbulence_band_hz))
        set_field(self, 'scale', checked_number(f'{_PAPER}.scale', self.scale, 0.0))


def _band(name, value) -> tuple[float, float]:
    if not isinstance(value, Sequence) or len(value) != 2:
        raise SimError(f'{name} must be two frequencies [low, high] in Hz (got {value!r})')
    low = checked_number(f'{name}[0]', value[0], 0.0, strict=True)
    return low, checked_number(f'{name}[1]', value[1], low, low_name=f'{name}[0]')


def _half_cosine(s: float) -> float:
    """0 -> 1 on s in [0, 1] with zero slope at both ends (C1)."""
    return 0.5 - 0.5 * math.cos(math.pi * s)


class PaperWindProfile:
    """Fig. 9 wind wrench; a pure function of t (independent of the step size)."""

    def __init__(self, params: PaperWindParams, seed: Seed):
        self.params = params
        rng = seeded_generator(f'{_PAPER}.seed', seed)
        shape = (6, _SINES_PER_CHANNEL)  # channels: force x, y, z, torque x, y, z
        self._omega = 2.0 * math.pi * rng.uniform(*params.turbulence_band_hz, size=shape).ravel()
        self._phase = rng.uniform(0.0, 2.0 * math.pi, size=shape).ravel()
        weight = rng.uniform(0.5, 1.0, size=shape)
        # Weights summing to the fraction bound every channel's deviation by it.
        weight *= params.turbulence_fraction / weight.sum(axis=1, keepdims=True)
        self._peak = params.scale * np.concatenate((params.peak_force_n, params.peak_torque_nm))
        # wrench_i += peak_i weight_ij sin(omega_ij t + phase_ij), j = 0..3 (6, 4).
        self._mix = self._peak[:, None] * weight

    def envelope(self, t_s: float) -> float:
        """Ramp-hold-decay envelope in [0, 1] at t_s (s)."""
        p = self.params
        if t_s <= p.ramp_start_s or t_s >= p.decay_end_s:
            return 0.0
        if t_s < p.ramp_end_s:
            return _half_cosine((t_s - p.ramp_start_s) / (p.ramp_end_s - p.ramp_start_s))
        if t_s <= p.hold_end_s:
            return 1.0
        return 1.0 - _half_cosine((t_s - p.hold_end_s) / (p.decay_end_s - p.hold_end_s))

    def sample(self, t_s: float) -> WindSample:
        envelope = self.envelope(t_s)
        if envelope == 0.0:
            return NO_WIND
        wrench = self._wrench(np.array([t_s]), np.array([envelope]))[0]
        return WindSample(wrench[:3], wrench[3:], ZERO3)

    def rows(self, times_s) -> np.ndarray:
        """(T, 9) force, torque (world) and air velocity (zero) at each time (s): the numbers
        `sample` gives, for many times at once (the batched engine's open-loop input)."""
        times = np.asarray(times_s, dtype=float)
        envelope = np.array([self.envelope(t) for t in times.tolist()])
        return np.column_stack((self._wrench(times, envelope), np.zeros((len(times), 3))))

    def _wrench(self, times, envelope):
        """(T, 6) force and torque (world) at the times (s) with their envelopes (Fig. 9)."""
        sines = np.sin(self._omega * times[:, None] + self._phase).reshape(-1, 6,
                                                                          _SINES_PER_CHANNEL)
        mix = self._mix
        oscillation = sines[:, :, 0] * mix[:, 0]
        for index in range(1, _SINES_PER_CHANNEL):   # summed left to right, channel by channel
            oscillation = oscillation + sines[:, :, index] * mix[:, index]
        return np.where(envelope[:, None] == 0.0, 0.0,
                        envelope[:, None] * (self._peak + oscillation))


# --- Discrete gust and composition --------------------------------------------------------

_GUST = 'wind.gust'


@dataclass(frozen=True)
class GustParams:
    """Discrete 1-cosine gust (MIL-F-8785C discrete gust shape)."""

    amplitude_world_mps: tuple[float, float, float] = (3.0, 0.0, 0.0)  # peak, world, m/s
    start_s: float = 5.0  # t0, gust onset, s
    duration_s: float = 2.0  # T, gust length, s

    def __post_init__(self):
        set_field(self, 'amplitude_world_mps',
                  require_vector3(f'{_GUST}.amplitude_world_mps', self.amplitude_world_mps))
        set_field(self, 'start_s', checked_number(f'{_GUST}.start_s', self.start_s, 0.0))
        set_field(self, 'duration_s',
                  checked_number(f'{_GUST}.duration_s', self.duration_s, 0.0, True))


class OneMinusCosineGust:
    """v(t) = A/2 (1 - cos(2 pi (t - t0) / T)) for t0 <= t <= t0 + T, else 0 (air velocity)."""

    def __init__(self, params: GustParams):
        self.params = params
        self._amplitude = np.array(params.amplitude_world_mps)

    def sample(self, t_s: float) -> WindSample:
        p = self.params
        if not p.start_s < t_s < p.start_s + p.duration_s:
            return NO_WIND
        shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - p.start_s) / p.duration_s))
        return WindSample(ZERO3, ZERO3, shape * self._amplitude)


class CompositeWind:
    """The sum of the samples of several models."""

    def __init__(self, models: Sequence[WindModel]):
        self.models = tuple(models)

    def sample(self, t_s: float) -> WindSample:
        totals = (np.zeros(3), np.zeros(3), np.zeros(3))
        for model in self.models:
            part = model.sample(t_s)
            values = (part.force_world_n, part.torque_world_nm, part.air_velocity_world_mps)
            for total, value in zip(totals, values, strict=True):
                if value is not ZERO3:  # most parts leave most fields at the shared zeros
                    total += value
        return WindSample(*totals)
