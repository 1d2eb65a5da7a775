"""`vr_uav_campaign`: one scenario over controllers x wind scales x seeds, in parallel.

    vr_uav_campaign --scenario paper_6_3 --controllers arcfc cfc smc --seeds 20 \\
        --wind-scale 1 2 --out campaigns/c1

Each run is the offline runner (`offline.run`, same parameters as `vr_uav_offline` with
--controller, --wind-scale and --seed 0..N-1) writing OUT/runs/<controller>_w<scale>_s<seed>/
(bag/ + metrics.json); an existing run folder is refused before anything runs. Then
OUT/campaign.json (the runs' metrics objects, ordered by controller, wind scale, seed),
OUT/campaign.md (per controller and wind scale: mean, sample std and worst case of the RMS
position and attitude error norms, per-axis means) and the box plots
OUT/campaign_rms_position.png and OUT/campaign_rms_attitude.png. The norms are
sqrt(sum of squared per-axis RMS), i.e. the RMS of the error vector's norm.
"""
import argparse
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

from vr_uav_control.errors import ControlError
from vr_uav_control.figures import campaign_boxplot
from vr_uav_control.offline import resolve_parameters, run, run_arguments
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.roster import CONTROLLER_KINDS, VEHICLE_KINDS
from vr_uav_sim.errors import SimError

BAR_WIDTH = 30  # characters of the progress bar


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


def run_job(task):
    """Worker: run one job; returns its metrics."""
    options, job, out_dir = task
    return run(resolve_parameters(offline_arguments(options, job, out_dir)), out_dir)


def plan(options):
    """Jobs of the campaign; ControlError if a run folder exists or the parameters are bad."""
    jobs = [Job(controller, float(scale), seed) for controller in options.controllers
            for scale in options.wind_scale for seed in range(options.seeds)]
    for job in jobs:
        folder = options.out / 'runs' / job.name
        if folder.exists():
            raise ControlError(f'{folder} already exists; a campaign never overwrites recorded '
                               'runs, so choose another --out')
    resolve_parameters(offline_arguments(options, jobs[0], options.out))
    return jobs


class Progress:
    """A plain-text progress bar with ETA on stderr ('\\r' on a terminal, lines otherwise)."""

    def __init__(self, total, stream=None):
        self._total = total
        self._stream = stream or sys.stderr
        self._start_s = time.monotonic()
        self._done = 0

    def advance(self):
        self._done += 1
        elapsed_s = time.monotonic() - self._start_s
        eta_s = elapsed_s / self._done * (self._total - self._done)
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


def execute(options, jobs, workers):
    """Run the jobs in `workers` processes; {job: metrics}. The first failure cancels the
    runs not started yet and is raised, naming its run."""
    progress = Progress(len(jobs))
    results = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        pending = {pool.submit(run_job, (options, job, options.out / 'runs' / job.name)): job
                   for job in jobs}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                job = pending.pop(future)
                error = future.exception()
                if isinstance(error, ValueError):  # ControlError, SimError, MsgsError: bad input
                    pool.shutdown(cancel_futures=True)
                    raise ControlError(f'run {job.name}: {error}') from error
                if error is not None:
                    pool.shutdown(cancel_futures=True)
                    raise error
                results[job] = future.result()
                progress.advance()
    return results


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


def _spread(values, digits):
    std = f'{np.std(values, ddof=1):.{digits}f}' if len(values) > 1 else 'n/a'
    return f'{np.mean(values):.{digits}f} | {std} | {np.max(values):.{digits}f}'


def campaign_table(rows):
    """Markdown table of group_statistics (std: sample std, ddof 1; worst: the largest)."""
    lines = ['| controller | wind scale | runs | RMS pos norm mean (mm) | std | worst | '
             'RMS att norm mean (deg) | std | worst | mean RMS pos x, y, z (mm) | '
             'mean RMS att r, p, y (deg) |', '|---' * 11 + '|']
    for controller, scale, stats in rows:
        lines.append(
            f'| {controller} | {scale:g} | {stats["runs"]} | '
            f'{_spread(stats["position_mm"], 3)} | {_spread(stats["attitude_deg"], 4)} | '
            f'{", ".join(f"{v:.3f}" for v in stats["axis_position_mm"])} | '
            f'{", ".join(f"{v:.4f}" for v in stats["axis_attitude_deg"])} |')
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
            'Norms: sqrt(sum of the squared per-axis RMS errors); std: sample std (ddof 1); '
            'worst: the largest over the seeds.', '',
            '![RMS position error norm](campaign_rms_position.png)', '',
            '![RMS attitude error norm](campaign_rms_attitude.png)', '']
    (out / 'campaign.md').write_text('\n'.join(text), encoding='utf-8')
    labels = {(c, s): f'{c.upper()}\nw={s:g}' for c, s, _ in rows}
    for key, ylabel, file_name in (('position_mm', 'RMS position error norm (mm)',
                                    'campaign_rms_position.png'),
                                   ('attitude_deg', 'RMS attitude error norm (deg)',
                                    'campaign_rms_attitude.png')):
        campaign_boxplot({labels[(c, s)]: stats[key] for c, s, stats in rows}, ylabel,
                         f'{options.scenario}: {ylabel.split(" (")[0]} over {seeds}',
                         out / file_name)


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
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--out', required=True, type=Path, help='campaign folder')
    options = parser.parse_args(argv)
    if options.seeds < 1 or options.workers < 1:
        parser.error('--seeds and --workers must be >= 1')
    return options


def main(argv=None):
    options = parse_arguments(argv)
    try:
        jobs = plan(options)
        options.out.mkdir(parents=True, exist_ok=True)
        results = execute(options, jobs, options.workers)
        write_outputs(options, jobs, results)
    except (ControlError, SimError, MsgsError) as error:
        print(f'vr_uav_campaign: {error}', file=sys.stderr)
        return 2
    print(f'{options.out}/campaign.md, campaign.json and box plots written ({len(jobs)} runs)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
