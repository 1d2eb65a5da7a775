"""`make demo`: the paper's scenarios through the ROS graph, recorded to bags, analysed.

Runs Section 6.2 (VR-UAV and QUAV, CFC), Section 6.3 (ARCFC, CFC, SMC), the realistic
variant (ARCFC, CFC, SMC) and the orchard-row look-at inspection (ARCFC), each through
`vr_uav_bringup` (six lockstep node processes and the visualizer) into
OUT/<date-time>/<run>/bag + metrics.json (OUT/latest points at the newest), then runs
`vr_uav_analyze` on every bag (figures, report.md in REPORT/), renders the orchard run into
REPORT/orchard.gif (vr_uav_render, RENDER_OPTIONS: a short clip) and prints the comparison
table.
`--runner offline` uses the one-process offline runner instead (same cores, same bags).

    python -m vr_uav_control.demo --out out --report report [--runner graph|offline]
"""
import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import os
from pathlib import Path
import subprocess
import sys
import time

from vr_uav_control import analyze, render
from vr_uav_control.offline import resolve_parameters, run, run_arguments, run_argv

RUNS = (
    ('6.2_vr_uav_cfc', 'paper_6_2', 'cfc', 'vr_uav'),
    ('6.2_quav_cfc', 'paper_6_2', 'cfc', 'quav'),
    ('6.3_arcfc', 'paper_6_3', 'arcfc', 'vr_uav'),
    ('6.3_cfc', 'paper_6_3', 'cfc', 'vr_uav'),
    ('6.3_smc', 'paper_6_3', 'smc', 'vr_uav'),
    ('6.3_realistic_arcfc', 'paper_6_3_realistic', 'arcfc', 'vr_uav'),
    ('6.3_realistic_cfc', 'paper_6_3_realistic', 'cfc', 'vr_uav'),
    ('6.3_realistic_smc', 'paper_6_3_realistic', 'smc', 'vr_uav'),
    ('orchard_row_arcfc', 'orchard_row', 'arcfc', 'vr_uav'),
)
# The animation of the orchard run: 36 s of flight at 4x in 9 s, 8 frames a second (72).
RENDERED = 'orchard_row_arcfc'
RENDER_OPTIONS = {'fps': 8.0, 'speed': 4.0}


def run_graph(job):
    """One scenario through vr_uav_bringup in its own process tree."""
    name, scenario, controller, vehicle, out = job
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 90 + 5))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    command = [sys.executable, '-m', 'vr_uav_control.bringup',
               *run_argv(scenario, out, controller=controller, vehicle=vehicle)]
    print(f'vr_uav_demo: {name}: {" ".join(command[2:])}', file=sys.stderr, flush=True)
    result = subprocess.run(command, env=env, check=False)
    if result.returncode != 0:
        raise SystemExit(f'vr_uav_demo: {name} failed (exit {result.returncode}); its node '
                         f'logs are in {out}/logs')
    return name, json.loads((out / 'metrics.json').read_text(encoding='utf-8'))


def run_offline(job):
    name, scenario, controller, vehicle, out = job
    args = run_arguments(scenario, out, controller=controller, vehicle=vehicle)
    return name, run(resolve_parameters(args), out)


def main(argv=None):
    parser = argparse.ArgumentParser(prog='vr_uav_demo', description=__doc__.split('\n')[0])
    parser.add_argument('--out', type=Path, default=Path('out'))
    parser.add_argument('--report', type=Path, default=Path('report'))
    parser.add_argument('--runner', choices=('graph', 'offline'), default='graph')
    parser.add_argument('--workers', type=int, default=2)
    args = parser.parse_args(argv)
    # Each demo run gets its own folder: recorded bags are never overwritten.
    out = args.out / time.strftime('%Y%m%d-%H%M%S')
    out.mkdir(parents=True)
    latest = args.out / 'latest'
    if latest.is_symlink():
        latest.unlink()
    latest.symlink_to(out.name)
    jobs = [(name, scenario, controller, vehicle, out / name)
            for name, scenario, controller, vehicle in RUNS]
    if args.runner == 'graph':   # one graph at a time: seven processes share two cores
        rows = [run_graph(job) for job in jobs]
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            rows = list(pool.map(run_offline, jobs))
    table = analyze.comparison_table(rows, analyze.HEADLINE_COLUMNS, first='run')
    args.report.mkdir(parents=True, exist_ok=True)
    (args.report / 'comparison.md').write_text(table + '\n', encoding='utf-8')
    code = analyze.main([*(str(out / name / 'bag') for name, *_ in RUNS),
                         '--out', str(args.report)])
    frames = render.render(out / RENDERED / 'bag', args.report / 'orchard.gif',
                           **RENDER_OPTIONS)
    print(table)
    print(f'\nbags and metrics.json in {out}/; figures, report.md and metrics.json in '
          f'{args.report}/; the orchard run as {args.report / "orchard.gif"} ({frames} frames)')
    return code


if __name__ == '__main__':
    sys.exit(main())
