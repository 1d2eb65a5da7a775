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
from scipy.linalg import cholesky, expm, solve_discrete_lyapunov

from vr_uav_sim.errors import SimError
from vr_uav_sim.vehicle import require_vector3

FT_M = 0.3048  # metres per foot (MIL-F-8785C works in ft)
LOW_ALTITUDE_MAX_M = 1000.0 * FT_M  # MIL-F-8785C low-altitude model holds below 1000 ft
TIME_TOLERANCE_S = 1e-9  # a stateful model accepts t within this of the next k dt

Seed = int | np.random.SeedSequence


def _readonly(values) -> np.ndarray:
    array = np.array(values, dtype=np.float64)
    array.flags.writeable = False
    return array


_ZERO3 = _readonly((0.0, 0.0, 0.0))


@dataclass(frozen=True, eq=False)
class WindSample:
    """What the wind does at one instant (all float64 arrays of shape (3,))."""

    force_world_n: np.ndarray  # direct disturbance force, world axes, N
    torque_world_nm: np.ndarray  # direct disturbance torque about the CoM, world axes, N m
    air_velocity_world_mps: np.ndarray  # air velocity, world axes, m/s (drag input)


_NO_WIND = WindSample(_ZERO3, _ZERO3, _ZERO3)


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


def _set(obj, name, value) -> None:
    object.__setattr__(obj, name, value)


def check_seed(name, seed: Seed) -> Seed:
    is_int = isinstance(seed, int | np.integer) and not isinstance(seed, bool)
    if not (isinstance(seed, np.random.SeedSequence) or (is_int and seed >= 0)):
        raise SimError(f'{name} must be an integer >= 0 or a SeedSequence (got {seed!r})')
    return seed


def _rng(name, seed: Seed) -> np.random.Generator:
    return np.random.default_rng(check_seed(name, seed))


class NoWind:
    """Still air, no disturbance."""

    def sample(self, t_s: float) -> WindSample:
        return _NO_WIND

    def rows(self, times_s) -> np.ndarray:
        """(T, 9) zeros: see PaperWindProfile.rows."""
        return np.zeros((len(times_s), 9))


class ConstantWind:
    """Uniform steady air velocity `velocity_world_mps` (3,), world axes, m/s; no wrench."""

    def __init__(self, velocity_world_mps):
        velocity = require_vector3('wind.constant.velocity_world_mps', velocity_world_mps)
        self._sample = WindSample(_ZERO3, _ZERO3, _readonly(velocity))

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
        _set(self, 'peak_force_n', require_vector3(f'{_PAPER}.peak_force_n', self.peak_force_n))
        _set(self, 'peak_torque_nm',
             require_vector3(f'{_PAPER}.peak_torque_nm', self.peak_torque_nm))
        times = ('ramp_start_s', 'ramp_end_s', 'hold_end_s', 'decay_end_s')
        low, low_name = 0.0, None  # each time >= the one before it
        for name in times:
            strict = name in ('ramp_end_s', 'decay_end_s')  # a C1 ramp needs a length
            low = checked_number(f'{_PAPER}.{name}', getattr(self, name), low=low, strict=strict,
                          low_name=low_name)
            _set(self, name, low)
            low_name = name
        fraction = checked_number(f'{_PAPER}.turbulence_fraction', self.turbulence_fraction, 0.0,
                           high=1.0)
        _set(self, 'turbulence_fraction', fraction)
        _set(self, 'turbulence_band_hz', _band(f'{_PAPER}.turbulence_band_hz',
                                               self.turbulence_band_hz))
        _set(self, 'scale', checked_number(f'{_PAPER}.scale', self.scale, 0.0))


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
        rng = _rng(f'{_PAPER}.seed', seed)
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
            return _NO_WIND
        wrench = self._wrench(np.array([t_s]), np.array([envelope]))[0]
        return WindSample(wrench[:3], wrench[3:], _ZERO3)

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


# --- Dryden turbulence (MIL-F-8785C, low altitude) ---------------------------------------

