"""A campaign with saturation against one offline run of its worst (lost) case, in one invocation.

    .venv/bin/python bench/saturated_campaign_speed.py [--workers 2] [--out DIR]

1. one offline run (bag + metrics, as `vr_uav_offline` runs it) of paper_6_3 SMC at wind 2,
   seed 0: it loses the vehicle and the allocator solves its QP on most ticks;
2. `vr_uav_campaign --scenario paper_6_3 --controllers arcfc cfc smc --seeds 34
   --wind-scale 1 2 --workers W` (204 runs, the 34 SMC runs at wind 2 lost).
Prints both wall times, the campaign's seconds per run, and how many times faster a campaign
run is than the offline lost run (target: >= 20 x); the saturated ticks and the allocator's
fallbacks of the offline run. Wall-clock on a shared host: the load average is printed.
"""
import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from vr_uav_control import campaign, offline  # noqa: E402

CAMPAIGN = ['--scenario', 'paper_6_3', '--controllers', 'arcfc', 'cfc', 'smc', '--seeds', '34',
            '--wind-scale', '1', '2']


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--out', type=Path, help='keep the campaign here (default: temporary)')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        out = args.out or Path(folder) / 'campaign'
        print(f'load average {os.getloadavg()[0]:.2f} at the start')
        start = time.perf_counter()
        metrics = offline.run(offline.resolve_parameters(offline.run_arguments(
            'paper_6_3', Path(folder) / 'offline', controller='smc', wind_scale=2.0, seed=0)),
            Path(folder) / 'offline')
        offline_s = time.perf_counter() - start
        print(f'offline paper_6_3 smc wind 2 seed 0: {offline_s:.1f} s, saturated '
              f'{metrics["saturated_fraction"]:.3f} of the ticks, max position error '
              f'{max(metrics["max_position_error_m"]):.0f} m, allocator_fallbacks '
              f'{metrics["allocator_fallbacks"]}')
        options = campaign.parse_arguments([*CAMPAIGN, '--workers', str(args.workers),
                                            '--out', str(out)])
        start = time.perf_counter()
        jobs = campaign.plan(options)
        campaign.write_outputs(options, jobs, campaign.execute(options, jobs))
        campaign_s = time.perf_counter() - start
        per_run = campaign_s / len(jobs)
        fallbacks = sum(json.loads(path.read_text())['allocator_fallbacks']
                        for path in out.rglob('metrics.json'))
        print(f'vr_uav_campaign {" ".join(CAMPAIGN)} --workers {args.workers}: {len(jobs)} '
              f'runs in {campaign_s:.1f} s ({60.0 * len(jobs) / campaign_s:.0f} runs/min, '
              f'{per_run:.2f} s per run); allocator_fallbacks over all runs: {fallbacks}')
        print(f'a campaign run is {offline_s / per_run:.1f} x faster than the offline lost '
              f'run (target >= 20 x); load average {os.getloadavg()[0]:.2f} at the end')


if __name__ == '__main__':
    main()
