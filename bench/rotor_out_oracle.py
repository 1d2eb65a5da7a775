"""Prototype (bench only, no package change): would paper_6_3 rotor-out fly if the allocator
knew the truth's s_m? After the detection each lane's degraded allocator is rebuilt with the
truth's c(t) = s_m,u(t) / s_f,u(t) in W (an oracle: the best any c estimate could do), the
runs of bench/rotor_out_sm_sensitivity.py (ARCFC, wind 1, rotor 1 or 2 lost at 5 s or 10 s,
12 s), paper_6_3's s_m swing scaled by each amplitude given (1 = the paper's). Options: the
shipped allocator instead (--nominal), the wind scale (--wind), the degraded QP's weights
(--weights). Measured 2026-12-22 (worst-axis post-fault max position error): amplitude 1,
oracle: 0.33-1.62 m (lost; x = y: a drift along the remaining diagonal), 0.14-1.69 m at wind 0;
oracle + force-first weights: 0.07-83 m with attitude errors of 56-180 deg; amplitude 0.65,
oracle: rotor 1 flown (4.2 / 1.8 cm), rotor 2 lost (0.86 / 0.77 m). No variant meets issue 21
(bench/rotor_out_feasibility.py: below c = 0.027 m no allocator can make torque of one sign
about that diagonal).

    .venv/bin/python bench/rotor_out_oracle.py 1.0 0.7
    .venv/bin/python bench/rotor_out_oracle.py --wind 0 1.0     # wind scale 0
    .venv/bin/python bench/rotor_out_oracle.py --nominal 1.0    # the shipped allocator
    .venv/bin/python bench/rotor_out_oracle.py --weights 100,100,100,10,10,10 1.0
        # the degraded allocator's QP weights (F_x, F_y, F_z, tau_x, tau_y, tau_z): force first
"""
import copy
import dataclasses
import sys

import numpy as np
from rotor_out_sm_sensitivity import fault_line, scaled  # bench/: the script's folder

import vr_uav_control.allocator as allocator_module
from vr_uav_control.allocator import effectiveness_matrix
from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
import vr_uav_sim.uncertainty as uncertainty

STEP_M = 5e-4   # rebuild the allocator when the truth's c moved by more than this (m)


class OracleLoop(BatchLoop):
    """BatchLoop whose degraded allocators use the truth's c(t) in W."""

    def _observe(self, index):
        super()._observe(index)
        t_s = index * self.timing.period_ns * 1e-9
        truth = uncertainty.paper_6_3_profile().at(t_s)
        c = truth.torque_coeff / truth.thrust_coeff
        for allocator in self.allocators:
            if not allocator.failed_rotors:
                continue
            if abs(getattr(allocator, 'oracle_c', np.inf) - c) > STEP_M:
                vehicle = allocator._vehicle
                allocator.W = effectiveness_matrix(dataclasses.replace(
                    vehicle, torque_coeff=c * vehicle.thrust_coeff))
                allocator.set_failed_rotors(allocator.failed_rotors)
                allocator.oracle_c = c


def main(argv):
    wind = float(argv[argv.index('--wind') + 1]) if '--wind' in argv else 1.0
    weights = (argv[argv.index('--weights') + 1] if '--weights' in argv
               else ','.join(f'{w:g}' for w in allocator_module.PRIORITY_WEIGHTS))
    oracle = '--nominal' not in argv
    argv = [a for i, a in enumerate(argv) if not a.startswith('--')
            and not (i and argv[i - 1] in ('--wind', '--weights'))]
    shipped = allocator_module.PRIORITY_WEIGHTS
    for amplitude in [float(a) for a in argv] or [1.0]:
        uncertainty.paper_6_3_profile = scaled(amplitude)   # read by builders.make_profile
        cells = [(rotor, at_s) for rotor in (1, 2) for at_s in (5.0, 10.0)]
        runs = []
        for rotor, at_s in cells:
            merged = resolve_parameters(run_arguments('paper_6_3', '/unused', controller='arcfc',
                                                  wind_scale=wind))
            merged.setdefault('/**', {})['duration_s'] = 12.0
            merged.setdefault('/**/plant', {}).update({'faults.rotor': rotor,
                                                       'faults.at_s': at_s})
            runs.append(merged)
        allocator_module.PRIORITY_WEIGHTS = shipped   # the healthy allocators' QP
        batch = (OracleLoop if oracle else BatchLoop)([copy.deepcopy(m) for m in runs],
                                                      DEFAULT_NAMESPACE)
        # read by Allocator.set_failed_rotors: the degraded QP of each lane
        allocator_module.PRIORITY_WEIGHTS = np.array([float(w) for w in weights.split(',')])
        for (rotor, at_s), m in zip(cells, batch_metrics(batch, batch.run(),
                                                         DEFAULT_NAMESPACE), strict=True):
            print(f'{"oracle" if oracle else "nominal"} c, weights {weights}, wind {wind:g}, '
                  f's_m amplitude {amplitude:g}: {fault_line(rotor, at_s, m)}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