_DRYDEN = 'wind.dryden'


@dataclass(frozen=True)
class DrydenParams:
    """MIL-F-8785C low-altitude Dryden turbulence (h < 1000 ft)."""

    wind_speed_20ft_mps: float = 5.0  # W20, mean wind speed at 20 ft (6.1 m), m/s
    altitude_m: float = 5.0  # h above ground, m (0 < h <= 304.8)
    mean_wind_world_mps: tuple[float, float, float] = (5.0, 0.0, 0.0)  # world axes, m/s
    sigma_u_mps: float | None = None  # override of the longitudinal intensity, m/s
    sigma_v_mps: float | None = None  # override of the lateral intensity, m/s
    sigma_w_mps: float | None = None  # override of the vertical intensity, m/s
    min_airspeed_mps: float = 1.0  # floor of V = |mean wind| in the filters (hover), m/s

    def __post_init__(self):
        _set(self, 'wind_speed_20ft_mps',
             checked_number(f'{_DRYDEN}.wind_speed_20ft_mps', self.wind_speed_20ft_mps, 0.0))
        _set(self, 'altitude_m', checked_number(f'{_DRYDEN}.altitude_m', self.altitude_m, 0.0,
                                         strict=True, high=LOW_ALTITUDE_MAX_M))
        _set(self, 'mean_wind_world_mps',
             require_vector3(f'{_DRYDEN}.mean_wind_world_mps', self.mean_wind_world_mps))
        for name in ('sigma_u_mps', 'sigma_v_mps', 'sigma_w_mps'):
            if getattr(self, name) is not None:
                _set(self, name, checked_number(f'{_DRYDEN}.{name}', getattr(self, name), 0.0))
        _set(self, 'min_airspeed_mps', checked_number(
            f'{_DRYDEN}.min_airspeed_mps', self.min_airspeed_mps, 0.0, strict=True))


def dryden_scales(params: DrydenParams) -> tuple[np.ndarray, np.ndarray]:
    """MIL-F-8785C low-altitude (sigma_uvw m/s, L_uvw m), each (3,) in turbulence axes."""
    h_ft = params.altitude_m / FT_M
    shape = 0.177 + 0.000823 * h_ft
    length_uv_ft = h_ft / shape**1.2  # L_u = L_v = h / (0.177 + 0.000823 h)^1.2, L_w = h
    sigma_w = 0.1 * params.wind_speed_20ft_mps  # sigma_w = 0.1 W20
    sigma_uv = sigma_w / shape**0.4  # sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    defaults = (sigma_uv, sigma_uv, sigma_w)
    overrides = (params.sigma_u_mps, params.sigma_v_mps, params.sigma_w_mps)
    sigma = [d if o is None else o for d, o in zip(defaults, overrides, strict=True)]
    length = np.array([length_uv_ft, length_uv_ft, h_ft]) * FT_M
    return np.array(sigma), length


