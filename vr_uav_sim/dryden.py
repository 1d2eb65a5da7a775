"""MIL-F-8785C low-altitude Dryden turbulence (h < 1000 ft): the air velocity of a
continuous gust field, one exact discrete step per control tick (Van Loan), seeded.

A WindModel (vr_uav_sim.wind): `sample(t_s)` at t = k dt gives the air velocity (world axes,
z up) that the plant turns into drag; no direct wrench.
"""
from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import cholesky, expm, solve_discrete_lyapunov

from vr_uav_sim.errors import SimError
from vr_uav_sim.vehicle import require_vector3
from vr_uav_sim.wind import (
    TIME_TOLERANCE_S,
    ZERO3,
    Seed,
    WindSample,
    checked_number,
    seeded_generator,
    set_field,
)

FT_M = 0.3048  # metres per foot (MIL-F-8785C works in ft)
LOW_ALTITUDE_MAX_M = 1000.0 * FT_M  # MIL-F-8785C low-altitude model holds below 1000 ft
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
        set_field(self, 'wind_speed_20ft_mps',
                  checked_number(f'{_DRYDEN}.wind_speed_20ft_mps', self.wind_speed_20ft_mps, 0.0))
        set_field(self, 'altitude_m', checked_number(
            f'{_DRYDEN}.altitude_m', self.altitude_m, 0.0, strict=True, high=LOW_ALTITUDE_MAX_M))
        set_field(self, 'mean_wind_world_mps',
                  require_vector3(f'{_DRYDEN}.mean_wind_world_mps', self.mean_wind_world_mps))
        for name in ('sigma_u_mps', 'sigma_v_mps', 'sigma_w_mps'):
            if getattr(self, name) is not None:
                value = checked_number(f'{_DRYDEN}.{name}', getattr(self, name), 0.0)
                set_field(self, name, value)
        set_field(self, 'min_airspeed_mps', checked_number(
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
        self._rng = seeded_generator(f'{_DRYDEN}.seed', seed)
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
        return WindSample(ZERO3, ZERO3, np.array((c * u - s * v, s * u + c * v, w)))


def _ar1(start: float, a: float, drive: np.ndarray) -> np.ndarray:
    """x_0 = start, x_{k+1} = a x_k + drive_k for the n drives: (n + 1,)."""
    # Imported here: scipy.signal loads scipy.optimize (~0.3 s), which the wind and plant
    # nodes otherwise never need.
    from scipy.signal import lfilter
    return lfilter([1.0], [1.0, -a], np.concatenate(([start], drive)))
