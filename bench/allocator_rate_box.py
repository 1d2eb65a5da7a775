"""The servo rate box's cost: allocate() per call with and without the box (CPU time of this
thread, us; p50 / p99), on a sequence of demands whose answers move faster than the servo
(realistic limits: 0.5..35 N, 45 deg, 300 deg/s at 250 Hz).

    PYTHONPATH=. .venv/bin/python bench/allocator_rate_box.py [--calls 3000]

With the box every call rebuilds its 16 rows (allocation_qp.rate_box_rows) and, on a
limited solve, pushes them to DAQP (Model.update of A and the bounds: a refactorization of
its LDP form), which is the cost measured here against the same calls without a box.
"""
import argparse
import math
import time

import numpy as np

from vr_uav_control.allocation_qp import RATE
from vr_uav_control.allocator import Allocator
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.vehicle import VehicleParams


def demands(count, seed):
    """A random walk of demands around hover (lateral up to ~0.8 m g, torques up to 4 N m)."""
    rng = np.random.default_rng(seed)
    weight = VehicleParams().mass_kg * VehicleParams().gravity_mps2
    walk = np.cumsum(rng.normal(0.0, 1.0, (count, 6)) * [6, 6, 3, 0.4, 0.4, 0.4], axis=0)
    walk = np.clip(walk, [-0.8 * weight] * 2 + [-0.3 * weight] + [-4] * 3,
                   [0.8 * weight] * 2 + [0.6 * weight] + [4] * 3)
    return walk + [0, 0, weight, 0, 0, 0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--calls', type=int, default=3000)
    args = parser.parse_args()
    limits = ActuatorParams(thrust_min_n=0.5, thrust_max_n=35.0,
                            tilt_max_rad=math.radians(45.0),
                            tilt_rate_limit_radps=math.radians(300.0))
    vehicle = VehicleParams()
    cases = {'no box': Allocator(vehicle, limits), 'rate box': Allocator(
        vehicle, limits, control_dt_s=0.004)}
    times = {name: {'exact': [], 'limited': []} for name in cases}
    rate_bound = 0
    for wrench in demands(args.calls, 1):
        for name, allocator in cases.items():   # interleaved call by call
            start = time.thread_time_ns()
            allocation = allocator.allocate(wrench[:3], wrench[3:])
            elapsed = (time.thread_time_ns() - start) * 1e-3
            kind = 'exact' if allocation.status == 'exact' else 'limited'
            times[name][kind].append(elapsed)
            if name == 'rate box' and allocation.binding is not None:
                rate_bound += bool(np.any(allocation.binding & RATE))
    print(f'{args.calls} calls; rate box bound on {rate_bound}')
    print('| allocator | calls | kind | CPU p50 (us) | CPU p99 (us) | fallbacks |')
    print('|---|---|---|---|---|---|')
    for name, allocator in cases.items():
        for kind, values in times[name].items():
            if values:
                print(f'| {name} | {len(values)} | {kind} | {np.percentile(values, 50):.1f} | '
                      f'{np.percentile(values, 99):.1f} | {allocator.fallbacks} |')


if __name__ == '__main__':
    main()