def _van_loan(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact step of x' = A x + B n (unit white n): (Ad, Qd), Van Loan (1978).

    Each Van Loan step spans at most one time constant (e^(-A dt) would overflow and cancel
    for dt >> tau); longer steps are doubled exactly: Q(2h) = Q(h) + Ad(h) Q(h) Ad(h)^T.
    """
    doublings = max(0, math.ceil(math.log2(dt_s * np.abs(a).max())))
    step_s = dt_s / 2**doublings
    n = a.shape[0]
    blocks = expm(np.block([[-a, b @ b.T], [np.zeros((n, n)), a.T]]) * step_s)
    ad = blocks[n:, n:].T
    qd = ad @ blocks[:n, n:]
    for _ in range(doublings):
        qd = qd + ad @ qd @ ad.T
        ad = ad @ ad
    return ad, 0.5 * (qd + qd.T)


def _w_channel(tau_s: float, dt_s: float, sigma: float):
    """Exact discretization of the Dryden w filter (1 + sqrt3 tau s) / (1 + tau s)^2.

    Cascade form: x2' = (-x2 + noise) / tau, x1' = (x2 - x1) / tau, w = x1 + sqrt3 tau x1'.
    Returns (Ad (2,2) upper triangular, chol of the step noise (2,2), chol of the stationary
    covariance (2,2), output row (2,)) scaled so the stationary variance of w is exactly
    sigma^2 at any dt (MIL-F-8785C fixes the spectrum's shape; its gain cancels here).
    """
    a = np.array([[-1.0, 1.0], [0.0, -1.0]]) / tau_s
    ad, qd = _van_loan(a, np.array([[0.0], [1.0 / tau_s]]), dt_s)
    ad = np.triu(ad)  # A is upper triangular, so exactly is Ad: drop round-off below
    cov = solve_discrete_lyapunov(ad, qd)  # stationary: P = Ad P Ad^T + Qd
    row = np.array([1.0 - math.sqrt(3.0), math.sqrt(3.0)])
    row *= sigma / math.sqrt(row @ cov @ row)
    return ad, cholesky(qd, lower=True), cholesky(cov, lower=True), row


class DrydenTurbulence:
    """Zero-mean Dryden turbulence velocity in world axes, stepped at a fixed dt.

    Turbulence axes (MIL-F-8785C low altitude): u along the horizontal direction of the mean
    wind (world x if it has none), w up, v = w x u. V = max(|mean wind|, min_airspeed).
    The mean itself is NOT in the output (`wind_spec.make_wind` adds it as a ConstantWind).
    u, v are first order, w second order; all are discretized exactly and start stationary, so
    sigma is exact at any dt.
    """

    def __init__(self, params: DrydenParams, dt_s: float, seed: Seed):
        self.params = params
        self.dt_s = checked_number(f'{_DRYDEN}.dt_s', dt_s, 0.0, strict=True)
        self.sigma_uvw_mps, self.length_uvw_m = dryden_scales(params)
        mean = np.array(params.mean_wind_world_mps)
        self.airspeed_mps = max(float(np.linalg.norm(mean)), params.min_airspeed_mps)
        heading = math.atan2(mean[1], mean[0]) if np.any(mean[:2]) else 0.0
        self._cos, self._sin = math.cos(heading), math.sin(heading)
        tau = self.length_uvw_m / self.airspeed_mps
        self.lag_one_uv = np.exp(-self.dt_s / tau[:2])  # a = exp(-V dt / L)
        gain_uv = self.sigma_uvw_mps[:2] * np.sqrt(1.0 - self.lag_one_uv**2)
        ad, noise_w, stationary_w, row_w = _w_channel(tau[2], self.dt_s, self.sigma_uvw_mps[2])
        # Step constants as floats: sample() runs every tick, and float algebra on a handful
        # of numbers is several times cheaper than numpy calls.
        self._lag_gain = (*self.lag_one_uv.tolist(), *gain_uv.tolist())  # a_u, a_v, g_u, g_v
        self._ad = (ad[0, 0], ad[0, 1], ad[1, 1])  # upper triangle of Ad
        self._chol = (noise_w[0, 0], noise_w[1, 0], noise_w[1, 1])  # lower triangle of chol Qd
        self._row = tuple(row_w.tolist())
        self._rng = _rng(f'{_DRYDEN}.seed', seed)
        start = self._rng.standard_normal(4)
        stationary = (*(self.sigma_uvw_mps[:2] * start[:2]), *(stationary_w @ start[2:]))
        self._state = tuple(float(x) for x in stationary)  # u, v (m/s), w filter x1, x2
        self._step = 0

    @property
    def axes_world(self) -> np.ndarray:
        """(3,3) rotation turbulence -> world; columns are u, v, w."""
        c, s = self._cos, self._sin
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def generate(self, n: int) -> np.ndarray:
        """The next n turbulence velocities (n, 3), world axes, m/s; same as n sample() calls."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise SimError(f'{_DRYDEN}.n must be an integer >= 0 (got {n!r})')
        noise = self._rng.standard_normal((n, 4))
        u, v, x1, x2 = self._state
        a_u, a_v, g_u, g_v = self._lag_gain
        a00, a01, a11 = self._ad
        l00, l10, l11 = self._chol
        us = _ar1(u, a_u, g_u * noise[:, 0])
        vs = _ar1(v, a_v, g_v * noise[:, 1])
        x2s = _ar1(x2, a11, l10 * noise[:, 2] + l11 * noise[:, 3])
        x1s = _ar1(x1, a00, a01 * x2s[:-1] + l00 * noise[:, 2])
        self._state = (float(us[-1]), float(vs[-1]), float(x1s[-1]), float(x2s[-1]))
        self._step += n
        c, s = self._cos, self._sin
        ws = self._row[0] * x1s + self._row[1] * x2s
        return np.column_stack((c * us - s * vs, s * us + c * vs, ws))[:-1]

    def sample(self, t_s: float) -> WindSample:
        """Turbulence at t_s, which must be the next step k dt; advances one step."""
        expected = self._step * self.dt_s
        if not abs(t_s - expected) <= TIME_TOLERANCE_S:
            raise SimError(f'{_DRYDEN}.t_s must be the next step time {expected} s '
                           f'(k dt_s within {TIME_TOLERANCE_S} s) (got {t_s})')
        n0, n1, n2, n3 = self._rng.standard_normal(4).tolist()
        u, v, x1, x2 = self._state
        a_u, a_v, g_u, g_v = self._lag_gain
        a00, a01, a11 = self._ad
        l00, l10, l11 = self._chol
        self._state = (a_u * u + g_u * n0, a_v * v + g_v * n1,
                       a00 * x1 + (a01 * x2 + l00 * n2), a11 * x2 + (l10 * n2 + l11 * n3))
        self._step += 1
        c, s = self._cos, self._sin
        w = self._row[0] * x1 + self._row[1] * x2
        return WindSample(_ZERO3, _ZERO3, np.array((c * u - s * v, s * u + c * v, w)))


def _ar1(start: float, a: float, drive: np.ndarray) -> np.ndarray:
    """x_0 = start, x_{k+1} = a x_k + drive_k for the n drives: (n + 1,)."""
    # Imported here: scipy.signal loads scipy.optimize (~0.3 s), which the wind and plant
    # nodes otherwise never need.
    from scipy.signal import lfilter
    return lfilter([1.0], [1.0, -a], np.concatenate(([start], drive)))


# --- Discrete gust and composition --------------------------------------------------------

_GUST = 'wind.gust'


@dataclass(frozen=True)
class GustParams:
    """Discrete 1-cosine gust (MIL-F-8785C discrete gust shape)."""

    amplitude_world_mps: tuple[float, float, float] = (3.0, 0.0, 0.0)  # peak, world, m/s
    start_s: float = 5.0  # t0, gust onset, s
    duration_s: float = 2.0  # T, gust length, s

    def __post_init__(self):
        _set(self, 'amplitude_world_mps',
             require_vector3(f'{_GUST}.amplitude_world_mps', self.amplitude_world_mps))
        _set(self, 'start_s', checked_number(f'{_GUST}.start_s', self.start_s, 0.0))
        _set(self, 'duration_s', checked_number(f'{_GUST}.duration_s', self.duration_s, 0.0, True))


class OneMinusCosineGust:
    """v(t) = A/2 (1 - cos(2 pi (t - t0) / T)) for t0 <= t <= t0 + T, else 0 (air velocity)."""

    def __init__(self, params: GustParams):
        self.params = params
        self._amplitude = np.array(params.amplitude_world_mps)

    def sample(self, t_s: float) -> WindSample:
        p = self.params
        if not p.start_s < t_s < p.start_s + p.duration_s:
            return _NO_WIND
        shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - p.start_s) / p.duration_s))
        return WindSample(_ZERO3, _ZERO3, shape * self._amplitude)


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
                if value is not _ZERO3:  # most parts leave most fields at the shared zeros
                    total += value
        return WindSample(*totals)
