"""Allocator cost per allocate(), unsaturated and saturated, with QP solvers side by side.

    .venv/bin/python bench/allocator_speed.py [--repeats 3] [--random 400]

Demands: random unsaturated wrenches (hover +- small), random saturated wrenches, and the
saturated ticks of a real lost run (paper_6_3, SMC, wind 2, seed 0: the campaign's worst case).
Every solver solves the same QP (vr_uav_control.allocation_qp) inside the same allocate():
DAQP (the allocator's, dual active set, warm-started; primal tolerance 1e-9), Clarabel
(interior point, defaults), OSQP (ADMM, warm-started, eps 1e-6), ProxQP (proxsuite, augmented
Lagrangian, eps 1e-9, cold: its WARM_START_WITH_PREVIOUS_RESULT segfaults here with proxsuite
0.8.0); a solver not installed is skipped. The sets are interleaved demand by demand, so the
host's load falls on all alike. Printed per solver and demand set: p50 / p99 per allocate() in
us of this thread's CPU time (what a solve costs; the ratios use it) and of wall time, the ratio
of the saturated p50 and p99 to the unsaturated p50 of the same run (targets: <= 5 x and
<= 40 x), fallbacks, and the largest difference of the actuator values from DAQP's.
"""
import argparse
import copy
import math
import os
import time

import numpy as np

from vr_uav_control.allocation_qp import QpSolution
from vr_uav_control.allocator import Allocator
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.vehicle import VehicleParams

LIMITS = ActuatorParams(thrust_min_n=0.0, thrust_max_n=40.0, tilt_max_rad=math.radians(60.0))


class _Alternative:
    """Another solver of allocator.qp's problem behind AllocationQp.solve's interface."""

    def __init__(self, qp):
        self.qp = qp
        self.hessian, self.G, self.h = qp.hessian, qp.G, qp.h

    def linear_term(self, wrench):
        return self.qp.linear_term(wrench)


class ClarabelQp(_Alternative):
    def __init__(self, qp):
        super().__init__(qp)
        import clarabel
        from scipy import sparse
        self._clarabel = clarabel
        self._settings = clarabel.DefaultSettings()
        self._settings.verbose = False
        self._P = sparse.csc_matrix(np.triu(self.hessian))
        self._A = sparse.csc_matrix(self.G)
        self._cones = [clarabel.NonnegativeConeT(len(self.h))]

    def solve(self, wrench):
        solver = self._clarabel.DefaultSolver(self._P, self.linear_term(wrench), self._A, self.h,
                                              self._cones, self._settings)
        solution = solver.solve()
        ok = str(solution.status) in ('Solved', 'AlmostSolved')
        return QpSolution(np.array(solution.x) if ok else None, str(solution.status),
                          solution.iterations, np.zeros(4, dtype=int))


class OsqpQp(_Alternative):
    def __init__(self, qp):
        super().__init__(qp)
        import osqp
        from scipy import sparse
        self._solver = osqp.OSQP()
        self._solver.setup(sparse.csc_matrix(self.hessian), np.zeros(12),
                           sparse.csc_matrix(self.G), np.full(len(self.h), -np.inf), self.h,
                           verbose=False, eps_abs=1e-6, eps_rel=1e-6, max_iter=20000,
                           polishing=False, warm_starting=True)

    def solve(self, wrench):
        self._solver.update(q=self.linear_term(wrench))
        result = self._solver.solve()
        status = result.info.status
        ok = status == 'solved'
        return QpSolution(np.array(result.x) if ok else None, status, result.info.iter,
                          np.zeros(4, dtype=int))


class ProxQp(_Alternative):
    def __init__(self, qp):
        super().__init__(qp)
        import proxsuite
        self._qp = proxsuite.proxqp.dense.QP(12, 0, len(self.h))
        self._qp.settings.eps_abs = 1e-9
        self._qp.settings.verbose = False
        self._lower = np.full(len(self.h), -1e20)
        # proxsuite may keep references to the arrays it was given: keep them alive, C-ordered
        self._data = [np.ascontiguousarray(a) for a in (self.hessian, np.zeros(12), self.G,
                                                        self._lower, self.h)]
        hessian, g, C, lower, upper = self._data
        self._qp.init(H=hessian, g=g, C=C, l=lower, u=upper)
        self._proxsuite = proxsuite

    def solve(self, wrench):
        self._g = np.ascontiguousarray(self.linear_term(wrench))
        self._qp.update(g=self._g)
        self._qp.solve()
        status = str(self._qp.results.info.status)
        ok = status.endswith('SOLVED')
        return QpSolution(np.array(self._qp.results.x) if ok else None, status,
                          self._qp.results.info.iter, np.zeros(4, dtype=int))


SOLVERS = {'daqp': None, 'clarabel': ClarabelQp, 'osqp': OsqpQp, 'proxqp': ProxQp}


