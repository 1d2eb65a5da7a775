"""Speed of the six-process lockstep graph (not a test: it prints figures).

    python bench/graph_speed.py [--runs 3] [--scenario paper_6_3] [--out bench_out]
                                [--params-file extra.yaml ...] [--viz-ab]

Each run is one `vr_uav_bringup` of the scenario (paper_6_3: 20 s at 250 Hz) with the plant's
`latency_log_path` on. Per run: the real-time factor the plant reports (sim time / wall time
from tick 0 to the last tick, start-up and shutdown excluded) and the p50 / p99 of the wall
latency from the plant's odom publish to the matching actuator_cmd arriving at the plant.
The median over the runs is printed last. Targets: RTF >= 1.0, p99 <= 3 ms. Also per run:
the CPU time of each node process from tick 0 to the last tick (sampled every 0.5 s from
/proc), per tick, and a two-process pipe ping-pong measured just before the run: on a shared
VM the graph's figures move with it (cross-process wake-ups are the graph's main cost).

`--viz-ab`: each run is a pair, interleaved, of the graph with its visualizer (the default
bring-up) and without (`--no-viz`), in alternating order; the medians of each arm are printed
(the visualizer may cost CPU, never ticks).
"""
import argparse
import os
from pathlib import Path
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from soak import NODES, node_children

NODES.setdefault('visualizer', 'visualizer_node')   # counted in the CPU figures too
CPU_SAMPLE_S = 0.5                            # wall time between CPU readings, s
CLOCK_TICKS_PER_S = os.sysconf('SC_CLK_TCK')  # unit of /proc/<pid>/stat utime, stime
FINISHED = re.compile(r'finished: (\d+) ticks, ([\d.]+) s of sim time in ([\d.]+) s wall')


def one_run(scenario, out_dir, domain_id, params_files=(), options=()):
    """(real-time factor, p50 ms, p99 ms, ticks per wall s, bring-up wall s, CPU ms per tick
    per node) of one run; params_files are passed to the bring-up before the bench's own."""
    latency_path = out_dir / 'latency_us.txt'
    settings = out_dir / 'bench.yaml'
    out_dir.mkdir(parents=True)
    settings.write_text('/**/plant:\n  ros__parameters:\n'
                        f'    latency_log_path: {latency_path}\n', encoding='utf-8')
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id)}
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    command = [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', scenario]
    for path in (*params_files, settings):
        command += ['--params-file', str(path)]
    command += ['--out', str(out_dir / 'run'), *options]
    start = time.monotonic()
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL)
    plant_log = out_dir / 'run' / 'logs' / 'plant.log'
    cpu_at_start, cpu_last = None, {}
    while process.poll() is None:       # CPU seconds of every node, from tick 0 to the end
        time.sleep(CPU_SAMPLE_S)
        cpu = {role: cpu_seconds(pid) for role, pid in node_children(process.pid).items()}
        cpu = {role: value for role, value in cpu.items() if value is not None}
        log = plant_log.read_text() if plant_log.exists() else ''
        if cpu_at_start is None and 'graph complete' in log:
            cpu_at_start = cpu
        if 'finished:' not in log:
            cpu_last = cpu
    if process.returncode:
        raise subprocess.CalledProcessError(process.returncode, command)
    wall_s = time.monotonic() - start
    match = FINISHED.search((out_dir / 'run' / 'logs' / 'plant.log').read_text())
    ticks, sim_s, run_s = int(match.group(1)), float(match.group(2)), float(match.group(3))
    latency_ms = np.loadtxt(latency_path) * 1e-3
    cpu_ms = {role: 1e3 * (cpu_last[role] - cpu_at_start[role]) / ticks
              for role in sorted(cpu_last) if role in (cpu_at_start or {})}
    return (sim_s / run_s, float(np.nanpercentile(latency_ms, 50)),
            float(np.nanpercentile(latency_ms, 99)), ticks / run_s, wall_s, cpu_ms)


def wakeup_round_trip_us(round_trips=20_000):
    """Machine gauge: mean wall time (us) of a one-byte ping-pong between two
    processes over pipes, i.e. two cross-process wake-ups. A shared or throttled host
    shows here first (15 us on a quiet two-core VM, 40 us on a busy one)."""
    ping_read, ping_write = os.pipe()
    pong_read, pong_write = os.pipe()
    child = os.fork()
    if child == 0:
        for _ in range(round_trips):
            os.read(ping_read, 1)
            os.write(pong_write, b'x')
        os._exit(0)
    start = time.perf_counter()
    for _ in range(round_trips):
        os.write(ping_write, b'x')
        os.read(pong_read, 1)
    elapsed = time.perf_counter() - start
    os.waitpid(child, 0)
    for fd in (ping_read, ping_write, pong_read, pong_write):
        os.close(fd)
    return elapsed / round_trips * 1e6


def cpu_seconds(pid):
    """User + system CPU seconds of process `pid` (/proc/<pid>/stat), None once it is gone."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text(encoding='ascii').rsplit(')', 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--scenario', default='paper_6_3')
    parser.add_argument('--out', type=Path, help='keep the runs here (default: a temp dir)')
    parser.add_argument('--params-file', action='append', default=[], type=Path,
                        metavar='YAML', help='extra parameters for the bring-up (repeatable)')
    parser.add_argument('--viz-ab', action='store_true',
                        help='pairs with and without the visualizer, interleaved')
    args = parser.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix='graph_speed_'))
    first_domain = int(os.environ.get('ROS_DOMAIN_ID', os.getpid() % 90 + 1))
    arms = {'viz on': (), 'viz off': ('--no-viz',)} if args.viz_ab else {'': ()}
    results = {arm: [] for arm in arms}
    runs = 0
    for index in range(args.runs):
        order = list(arms) if index % 2 == 0 else list(reversed(arms))
        for arm in order:
            wakeup_us = wakeup_round_trip_us()
            rtf, p50, p99, rate, wall_s, cpu_ms = one_run(
                args.scenario, root / f'run{runs}', (first_domain + runs) % 100 or 1,
                args.params_file, arms[arm])
            runs += 1
            results[arm].append((rtf, p50, p99))
            per_node = ', '.join(f'{role} {value:.2f}' for role, value in cpu_ms.items())
            label = f' ({arm})' if arm else ''
            print(f'run {index}{label}: real-time factor {rtf:.2f} ({rate:.0f} ticks/s), odom '
                  f'-> actuator_cmd latency p50 {p50:.2f} ms, p99 {p99:.2f} ms (whole '
                  f'bring-up {wall_s:.1f} s wall); CPU per tick {sum(cpu_ms.values()):.2f} ms '
                  f'({per_node}); pipe ping-pong before the run {wakeup_us:.0f} us',
                  flush=True)
    for arm, rows in results.items():
        rtf, p50, p99 = (statistics.median(column) for column in zip(*rows, strict=True))
        label = f' {arm}' if arm else ''
        print(f'median of {args.runs}{label}: real-time factor {rtf:.2f} (target >= 1.0), '
              f'latency p50 {p50:.2f} ms, p99 {p99:.2f} ms (target <= 3 ms); runs in {root}')


if __name__ == '__main__':
    main()
