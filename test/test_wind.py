"""Wind (paper profile, Dryden, gust, composite, make_wind) and drag cores."""
import math

import numpy as np
import pytest

from vr_uav_sim.aero import DragParams, drag_wrench
from vr_uav_sim.dryden import DrydenParams, DrydenTurbulence
from vr_uav_sim.errors import SimError
from vr_uav_sim.wind import (
    CompositeWind,
    ConstantWind,
    GustParams,
    NoWind,
    OneMinusCosineGust,
    PaperWindParams,
    PaperWindProfile,
    WindSample,
)
from vr_uav_sim.wind_spec import make_wind

# h = 2 m = 6.562 ft, V = 10 m/s: L_u = 15.41 m (tau_u = 1.54 s), L_w = 2 m (tau_w = 0.2 s).
DRYDEN = DrydenParams(wind_speed_20ft_mps=10.0, altitude_m=2.0, mean_wind_world_mps=(10, 0, 0))
DURATION_S = 1500.0  # ~1000 tau_u: sigma estimate error ~2 % (1 standard error)


def _air(model, times):
    return np.array([model.sample(t).air_velocity_world_mps for t in times])


def _wrench(model, times):
    return np.array([np.concatenate((s.force_world_n, s.torque_world_nm))
                     for s in map(model.sample, times)])


# --- Dryden -----------------------------------------------------------------------------

def test_dryden_scales_follow_mil_f_8785c():
    turbulence = DrydenTurbulence(DRYDEN, 0.01, seed=0)
    # h = 6.562 ft: 0.177 + 0.000823 h = 0.18240; sigma_u = 1.0 / 0.18240^0.4,
    # L_u = 6.562 ft / 0.18240^1.2 = 50.557 ft.
    np.testing.assert_allclose(turbulence.sigma_uvw_mps, [1.97510, 1.97510, 1.0], rtol=1e-5)
    np.testing.assert_allclose(turbulence.length_uvw_m, [15.4099, 15.4099, 2.0], rtol=1e-5)
    assert turbulence.airspeed_mps == 10.0


@pytest.mark.parametrize('dt_s', [0.001, 0.002, 0.005, 0.010])
def test_dryden_sigma_is_independent_of_dt(dt_s):
    turbulence = DrydenTurbulence(DRYDEN, dt_s, seed=7)
    velocity = turbulence.generate(round(DURATION_S / dt_s))
    np.testing.assert_allclose(velocity.std(axis=0), turbulence.sigma_uvw_mps, rtol=0.10)
    tau_s = turbulence.length_uvw_m / turbulence.airspeed_mps
    standard_error = turbulence.sigma_uvw_mps * np.sqrt(2.0 * tau_s / DURATION_S)
    assert np.all(np.abs(velocity.mean(axis=0)) < 4.0 * standard_error)


@pytest.mark.parametrize('dt_s', [0.002, 0.010])
def test_dryden_first_order_lag_one_autocorrelation(dt_s):
    turbulence = DrydenTurbulence(DRYDEN, dt_s, seed=11)
    n = round(DURATION_S / dt_s)
    u = turbulence.generate(n)[:, 0]
    expected = math.exp(-10.0 * dt_s / 15.40988)  # a = exp(-V dt / L_u)
    estimate = (u[:-1] @ u[1:]) / (u[:-1] @ u[:-1])
    standard_error = math.sqrt((1.0 - expected**2) / n)
    assert turbulence.lag_one_uv[0] == pytest.approx(expected, rel=1e-6)
    assert abs(estimate - expected) < 4.0 * standard_error


def test_dryden_w_autocorrelation_matches_the_spectrum():
    # Dryden w: R(xi) = sigma^2 (1 - xi / (2 L_w)) exp(-xi / L_w): exp(-1) / 2 at xi = L_w
    # and 0 at 2 L_w (a first-order filter would give exp(-1) and exp(-2)).
    turbulence = DrydenTurbulence(DRYDEN, 0.01, seed=3)
    w = turbulence.generate(round(DURATION_S / 0.01))[:, 2]
    for lag, expected in ((20, 0.5 * math.exp(-1.0)), (40, 0.0)):  # steps of L_w / V = 0.2 s
        assert (w[:-lag] @ w[lag:]) / (w @ w) == pytest.approx(expected, abs=0.04)


