"""orchard_row_rotor_out flown by ARCFC, CFC and SMC on the batched engine (issue 21), with
the same row without the fault beside it: detection, post-fault errors, eta_hat's peak, and
a figure (position error of every run; ARCFC's thrust and tilt commands of the four rotors and
its eta_hat; the detection marked). The batched run record has no tilts, so ARCFC's come from
its scalar run (LockstepLoop on the same parameters, equal to its lane bit for bit).

    .venv/bin/python bench/orchard_rotor_out.py [--out orchard_rotor_out.png]
"""
import argparse
import copy
import sys

import numpy as np

from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

CONTROLLERS = ('arcfc', 'cfc', 'smc')


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument('--out', default='orchard_rotor_out.png')
    args = parser.parse_args(argv)
    cells = [(c, 'orchard_row_rotor_out') for c in CONTROLLERS] + [('arcfc', 'orchard_row')]
    runs = [resolve_parameters(run_arguments(scenario, '/unused', controller=controller))
            for controller, scenario in cells]
    batch = BatchLoop([copy.deepcopy(m) for m in runs], DEFAULT_NAMESPACE)
    records = batch.run()
    metrics = batch_metrics(batch, records, DEFAULT_NAMESPACE)
    for (controller, scenario), m in zip(cells, metrics, strict=True):
        print(f'{scenario} {controller}: fault {m["rotor_fault_s"]} s, detected '
              f'{m["rotor_fault_detected_s"]} s, post-fault max position error '
              f'{m["max_position_error_after_fault_m"]} m, attitude '
              f'{m["max_attitude_error_after_fault_deg"]} deg, whole-run max position error '
              f'{m["max_position_error_m"]} m, eta_hat max {m["eta_hat_max"]}, crashed '
              f'{m["crashed"]}', flush=True)
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        return 0
    dt = batch.timing.control_dt_s
    ticks = list(LockstepLoop(copy.deepcopy(runs[0]), DEFAULT_NAMESPACE).ticks())
    tilts_deg = np.degrees([(tick.allocation.alpha_rad, tick.allocation.beta_rad)
                            for tick in ticks])     # (ticks, alpha / beta, rotor)
    assert np.array_equal([tick.allocation.thrust_n for tick in ticks],
                          records[0].thrust_n[:len(ticks)]), 'scalar run != its lane'
    figure, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for lane, ((controller, scenario), m) in enumerate(zip(cells, metrics, strict=True)):
        record = records[lane]
        t = np.arange(len(record.position_m)) * dt
        error = np.linalg.norm(record.position_m - batch.reference_rows[:len(t), 0:3, lane],
                               axis=1)
        axes[0].plot(t, error, label=f'{controller} {scenario}')
        if lane == 0:
            for rotor in range(4):
                axes[1].plot(t, record.thrust_n[:, rotor], label=f'rotor {rotor + 1}')
        if m['rotor_fault_detected_s'] is not None and lane == 0:
            for ax in axes:
                ax.axvline(m['rotor_fault_detected_s'], color='k', ls='--', lw=0.8)
    axes[0].set_ylabel('|position error| m')
    axes[0].set_yscale('log')
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel('ARCFC thrust command N')
    axes[1].legend(fontsize=7)
    t_scalar = np.arange(len(ticks)) * dt
    for rotor in range(4):
        line, = axes[2].plot(t_scalar, tilts_deg[:, 0, rotor], label=f'rotor {rotor + 1} alpha')
        axes[2].plot(t_scalar, tilts_deg[:, 1, rotor], color=line.get_color(), ls=':',
                     label=f'rotor {rotor + 1} beta')
    axes[2].set_ylabel('ARCFC tilt command deg')
    axes[2].legend(fontsize=6, ncol=4)
    axes[3].plot(np.arange(len(records[0].eta_hat)) * dt, records[0].eta_hat)
    axes[3].set_ylabel('ARCFC eta_hat')
    axes[3].set_xlabel('t s (dashed: detection)')
    figure.tight_layout()
    figure.savefig(args.out, dpi=110)
    print(f'figure: {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
