"""The allocator QP's tie-break eps (allocation_qp.TIE_BREAK), measured: what it costs in the
wrench refused and what it buys in continuity and solver effort.

    .venv/bin/python bench/allocator_tie_break.py [--demands 300]

For each eps: on random saturated demands (limits 0..40 N, 60 deg), the largest increase of
the weighted wrench error |D (W u - w)| over the smallest eps tried (the price of the
tie-break) and the largest difference of the refused wrench from it (N, N m); DAQP's median
and largest iteration count; fallbacks; and over the continuity sweeps of
test/test_allocator_limits.py the largest tilt change per unit of demand change of a rotor
carrying > 1 N (rad per N or N m) and of the refused part (per unit).
"""
import argparse
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test'))

from test_allocator_limits import LIMITS, SWEEPS, VEHICLE, _saturated_demands  # noqa: E402

from vr_uav_control.allocation_qp import AllocationQp  # noqa: E402
from vr_uav_control.allocator import PRIORITY_WEIGHTS, Allocator  # noqa: E402

EPSILONS = (1e-8, 1e-6, 1e-4, 1e-2, 1.0)


def allocator_with(eps):
    allocator = Allocator(VEHICLE, LIMITS)
    allocator.qp = AllocationQp(allocator.W, allocator.W_pinv, PRIORITY_WEIGHTS,
                                allocator.limit_rows, tie_break=eps)
    return allocator


def sweep_ratios(allocator):
    tilt_ratio, refused_ratio = 0.0, 0.0
    for wrenches in SWEEPS.values():
        wrenches = np.array(wrenches)
        results = [allocator.allocate(w[:3], w[3:]) for w in wrenches]
        step = np.linalg.norm(np.diff(wrenches, axis=0), axis=1)
        thrust = np.array([r.thrust_n for r in results])
        tilts = np.array([np.concatenate((r.alpha_rad, r.beta_rad)) for r in results])
        carrying = np.tile(np.minimum(thrust[1:], thrust[:-1]) > 1.0, 2)
        change = np.where(carrying, np.abs(np.diff(tilts, axis=0)), 0.0).max(axis=1)
        refused = np.linalg.norm(np.diff([r.unallocated for r in results], axis=0), axis=1)
        tilt_ratio = max(tilt_ratio, float(np.max(change / step)))
        refused_ratio = max(refused_ratio, float(np.max(refused / step)))
    return tilt_ratio, refused_ratio


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--demands', type=int, default=300)
    args = parser.parse_args(argv)
    demands = _saturated_demands(args.demands, 7)
    reference, rows = None, []
    print(f'{"eps":>7s} {"+|D e| max":>11s} {"d refused max":>13s} {"iter p50":>8s} '
          f'{"iter max":>8s} {"fallbacks":>9s} {"tilt/|dw|":>9s} {"refused/|dw|":>12s}')
    for eps in EPSILONS:
        allocator = allocator_with(eps)
        errors, refused, iterations, solved = [], [], [], []
        for wrench in demands:
            allocation = allocator.allocate(wrench[:3], wrench[3:])
            errors.append(float(np.linalg.norm(PRIORITY_WEIGHTS * allocation.unallocated)))
            refused.append(allocation.unallocated)
            solved.append(allocation.status in ('exact', 'optimal'))
            if allocation.status != 'exact':
                iterations.append(allocator.qp.last_iterations)
        errors, refused, solved = np.array(errors), np.array(refused), np.array(solved)
        if reference is None and solved.all():
            reference = (eps, errors, refused)
        tilt_ratio, refused_ratio = sweep_ratios(allocator_with(eps))
        row = (f'{eps:7.0e} {{}} {np.median(iterations):8.0f} {max(iterations):8d} '
               f'{allocator.fallbacks:9d} {tilt_ratio:9.3f} {refused_ratio:12.3f}')
        rows.append((eps, errors, refused, solved, row))
    for _, errors, refused, solved, row in rows:
        both = solved
        excess = float(np.max(errors[both] - reference[1][both]))
        difference = float(np.max(np.abs(refused[both] - reference[2][both])))
        print(row.format(f'{excess:11.2e} {difference:13.2e}'))
    print(f'(+|D e|, d refused: against eps = {reference[0]:g}, the smallest eps without a '
          'fallback, on the demands both solved)')

if __name__ == '__main__':
    main()
