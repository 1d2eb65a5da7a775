"""Offline full-loop speed: plant steps per second (plant + wind + controller + allocator).

ARCFC on paper_6_3 (uncertainty profile, paper wind), 1 ms plant step, control every plant
step (1 kHz), no recording; then the default 250 Hz loop, and the 250 Hz runner with the bag.
Prints the median of several runs. Not a test: no assertion on time.

    .venv/bin/python bench/offline_speed.py [--runs 5] [--seconds 5]
"""
import argparse
from pathlib import Path
import statistics
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from vr_uav_control.lockstep import LockstepLoop  # noqa: E402
from vr_uav_control.offline import run  # noqa: E402
from vr_uav_msgs_py import topics  # noqa: E402
from vr_uav_msgs_py.params_file import read_params_files, scenario_files  # noqa: E402


def merged(rate_hz, seconds):
    params = read_params_files(scenario_files('paper_6_3'))
    params['/**'].update(control_rate_hz=float(rate_hz), duration_s=float(seconds))
    params.setdefault('/**/controller', {})['controller'] = 'arcfc'
    return params


def loop_rate(rate_hz, seconds):
    loop = LockstepLoop(merged(rate_hz, seconds), topics.DEFAULT_NAMESPACE)
    start = time.perf_counter()
    for _ in loop.ticks():
        pass
    elapsed = time.perf_counter() - start
    return loop.plant.step_index / elapsed


def recorded_rate(seconds):
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        run(merged(250.0, seconds), Path(folder) / 'run')
        return seconds * 1000.0 / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--seconds', type=float, default=5.0, help='simulated s per run')
    args = parser.parse_args()
    cases = [('full loop, control every 1 ms step (1 kHz)', lambda: loop_rate(1000, args.seconds)),
             ('full loop, 250 Hz control, 4 plant steps per tick',
              lambda: loop_rate(250, args.seconds)),
             ('offline runner with MCAP bag + metrics, 250 Hz', lambda: recorded_rate(
                 args.seconds))]
    for name, case in cases:
        rates = [case() for _ in range(args.runs)]
        print(f'{name}: median {statistics.median(rates):,.0f} plant steps/s '
              f'(min {min(rates):,.0f}, max {max(rates):,.0f}, {args.runs} runs of '
              f'{args.seconds:g} s); real-time factor {statistics.median(rates) / 1000:.1f}')


if __name__ == '__main__':
    main()
