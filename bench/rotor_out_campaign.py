"""Rotor-out campaign on the batched engine (issue 21): rotor 1-4 x loss time x wind scale x
controller on paper_6_3, a total loss each, detected and flown on three rotors. Prints per
controller the survival rate (max position error after the fault below SURVIVED_M, no
crash) and the median post-fault max position error, then one line per run.

    .venv/bin/python bench/rotor_out_campaign.py [--profile none|paper_6_3] [--duration 12] \
        [--gains default|tuned]

--gains tuned flies each controller with its shipped tuned gains (config/gains/
CONTROLLER_tuned.yaml, tuned by vr_uav_tune on the unchanged training set: never on faults).
"""
import argparse
import copy
import itertools
import sys

import numpy as np

from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.params_file import config_dir
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

SURVIVED_M = 0.3
CONTROLLERS = ('arcfc', 'cfc', 'smc')


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument('--profile', default='paper_6_3')
    parser.add_argument('--duration', type=float, default=12.0)
    parser.add_argument('--times', type=float, nargs='+', default=[4.0, 8.0])
    parser.add_argument('--winds', type=float, nargs='+', default=[1.0, 2.0])
    parser.add_argument('--gains', choices=('default', 'tuned'), default='default')
    args = parser.parse_args(argv)
    cells = list(itertools.product(CONTROLLERS, (1, 2, 3, 4), args.times, args.winds))
    runs = []
    for controller, rotor, at_s, wind in cells:
        gains = ([config_dir() / 'gains' / f'{controller}_tuned.yaml']
                 if args.gains == 'tuned' else [])
        merged = resolve_parameters(run_arguments('paper_6_3', '/unused', controller=controller,
                                                  wind_scale=wind, params_files=gains))
        merged.setdefault('/**', {})['duration_s'] = args.duration
        merged.setdefault('/**/plant', {}).update({
            'faults.rotor': rotor, 'faults.at_s': at_s,
            'uncertainty_profile': args.profile})
        runs.append(merged)
    batch = BatchLoop([copy.deepcopy(m) for m in runs], DEFAULT_NAMESPACE)
    metrics = batch_metrics(batch, batch.run(), DEFAULT_NAMESPACE)
    print(f'paper_6_3, uncertainty {args.profile}, {args.gains} gains, {args.duration} s, '
          'total loss of one rotor; '
          f'survived = max position error after the fault < {SURVIVED_M} m')
    rows = []
    for (controller, rotor, at_s, wind), m in zip(cells, metrics, strict=True):
        error = m['max_position_error_after_fault_m']
        worst = float(np.max(error)) if error is not None and None not in error else np.inf
        latency = (None if m['rotor_fault_detected_s'] is None
                   else m['rotor_fault_detected_s'] - m['rotor_fault_s'])
        rows.append((controller, rotor, at_s, wind, worst, latency, m['eta_hat_max']))
    for controller in CONTROLLERS:
        mine = [row for row in rows if row[0] == controller]
        errors = np.array([row[4] for row in mine])
        print(f'{controller}: survived {np.sum(errors < SURVIVED_M)}/{len(mine)}, median '
              f'post-fault max error {np.median(errors):.3f} m')
    for controller, rotor, at_s, wind, worst, latency, eta in rows:
        print(f'  {controller} rotor {rotor} at {at_s:g} s wind {wind:g}: post-fault max '
              f'error {worst:.3f} m, detected after '
              f'{"never" if latency is None else f"{latency:.3f} s"}, eta_hat max {eta:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
