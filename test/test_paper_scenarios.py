"""The paper's Sections 6.2 and 6.3 through the offline runner (bags + metrics.json)."""
from concurrent.futures import ProcessPoolExecutor
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from vr_uav_control.flight_log import load_flight

RUNS = {
    'vr_6_2': ['--scenario', 'paper_6_2', '--vehicle', 'vr_uav'],
    'quav_6_2': ['--scenario', 'paper_6_2', '--vehicle', 'quav'],
    'arcfc': ['--scenario', 'paper_6_3', '--controller', 'arcfc'],
    'arcfc_again': ['--scenario', 'paper_6_3', '--controller', 'arcfc'],
    'cfc': ['--scenario', 'paper_6_3', '--controller', 'cfc'],
    'smc': ['--scenario', 'paper_6_3', '--controller', 'smc'],
}


def _run(args_and_out):
    args, out = args_and_out
    result = subprocess.run([sys.executable, '-m', 'vr_uav_control.offline', *args,
                             '--out', str(out)], capture_output=True, text=True, check=False,
                            env={**os.environ, 'PYTHONHASHSEED': '0'})
    return result.returncode, result.stderr


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp('paper')
    jobs = [(args, root / name) for name, args in RUNS.items()]
    with ProcessPoolExecutor(max_workers=2) as pool:
        for (code, stderr), name in zip(pool.map(_run, jobs), RUNS, strict=True):
            assert code == 0, f'{name}: {stderr}'
    return {name: root / name for name in RUNS}


def metrics(runs, name):
    return json.loads((runs[name] / 'metrics.json').read_text(encoding='utf-8'))


def test_6_2_vr_uav_holds_position_while_the_quav_drifts(runs):
    vr, quav = metrics(runs, 'vr_6_2'), metrics(runs, 'quav_6_2')
    assert vr['vehicle'] == 'vr_uav' and quav['vehicle'] == 'quav'
    assert vr['controller'] == 'cfc'
    assert vr['max_horizontal_drift_m'] < 0.005
    assert quav['max_horizontal_drift_m'] > 1.0


def test_6_2_quav_holds_its_altitude_while_it_drifts(runs):
    """The fair baseline: a conventional quadrotor's collective thrust keeps the altitude at
    the commanded attitude (no fall), and it drifts horizontally (Fig. 7), from its bag."""
    quav = metrics(runs, 'quav_6_2')
    assert quav['rms_position_error_m'][2] <= 0.5
    assert quav['max_horizontal_drift_m'] > 1.0
    log = load_flight(runs['quav_6_2'] / 'bag')
    assert np.array_equal(log.pose.stamp_ns, log.reference.stamp_ns)
    pose, reference = log.pose.values, log.reference.values   # x, y, z, roll, pitch, yaw
    assert np.sqrt(np.mean((pose[:, 2] - reference[:, 2]) ** 2)) <= 0.5
    assert pose[:, 2].min() >= -0.5 and pose[-1, 2] == pytest.approx(5.0, abs=0.5)
    assert np.hypot(*(pose[-1, :2] - reference[-1, :2])) > 1.0
    roll, pitch = np.degrees(pose[-1, 3:5])   # it flies the commanded attitude
    assert roll == pytest.approx(15.0, abs=0.5) and pitch == pytest.approx(25.0, abs=0.5)


def test_6_3_arcfc_errors_are_a_quarter_of_cfc_on_every_axis(runs):
    arcfc, cfc = metrics(runs, 'arcfc'), metrics(runs, 'cfc')
    for key in ('rms_position_error_m', 'rms_attitude_error_deg'):
        ratio = np.array(arcfc[key]) / np.array(cfc[key])
        assert np.all(ratio <= 0.25), (key, ratio)


def test_6_3_smc_chatters_at_least_50_times_more_than_arcfc(runs):
    arcfc, smc = metrics(runs, 'arcfc'), metrics(runs, 'smc')
    ratio = np.array(smc['thrust_hf_rms_n']) / np.array(arcfc['thrust_hf_rms_n'])
    assert np.all(ratio >= 50.0), ratio


def test_6_3_adaptation_rises_under_wind_and_settles(runs):
    arcfc = metrics(runs, 'arcfc')
    assert arcfc['eta_hat_max'] > 2.0 * 0.5
    assert arcfc['eta_hat_final'] < arcfc['eta_hat_max']
    assert arcfc['saturated_fraction'] == 0.0


def test_same_command_twice_gives_byte_identical_metrics(runs):
    first = (runs['arcfc'] / 'metrics.json').read_bytes()
    assert first == (runs['arcfc_again'] / 'metrics.json').read_bytes()


def test_metrics_keys_and_shapes(runs):
    arcfc = metrics(runs, 'arcfc')
    assert arcfc['scenario'] == 'paper_6_3' and arcfc['seed'] == 0
    assert arcfc['wind_scale'] == 1.0 and arcfc['control_rate_hz'] == 250.0
    assert arcfc['duration_s'] == 20.0
    assert arcfc['crashed'] is False and arcfc['crash_s'] is None   # always present (no ground)
    assert arcfc['crash_speed_mps'] is None
    for key, size in (('rms_position_error_m', 3), ('rms_attitude_error_deg', 3),
                      ('max_position_error_m', 3), ('max_attitude_error_deg', 3),
                      ('thrust_hf_rms_n', 4), ('thrust_total_variation_n_per_s', 4)):
        assert len(arcfc[key]) == size


def test_existing_output_is_never_overwritten(runs):
    result = subprocess.run([sys.executable, '-m', 'vr_uav_control.offline', '--scenario',
                             'paper_6_3', '--out', str(runs['arcfc'])], capture_output=True,
                            text=True, check=False)
    assert result.returncode == 2
    assert 'already exists; refusing to overwrite a recorded bag' in result.stderr