def test_dryden_axes_follow_the_mean_wind():
    params = DrydenParams(altitude_m=2.0, mean_wind_world_mps=(0.0, 8.0, 0.0),
                          sigma_u_mps=2.0, sigma_v_mps=0.5, sigma_w_mps=1.0)
    turbulence = DrydenTurbulence(params, 0.01, seed=5)
    np.testing.assert_allclose(turbulence.axes_world, [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
                               atol=1e-15)
    # u is along world +y, v = w x u along world -x.
    std = turbulence.generate(round(DURATION_S / 0.01)).std(axis=0)
    np.testing.assert_allclose(std, [0.5, 2.0, 1.0], rtol=0.10)


def test_dryden_generate_equals_stepping_sample():
    stepped = DrydenTurbulence(DRYDEN, 0.005, seed=42)
    batch = DrydenTurbulence(DRYDEN, 0.005, seed=42)
    expected = _air(stepped, [k * 0.005 for k in range(60)])
    actual = np.vstack((batch.generate(50), _air(batch, [k * 0.005 for k in range(50, 60)])))
    np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-14)


def test_dryden_seeds():
    first = DrydenTurbulence(DRYDEN, 0.01, seed=1).generate(500)
    again = DrydenTurbulence(DRYDEN, 0.01, seed=1).generate(500)
    other = DrydenTurbulence(DRYDEN, 0.01, seed=2).generate(500)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).mean() > 0.1


def test_dryden_rejects_a_skipped_step():
    turbulence = DrydenTurbulence(DRYDEN, 0.01, seed=1)
    turbulence.sample(0.0)
    turbulence.sample(0.01 + 5e-10)
    with pytest.raises(SimError, match=r'^wind\.dryden\.t_s must be the next step time 0\.02 s'):
        turbulence.sample(0.03)


# --- Paper profile ------------------------------------------------------------------------

def test_paper_profile_is_zero_outside_the_envelope():
    profile = PaperWindProfile(PaperWindParams(), seed=0)
    np.testing.assert_array_equal(_wrench(profile, [0.0, 0.5, 1.0, 18.0, 18.5, 30.0]), 0.0)
    np.testing.assert_array_equal(_air(profile, [2.0, 10.0]), 0.0)
    assert profile.envelope(2.5) == pytest.approx(0.5)
    assert profile.envelope(16.0) == pytest.approx(0.5)
    assert profile.envelope(1.0 + 1e-4) < 1e-8  # C1: zero slope where the ramp starts


def test_paper_profile_stays_within_the_turbulence_band_during_hold():
    params = PaperWindParams()
    profile = PaperWindProfile(params, seed=3)
    wrench = _wrench(profile, np.arange(4.0, 14.0, 0.001))
    for columns, peak in ((slice(0, 3), params.peak_force_n),
                          (slice(3, 6), params.peak_torque_nm)):
        ratio = np.linalg.norm(wrench[:, columns], axis=1) / np.linalg.norm(peak)
        assert ratio.min() >= 1.0 - params.turbulence_fraction
        assert ratio.max() <= 1.0 + params.turbulence_fraction
        assert ratio.max() - ratio.min() > 0.5 * params.turbulence_fraction  # it oscillates


def test_paper_profile_is_a_pure_function_of_time():
    profile = PaperWindProfile(PaperWindParams(), seed=9)
    times = np.linspace(0.0, 20.0, 401)
    shuffled = np.random.default_rng(0).permutation(times)
    in_order = dict(zip(times, _wrench(profile, times), strict=True))
    for t, wrench in zip(shuffled, _wrench(profile, shuffled), strict=True):
        np.testing.assert_array_equal(wrench, in_order[t])


def test_paper_profile_scales_linearly():
    times = np.linspace(0.0, 20.0, 201)
    base = _wrench(PaperWindProfile(PaperWindParams(), seed=4), times)
    doubled = _wrench(PaperWindProfile(PaperWindParams(scale=2.0), seed=4), times)
    swept = _wrench(make_wind({'model': 'paper_profile'}, 0.001, seed=4, scale=2.0), times)
    np.testing.assert_allclose(doubled, 2.0 * base, rtol=1e-14)
    np.testing.assert_allclose(swept, 2.0 * base, rtol=1e-14)


# --- Gust, composite, make_wind ---------------------------------------------------------------

def test_one_minus_cosine_gust():
    gust = OneMinusCosineGust(GustParams(amplitude_world_mps=(3.0, -1.0, 0.5), start_s=2.0,
                                         duration_s=4.0))
    np.testing.assert_allclose(gust.sample(4.0).air_velocity_world_mps, [3.0, -1.0, 0.5])
    np.testing.assert_allclose(gust.sample(3.0).air_velocity_world_mps, [1.5, -0.5, 0.25])
    np.testing.assert_array_equal(_air(gust, [0.0, 1.99, 2.0, 6.0, 6.01, 100.0]), 0.0)
    np.testing.assert_array_equal(_wrench(gust, [3.0, 4.0]), 0.0)


