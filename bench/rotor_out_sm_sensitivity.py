"""Why paper_6_3 as shipped is lost on three rotors (issue 21): the same rotor losses (rotor
1 or 2 at 5 s or 10 s, ARCFC, wind 1, 12 s) with paper_6_3's s_m,u swing scaled (amplitude
a x nominal; the paper: a = 1, i.e. 0-2x nominal). Prints detection time and post-fault
max position / attitude errors per run.

    .venv/bin/python bench/rotor_out_sm_sensitivity.py 0.0 0.3 0.5 0.7 1.0
"""
import copy
import dataclasses
import sys

import numpy as np

from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
import vr_uav_sim.uncertainty as uncertainty

PAPER = uncertainty.paper_6_3_profile


def scaled(amplitude):
    def profile():
        base = PAPER()
        nominal = base.torque_coeff.base
        return dataclasses.replace(base, torque_coeff=uncertainty.SinusoidTerm(
            nominal, amplitude * nominal, base.torque_coeff.frequency_radps))
    return profile


def fault_line(rotor, at_s, metrics):
    """'rotor R lost at T s, detected ..., post-fault max position error ... m, attitude ...
    deg' of one run's metrics.json."""
    return (f'rotor {rotor} lost at {at_s:g} s, detected '
            f'{metrics["rotor_fault_detected_s"]:.3f} s, post-fault max position error '
            f'{np.round(metrics["max_position_error_after_fault_m"], 3).tolist()} m, attitude '
            f'{np.round(metrics["max_attitude_error_after_fault_deg"], 1).tolist()} deg')


def main(argv):
    for amplitude in [float(a) for a in argv] or [0.0, 0.3, 0.5, 0.7, 1.0]:
        uncertainty.paper_6_3_profile = scaled(amplitude)   # read by builders.make_profile
        cells = [(rotor, at_s) for rotor in (1, 2) for at_s in (5.0, 10.0)]
        runs = []
        for rotor, at_s in cells:
            merged = resolve_parameters(run_arguments('paper_6_3', '/unused', controller='arcfc'))
            merged.setdefault('/**', {})['duration_s'] = 12.0
            merged.setdefault('/**/plant', {}).update({'faults.rotor': rotor,
                                                       'faults.at_s': at_s})
            runs.append(merged)
        batch = BatchLoop([copy.deepcopy(m) for m in runs], DEFAULT_NAMESPACE)
        for (rotor, at_s), m in zip(cells, batch_metrics(batch, batch.run(),
                                                         DEFAULT_NAMESPACE), strict=True):
            print(f's_m amplitude {amplitude:g}: {fault_line(rotor, at_s, m)}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