def lost_run_demands(limit):
    """Wrenches (n, 6) of the saturated ticks of paper_6_3 SMC wind 2 seed 0, and its
    ActuatorParams."""
    merged = resolve_parameters(run_arguments('paper_6_3', '/unused', controller='smc',
                                              wind_scale=2.0, seed=0))
    loop = LockstepLoop(copy.deepcopy(merged), DEFAULT_NAMESPACE)
    wrenches = []
    for tick in loop.ticks():
        if tick.allocation.saturated:
            wrenches.append(np.concatenate((tick.control.force_body_n,
                                            tick.control.torque_body_nm)))
            if len(wrenches) >= limit:
                break
    return np.array(wrenches), loop.allocator.limits


def random_demands(count, seed, saturated):
    rng = np.random.default_rng(seed)
    weight = VehicleParams().mass_kg * VehicleParams().gravity_mps2
    scale = [80, 80, 90, 12, 12, 12] if saturated else [3, 3, 3, 0.3, 0.3, 0.3]
    return rng.uniform(-1.0, 1.0, (count, 6)) * scale + [0, 0, weight, 0, 0, 0]


def time_allocations(allocators, sets, repeats):
    """{label: (CPU times s, wall times s, answers (n, 12) of the last pass)}: the sets
    interleaved demand by demand (the host's load falls on all alike), each set on its own
    allocator (its own warm start). CPU time is this thread's (CLOCK_THREAD_CPUTIME_ID): what
    a solve costs, without the time other processes took the core."""
    cpu = {label: [] for label in sets}
    wall = {label: [] for label in sets}
    answers = {label: [None] * len(wrenches) for label, wrenches in sets.items()}
    longest = max(len(wrenches) for wrenches in sets.values())
    for _ in range(repeats):
        for index in range(longest):
            for label, wrenches in sets.items():
                if index >= len(wrenches):
                    continue
                force, torque = wrenches[index][:3], wrenches[index][3:]
                allocate = allocators[label].allocate
                start_cpu, start = time.thread_time_ns(), time.perf_counter_ns()
                allocation = allocate(force, torque)
                wall[label].append(time.perf_counter_ns() - start)
                cpu[label].append(time.thread_time_ns() - start_cpu)
                answers[label][index] = np.concatenate((allocation.thrust_n,
                                                        allocation.alpha_rad,
                                                        allocation.beta_rad))
    return {label: (np.array(cpu[label]) * 1e-9, np.array(wall[label]) * 1e-9,
                    np.array(answers[label])) for label in sets}


def make_allocator(name, limits):
    allocator = Allocator(VehicleParams(), limits)
    if SOLVERS[name] is not None:
        allocator.qp = SOLVERS[name](allocator.qp)
    return allocator


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--random', type=int, default=400, help='random demands per set')
    parser.add_argument('--lost-ticks', type=int, default=600,
                        help='saturated ticks of the lost run to replay')
    args = parser.parse_args(argv)
    lost, lost_limits = lost_run_demands(args.lost_ticks)
    sets = {'unsaturated random': (random_demands(args.random, 1, False), LIMITS),
            'saturated random': (random_demands(args.random, 2, True), LIMITS),
            'saturated, lost SMC run': (lost, lost_limits)}
    print(f'host load average {os.getloadavg()[0]:.2f} (1 min)')
    print(f'{len(lost)} saturated ticks of paper_6_3 SMC wind 2 seed 0; repeats '
          f'{args.repeats}')
    reference = {}
    print(f'{"solver":9s} {"demands":24s} {"CPU p50":>8s} {"p99 us":>7s} {"p50/unsat":>9s} '
          f'{"p99/unsat":>9s} {"wall p50":>8s} {"p99 us":>7s} {"fallbacks":>9s} '
          f'{"|du| vs daqp":>12s}')
    for name in SOLVERS:
        try:
            allocators = {label: make_allocator(name, limits)
                          for label, (_, limits) in sets.items()}
        except ImportError:
            print(f'{name:9s} (not installed: skipped)')
            continue
        for label, (wrenches, _) in sets.items():   # set-up outside the timing
            allocators[label].allocate(wrenches[0][:3], wrenches[0][3:])
        timed = time_allocations(allocators, {label: wrenches for label, (wrenches, _)
                                              in sets.items()}, args.repeats)
        unsaturated_p50 = float(np.percentile(timed['unsaturated random'][0], 50))
        for label, (cpu, wall, answers) in timed.items():
            p50, p99 = np.percentile(cpu, [50, 99])
            wall_p50, wall_p99 = np.percentile(wall, [50, 99]) * 1e6
            if name == 'daqp':
                reference[label] = answers
            difference = float(np.max(np.abs(answers - reference[label])))
            print(f'{name:9s} {label:24s} {p50 * 1e6:8.1f} {p99 * 1e6:7.1f} '
                  f'{p50 / unsaturated_p50:9.2f} {p99 / unsaturated_p50:9.2f} '
                  f'{wall_p50:8.1f} {wall_p99:7.1f} {allocators[label].fallbacks:9d} '
                  f'{difference:12.2e}')
    print("(|du|: largest difference of thrust N / tilt rad from DAQP's answer)")


if __name__ == '__main__':
    main()