def test_composite_sums_its_parts():
    def parts():
        return (PaperWindProfile(PaperWindParams(), seed=1), ConstantWind((1.0, 2.0, 3.0)),
                OneMinusCosineGust(GustParams()), NoWind())
    composite = CompositeWind(parts())
    for t in (0.0, 3.0, 5.5, 6.0, 10.0):
        samples = [part.sample(t) for part in parts()]
        total = composite.sample(t)
        for name in ('force_world_n', 'torque_world_nm', 'air_velocity_world_mps'):
            expected = sum(getattr(s, name) for s in samples)
            np.testing.assert_allclose(getattr(total, name), expected, rtol=1e-15)


def test_make_wind_builds_each_model():
    none = make_wind({'model': 'none'}, 0.001, seed=0)
    constant = make_wind({'model': 'constant', 'velocity_world_mps': [1, 2, 3]}, 0.001, 0, 2.0)
    gust = make_wind({'model': 'gust', 'amplitude_world_mps': [2, 0, 0], 'start_s': 1.0,
                      'duration_s': 2.0}, 0.001, seed=0, scale=0.5)
    dryden = make_wind({'model': 'dryden', 'altitude_m': 2.0, 'wind_speed_20ft_mps': 10.0,
                        'mean_wind_world_mps': [4.0, 3.0, 0.0]}, 0.01, seed=0)
    assert isinstance(none.sample(1.0), WindSample)
    np.testing.assert_array_equal(_air(none, [1.0]), 0.0)
    np.testing.assert_allclose(constant.sample(5.0).air_velocity_world_mps, [2, 4, 6])
    np.testing.assert_allclose(gust.sample(2.0).air_velocity_world_mps, [1, 0, 0])
    turbulence = DrydenTurbulence(DrydenParams(altitude_m=2.0, wind_speed_20ft_mps=10.0,
                                               mean_wind_world_mps=(4.0, 3.0, 0.0)), 0.01, 0)
    times = [k * 0.01 for k in range(100)]
    np.testing.assert_allclose(_air(dryden, times), _air(turbulence, times) + [4.0, 3.0, 0.0],
                               rtol=1e-15)  # the dryden model is the mean plus turbulence


def test_make_wind_composite_parts_keep_their_seeds():
    dryden = {'model': 'dryden', 'altitude_m': 2.0}
    one = make_wind({'model': 'composite', 'parts': [dryden]}, 0.01, seed=5)
    two = make_wind({'model': 'composite', 'parts': [dryden, {'model': 'none'}]}, 0.01, 5)
    pair = make_wind({'model': 'composite', 'parts': [dryden, dryden]}, 0.01, seed=5)
    times = [k * 0.01 for k in range(200)]
    np.testing.assert_array_equal(_air(one, times), _air(two, times))
    first, second = (part.models[1].generate(200) for part in pair.models)
    assert np.abs(first - second).mean() > 0.1  # each part has its own child seed


@pytest.mark.parametrize(('spec', 'message'), [
    ({'model': 'hurricane'}, "wind.model must be one of composite, constant, dryden, gust, "
                             "none, paper_profile (got 'hurricane')"),
    ({'model': 'constant', 'speed': 3}, "wind.speed is not a key of model 'constant' "
                                        '(allowed: model, velocity_world_mps)'),
    ({'model': 'composite', 'parts': [{'model': 'none', 'x': 1}]},
     "wind.parts[0].x is not a key of model 'none' (allowed: model)"),
    ({'model': 'gust', 'duration': 1.0},
     "wind.duration is not a key of model 'gust' "
     '(allowed: model, amplitude_world_mps, start_s, duration_s)'),
    ({'velocity_world_mps': [1, 2, 3]},
     "wind must be a mapping with a \"model\" key (got {'velocity_world_mps': [1, 2, 3]})"),
])
def test_make_wind_rejects_unknown_models_and_keys(spec, message):
    with pytest.raises(SimError) as error:
        make_wind(spec, 0.001, seed=0)
    assert str(error.value) == message


# --- Parameter validation ---------------------------------------------------------------

