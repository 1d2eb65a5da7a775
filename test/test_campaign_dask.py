"""vr_uav_campaign --scheduler: a Dask LocalCluster on loopback gives the local campaign's
files; the workers' sources are checked; Ctrl-C and a lost worker keep what is finished."""
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import distributed
import numpy as np
import psutil
import pytest

from vr_uav_control import campaign, campaign_executors

CONTROLLERS = ('arcfc', 'smc')
SEEDS = 2
LOOPBACK = ('127.0.0.1', '::1')
SOURCE_ROOT = Path(__file__).resolve().parents[1]


def _listening(pid):
    """(ip, port) of the process's listening inet sockets."""
    return [(c.laddr.ip, c.laddr.port) for c in psutil.Process(pid).net_connections('inet')
            if c.status == psutil.CONN_LISTEN]


def _gone(pid):
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.fixture(scope='module')
def cluster():
    """(LocalCluster, a client of it, worker pids seen): 2 worker processes, 1 thread each,
    scheduler, nannies, workers and the scheduler's HTTP server on 127.0.0.1 only. The
    teardown closes it and checks every worker process is gone."""
    local = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     host='127.0.0.1', dashboard_address='127.0.0.1:0',
                                     scheduler_port=0)
    client = distributed.Client(local.scheduler_address, set_as_default=False)
    seen = set(client.run(os.getpid).values())
    try:
        yield local, client, seen
    finally:
        seen.update(client.run(os.getpid).values())
        client.close()
        local.close()
        deadline = time.monotonic() + 30.0
        while not all(_gone(pid) for pid in seen) and time.monotonic() < deadline:
            time.sleep(0.1)   # polling the process table for the workers' exit
        assert [pid for pid in seen if not _gone(pid)] == []


def _argv(out, params, *extra):
    return ['--scenario', 'paper_6_3', '--controllers', *CONTROLLERS, '--seeds', str(SEEDS),
            '--wind-scale', '1', '--params-file', str(params), '--out', str(out), *extra]


@pytest.fixture(scope='module')
def local_campaign(tmp_path_factory, short_params):
    """The campaign on 2 local worker processes (default batches)."""
    out = tmp_path_factory.mktemp('local') / 'c'
    assert campaign.main(_argv(out, short_params, '--workers', '2')) == 0
    return out


def test_every_socket_of_the_cluster_is_on_loopback(cluster):
    local, client, _ = cluster
    assert local.scheduler_address.startswith('tcp://127.0.0.1:')
    workers = client.run(os.getpid)
    assert len(workers) == 2 and os.getpid() not in workers.values()
    for pid in (os.getpid(), *workers.values()):   # scheduler and nannies live in this one
        sockets = _listening(pid)
        assert sockets and all(ip in LOOPBACK for ip, _ in sockets), (pid, sockets)


def test_a_dask_campaign_equals_the_local_one(cluster, local_campaign, short_params,
                                              tmp_path, monkeypatch):
    """Batches of 3 on the cluster (a 3-run and a 1-run task) against 2 local batches of 2;
    the worst runs' bags are written here, by the client."""
    out = tmp_path / 'dask'
    stderr_path = tmp_path / 'stderr.txt'
    with stderr_path.open('w') as stream:
        monkeypatch.setattr(campaign.sys, 'stderr', stream)
        assert campaign.main(_argv(out, short_params, '--scheduler',
                                   cluster[0].scheduler_address, '--batch', '3',
                                   '--bags', 'worst')) == 0
    monkeypatch.undo()
    for name in ('campaign.json', 'campaign.md'):
        assert (out / name).read_bytes() == (local_campaign / name).read_bytes(), name
    runs = json.loads((out / 'campaign.json').read_text())
    assert len(runs) == 4 and runs[0]['rms_position_error_m'] != runs[1]['rms_position_error_m']
    worst = sorted(max((m for m in runs if m['controller'] == controller),
                       key=lambda m: np.linalg.norm(m['rms_position_error_m']))['seed']
                   for controller in CONTROLLERS)
    bags = sorted(path.parent.parent.name for path in out.glob('runs/*/bag/metadata.yaml'))
    assert len(bags) == 2 and bags[0].startswith('arcfc') and bags[1].startswith('smc')
    assert sorted(int(name.rsplit('_s', 1)[1]) for name in bags) == worst
    counts = [line.split('] ')[1].split(' runs')[0]
              for line in stderr_path.read_text().splitlines()]
    assert counts == ['1/4', '2/4', '3/4', '4/4']


def test_a_worker_with_other_sources_is_refused(cluster, short_params, tmp_path,
                                                monkeypatch, capsys):
    """The workers report their own fingerprint (this process's is replaced: in campaign, where
    the client looks it up; campaign_executors' own, which the workers run, is untouched)."""
    real = campaign_executors.source_fingerprint()
    other = 'vr_uav source sha256 0000000000000000, numpy 0, Python 0'
    monkeypatch.setattr(campaign, 'source_fingerprint', lambda: other)
    out = tmp_path / 'refused'
    assert campaign.main(_argv(out, short_params, '--scheduler',
                               cluster[0].scheduler_address)) == 2
    error = capsys.readouterr().err
    assert error.startswith('vr_uav_campaign: Dask worker tcp://127.0.0.1:')
    assert f' runs {real}, this client {other}; results must be identical' in error
    assert error.count('\n') == 1
    assert list(out.glob('runs/*/metrics.json')) == []


