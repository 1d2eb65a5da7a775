"""The batched engine: every lane equals the scalar LockstepLoop run with the same inputs, and
its metrics (no bag) equal the metrics the offline runner computes from the run's bag."""
import copy
import json
import math

import numpy as np
import pytest

from vr_uav_control import offline
from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

DURATION_S = 5.0   # long enough for the wind ramp (1-4 s) and the first saturated ticks


def _merged(scenario, extra=None, **options):
    merged = resolve_parameters(run_arguments(scenario, '/unused', **options))
    merged.setdefault('/**', {})['duration_s'] = DURATION_S
    for section, values in (extra or {}).items():
        merged.setdefault(section, {}).update(values)
    return merged


# Eight runs that differ in everything a lane carries: controller and vehicle kind, seed, wind
# model and scale, uncertainty profile, gains, sensor noise and delay, drag, actuator dynamics
# and limits (the realistic scenario has all of them), saturated and unsaturated.
RUNS = {
    'arcfc_seed1': _merged('paper_6_3', controller='arcfc', seed=1),
    'cfc_wind2': _merged('paper_6_3', controller='cfc', wind_scale=2.0),
    'smc_wind3_saturating': _merged('paper_6_3', controller='smc', wind_scale=3.0, seed=4),
    'realistic_arcfc': _merged('paper_6_3_realistic', controller='arcfc', seed=3),
    'realistic_smc': _merged('paper_6_3_realistic', controller='smc'),
    # Sec. 6.2's QUAV, its tilt flown within the 5 s (collective thrust at 15, 25 deg).
    'quav': _merged('paper_6_2', vehicle='quav', extra={'/**/setpoint': {
        'mission.start_s': [0.0, 1.0], 'mission.end_s': [1.0, 3.0]}}),
    'vr_uav_other_gains': _merged('paper_6_2', extra={
        '/**/controller': {'gains.nu': 7.0, 'gains.K': [6.0, 6.0, 6.0, 10.0, 10.0, 10.0],
                           'gains.sigma1': 300.0}}),
    # The servo rate box (allocator tilt_rate_box) makes every tick's QP depend on the last
    # command: a boxed lane is allocated by its own scalar allocator.
    'realistic_arcfc_rate_box': _merged('paper_6_3_realistic', controller='arcfc', seed=2,
                                        extra={'/**/allocator': {'tilt_rate_box': True}}),
    'noise_only_tight_tilt': _merged('paper_6_3', controller='arcfc', seed=9, extra={
        '/**/plant': {'sensors.position_noise_m': 0.01, 'sensors.attitude_noise_deg': 0.2},
        '/**': {'actuators.tilt_max_deg': 35.0}}),
}


def _scalar(merged):
    """Per tick: odom position, commanded thrust, eta_hat, saturated, of LockstepLoop."""
    ticks = list(LockstepLoop(copy.deepcopy(merged), DEFAULT_NAMESPACE).ticks())
    return (np.array([t.odometry.position_m for t in ticks]),
            np.array([t.allocation.thrust_n for t in ticks]),
            np.array([t.control.eta_hat for t in ticks]),
            np.array([t.allocation.saturated for t in ticks]))


@pytest.fixture(scope='module')
def batched():
    batch = BatchLoop([copy.deepcopy(m) for m in RUNS.values()], DEFAULT_NAMESPACE)
    records = batch.run()
    return batch, dict(zip(RUNS, records, strict=True))


def test_numpy_ufuncs_give_the_bits_of_math():
    """The engine's premise (vr_uav_sim.lanes): numpy's float64 sin, cos, tan, sqrt, atan2,
    asin and % give the values of Python's math on this machine."""
    values = np.random.default_rng(0).uniform(-40.0, 40.0, 20_000)
    unit = np.random.default_rng(1).uniform(-1.0, 1.0, 20_000)
    for array_fn, scalar_fn, inputs in ((np.sin, math.sin, values), (np.cos, math.cos, values),
                                        (np.tan, math.tan, values),
                                        (np.sqrt, math.sqrt, np.abs(values)),
                                        (np.arcsin, math.asin, unit)):
        assert np.array_equal(array_fn(inputs), [scalar_fn(v) for v in inputs.tolist()])
    assert np.array_equal(np.arctan2(values, unit),
                          [math.atan2(a, b) for a, b in zip(values.tolist(), unit.tolist(),
                                                                  strict=True)])
    assert np.array_equal(values % 2.5, [v % 2.5 for v in values.tolist()])