@pytest.mark.parametrize(('build', 'message'), [
    (lambda: DrydenParams(altitude_m=-3), 'wind.dryden.altitude_m must be > 0.0 (got -3.0)'),
    (lambda: DrydenParams(altitude_m=400), 'wind.dryden.altitude_m must be <= 304.8 (got 400.0)'),
    (lambda: DrydenParams(wind_speed_20ft_mps=math.nan),
     'wind.dryden.wind_speed_20ft_mps must be a finite number (got nan)'),
    (lambda: DrydenParams(sigma_w_mps=-1), 'wind.dryden.sigma_w_mps must be >= 0.0 (got -1.0)'),
    (lambda: DrydenParams(mean_wind_world_mps=(1, 2)),
     'wind.dryden.mean_wind_world_mps must be 3 finite numbers (got (1, 2))'),
    (lambda: DrydenTurbulence(DrydenParams(), 0.0, seed=0),
     'wind.dryden.dt_s must be > 0.0 (got 0.0)'),
    (lambda: DrydenTurbulence(DrydenParams(), 0.01, seed=-1),
     'wind.dryden.seed must be an integer >= 0 or a SeedSequence (got -1)'),
    (lambda: PaperWindParams(decay_end_s=12.0),
     'wind.paper_profile.decay_end_s must be > hold_end_s = 14.0 (got 12.0)'),
    (lambda: PaperWindParams(ramp_end_s=1.0),
     'wind.paper_profile.ramp_end_s must be > ramp_start_s = 1.0 (got 1.0)'),
    (lambda: PaperWindParams(turbulence_fraction=1.5),
     'wind.paper_profile.turbulence_fraction must be <= 1.0 (got 1.5)'),
    (lambda: PaperWindParams(scale=-1.0), 'wind.paper_profile.scale must be >= 0.0 (got -1.0)'),
    (lambda: GustParams(duration_s=0.0), 'wind.gust.duration_s must be > 0.0 (got 0.0)'),
    (lambda: ConstantWind((0.0, math.inf, 0.0)),
     'wind.constant.velocity_world_mps must be 3 finite numbers (got (0.0, inf, 0.0))'),
    (lambda: make_wind({'model': 'none'}, -0.001, seed=0),
     'wind.dt_s must be > 0.0 (got -0.001)'),
    (lambda: DragParams(air_density_kgpm3=math.nan),
     'aero.drag.air_density_kgpm3 must be a finite number >= 0 (got nan)'),
    (lambda: DragParams(drag_area_body_m2=(0.1, -0.1, 0.1)),
     'aero.drag.drag_area_body_m2 must be 3 numbers >= 0.0 (got (0.1, -0.1, 0.1))'),
    (lambda: DragParams(center_of_pressure_body_m=(0.0, 0.0)),
     'aero.drag.center_of_pressure_body_m must be 3 finite numbers (got (0.0, 0.0))'),
])
def test_bad_parameters_raise_one_sentence(build, message):
    with pytest.raises(SimError) as error:
        build()
    assert str(error.value) == message


# --- Drag -----------------------------------------------------------------------------------

def _yaw(angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_drag_is_zero_when_moving_with_the_air():
    force, torque = drag_wrench(DragParams(), np.array([3.0, -2.0, 1.0]),
                                np.array([3.0, -2.0, 1.0]), _yaw(0.7))
    np.testing.assert_array_equal(np.concatenate((force, torque)), 0.0)


def test_drag_opposes_motion_in_still_air():
    velocity = np.array([2.0, -1.0, 0.5])
    force, _ = drag_wrench(DragParams(), np.zeros(3), velocity, _yaw(0.3))
    assert force @ velocity < 0.0
    assert np.linalg.norm(force) > 0.0


def test_drag_magnitude_for_axis_aligned_flow():
    params = DragParams()
    # Wind along world +y with the body yawed +90 deg: the flow is along body +x.
    force, torque = drag_wrench(params, np.array([0.0, 8.0, 0.0]), np.zeros(3),
                                _yaw(math.pi / 2))
    magnitude = 0.5 * 1.225 * 0.05 * 8.0**2  # 0.5 rho CdA_x v^2 = 1.96 N
    np.testing.assert_allclose(force, [0.0, magnitude, 0.0], atol=1e-12)
    np.testing.assert_allclose(torque, np.cross([0.0, 0.0, 0.05], [magnitude, 0.0, 0.0]),
                               atol=1e-12)
    vertical, _ = drag_wrench(params, np.zeros(3), np.array([0.0, 0.0, -5.0]), np.eye(3))
    np.testing.assert_allclose(vertical, [0.0, 0.0, 0.5 * 1.225 * 0.10 * 25.0], rtol=1e-14)


def test_drag_torque_is_centre_of_pressure_cross_force():
    params = DragParams(center_of_pressure_body_m=(0.02, -0.03, 0.05))
    rotation = _yaw(0.4) @ np.array([[1.0, 0.0, 0.0], [0.0, 0.8, -0.6], [0.0, 0.6, 0.8]])
    air, velocity = np.array([4.0, -3.0, 1.0]), np.array([-1.0, 0.5, 0.2])
    force, torque = drag_wrench(params, air, velocity, rotation)
    relative_body = rotation.T @ (air - velocity)
    force_body = params.half_rho_cda_body * relative_body * np.linalg.norm(relative_body)
    np.testing.assert_allclose(force, rotation @ force_body, rtol=1e-14)
    np.testing.assert_allclose(torque, np.cross(params.center_of_pressure_body_m, force_body),
                               rtol=1e-14)


def test_drag_zero_params():
    params = DragParams.zero()
    force, torque = drag_wrench(params, np.array([10.0, 0.0, 0.0]), np.zeros(3), np.eye(3))
    assert not params.enabled and DragParams().enabled
    np.testing.assert_array_equal(np.concatenate((force, torque)), 0.0)
