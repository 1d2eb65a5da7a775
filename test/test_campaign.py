"""vr_uav_campaign: parallel runs equal to single offline runs, statistics, no overwrite."""
import json
from pathlib import Path
import struct

import numpy as np
import pytest

from vr_uav_control import campaign, offline

CONTROLLERS = ('arcfc', 'smc')
SEEDS = 2


@pytest.fixture(scope='module')
def short_params(tmp_path_factory):
    path = tmp_path_factory.mktemp('params') / 'short.yaml'
    path.write_text('/**:\n  ros__parameters:\n    duration_s: 2.0\n', encoding='utf-8')
    return path


def _argv(out, params):
    return ['--scenario', 'paper_6_3', '--controllers', *CONTROLLERS, '--seeds', str(SEEDS),
            '--wind-scale', '1', '--params-file', str(params), '--workers', '2',
            '--out', str(out)]


@pytest.fixture(scope='module')
def finished(tmp_path_factory, short_params):
    """(campaign folder, stderr) of a 2 controllers x 2 seeds campaign of 2 s runs."""
    out = tmp_path_factory.mktemp('campaign') / 'c'
    capture = pytest.MonkeyPatch()
    stderr_path = out.parent / 'stderr.txt'
    with stderr_path.open('w') as stream:
        capture.setattr(campaign.sys, 'stderr', stream)
        try:
            assert campaign.main(_argv(out, short_params)) == 0
        finally:
            capture.undo()
    return out, stderr_path.read_text()


def test_every_run_equals_a_single_offline_run_with_its_seed(finished, short_params, tmp_path):
    out, _ = finished
    runs = json.loads((out / 'campaign.json').read_text())
    assert [(m['controller'], m['seed'], m['wind_scale']) for m in runs] == [
        (controller, seed, 1.0) for controller in CONTROLLERS for seed in range(SEEDS)]
    for metrics in runs:
        name = f'{metrics["controller"]}_w1_s{metrics["seed"]}'
        assert (out / 'runs' / name / 'bag' / 'metadata.yaml').is_file()
        single = tmp_path / name
        assert offline.main(['--scenario', 'paper_6_3', '--controller', metrics['controller'],
                             '--seed', str(metrics['seed']), '--wind-scale', '1',
                             '--params-file', str(short_params), '--out', str(single)]) == 0
        assert json.loads((single / 'metrics.json').read_text()) == metrics
    assert runs[0]['duration_s'] == 2.0


def test_seeds_change_the_turbulence(finished):
    runs = json.loads((finished[0] / 'campaign.json').read_text())
    seed0, seed1 = runs[0], runs[1]
    assert (seed0['controller'], seed1['controller']) == ('arcfc', 'arcfc')
    assert seed0['rms_position_error_m'] != seed1['rms_position_error_m']


def test_campaign_md_holds_the_statistics(finished):
    out, _ = finished
    runs = json.loads((out / 'campaign.json').read_text())
    table = (out / 'campaign.md').read_text()
    for controller in CONTROLLERS:
        group = [m for m in runs if m['controller'] == controller]
        position = [1000 * np.linalg.norm(m['rms_position_error_m']) for m in group]
        attitude = [np.linalg.norm(m['rms_attitude_error_deg']) for m in group]
        axes = 1000 * np.mean([m['rms_position_error_m'] for m in group], axis=0)
        row = (f'| {controller} | 1 | {SEEDS} | {np.mean(position):.3f} | '
               f'{np.std(position, ddof=1):.3f} | {max(position):.3f} | '
               f'{np.mean(attitude):.4f} | {np.std(attitude, ddof=1):.4f} | '
               f'{max(attitude):.4f} | {", ".join(f"{v:.3f}" for v in axes)} |')
        assert row in table


def test_box_plots_and_progress(finished):
    out, stderr = finished
    for name in ('campaign_rms_position.png', 'campaign_rms_attitude.png'):
        head = (out / name).read_bytes()[:24]
        assert head[:8] == b'\x89PNG\r\n\x1a\n' and head[12:16] == b'IHDR'
        assert struct.unpack('>II', head[16:24]) >= (600, 400)
    lines = stderr.splitlines()
    assert [line.split('] ')[1].split(' runs')[0] for line in lines] == ['1/4', '2/4', '3/4',
                                                                         '4/4']
    assert all('elapsed, ETA ' in line for line in lines)


def test_an_existing_run_folder_is_refused(finished, short_params, capsys):
    out, _ = finished
    before = (out / 'runs' / 'arcfc_w1_s0' / 'metrics.json').stat().st_mtime_ns
    assert campaign.main(_argv(out, short_params)) == 2
    assert capsys.readouterr().err == (
        f'vr_uav_campaign: {out / "runs" / "arcfc_w1_s0"} already exists; a campaign never '
        'overwrites recorded runs, so choose another --out\n')
    assert (out / 'runs' / 'arcfc_w1_s0' / 'metrics.json').stat().st_mtime_ns == before


def test_a_bad_scenario_is_one_sentence(tmp_path, capsys):
    assert campaign.main(['--scenario', 'nope', '--controllers', 'arcfc', '--seeds', '1',
                          '--wind-scale', '1', '--out', str(tmp_path / 'c')]) == 2
    error = capsys.readouterr().err
    assert error.startswith("vr_uav_campaign: scenario 'nope' not found") and (
        error.count('\n') == 1)
    assert not Path(tmp_path / 'c').exists()
