"""`vr_uav_campaign`: one scenario over controllers x wind scales x seeds, in parallel.

    vr_uav_campaign --scenario paper_6_3 --controllers arcfc cfc smc --seeds 20 \\
        --wind-scale 1 2 --out campaigns/c1

Runs go through the batched engine (`vr_uav_control.batch`: lanes equal to the offline
runner's `LockstepLoop`, same parameters as `vr_uav_offline` with --controller, --wind-scale
and --seed 0..N-1) in batches of --batch runs on --workers processes; each finished run
writes OUT/runs/<controller>_w<scale>_s<seed>/metrics.json as its batch returns, plus bag/
with --bags all (every run) or worst (the worst run of each cell), written by the offline
runner itself. With --scheduler ADDRESS the batches run on an existing Dask distributed
cluster instead (the same tasks: each batch's merged parameters are resolved here and sent
with it; the workers need only the same installed vr_uav, checked before the first batch).
OUT/plan.json records what defines the runs: the same command on the same --out resumes an
interrupted campaign (Ctrl-C, a killed process; only the missing runs run), a changed plan
is refused.
Then OUT/campaign.json (the runs' metrics objects, ordered by controller, wind scale, seed),
OUT/campaign.md (per controller and wind scale: mean, its 95 % confidence interval, sample
std and worst case of the RMS position and attitude error norms, per-axis means) and the box
plots OUT/campaign_rms_position.png and OUT/campaign_rms_attitude.png. The norms are
sqrt(sum of squared per-axis RMS), i.e. the RMS of the error vector's norm.
"""
import argparse
import concurrent.futures
from dataclasses import dataclass
import functools
import hashlib
import json
import math
import os
from pathlib import Path
import platform
import signal
import sys
import time

import numpy as np
from scipy import stats

from vr_uav_control.batch import BatchLoop, batch_metrics
from vr_uav_control.errors import ControlError
from vr_uav_control.figures import campaign_boxplot, campaign_sweep
from vr_uav_control.offline import resolve_parameters, run, run_arguments
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.roster import CONTROLLER_KINDS, VEHICLE_KINDS
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
from vr_uav_sim.errors import SimError

BAR_WIDTH = 30  # characters of the progress bar
MAX_BATCH = 1024  # default ceiling of runs per batch (bench/campaign_speed.py; ~2.4 GB)
BAG_CHOICES = ('none', 'all', 'worst')
PLAN_FILE = 'plan.json'
SWEEP_MIN_SCALES = 3   # wind scales from which campaign.md gets the sweep plot and crossings
SWEEP_PANELS = {'position_mm': 'RMS position error norm (mm)',
                'attitude_deg': 'RMS attitude error norm (deg)'}
PACKAGES = ('vr_uav_msgs_py', 'vr_uav_sim', 'vr_uav_control')  # whose sources a worker must share
CONNECT_TIMEOUT_S = 10.0  # to reach the --scheduler
WORKER_WAIT_S = 60.0  # for the cluster's first worker
INTERRUPTED_EXIT = 130  # exit status after Ctrl-C (128 + SIGINT)


@dataclass(frozen=True)
class Job:
    """One offline run of the campaign."""

    controller: str
    wind_scale: float
    seed: int

    @property
    def name(self):
        return f'{self.controller}_w{self.wind_scale:g}_s{self.seed}'


def offline_arguments(options, job, out_dir):
    """The vr_uav_offline arguments of one job."""
    return run_arguments(options.scenario, out_dir, controller=job.controller,
                         vehicle=options.vehicle, wind_scale=float(job.wind_scale),
                         seed=int(job.seed), control_rate=options.control_rate,
                         params_files=options.params_file)


def merged_parameters(options, job):
    """The job's merged parameters (plain data): the scenario and --params-file are read
    here, on the client, so a worker host needs none of them."""
    return resolve_parameters(offline_arguments(options, job, options.out))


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


