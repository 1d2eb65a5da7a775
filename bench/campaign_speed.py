"""Campaign speed: runs per minute of the batched engine against the scalar per-run cost.

paper_6_3, 20 s, 250 Hz control over the 1 ms plant step, ARCFC, CFC and SMC at two wind
scales (--scales, default 0.5 and 1; the runs cycle over the six cells, seeds 0, 1, ...),
metrics computed, no bag:
- the scalar cost: LockstepLoop per run, no bag and no metrics (a lower bound of what a
  campaign run cost before the engine);
- the batch-size scan: runs/min of one process for batches of 1, 8, 32, 128, 512, 1024;
- 1 and 2 local workers (vr_uav_campaign's own execute) at the default batch size;
- the memory per run: the peak RSS of a fresh process running a batch of 512 less one of
  64, over the 448 runs between;
- with --saturating-scales (default 1 and 2: SMC loses the vehicle at 2 and the allocator's
  limited solver, SLSQP per run and tick, dominates) the default batch on one process again.
Median of --repeats runs for the scalar cost and each batch size; prints figures and writes
the batch-size curve to --png. Not a test: no assertion on time.

    .venv/bin/python bench/campaign_speed.py [--repeats 3] [--png bench/campaign_speed.png]
"""
import argparse
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from vr_uav_control import batch_inputs, campaign  # noqa: E402
from vr_uav_control.batch import BatchLoop  # noqa: E402
from vr_uav_control.batch_results import batch_metrics  # noqa: E402
from vr_uav_control.lockstep import LockstepLoop  # noqa: E402
from vr_uav_control.offline import resolve_parameters, run_arguments  # noqa: E402
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE  # noqa: E402

CONTROLLERS = ('arcfc', 'cfc', 'smc')
SIZES = (1, 8, 32, 128, 512, 1024)


def merged_runs(count, scales, first_seed=0):
    """`count` runs cycling over the cells, each cell's seeds counting up from first_seed."""
    cells = [(controller, scale) for controller in CONTROLLERS for scale in scales]
    runs = []
    for index in range(count):
        controller, scale = cells[index % len(cells)]
        runs.append(resolve_parameters(run_arguments(
            'paper_6_3', '/unused', controller=controller, wind_scale=scale,
            seed=first_seed + index // len(cells))))
    return runs


def scalar_seconds_per_run(merged):
    """LockstepLoop to the end, no bag, no metrics (a lower bound of the scalar cost)."""
    start = time.perf_counter()
    loop = LockstepLoop(merged, DEFAULT_NAMESPACE)
    for _ in loop.ticks():
        pass
    return time.perf_counter() - start


def batch_seconds(merged):
    batch_inputs._OPEN_LOOP.clear()   # every measurement pays for its own open-loop inputs
    start = time.perf_counter()
    batch = BatchLoop(merged, DEFAULT_NAMESPACE)
    batch_metrics(batch, batch.run(), DEFAULT_NAMESPACE)
    return time.perf_counter() - start


def peak_rss_kib(size, scales):
    """Peak RSS (KiB) of a fresh process that runs one batch of `size` runs and its metrics
    (VmHWM: getrusage's ru_maxrss keeps the parent's peak across fork and exec)."""
    code = ('import sys; sys.path.insert(0, sys.argv[1]); '
            'from bench.campaign_speed import batch_seconds, merged_runs; '
            f'batch_seconds(merged_runs({size}, {tuple(scales)!r}, first_seed=1000)); '
            "print([line.split()[1] for line in open('/proc/self/status') "
            "if line.startswith('VmHWM')][0])")
    result = subprocess.run([sys.executable, '-c', code, str(ROOT)], capture_output=True,
                            text=True, check=True)
    return int(result.stdout.split()[-1])


def worker_runs_per_minute(workers, count, scales):
    with tempfile.TemporaryDirectory() as folder:
        options = campaign.parse_arguments([
            '--scenario', 'paper_6_3', '--controllers', *CONTROLLERS, '--seeds',
            str(count // (len(CONTROLLERS) * len(scales))), '--wind-scale',
            *(repr(s) for s in scales), '--workers', str(workers),
            '--out', str(Path(folder) / 'c')])
        jobs = campaign.plan(options)
        start = time.perf_counter()
        campaign.execute(options, jobs)
        return len(jobs) / (time.perf_counter() - start) * 60.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--png', type=Path, default=Path('bench/campaign_speed.png'))
    parser.add_argument('--scales', nargs=2, type=float, default=(0.5, 1.0))
    parser.add_argument('--saturating-scales', nargs=2, type=float, default=(1.0, 2.0))
    options = parser.parse_args()
    scales = tuple(options.scales)
    print(f'paper_6_3, 20 s, 250 Hz; ARCFC, CFC, SMC x wind scales {scales}')
    scalar = statistics.median(scalar_seconds_per_run(m)
                               for m in merged_runs(options.repeats, scales))
    print(f'scalar LockstepLoop per run: {scalar:.2f} s ({60.0 / scalar:.1f} runs/min)')
    rates = {}
    for size in SIZES:
        merged = merged_runs(size, scales)
        seconds = statistics.median(batch_seconds(merged) for _ in range(
            options.repeats if size <= 32 else 1))
        rates[size] = size / seconds * 60.0
        print(f'batch {size:4d}: {seconds:7.2f} s, {rates[size]:7.1f} runs/min, '
              f'{rates[size] * scalar / 60.0:5.1f} x the scalar per-run cost')
    small, large = peak_rss_kib(64, scales), peak_rss_kib(512, scales)
    print(f'memory: peak RSS {small / 1024:.0f} MiB for a batch of 64, {large / 1024:.0f} MiB '
          f'for 512: {(large - small) / (512 - 64):.0f} KiB per run')
    for workers in (1, 2):
        print(f'{workers} worker(s), default batch: '
              f'{worker_runs_per_minute(workers, 384, scales):.0f} runs/min (384 runs)')
    saturating = tuple(options.saturating_scales)
    merged = merged_runs(24, saturating)
    seconds = batch_seconds(merged)
    print(f'wind scales {saturating}, batch 24, one process: {24 / seconds * 60.0:.1f} runs/min')
    figure, axes = plt.subplots(figsize=(6.4, 4.0))
    axes.plot(list(rates), list(rates.values()), 'o-')
    axes.axhline(60.0 / scalar, color='grey', linestyle='--', label='scalar loop')
    axes.set_xscale('log', base=2)
    axes.set_xlabel('runs per batch')
    axes.set_ylabel('runs per minute (one process)')
    axes.set_title(f'paper_6_3, 20 s, 250 Hz, wind scales {scales[0]:g} and {scales[1]:g}')
    axes.legend()
    figure.tight_layout()
    figure.savefig(options.png, dpi=100)
    print(f'wrote {options.png}')


if __name__ == '__main__':
    main()
