"""Analysis speed: `vr_uav_analyze` on a 20 s, 250 Hz bag, and campaign throughput.

Makes one paper_6_3 ARCFC bag with the offline runner (20 s at 250 Hz, 55,005 messages), times
the `vr_uav_analyze` command on it end to end (a fresh process: imports, bag reading, metrics,
six figures; median of --repeats runs; target < 5 s) and splits one in-process analysis into
reading, metrics and figures. Then times a `vr_uav_campaign` of paper_6_3 with the three
controllers x --seeds seeds on --workers processes and prints runs per minute. Not a test: no
assertion on time.

    .venv/bin/python bench/analysis_speed.py [--repeats 5] [--seeds 2] [--workers 2]
"""
import argparse
from pathlib import Path
import resource
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from vr_uav_control.analyze import draw_figures  # noqa: E402
from vr_uav_control.figures import label_runs  # noqa: E402
from vr_uav_control.flight_log import load_flight  # noqa: E402
from vr_uav_control.metrics import compute_metrics  # noqa: E402
from vr_uav_control.offline import main as offline_main  # noqa: E402

TARGET_S = 5.0


def _children_cpu_s():
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_command(*argv):
    """(wall s, CPU s of it and its children) of one command run from the repository root
    (source tree imported). On a shared machine the CPU time is the steadier figure."""
    start, start_cpu = time.perf_counter(), _children_cpu_s()
    subprocess.run([sys.executable, '-m', *argv], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start, _children_cpu_s() - start_cpu


def analysis_parts(bag_dir, out_dir):
    """(read s, metrics s, figures s) of one in-process analysis."""
    start = time.perf_counter()
    log = load_flight(bag_dir)
    read_s = time.perf_counter() - start
    compute_metrics(log)
    metrics_s = time.perf_counter() - start - read_s
    out_dir.mkdir()
    draw_figures(label_runs([log]), out_dir)
    return read_s, metrics_s, time.perf_counter() - start - read_s - metrics_s


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--seeds', type=int, default=2, help='campaign seeds per controller')
    parser.add_argument('--workers', type=int, default=2, help='campaign processes')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        start = time.perf_counter()
        offline_main(['--scenario', 'paper_6_3', '--controller', 'arcfc',
                      '--out', str(folder / 'run')])
        print(f'bag: 20 s at 250 Hz written (offline run + metrics) in '
              f'{time.perf_counter() - start:.1f} s')
        times, cpu = zip(*(timed_command('vr_uav_control.analyze', str(folder / 'run'),
                                         '--out', str(folder / f'analysis{i}'))
                           for i in range(args.repeats)), strict=True)
        median = statistics.median(times)
        print(f'vr_uav_analyze, one 20 s 250 Hz bag: median {median:.2f} s wall (min '
              f'{min(times):.2f}, max {max(times):.2f}, {args.repeats} runs), median CPU '
              f'{statistics.median(cpu):.2f} s; target < {TARGET_S:g} s: '
              f'{"met" if median < TARGET_S else "NOT met"}')
        read_s, metrics_s, figures_s = analysis_parts(folder / 'run' / 'bag', folder / 'parts')
        print(f'  in process: read bag {read_s:.2f} s, metrics {metrics_s:.3f} s, '
              f'figures {figures_s:.2f} s')
        runs = 3 * args.seeds
        wall_s, cpu_s = timed_command('vr_uav_control.campaign', '--scenario', 'paper_6_3',
                               '--controllers', 'arcfc', 'cfc', 'smc', '--seeds',
                               str(args.seeds), '--wind-scale', '1', '--workers',
                               str(args.workers), '--out', str(folder / 'campaign'))
        print(f'vr_uav_campaign, {runs} runs of paper_6_3 (20 s each) on {args.workers} '
              f'workers: {wall_s:.1f} s wall, {60 * runs / wall_s:.1f} runs per minute '
              f'({cpu_s / runs:.1f} CPU s per run)')


if __name__ == '__main__':
    main()