def run_with_bag(options, job):
    """The job through the scalar offline runner, writing runs/<name>/bag and metrics.json
    (the batched engine gives the same numbers: test_batch)."""
    folder = run_folder(options, job)
    if (folder / 'bag').exists():
        return json.loads((folder / 'metrics.json').read_text(encoding='utf-8'))
    return run(resolve_parameters(offline_arguments(options, job, folder)), folder)


def run_folder(options, job):
    return options.out / 'runs' / job.name


def plan_document(options):
    """What defines the campaign's runs: a resumed campaign must have the same."""
    files = [{'path': str(path), 'sha256': file_digest(path)} for path in options.params_file]
    return {'scenario': options.scenario, 'controllers': list(options.controllers),
            'seeds': options.seeds, 'wind_scale': [float(s) for s in options.wind_scale],
            'vehicle': options.vehicle, 'control_rate': options.control_rate,
            'params_files': files}


def file_digest(path, what='--params-file'):
    """sha256 (hex) of a file a plan depends on; ControlError naming `what` if unreadable."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as error:
        raise ControlError(f'{what} {path} cannot be read ({error.strerror})') from None


def plan(options):
    """Jobs of the campaign; ControlError if OUT holds another plan or the parameters are
    bad. Writes OUT/plan.json on a new campaign."""
    jobs = [Job(controller, float(scale), seed) for controller in options.controllers
            for scale in options.wind_scale for seed in range(options.seeds)]
    resolve_parameters(offline_arguments(options, jobs[0], options.out))
    claim_out(options.out, plan_document(options), 'campaign')
    return jobs


def claim_out(out, document, what):
    """Make `out` the folder of this plan: a new folder gets OUT/plan.json; a folder with the
    same plan is resumed; ControlError if it holds another plan (naming the first key that
    differs) or files but no plan (`what`: campaign, tuning)."""
    path = out / PLAN_FILE
    if path.exists():
        previous = json.loads(path.read_text(encoding='utf-8'))
        changed = [key for key in document if previous.get(key) != document[key]]
        if changed:
            key = changed[0]
            raise ControlError(f'{out} holds a {what} with another plan ({key} was '
                               f'{previous.get(key)!r}, now {document[key]!r}); rerun its '
                               'command to resume it, or choose another --out')
    elif out.exists() and any(out.iterdir()):
        raise ControlError(f'{out} exists and holds no {what} plan ({PLAN_FILE}); a {what} '
                           'never writes into another folder, choose another --out')
    else:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps(document, indent=2, sort_keys=True) + '\n')


def finished_results(options, jobs):
    """{job: metrics} of the runs already on disk (a resumed campaign skips them)."""
    results = {}
    for job in jobs:
        path = run_folder(options, job) / 'metrics.json'
        if path.is_file():
            results[job] = json.loads(path.read_text(encoding='utf-8'))
    return results


def write_atomic(path, text):
    """Write via a temporary file and a rename: a killed campaign never leaves half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + '.partial')
    temporary.write_text(text, encoding='utf-8')
    os.replace(temporary, path)


def default_batch_size(missing, workers):
    """Runs per batch: enough to spread the missing runs over the workers, at most
    MAX_BATCH (bench/campaign_speed.py: runs/min still rose from 512 to 1024 lanes, at
    ~2.3 MB per lane)."""
    return max(1, min(MAX_BATCH, math.ceil(missing / workers)))


def batches(jobs, size):
    """The jobs in batches of `size`, ordered by wind scale and seed first so the controllers
    of one wind field share a batch (and its cached open-loop inputs)."""
    ordered = sorted(jobs, key=lambda job: (job.wind_scale, job.seed, job.controller))
    return [ordered[start:start + size] for start in range(0, len(ordered), size)]


class Progress:
    """A plain-text progress bar with ETA on stderr ('\\r' on a terminal, lines otherwise)."""

    def __init__(self, total, stream=None, done=0):
        self._total = total
        self._stream = stream or sys.stderr
        self._start_s = time.monotonic()
        self._done = self._resumed = done

    def advance(self):
        self._done += 1
        elapsed_s = time.monotonic() - self._start_s
        eta_s = elapsed_s / (self._done - self._resumed) * (self._total - self._done)
        filled = round(BAR_WIDTH * self._done / self._total)
        line = (f'[{"#" * filled}{"." * (BAR_WIDTH - filled)}] {self._done}/{self._total} runs '
                f'{_clock(elapsed_s)} elapsed, ETA {_clock(eta_s)}')
        terminal = self._stream.isatty()
        end = '\n' if not terminal or self._done == self._total else ''
        self._stream.write(('\r' if terminal else '') + line + end)
        self._stream.flush()


