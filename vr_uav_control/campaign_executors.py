"""Where the batches of the batched engine run: local worker processes or an existing Dask
distributed cluster (vr_uav_campaign, vr_uav_tune and vr_uav_compare share them), and the
sources fingerprint every worker must share with the client.

An executor runs a module-level worker function on tasks (client fingerprint, merged
parameters of each run, ...) and gives futures; the default function is the campaign's
`run_batch` (the runs' metrics.json objects). A function for Dask must come from an
importable module, never __main__, so that it pickles by reference and the worker runs its
own installed copy. `check` refuses a cluster without workers or with a worker whose
`source_fingerprint` differs from the client's.
"""
import concurrent.futures
import functools
import hashlib
from pathlib import Path
import platform
import signal

import numpy as np

from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.errors import ControlError
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

PACKAGES = ('vr_uav_msgs_py', 'vr_uav_sim', 'vr_uav_control')  # whose sources a worker must share
CONNECT_TIMEOUT_S = 10.0  # to reach the --scheduler
WORKER_WAIT_S = 60.0  # for the cluster's first worker


@functools.lru_cache(maxsize=1)
def source_fingerprint():
    """What must be equal on the client and every worker for equal results: the sha256 of
    the three packages' sources, the numpy and the Python versions."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).glob('*.py')):
            digest.update(f'{package}/{path.name}'.encode() + b'\0' + path.read_bytes() + b'\0')
    return (f'vr_uav source sha256 {digest.hexdigest()[:16]}, numpy {np.__version__}, '
            f'Python {platform.python_version()}')


def report_fingerprint():
    """Worker: this process's source_fingerprint (sent by reference: the worker's own)."""
    return source_fingerprint()


def run_batch(task):
    """Worker: (client fingerprint, merged parameters of each run) through the batched
    engine; returns their metrics. Refused if this worker's sources differ from the
    client's."""
    fingerprint, merged_runs = task
    if source_fingerprint() != fingerprint:
        raise ControlError(f'this worker runs {source_fingerprint()}, the client '
                           f'{fingerprint}; install the same vr_uav on every worker')
    batch = BatchLoop(merged_runs, DEFAULT_NAMESPACE)
    return batch_metrics(batch, batch.run(), DEFAULT_NAMESPACE)


def _ignore_interrupts():
    """Local worker initializer: Ctrl-C is the client's to handle (it stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor:
    """Batches on local worker processes."""

    def __init__(self, workers):
        self._workers = workers
        self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers,
                                                            initializer=_ignore_interrupts)

    def check(self, fingerprint):
        """The workers are forked or spawned from this process's sources: nothing to check."""

    def slots(self):
        """Batches that run at once."""
        return self._workers

    def submit(self, task, function=None):
        """function(task) on a worker (default: run_batch); a module-level function."""
        return self._pool.submit(function or run_batch, task)

    def as_completed(self, futures):
        return concurrent.futures.as_completed(futures)

    def stop(self, futures):
        """Drop the batches not finished: cancel the queued ones, end the running ones."""
        for future in futures:
            future.cancel()
        processes = list((getattr(self._pool, '_processes', None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()

    def close(self):
        self._pool.shutdown(wait=True)


class DaskExecutor:
    """Batches as tasks on an existing Dask distributed cluster (dask imported only here)."""

    def __init__(self, address):
        try:
            import distributed
        except ImportError:
            raise ControlError('--scheduler needs dask.distributed, not installed here: '
                               "pip install 'vr_uav_control[dask]' (or pip install "
                               "'dask[distributed]')") from None
        # This module's functions pickle by reference (it is never __main__).
        self._distributed = distributed
        try:
            self._client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S,
                                              set_as_default=False)
        except (OSError, TimeoutError, ValueError) as error:
            raise ControlError(f'--scheduler {address}: no Dask scheduler reached within '
                               f'{CONNECT_TIMEOUT_S:g} s ({error})') from None
        self._address = address

    def check(self, fingerprint):
        """Refuse a cluster without workers or with a worker whose sources differ."""
        try:
            self._client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except TimeoutError:
            raise ControlError(f'--scheduler {self._address}: no worker joined within '
                               f'{WORKER_WAIT_S:g} s (start dask worker {self._address} on '
                               'the worker hosts)') from None
        reported = self._client.run(report_fingerprint, on_error='return')
        for worker, theirs in sorted(reported.items()):
            if isinstance(theirs, BaseException):
                raise ControlError(f'Dask worker {worker} cannot run vr_uav ({theirs!r}); '
                                   'install the same vr_uav on every worker')
            if theirs != fingerprint:
                raise ControlError(f'Dask worker {worker} runs {theirs}, this client '
                                   f'{fingerprint}; results must be identical: install the '
                                   'same vr_uav on every worker')

    def slots(self):
        """Batches that run at once: the worker threads of the cluster now."""
        return max(1, sum(self._client.nthreads().values()))

    def submit(self, task, function=None):
        # pure=False: a unique key per batch, never shared with another client's task.
        # `function` (default run_batch) must be taken from its importable module, never
        # from __main__, so that it pickles by reference.
        return self._client.submit(function or run_batch, task, pure=False)

    def as_completed(self, futures):
        return self._distributed.as_completed(list(futures), loop=self._client.loop)

    def stop(self, futures):
        """Cancel the batches not finished (a running one ends on its worker, unused)."""
        self._client.cancel(list(futures))

    def close(self):
        self._client.close()


def make_executor(options):
    if options.scheduler:
        return DaskExecutor(options.scheduler)
    return LocalExecutor(options.workers)