@pytest.mark.parametrize('name', list(RUNS))
def test_a_lane_equals_the_scalar_run(batched, name):
    _, records = batched
    record = records[name]
    position, thrust, eta_hat, saturated = _scalar(RUNS[name])
    assert record.position_m.shape == position.shape == (int(DURATION_S * 250), 3)
    assert np.max(np.abs(record.position_m - position)) <= 1e-9
    assert np.max(np.abs(record.thrust_n - thrust)) <= 1e-9 * max(1.0, np.abs(thrust).max())
    assert np.max(np.abs(record.eta_hat - eta_hat)) <= 1e-9 * max(1.0, np.abs(eta_hat).max())
    batch_saturated = np.abs(record.unallocated).max(axis=1) > 1e-6
    assert np.array_equal(batch_saturated, saturated)


def test_the_runs_cover_what_they_claim(batched):
    """The set above really exercises the limited solver, the QUAV, noise and adaptation."""
    batch, records = batched
    saturated_ticks = {name: int((np.abs(r.unallocated).max(axis=1) > 1e-6).sum())
                       for name, r in records.items()}
    assert saturated_ticks['smc_wind3_saturating'] > 50
    assert batch.is_quav.tolist() == [name == 'quav' for name in RUNS]
    assert batch.is_smc.sum() == 2 and batch.is_arcfc.sum() == 4   # paper_6_2 flies cfc
    assert not batch.perfect.all() and batch.delay_steps.max() == 4 and batch.drag is not None
    assert records['arcfc_seed1'].eta_hat.max() > records['arcfc_seed1'].eta_hat[0]
    quav = records['quav'].position_m   # tilted QUAV: altitude held, drifting horizontally
    assert np.hypot(*quav[-1, :2]) > 1.0 and abs(quav[-1, 2] - 5.0) < 0.01
    noisy = records['noise_only_tight_tilt'].position_m
    assert np.std(np.diff(noisy[-200:, 0])) > 1e-3   # 1 cm noise shows tick to tick


def test_metrics_without_a_bag_equal_the_bag_s(batched, tmp_path):
    batch, records = batched
    metrics = dict(zip(RUNS, batch_metrics(batch, list(records.values()), DEFAULT_NAMESPACE),
                       strict=True))
    for name in ('smc_wind3_saturating', 'realistic_arcfc', 'quav'):
        from_bag = offline.run(copy.deepcopy(RUNS[name]), tmp_path / name)
        assert json.loads(json.dumps(metrics[name])) == json.loads(json.dumps(from_bag)), name


def test_no_rotor_failure_is_detected_in_any_lane(batched):
    """Issue 21: none of the eight fault-free runs (saturating, noisy, lagging, QUAV) trips
    the rotor failure detector (vr_uav_control.rotor_fault)."""
    batch, _ = batched
    assert [a.detected for a in batch.allocators] == [[]] * len(RUNS)
    assert not batch.degraded.any()


def test_the_rate_box_keeps_every_tilt_command_within_a_servo_step_of_the_last():
    """tilt_rate_box on (paper_6_3_realistic: 300 deg/s at 250 Hz, 1.2 deg per tick): every
    commanded tilt moves at most that from the previous command, and the box binds; off, the
    same run's commands step further."""
    steps = {}
    for box in (True, False):
        merged = _merged('paper_6_3_realistic', controller='arcfc', seed=2,
                         extra={'/**/allocator': {'tilt_rate_box': box}})
        ticks = list(LockstepLoop(merged, DEFAULT_NAMESPACE).ticks())
        tilts = np.array([np.concatenate((t.allocation.alpha_rad, t.allocation.beta_rad))
                          for t in ticks])
        steps[box] = np.degrees(np.max(np.abs(np.diff(tilts, axis=0))))
    assert steps[True] <= 300.0 * 0.004 + 1e-9
    assert steps[False] > 300.0 * 0.004