def _clock(seconds):
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f'{minutes}m{seconds:02d}s'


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
        self._distributed = distributed
        # The functions by their importable name (pickled by reference, never as __main__'s
        # when run with python -m): the worker runs its own installed copy.
        from vr_uav_control import campaign
        self._module = campaign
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
        reported = self._client.run(self._module.report_fingerprint, on_error='return')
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
        return self._client.submit(function or self._module.run_batch, task, pure=False)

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


def execute(options, jobs):
    """Run the missing jobs in batches on the executor's workers; {job: metrics}. Each
    finished run's metrics.json is written as its batch returns, so an interrupted campaign
    resumes where it stopped. The first failure cancels the batches not finished and is
    raised, naming its first run; so does Ctrl-C (KeyboardInterrupt)."""
    results = finished_results(options, jobs)
    missing = [job for job in jobs if job not in results]
    progress = Progress(len(jobs), done=len(results))
    if missing:
        executor = make_executor(options)
        try:
            _run_missing(options, executor, missing, results, progress)
        finally:
            executor.close()
    if options.bags == 'worst':
        for job in worst_runs(jobs, results):
            run_with_bag(options, job)
    return results


def _run_missing(options, executor, missing, results, progress):
    fingerprint = source_fingerprint()
    executor.check(fingerprint)
    size = options.batch or default_batch_size(len(missing), executor.slots())
    pending = {}
    try:
        for batch in batches(missing, size):
            merged = [merged_parameters(options, job) for job in batch]
            pending[executor.submit((fingerprint, merged))] = batch
        for future in executor.as_completed(list(pending)):
            batch = pending.pop(future)
            error = future.exception()
            if error is not None:
                if isinstance(error, ValueError):  # ControlError, SimError, MsgsError
                    raise ControlError(f'run {batch[0].name}: {error}') from error
                raise error
            for job, metrics in zip(batch, future.result(), strict=True):
                if options.bags == 'all':
                    metrics = run_with_bag(options, job)
                write_atomic(run_folder(options, job) / 'metrics.json',
                              json.dumps(metrics, indent=2, sort_keys=True) + '\n')
                results[job] = metrics
                progress.advance()
    except BaseException:
        executor.stop(pending)
        raise


def worst_runs(jobs, results):
    """Per controller and wind scale, the job of the largest RMS position error norm."""
    worst = {}
    for job in jobs:
        key = (job.controller, job.wind_scale)
        norm = error_norms(results[job], 'rms_position_error_m')
        if key not in worst or norm > worst[key][0]:
            worst[key] = (norm, job)
    return [job for _, job in worst.values()]


def error_norms(metrics, key):
    """Norm of the per-axis RMS errors of one run (m or deg)."""
    return float(np.linalg.norm(metrics[key]))


def group_statistics(jobs, results):
    """[(controller, wind scale, {statistic: value})] in job order; norms in mm and deg."""
    groups = {}
    for job in jobs:
        groups.setdefault((job.controller, job.wind_scale), []).append(results[job])
    rows = []
    for (controller, scale), runs in groups.items():
        position = np.array([1000 * error_norms(m, 'rms_position_error_m') for m in runs])
        attitude = np.array([error_norms(m, 'rms_attitude_error_deg') for m in runs])
        rows.append((controller, scale, {
            'runs': len(runs), 'position_mm': position, 'attitude_deg': attitude,
            'axis_position_mm': 1000 * np.mean([m['rms_position_error_m'] for m in runs], axis=0),
            'axis_attitude_deg': np.mean([m['rms_attitude_error_deg'] for m in runs], axis=0)}))
    return rows


