"""Wind-scale sweep of paper_6_3: RMS errors of ARCFC, CFC and SMC, and where SMC and ARCFC
cross. Runs the offline runner (bags + metrics.json, the same code as every run) in two
processes and prints Markdown tables for doc/results.md.

    .venv/bin/python bench/wind_sweep.py [--scales 0.5 1 2 3] [--rates 250 1000]
"""
import argparse
from concurrent.futures import ProcessPoolExecutor
import itertools
from pathlib import Path
import sys
import tempfile

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from vr_uav_control.offline import resolve_parameters, run, run_arguments  # noqa: E402
from vr_uav_msgs_py.roster import CONTROLLER_KINDS  # noqa: E402


def one_run(job):
    controller, scale, rate, folder = job
    out = Path(folder) / f'{controller}_{scale}_{rate}'
    merged = resolve_parameters(run_arguments('paper_6_3', out, controller=controller,
                                              wind_scale=float(scale), control_rate=float(rate)))
    metrics = run(merged, out)
    return (controller, scale, rate), metrics


def table(results, scales, rate):
    lines = ['| wind scale | ' + ' | '.join(
        f'{c} RMS pos (m) x, y, z | {c} RMS att (deg) r, p, y' for c in CONTROLLER_KINDS) + ' |',
        '|---' * (1 + 2 * len(CONTROLLER_KINDS)) + '|']
    for scale in scales:
        cells = []
        for controller in CONTROLLER_KINDS:
            metrics = results[(controller, scale, rate)]
            cells.append(', '.join(f'{v:.4f}' for v in metrics['rms_position_error_m']))
            cells.append(', '.join(f'{v:.3f}' for v in metrics['rms_attitude_error_deg']))
        lines.append(f'| {scale:g} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def crossing(results, scales, rate):
    """First scale where ARCFC's mean RMS position error is below SMC's (linear interp)."""
    def norm(controller, scale):
        return float(np.linalg.norm(results[(controller, scale, rate)]['rms_position_error_m']))
    gap = [norm('smc', s) - norm('arcfc', s) for s in scales]
    for (s0, g0), (s1, g1) in itertools.pairwise(zip(scales, gap, strict=True)):
        if g0 < 0.0 <= g1:
            return s0 + (s1 - s0) * (-g0) / (g1 - g0)
    return None if gap[0] < 0.0 else scales[0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--scales', type=float, nargs='+', default=[0.5, 1.0, 2.0, 3.0])
    parser.add_argument('--rates', type=float, nargs='+', default=[250.0, 1000.0])
    parser.add_argument('--workers', type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        jobs = [(c, s, r, folder) for r in args.rates for s in args.scales
                for c in CONTROLLER_KINDS]
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            results = dict(pool.map(one_run, jobs))
    for rate in args.rates:
        print(f'\n### paper_6_3, {rate:g} Hz control\n')
        print(table(results, args.scales, rate))
        cross = crossing(results, args.scales, rate)
        where = ('ARCFC has the lower RMS position error at every scale' if cross == args.scales[0]
                 else 'SMC stays ahead at every scale swept' if cross is None
                 else f'the |RMS position error| lines of SMC and ARCFC cross at wind scale '
                      f'~{cross:.2f}')
        print(f'\n{where} ({rate:g} Hz).')


if __name__ == '__main__':
    main()
