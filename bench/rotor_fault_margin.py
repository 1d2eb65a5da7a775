"""Rotor failure detector margins (issue 21): over the existing scenarios (no fault), the
smallest realized/commanded thrust share of a healthy rotor and its longest run of suspect
ticks (below rotor_fault.KEEP_SHARE), against the detector's window; with a total loss, the
detection latency. Prints one line per run.

    .venv/bin/python bench/rotor_fault_margin.py
"""
import copy
import sys

import numpy as np

from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_control.rotor_fault import KEEP_SHARE, MIN_COMMAND_N, WINDOW_S
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

RUNS = [('paper_6_2', {}), ('paper_6_3', {'controller': 'arcfc'}),
        ('paper_6_3', {'controller': 'cfc', 'wind_scale': 2.0}),
        ('paper_6_3', {'controller': 'smc', 'wind_scale': 3.0}),
        ('paper_6_3_realistic', {'controller': 'arcfc'}),
        ('paper_6_3_realistic', {'controller': 'smc', 'wind_scale': 2.0}),
        ('paper_6_3_physical', {}), ('orchard_row', {})]


def margins(scenario, options):
    merged = resolve_parameters(run_arguments(scenario, '/unused', **options))
    loop = LockstepLoop(copy.deepcopy(merged), DEFAULT_NAMESPACE)
    coeff = loop.plant.vehicle.thrust_coeff
    previous, shares, run, longest = None, [], np.zeros(4, dtype=int), 0
    for tick in loop.ticks():
        speed = tick.actuator_state.rotor_speed_radps
        if previous is not None:
            judged = previous > MIN_COMMAND_N
            share = np.where(judged, coeff * speed * speed / np.maximum(previous, 1e-9), np.inf)
            shares.append(share.min())
            run = np.where(judged & (share < KEEP_SHARE), run + 1, 0)
            longest = max(longest, int(run.max()))
        previous = tick.allocation.thrust_n
    return (float(np.min(shares)), longest, loop.allocator.detected,
            loop.timing.control_dt_s)


def main():
    print(f'KEEP_SHARE {KEEP_SHARE}, WINDOW_S {WINDOW_S} s, MIN_COMMAND_N {MIN_COMMAND_N} N')
    for scenario, options in RUNS:
        low, longest, detected, dt = margins(scenario, options)
        print(f'{scenario} {options}: min realized/commanded share {low:.3f}, longest run '
              f'below {KEEP_SHARE} {longest} ticks ({longest * dt:.3f} s; window '
              f'{WINDOW_S} s), false detections {detected}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