def confidence_interval(values, level=0.95):
    """(low, high) of the mean's two-sided Student-t interval; (nan, nan) for one value."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return math.nan, math.nan
    half = (stats.t.ppf(0.5 + level / 2.0, len(values) - 1) * np.std(values, ddof=1)
            / math.sqrt(len(values)))
    return float(np.mean(values) - half), float(np.mean(values) + half)


def _spread(values, digits):
    std = f'{np.std(values, ddof=1):.{digits}f}' if len(values) > 1 else 'n/a'
    low, high = confidence_interval(values)
    interval = f'{low:.{digits}f} .. {high:.{digits}f}' if len(values) > 1 else 'n/a'
    return f'{np.mean(values):.{digits}f} | {interval} | {std} | {np.max(values):.{digits}f}'


def campaign_table(rows):
    """Markdown table of group_statistics (95 % CI: Student t of the mean; std: sample std,
    ddof 1; worst: the largest)."""
    lines = ['| controller | wind scale | runs | RMS pos norm mean (mm) | 95 % CI | std | worst '
             '| RMS att norm mean (deg) | 95 % CI | std | worst | mean RMS pos x, y, z (mm) | '
             'mean RMS att r, p, y (deg) |', '|---' * 13 + '|']
    for controller, scale, cell in rows:
        lines.append(
            f'| {controller} | {scale:g} | {cell["runs"]} | '
            f'{_spread(cell["position_mm"], 3)} | {_spread(cell["attitude_deg"], 4)} | '
            f'{", ".join(f"{v:.3f}" for v in cell["axis_position_mm"])} | '
            f'{", ".join(f"{v:.4f}" for v in cell["axis_attitude_deg"])} |')
    return '\n'.join(lines)


def write_outputs(options, jobs, results):
    """campaign.json, campaign.md and the two box plots in options.out."""
    out = options.out
    (out / 'campaign.json').write_text(json.dumps([results[job] for job in jobs], indent=2,
                                                  sort_keys=True) + '\n', encoding='utf-8')
    rows = group_statistics(jobs, results)
    seeds = f'seeds 0..{options.seeds - 1}'
    text = [f'# Campaign: {options.scenario}', '',
            f'{len(jobs)} offline runs ({", ".join(options.controllers)}; wind scale '
            f'{", ".join(f"{s:g}" for s in options.wind_scale)}; {seeds}); run folders in runs/.',
            '', campaign_table(rows), '',
            'Norms: sqrt(sum of the squared per-axis RMS errors); 95 % CI: Student-t interval '
            'of the mean over the seeds; std: sample std (ddof 1); worst: the largest over the '
            'seeds.', '',
            '![RMS position error norm](campaign_rms_position.png)', '',
            '![RMS attitude error norm](campaign_rms_attitude.png)', '']
    if len(options.wind_scale) >= SWEEP_MIN_SCALES:
        text += sweep_section(options, rows)
    (out / 'campaign.md').write_text('\n'.join(text), encoding='utf-8')
    labels = {(c, s): f'{c.upper()}\nw={s:g}' for c, s, _ in rows}
    for key, ylabel, file_name in (('position_mm', 'RMS position error norm (mm)',
                                    'campaign_rms_position.png'),
                                   ('attitude_deg', 'RMS attitude error norm (deg)',
                                    'campaign_rms_attitude.png')):
        campaign_boxplot({labels[(c, s)]: stats[key] for c, s, stats in rows}, ylabel,
                         f'{options.scenario}: {ylabel.split(" (")[0]} over {seeds}',
                         out / file_name)


def sweep_series(rows):
    """{controller: (scales, {panel: (mean, 95 % CI low, high)})} of the error norms."""
    series = {}
    for controller, scale, cell in rows:
        scales, panels = series.setdefault(controller, ([], {label: ([], [], []) for label in
                                                            SWEEP_PANELS.values()}))
        scales.append(scale)
        for key, label in SWEEP_PANELS.items():
            mean, low, high = panels[label]
            mean.append(float(np.mean(cell[key])))
            interval = confidence_interval(cell[key])
            low.append(interval[0])
            high.append(interval[1])
    return series


def crossings(series, label):
    """[(controller a, controller b, wind scale)] where the two mean curves of `label` cross
    (a sign change of their difference between grid points, linearly interpolated)."""
    found = []
    controllers = list(series)
    for index, first in enumerate(controllers):
        for second in controllers[index + 1:]:
            scales = series[first][0]
            gap = np.subtract(series[first][1][label][0], series[second][1][label][0])
            for k in range(len(scales) - 1):
                if gap[k] == 0.0:
                    found.append((first, second, scales[k]))
                elif gap[k] * gap[k + 1] < 0.0:
                    found.append((first, second, scales[k] + (scales[k + 1] - scales[k])
                                  * gap[k] / (gap[k] - gap[k + 1])))
    return found


def sweep_section(options, rows):
    """campaign.md lines of a sweep over wind scales: the crossings and the plot."""
    series = sweep_series(rows)
    campaign_sweep(series, f'{options.scenario}: error norms vs wind scale (mean, 95 % CI)',
                   options.out / 'campaign_wind_sweep.png')
    lines = ['## Where the mean curves cross', '',
             '| curve | controllers | wind scale |', '|---|---|---|']
    for label in SWEEP_PANELS.values():
        for first, second, scale in crossings(series, label):
            lines.append(f'| {label} | {first} = {second} | {scale:.3f} |')
    return [*lines, '', 'Linear interpolation between neighbouring grid scales.', '',
            '![Error norms vs wind scale](campaign_wind_sweep.png)', '']


def parse_arguments(argv):
    parser = argparse.ArgumentParser(prog='vr_uav_campaign', description=__doc__.split('\n')[0])
    parser.add_argument('--scenario', required=True,
                        help='scenario name in config/scenarios/ or a YAML path')
    parser.add_argument('--controllers', nargs='+', choices=CONTROLLER_KINDS, required=True)
    parser.add_argument('--seeds', type=int, required=True, metavar='N', help='seeds 0..N-1')
    parser.add_argument('--wind-scale', nargs='+', type=float, required=True, metavar='S')
    parser.add_argument('--vehicle', choices=VEHICLE_KINDS)
    parser.add_argument('--control-rate', type=float, metavar='HZ')
    parser.add_argument('--params-file', action='append', default=[], metavar='YAML',
                        help='extra ros__parameters file applied last (repeatable)')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='local worker processes (default: the CPU count; not used with '
                             '--scheduler)')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run the batches on this Dask distributed scheduler (e.g. '
                             'tcp://host:8786) instead of local processes')
    parser.add_argument('--batch', type=int, metavar='N',
                        help=f'runs per batch of the batched engine (default: the missing '
                             f'runs spread over the workers, at most {MAX_BATCH})')
    parser.add_argument('--bags', choices=BAG_CHOICES, default='none',
                        help="none (default): metrics only; all: every run's bag; worst: the "
                             'bag of the worst run (RMS position) of each controller and wind '
                             'scale')
    parser.add_argument('--out', required=True, type=Path, help='campaign folder')
    options = parser.parse_args(argv)
    if options.scheduler is not None and not options.scheduler.strip():
        parser.error('--scheduler needs an address, e.g. tcp://host:8786')
    if options.seeds < 1 or options.workers < 1 or (options.batch is not None
                                                    and options.batch < 1):
        parser.error('--seeds, --workers and --batch must be >= 1')
    return options


def main(argv=None):
    options = parse_arguments(argv)
    jobs = []
    try:
        jobs = plan(options)
        results = execute(options, jobs)
        write_outputs(options, jobs, results)
    except (ControlError, SimError, MsgsError) as error:
        print(f'vr_uav_campaign: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        on_disk = len(finished_results(options, jobs))
        end_bar = '\n' if sys.stderr.isatty() else ''
        print(f'{end_bar}vr_uav_campaign: interrupted; {on_disk} of {len(jobs)} runs are on '
              f'disk in {options.out}, the same command resumes the campaign', file=sys.stderr)
        return INTERRUPTED_EXIT
    print(f'{options.out}/campaign.md, campaign.json and box plots written ({len(jobs)} runs)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
