"""vr_uav_campaign: batched runs equal to single offline runs, statistics, resume."""
import json
import os
from pathlib import Path
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from vr_uav_control import campaign, campaign_report, offline

CONTROLLERS = ('arcfc', 'smc')
SEEDS = 2


def _argv(out, params, *extra):
    return ['--scenario', 'paper_6_3', '--controllers', *CONTROLLERS, '--seeds', str(SEEDS),
            '--wind-scale', '1', '--params-file', str(params), '--workers', '2',
            '--out', str(out), *extra]


@pytest.fixture(scope='module')
def finished(tmp_path_factory, short_params):
    """(campaign folder, stderr) of a 2 controllers x 2 seeds campaign of 2 s runs."""
    out = tmp_path_factory.mktemp('campaign') / 'c'
    capture = pytest.MonkeyPatch()
    stderr_path = out.parent / 'stderr.txt'
    with stderr_path.open('w') as stream:
        capture.setattr(campaign.sys, 'stderr', stream)
        try:
            assert campaign.main(_argv(out, short_params, '--bags', 'worst')) == 0
        finally:
            capture.undo()
    return out, stderr_path.read_text()


def test_every_run_equals_a_single_offline_run_with_its_seed(finished, short_params, tmp_path):
    out, _ = finished
    runs = json.loads((out / 'campaign.json').read_text())
    assert [(m['controller'], m['seed'], m['wind_scale']) for m in runs] == [
        (controller, seed, 1.0) for controller in CONTROLLERS for seed in range(SEEDS)]
    bags = sorted(path.parent.parent.name for path in out.glob('runs/*/bag/metadata.yaml'))
    worst = [max((m for m in runs if m['controller'] == controller),
                 key=lambda m: np.linalg.norm(m['rms_position_error_m'])) for controller in
             CONTROLLERS]
    assert bags == sorted(f'{m["controller"]}_w1_s{m["seed"]}' for m in worst)
    for metrics in runs:
        name = f'{metrics["controller"]}_w1_s{metrics["seed"]}'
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
        # 95 % CI of the mean of two values: t(0.975, 1) = 12.706.
        half_position = 12.7062047 * np.std(position, ddof=1) / np.sqrt(2)
        half_attitude = 12.7062047 * np.std(attitude, ddof=1) / np.sqrt(2)
        row = (f'| {controller} | 1 | {SEEDS} | {np.mean(position):.3f} | '
               f'{np.mean(position) - half_position:.3f} .. '
               f'{np.mean(position) + half_position:.3f} | '
               f'{np.std(position, ddof=1):.3f} | {max(position):.3f} | '
               f'{np.mean(attitude):.4f} | {np.mean(attitude) - half_attitude:.4f} .. '
               f'{np.mean(attitude) + half_attitude:.4f} | {np.std(attitude, ddof=1):.4f} | '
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


def test_the_same_command_resumes_and_runs_nothing_finished(finished, short_params):
    out, _ = finished
    before = (out / 'runs' / 'arcfc_w1_s0' / 'metrics.json').stat().st_mtime_ns
    summary = (out / 'campaign.json').read_text()
    assert campaign.main(_argv(out, short_params)) == 0
    assert (out / 'runs' / 'arcfc_w1_s0' / 'metrics.json').stat().st_mtime_ns == before
    assert (out / 'campaign.json').read_text() == summary


def test_a_changed_plan_on_an_existing_out_is_refused(finished, short_params, capsys):
    out, _ = finished
    summary = (out / 'campaign.json').read_text()
    argv = _argv(out, short_params)
    argv[argv.index('--seeds') + 1] = '3'
    assert campaign.main(argv) == 2
    assert capsys.readouterr().err == (
        f'vr_uav_campaign: {out} holds a campaign with another plan (seeds was 2, now 3); '
        'rerun its command to resume it, or choose another --out\n')
    assert (out / 'campaign.json').read_text() == summary


def test_a_killed_campaign_resumes_to_the_same_result(finished, short_params, tmp_path):
    """SIGKILL after the first finished run (one run per batch, one worker), then the same
    command: the campaign.json equals the uninterrupted campaign's."""
    out = tmp_path / 'killed'
    environment = {**os.environ, 'PYTHONPATH': str(Path(__file__).resolve().parents[1])}
    argv = _argv(out, short_params, '--batch', '1')
    argv[argv.index('--workers') + 1] = '1'
    process = subprocess.Popen([sys.executable, '-m', 'vr_uav_control.campaign', *argv],
                               env=environment, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 300.0
    while not list(out.glob('runs/*/metrics.json')):
        assert process.poll() is None, process.stderr.read().decode()
        assert time.monotonic() < deadline, 'no run finished within 300 s'
        time.sleep(0.05)   # polling the disk for the first finished run, not a topic
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    finished_before = len(list(out.glob('runs/*/metrics.json')))
    assert 1 <= finished_before < 4 and not (out / 'campaign.json').exists()
    assert campaign.main(_argv(out, short_params)) == 0
    assert (out / 'campaign.json').read_text() == (finished[0] / 'campaign.json').read_text()


def test_a_bad_scenario_is_one_sentence(tmp_path, capsys):
    assert campaign.main(['--scenario', 'nope', '--controllers', 'arcfc', '--seeds', '1',
                          '--wind-scale', '1', '--out', str(tmp_path / 'c')]) == 2
    error = capsys.readouterr().err
    assert error.startswith("vr_uav_campaign: scenario 'nope' not found") and (
        error.count('\n') == 1)
    assert not Path(tmp_path / 'c').exists()


def test_a_sweep_over_wind_scales_plots_and_finds_the_crossings(short_params, tmp_path):
    out = tmp_path / 'sweep'
    scales = ('0.5', '1', '1.5')
    assert campaign.main(['--scenario', 'paper_6_3', '--controllers', 'arcfc', 'smc',
                          '--seeds', '2', '--wind-scale', *scales, '--params-file',
                          str(short_params), '--workers', '2', '--out', str(out)]) == 0
    runs = json.loads((out / 'campaign.json').read_text())
    means = {(c, s): np.mean([1000 * np.linalg.norm(m['rms_position_error_m']) for m in runs
                              if m['controller'] == c and m['wind_scale'] == s])
             for c in ('arcfc', 'smc') for s in (0.5, 1.0, 1.5)}
    gap = [means[('arcfc', s)] - means[('smc', s)] for s in (0.5, 1.0, 1.5)]
    expected = []
    for (s0, g0), (s1, g1) in zip(zip((0.5, 1.0), gap[:2], strict=True),
                                  zip((1.0, 1.5), gap[1:], strict=True), strict=True):
        if g0 * g1 < 0.0:
            expected.append(f'| RMS position error norm (mm) | arcfc = smc | '
                            f'{s0 + (s1 - s0) * g0 / (g0 - g1):.3f} |')
    text = (out / 'campaign.md').read_text()
    rows = [line for line in text.splitlines() if line.startswith('| RMS position')]
    assert rows == expected
    head = (out / 'campaign_wind_sweep.png').read_bytes()[:24]
    assert head[:8] == b'\x89PNG\r\n\x1a\n' and struct.unpack('>II', head[16:24]) >= (600, 400)


def test_crossings_interpolates_sign_changes_of_the_mean_difference():
    """The sweep test above may see no crossing in 2 s runs; this pins the interpolation."""
    label = 'RMS position error norm (mm)'

    def curve(scales, means):
        return (scales, {label: (means, means, means)})

    series = {'arcfc': curve([0.5, 1.0, 1.5, 2.0], [1.0, 3.0, 3.0, 5.0]),
              'smc': curve([0.5, 1.0, 1.5, 2.0], [2.0, 1.0, 3.0, 4.0])}
    # gap = arcfc - smc = -1, 2, 0, 1: a crossing at 0.5 + 0.5 * 1/3 and a touch at 1.5.
    found = campaign_report.crossings(series, label)
    assert [(a, b) for a, b, _ in found] == [('arcfc', 'smc'), ('arcfc', 'smc')]
    assert np.allclose([s for _, _, s in found], [0.5 + 0.5 / 3.0, 1.5])
