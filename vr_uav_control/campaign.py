"""`vr_uav_campaign`: one scenario over controllers x wind scales x seeds, in parallel.

    vr_uav_campaign --scenario paper_6_3 --controllers arcfc cfc smc --seeds 20 \\
        --wind-scale 1 2 --out campaigns/c1

Runs go through the batched engine (`vr_uav_control.batch`: lanes equal to the offline
runner's `LockstepLoop`, same parameters as `vr_uav_offline` with --controller, --wind-scale
and --seed 0..N-1) in batches of --batch runs on --workers processes; each finished run
writes OUT/runs/<controller>_w<scale>_s<seed>/metrics.json as its batch returns, plus bag/
with --bags all (every run) or worst (the worst run of each cell), written by the offline
runner itself. With --scheduler ADDRESS the batches run on an existing Dask distributed
cluster instead (`vr_uav_control.campaign_executors`: the same tasks; each batch's merged
parameters are resolved here and sent with it; the workers need only the same installed
vr_uav, checked before the first batch).
OUT/plan.json records what defines the runs: the same command on the same --out resumes an
interrupted campaign (Ctrl-C, a killed process; only the missing runs run), a changed plan
is refused.
Then OUT/campaign.json (the runs' metrics objects, ordered by controller, wind scale, seed),
OUT/campaign.md and the box plots (`vr_uav_control.campaign_report`: per controller and wind
scale, the statistics of the RMS position and attitude error norms).
"""
import argparse
from dataclasses import dataclass
import hashlib
import json
import math
import os
from pathlib import Path
import sys
import time

from vr_uav_control.campaign_executors import make_executor, source_fingerprint
from vr_uav_control.campaign_report import error_norms, write_outputs
from vr_uav_control.errors import ControlError
from vr_uav_control.offline import resolve_parameters, run, run_arguments
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.roster import CONTROLLER_KINDS, VEHICLE_KINDS
from vr_uav_sim.errors import SimError

BAR_WIDTH = 30  # characters of the progress bar
MAX_BATCH = 1024  # default ceiling of runs per batch (bench/campaign_speed.py; ~2.4 GB)
BAG_CHOICES = ('none', 'all', 'worst')
PLAN_FILE = 'plan.json'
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