def test_a_batch_from_another_client_version_fails_on_the_worker(cluster):
    """A worker joining after the check refuses the batch itself."""
    future = cluster[1].submit(campaign_executors.run_batch, ('vr_uav source sha256 0, numpy 0, '
                                                              'Python 0', []), pure=False)
    with pytest.raises(ValueError, match=r'^this worker runs vr_uav source sha256 [0-9a-f]{16}'
                                         r', numpy .*, the client vr_uav source sha256 0,'):
        future.result(timeout=60)


def test_an_unreachable_scheduler_is_one_sentence(short_params, tmp_path, capsys):
    with SocketOnLoopback() as port:   # a bound port nobody accepts on
        assert campaign.main(_argv(tmp_path / 'c', short_params, '--scheduler',
                                   f'tcp://127.0.0.1:{port}')) == 2
    error = capsys.readouterr().err
    assert error.startswith(f'vr_uav_campaign: --scheduler tcp://127.0.0.1:{port}: no Dask '
                            'scheduler reached within 10 s (')
    assert error.count('\n') == 1


class SocketOnLoopback:
    """A TCP port bound on 127.0.0.1 and not listening: connecting to it is refused."""

    def __enter__(self):
        import socket
        self._socket = socket.socket()
        self._socket.bind(('127.0.0.1', 0))
        return self._socket.getsockname()[1]

    def __exit__(self, *_):
        self._socket.close()


@pytest.mark.parametrize('where', ['dask', 'local'])
def test_ctrl_c_keeps_the_finished_runs_and_the_same_command_resumes(
        where, request, local_campaign, short_params, tmp_path):
    """SIGINT to the client after its first finished run (batches of 1): exit 130 with one
    sentence counting the runs on disk, no traceback (local workers are stopped by the
    client); the same command then gives the local campaign."""
    out = tmp_path / 'interrupted'
    workers = (['--scheduler', request.getfixturevalue('cluster')[0].scheduler_address]
               if where == 'dask' else ['--workers', '2'])
    argv = _argv(out, short_params, *workers, '--batch', '1')
    environment = {**os.environ, 'PYTHONPATH': str(SOURCE_ROOT)}
    process = subprocess.Popen([sys.executable, '-m', 'vr_uav_control.campaign', *argv],
                               env=environment, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300.0
    while not list(out.glob('runs/*/metrics.json')):
        assert process.poll() is None, process.stderr.read()
        assert time.monotonic() < deadline, 'no run finished within 300 s'
        time.sleep(0.05)   # polling the disk for the first finished run, not a topic
    children = [child.pid for child in psutil.Process(process.pid).children(recursive=True)]
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    deadline = time.monotonic() + 30.0
    while not all(_gone(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)   # polling the process table for the local workers' exit
    assert [pid for pid in children if not _gone(pid)] == []
    assert where == 'dask' or len(children) >= 2   # the local worker processes
    on_disk = len(list(out.glob('runs/*/metrics.json')))
    assert 1 <= on_disk < 4 and not (out / 'campaign.json').exists()
    assert stderr.splitlines()[-1] == (
        f'vr_uav_campaign: interrupted; {on_disk} of 4 runs are on disk in {out}, the same '
        'command resumes the campaign')
    assert 'Traceback' not in stderr
    assert campaign.main(argv) == 0
    assert (out / 'campaign.json').read_bytes() == (local_campaign / 'campaign.json').read_bytes()


def test_a_lost_worker_is_rescheduled(cluster, local_campaign, short_params, tmp_path):
    """SIGKILL of a worker process while it runs a batch: Dask reruns the batch on another
    worker (its nanny starts a new one) and the campaign equals the local one."""
    local, client, seen = cluster
    out = tmp_path / 'lost'
    codes = []
    thread = threading.Thread(target=lambda: codes.append(campaign.main(_argv(
        out, short_params, '--scheduler', local.scheduler_address, '--batch', '1'))))
    thread.start()
    deadline = time.monotonic() + 300.0
    busy = []
    while not busy:
        assert thread.is_alive() and time.monotonic() < deadline
        busy = [worker for worker, keys in client.processing().items()
                if any(str(key).startswith('run_batch-') for key in keys)]
        time.sleep(0.05)   # polling the scheduler for a running batch
    pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
    assert not list(out.glob('runs/*/metrics.json'))
    os.kill(pid, signal.SIGKILL)
    seen.add(pid)
    thread.join(timeout=300.0)
    assert not thread.is_alive() and codes == [0]
    assert _gone(pid)
    assert (out / 'campaign.json').read_bytes() == (local_campaign / 'campaign.json').read_bytes()


@pytest.mark.parametrize('where', ['dask', 'local'])
def test_a_failed_batch_stops_the_campaign_naming_its_run(where, request, short_params,
                                                          tmp_path, monkeypatch, capsys):
    """One run's parameters (resolved here, on the client) are bad: its batch fails on the
    worker, the campaign stops with one sentence naming the run and writes no summary."""
    resolve = campaign.merged_parameters

    def one_bad(options, job):
        merged = resolve(options, job)
        if job.name == 'smc_w1_s1':
            merged['/**']['duration_s'] = -1.0
        return merged

    monkeypatch.setattr(campaign, 'merged_parameters', one_bad)
    out = tmp_path / 'failed'
    workers = (['--scheduler', request.getfixturevalue('cluster')[0].scheduler_address]
               if where == 'dask' else ['--workers', '2'])
    assert campaign.main(_argv(out, short_params, *workers, '--batch', '1')) == 2
    error = capsys.readouterr().err.splitlines()[-1]
    assert error == 'vr_uav_campaign: run smc_w1_s1: duration_s must be > 0.0 (got -1.0)'
    assert not (out / 'runs' / 'smc_w1_s1' / 'metrics.json').exists()
    assert not (out / 'campaign.json').exists()
