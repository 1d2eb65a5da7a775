"""paper_6_3_physical (issue 22) through the runners: a batched lane equals the scalar
LockstepLoop run bit for bit (also next to a paper lane, which stays the paper's), a crash is
the same in both and marked in metrics.json, from the bag and without one."""
import copy
import json

import numpy as np
import pytest

from vr_uav_control import offline
from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.kinematics import euler_from_quaternion
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.parameters import GROUND, ROTOR
from vr_uav_msgs_py.params_file import description, node_parameters
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
from vr_uav_sim.builders import build_plant

DURATION_S = 4.0   # on the ground, the take-off and the start of the position transition


def _merged(scenario, duration_s=DURATION_S, extra=None, **options):
    merged = resolve_parameters(run_arguments(scenario, '/unused', **options))
    merged.setdefault('/**', {})['duration_s'] = duration_s
    for section, values in (extra or {}).items():
        merged.setdefault(section, {}).update(values)
    return merged


RUNS = {
    'physical_arcfc': _merged('paper_6_3_physical', controller='arcfc'),
    'paper_cfc': _merged('paper_6_3', controller='cfc', seed=2),
    # Too little thrust to hold 6.73 kg (4 x 5 N < 66 N) from 2 m up: a crash at ~5 m/s.
    'physical_crash': _merged('paper_6_3_physical', duration_s=2.0, controller='smc', extra={
        '/**': {'initial_position_m': [0.0, 0.0, 2.0], 'actuators.thrust_max_n': 5.0,
                'actuators.thrust_min_n': 0.0},
        '/**/setpoint': {'mission.z_m': [2.0, 5.0, 5.0, 5.0, 2.0],
                         'mission_feasibility': 'warn'}}),
}


def _scalar(merged):
    loop = LockstepLoop(copy.deepcopy(merged), DEFAULT_NAMESPACE)
    ticks = list(loop.ticks())
    return (loop, np.array([t.odometry.position_m for t in ticks]),
            np.array([t.allocation.thrust_n for t in ticks]))


@pytest.fixture(scope='module')
def batched():
    runs = [copy.deepcopy(m) for m in RUNS.values()]
    for run in runs:   # one batch shares one timing: the crash run is cut to its 2 s below
        run['/**']['duration_s'] = DURATION_S
    batch = BatchLoop(runs, DEFAULT_NAMESPACE)
    return batch, dict(zip(RUNS, batch.run(), strict=True))


@pytest.mark.parametrize('name', list(RUNS))
def test_a_physical_lane_equals_the_scalar_run(batched, name):
    _, records = batched
    merged = copy.deepcopy(RUNS[name])
    merged['/**']['duration_s'] = DURATION_S
    loop, position, thrust = _scalar(merged)
    record = records[name]
    assert np.array_equal(record.position_m, position)      # bit for bit
    assert np.array_equal(record.thrust_n, thrust)
    crash = loop.plant.crash
    assert (record.crash is None) == (crash is None)
    if crash is not None:
        assert record.crash[1:] == crash


def test_the_physical_run_rests_then_takes_off_and_the_crash_run_crashes(batched):
    _, records = batched
    z = records['physical_arcfc'].position_m[:, 2]
    assert abs(z[:200]).max() < 0.03          # 0-0.8 s on the ground (odometry noise 5 mm)
    assert z[-1] > 1.5                        # 2 m reference by 4 s
    crash = records['physical_crash'].crash
    assert crash is not None and crash[2] > 4.0 and 0.6 < crash[1] < 1.0


def test_crash_metrics_from_the_bag_equal_the_batch_s(batched, tmp_path):
    batch, records = batched
    metrics = dict(zip(RUNS, batch_metrics(batch, list(records.values()), DEFAULT_NAMESPACE),
                       strict=True))
    for name in ('physical_crash', 'paper_cfc'):
        merged = copy.deepcopy(RUNS[name])
        merged['/**']['duration_s'] = DURATION_S
        from_bag = offline.run(merged, tmp_path / name)
        assert json.loads(json.dumps(metrics[name])) == json.loads(json.dumps(from_bag)), name
    assert metrics['physical_crash']['crashed'] is True
    assert metrics['physical_crash']['crash_speed_mps'] > 4.0
    assert metrics['paper_cfc']['crashed'] is False and metrics['paper_cfc']['crash_s'] is None


def test_the_plant_description_carries_every_new_coefficient():
    """An independent checker rebuilds the same truth from the bag's description alone."""
    params = node_parameters(RUNS['physical_arcfc'], 'plant', DEFAULT_NAMESPACE)
    described = json.loads(json.dumps(description('plant', params)))['parameters']
    assert {spec.name for spec in (*ROTOR, *GROUND)} <= set(described)
    original, _ = build_plant(params)
    rebuilt, _ = build_plant(described)
    assert rebuilt.rotor == original.rotor and rebuilt.ground == original.ground
    assert original.rotor.inertia_kg_m2 == 2.0e-4 and original.ground.enabled


def test_a_full_physical_run_takes_off_flies_the_profile_and_lands():
    """The whole 34 s of paper_6_3_physical (ARCFC, seed 0): at rest on the ground, the
    take-off, the paper's position and attitude profile, the landing; no crash."""
    merged = resolve_parameters(run_arguments('paper_6_3_physical', '/unused',
                                              controller='arcfc'))
    loop = LockstepLoop(merged, DEFAULT_NAMESPACE)
    period_s = loop.timing.control_dt_s
    rows = []
    for _tick in loop.ticks():
        truth = loop.plant   # the odometry is noisy: read the truth
        rows.append((*truth.position_m, *euler_from_quaternion(truth.quaternion_wxyz)))
    rows = np.array(rows)

    def at(t_s):
        return rows[int(round(t_s / period_s))]

    assert len(rows) == 34 * 250
    assert 0.0 <= at(0.9)[2] < 0.01                # on the ground before the take-off
    assert abs(at(4.0)[2] - 2.0) < 0.05            # take-off to 2 m
    np.testing.assert_allclose(at(16.0)[:3], (10.0, 10.0, 5.0), atol=0.05)
    np.testing.assert_allclose(np.degrees(at(16.0)[3:]), (15.0, 25.0, 0.0), atol=1.0)
    landed = rows[int(30.5 / period_s):, 2]        # landed, on the ground to the end
    assert landed.min() >= 0.0 and landed.max() < 0.01
    np.testing.assert_allclose(rows[-1, :2], (10.0, 10.0), atol=0.05)
    assert loop.plant.crash is None
