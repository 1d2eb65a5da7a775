"""Soak of the six-process lockstep graph (not a test: it prints figures; test/test_soak.py
runs the 60 s version).

    python bench/soak.py [--minutes 10] [--sim-seconds S] [--warmup-s 60] [--out DIR]

One `vr_uav_bringup` of paper_6_3 (ARCFC, 250 Hz lockstep over the 1 ms plant step) with an
extra params file that sets `duration_s` for every node (`/**`, read after the scenario's; the
plant, wind, setpoint and controller declare it, so does the allocator in current code; the
recorder has no end time). The nodes' `description` in the bag shows what each resolved.
Past the scenario's 20 s the mission holds its last pose, the Fig. 9 wind has decayed and the
Sec. 6.3 parameter profiles keep varying, so the graph carries the same traffic every tick.

Length. The lockstep graph runs below real time, by a factor that depends on the machine's
load, and `duration_s` is fixed at start. So `--minutes M` first runs a short calibration
bring-up (`--calibration-s` of sim time, default 8 s) and takes the real-time factor its plant
reports (sim time / wall time from tick 0 to the last tick); the soak then gets
duration_s = M * 60 s * that factor (whole seconds, at least 1 s). Its lockstep phase lasts
about M minutes of wall time as long as the load stays as it was (on this shared machine it
often does not); the wall time the plant actually took is printed. `--sim-seconds S` skips
the calibration and sets duration_s = S. A bring-up still running START_ALLOWANCE_S + sim
s / MIN_RTF after its start is taken as hung and stopped (a guard, not a target).

Memory. Every `--sample-s` (default 2 s) of wall time, VmRSS (/proc/<pid>/status, kB) of each
node process (the bring-up's children running `lib/vr_uav_control/<node>`). Times count from
the start of lockstep (the plant's 'graph complete' line), so start-up is not warm-up. Baseline:
the first sample at or after `--warmup-s` (default 60 s, "after the first minute"); end: the
last sample before the plant's 'finished' line (the shutdown is not part of the soak). Growth
= (end - baseline) / baseline; target < 10 % for every node. Also printed: the peak and the
least-squares slope (kB/min) from the baseline to the end. For runs shorter than a few
minutes give a shorter `--warmup-s` (the CI test takes 20 s of a 60 s run).

Everything measured, every RSS sample included, goes to OUT/soak.json; exit code 0 only if
every target is met.

Bag. Read with vr_uav_msgs_py.bag.BagReader. ticks = round(duration_s * control_rate_hz) of the
plant's resolved parameters (vr_uav_sim.builders.timing, as the bring-up and the graph tests
compute it). Each lockstep topic must hold exactly `ticks` messages (target: count = ticks,
dropped = 0). A stamped topic (Header or Time first) is logged at its own stamp, so it is
matched tick by tick: dropped = tick times k * period (k = 0 .. ticks - 1) without a message,
extra = messages beyond one per tick time. A header-less one (controller/eta_hat,
constraint_error) carries no tick, so dropped = ticks - count (extra = count - ticks); its i-th
message (write order) belongs to tick i, and `late` counts those the recorder logged at a later
tick (a log time error, not a drop; printed, not judged here).
"""
import argparse
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from vr_uav_control import bringup
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader
from vr_uav_msgs_py.msg_definitions import message_class
from vr_uav_msgs_py.params_file import node_parameters, read_params_files
from vr_uav_msgs_py.recording import is_stamped
from vr_uav_msgs_py.topics import LOCKSTEP_TOPICS
from vr_uav_sim.builders import timing

SCENARIO = 'paper_6_3'
NAMESPACE = topics.DEFAULT_NAMESPACE
NODES = dict(bringup.NODES)  # role -> executable, as the bring-up starts them
# One message per lockstep tick each (test/test_graph.py PER_TICK keeps its own copy).
PER_TICK = tuple(topic for topic, _, _ in LOCKSTEP_TOPICS)
GROWTH_TARGET_PCT = 10.0  # %, RSS growth after warm-up, every node
DEFAULT_WARMUP_S = 60.0  # s of lockstep wall time before the baseline sample
DEFAULT_SAMPLE_S = 2.0  # s, wall time between RSS samples
DEFAULT_CALIBRATION_S = 8.0  # s of sim time of the calibration run
STOP_WAIT_S = 60.0  # s, SIGINT -> bring-up exit (it stops the graph) before SIGKILL
# Hang guard (not a speed target): a bring-up gets START_ALLOWANCE_S + sim s / MIN_RTF.
START_ALLOWANCE_S = 300.0  # s
MIN_RTF = 0.1
FINISHED = re.compile(r'finished: (\d+) ticks, ([\d.]+) s of sim time in ([\d.]+) s wall')
LOCKSTEP_STARTED = 'graph complete:'


class SoakError(RuntimeError):
    """The soak could not be measured: one sentence saying why."""


@dataclass
class NodeMemory:
    """VmRSS of one node process: samples (lockstep wall s, kB) and the figures from them."""

    role: str
    pid: int
    samples: list = field(default_factory=list)
    warmup_kb: int = 0  # kB, first sample at or after the warm-up
    end_kb: int = 0  # kB, last sample before the plant finished
    peak_kb: int = 0  # kB, largest sample from the baseline to the end
    slope_kb_per_min: float = 0.0  # kB/min, least squares from the baseline to the end

    @property
    def growth_pct(self):
        """%, (end - baseline) / baseline."""
        return 100.0 * (self.end_kb - self.warmup_kb) / self.warmup_kb

    @property
    def passed(self):
        return self.growth_pct < GROWTH_TARGET_PCT


@dataclass
class TopicCount:
    """Messages of one lockstep topic in the bag against the ticks of the run."""

    topic: str
    stamped: bool  # logged at its own stamp (else at the recorder's clock)
    count: int
    dropped: int  # ticks without their message
    extra: int  # messages beyond one per tick
    late: int = 0  # header-less only: messages logged at a later tick than their own


@dataclass
class SoakResult:
    """One soak: timing (s), memory per node role, counts per lockstep topic."""

    out_dir: Path
    sim_seconds: float  # s, duration_s given to every node
    ticks: int  # round(duration_s * control_rate_hz) of the plant's parameters
    plant_ticks: int  # ticks the plant's 'finished' line reports
    control_rate_hz: float  # Hz
    calibration_rtf: float | None  # real-time factor of the calibration run (None: not run)
    startup_wall_s: float  # s, bring-up start -> lockstep start (wall)
    lockstep_wall_s: float  # s, tick 0 -> last tick, as the plant reports it (wall)
    rtf: float  # sim s / lockstep wall s
    warmup_s: float  # s of lockstep wall time before the baseline sample
    nodes: dict  # role -> NodeMemory
    counts: dict  # topic (absolute) -> TopicCount
    durations: dict  # role -> duration_s that node's `description` reports (s)
    metrics: dict  # the bring-up's metrics.json

    @property
    def dropped(self):
        return sum(count.dropped for count in self.counts.values())


def vm_rss_kb(pid):
    """VmRSS of `pid` in kB; None if the process is gone."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as status:
            for line in status:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def node_children(parent_pid):
    """{role: pid} of the node processes whose parent is `parent_pid`."""
    by_executable = {name: role for role, name in NODES.items()}
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text(encoding='ascii')
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        ppid = int(stat.rsplit(')', 1)[1].split()[1])
        if ppid != parent_pid or len(argv) < 2:
            continue
        script = Path(argv[1].decode(errors='replace'))
        if script.parent.name == 'vr_uav_control' and script.name in by_executable:
            found[by_executable[script.name]] = int(entry.name)
    return found


def runs_node(pid, role):
    """True if process `pid` is alive and runs the executable of node `role`."""
    try:
        argv = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except (FileNotFoundError, ProcessLookupError):
        return False
    return len(argv) > 1 and Path(argv[1].decode(errors='replace')).name == NODES[role]


def write_duration_file(path, sim_seconds):
    """The extra params file: duration_s (s) for every node."""
    path.write_text('# bench/soak.py: the soak length, for every node\n'
                    f'/**:\n  ros__parameters:\n    duration_s: {float(sim_seconds)!r}\n',
                    encoding='utf-8')


def bringup_command(run_dir, params_file):
    return [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', SCENARIO,
            '--params-file', str(params_file), '--out', str(run_dir)]


def graph_environment(domain_id):
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id)}
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    return env


def plant_finished(run_dir):
    """(ticks, sim s, wall s) of the plant's 'finished' line; None before it."""
    log = run_dir / 'logs' / 'plant.log'
    match = FINISHED.search(log.read_text(encoding='utf-8')) if log.is_file() else None
    if match is None:
        return None
    return int(match.group(1)), float(match.group(2)), float(match.group(3))


def stop(process, nodes=None):
    """SIGINT (the bring-up stops its graph), then SIGKILL after STOP_WAIT_S; then SIGKILL to
    any node of `nodes` ({role: NodeMemory}) the bring-up left running, saying so."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    for node in (nodes or {}).values():
        if runs_node(node.pid, node.role):
            print(f'soak: {node.role} (pid {node.pid}) outlived the bring-up; SIGKILL',
                  file=sys.stderr)
            os.kill(node.pid, signal.SIGKILL)


def hang_guard_s(sim_seconds):
    """s of wall time after which a bring-up of `sim_seconds` is taken as hung."""
    return START_ALLOWANCE_S + sim_seconds / MIN_RTF


def wait_or_stop(process, timeout_s):
    """Wait for the bring-up; SoakError (after stopping it) if it runs past timeout_s."""
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stop(process)
        raise SoakError(f'vr_uav_bringup did not finish within {timeout_s:g} s; '
                        'stopped it') from None


def check_bringup(process, run_dir):
    if process.returncode != 0:
        errors = (run_dir / 'bringup_stderr.log').read_text(encoding='utf-8').strip()
        last = errors.splitlines()[-1] if errors else '(no output)'
        raise SoakError(f'vr_uav_bringup exited with code {process.returncode}: {last}')


@contextmanager
def bringup_run(out_dir, name, sim_seconds, domain_id, nodes=None):
    """(process, run dir) of a vr_uav_bringup of `sim_seconds` in out_dir/name (its stderr in
    bringup_stderr.log there); stopped on leaving (with `nodes`, see stop), then its exit
    code checked."""
    run_dir = out_dir / name
    run_dir.mkdir(parents=True)
    params_file = out_dir / f'{name}_duration.yaml'
    write_duration_file(params_file, sim_seconds)
    with open(run_dir / 'bringup_stderr.log', 'w', encoding='utf-8') as errors:
        process = subprocess.Popen(bringup_command(run_dir, params_file),
                                   env=graph_environment(domain_id), stdout=subprocess.DEVNULL,
                                   stderr=errors)
        try:
            yield process, run_dir
        finally:
            stop(process, nodes)
    check_bringup(process, run_dir)


def calibrate(out_dir, domain_id, sim_seconds=DEFAULT_CALIBRATION_S):
    """Real-time factor of a short bring-up of the same graph (sim s / lockstep wall s)."""
    with bringup_run(out_dir, 'calibration', sim_seconds, domain_id) as (process, run_dir):
        wait_or_stop(process, hang_guard_s(sim_seconds))
    _, sim_s, wall_s = plant_finished(run_dir)
    return sim_s / wall_s


def sample_graph(process, run_dir, sample_s, nodes, timeout_s):
    """Sample every node's VmRSS into `nodes` ({role: NodeMemory}, filled as the processes
    appear; samples in s from lockstep start) until the bring-up exits.

    Returns the wall s from the bring-up start to lockstep start (None: it never started).
    SoakError if the bring-up runs past timeout_s (s).
    """
    started = time.monotonic()
    plant_log = run_dir / 'logs' / 'plant.log'
    lockstep_at = None
    finished = False
    samples = []  # (monotonic s, {role: kB})
    while process.poll() is None:
        now = time.monotonic()
        if now - started > timeout_s:
            raise SoakError(f'vr_uav_bringup did not finish within {timeout_s:g} s (lockstep '
                            f'{"started" if lockstep_at else "never started"}); stopped it')
        if len(nodes) < len(NODES):
            for role, pid in node_children(process.pid).items():
                nodes.setdefault(role, NodeMemory(role, pid))
        log = plant_log.read_text(encoding='utf-8') if plant_log.is_file() else ''
        if lockstep_at is None and LOCKSTEP_STARTED in log:
            lockstep_at = now
        finished = finished or FINISHED.search(log) is not None
        if lockstep_at is not None and not finished:
            samples.append((now, {role: vm_rss_kb(node.pid) for role, node in nodes.items()}))
        time.sleep(max(0.0, sample_s - (time.monotonic() - now)))
    if lockstep_at is None:
        return None
    for now, rss in samples:
        for role, kb in rss.items():
            if kb is not None:
                nodes[role].samples.append((now - lockstep_at, kb))
    return lockstep_at - started


def summarize_memory(node, warmup_s):
    """Fill in the baseline, end, peak and slope of `node` from its samples."""
    after = [(t_s, kb) for t_s, kb in node.samples if t_s >= warmup_s]
    if len(after) < 2:
        raise SoakError(f'{node.role}: {len(after)} RSS samples after the {warmup_s} s warm-up '
                        f'(of {len(node.samples)}); the soak must run longer than its warm-up')
    t_s, kb = np.array(after, dtype=float).T
    node.warmup_kb, node.end_kb = int(kb[0]), int(kb[-1])
    node.peak_kb = int(kb.max())
    node.slope_kb_per_min = float(np.polyfit(t_s / 60.0, kb, 1)[0])


def count_messages(bag_dir, ticks, period_ns):
    """{absolute topic: TopicCount} of every lockstep topic (see the module docstring)."""
    reader = BagReader(bag_dir)
    names = [topics.full_name(NAMESPACE, topic) for topic in PER_TICK]
    log_times = {name: [] for name in names}
    for topic, log_time_ns, _ in reader.raw_messages(names, log_time_order=False):
        log_times[topic].append(log_time_ns)  # write order per topic
    expected = np.arange(ticks, dtype=np.int64) * period_ns
    counts = {}
    for name, stamps in log_times.items():
        stamps = np.array(stamps, dtype=np.int64)
        if is_stamped(message_class(reader.topics[name])):
            present = len(np.intersect1d(np.unique(stamps), expected))
            counts[name] = TopicCount(name, True, len(stamps), dropped=ticks - present,
                                      extra=len(stamps) - present)
        else:
            own = expected[:len(stamps)]
            late = int(np.count_nonzero(stamps[:len(own)] > own))
            counts[name] = TopicCount(name, False, len(stamps),
                                      dropped=max(ticks - len(stamps), 0),
                                      extra=max(len(stamps) - ticks, 0), late=late)
    return counts


def described_durations(bag_dir):
    """{role: duration_s} from each node's `description` in the bag (None: not declared)."""
    reader = BagReader(bag_dir)
    durations = {}
    for _, _, msg in reader.messages(topics.full_name(NAMESPACE, topics.DESCRIPTION)):
        document = json.loads(msg.data)
        durations[document['node']] = document['parameters'].get('duration_s')
    return durations


def soak(out_dir, domain_id, minutes=None, sim_seconds=None, warmup_s=DEFAULT_WARMUP_S,
         sample_s=DEFAULT_SAMPLE_S, calibration_s=DEFAULT_CALIBRATION_S):
    """One soak of paper_6_3 through the graph in ROS domain `domain_id`, into `out_dir`.

    Length: `sim_seconds` (s of sim time) if given, else `minutes` of lockstep wall time
    through a calibration run. warmup_s, sample_s: s of wall time. Writes out_dir/soak.json
    (the result with every RSS sample). Raises SoakError if the bring-up fails or the run is
    too short to sample after the warm-up.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    calibration_rtf = None
    if sim_seconds is None:
        if minutes is None:
            raise SoakError('give the soak length: minutes or sim_seconds')
        calibration_rtf = calibrate(out_dir, domain_id, calibration_s)
        sim_seconds = max(1.0, round(minutes * 60.0 * calibration_rtf))
    nodes = {}
    with bringup_run(out_dir, 'soak', sim_seconds, domain_id, nodes) as (process, run_dir):
        startup_wall_s = sample_graph(process, run_dir, sample_s, nodes,
                                      hang_guard_s(sim_seconds))
    missing = sorted(set(NODES) - set(nodes))
    if missing or startup_wall_s is None:
        raise SoakError(f'node processes not found ({", ".join(missing) or "none missing"}) or '
                        'lockstep never started')
    for node in nodes.values():
        summarize_memory(node, warmup_s)
    merged = read_params_files(sorted((run_dir / 'params').glob('*.yaml')))
    plan = timing(node_parameters(merged, 'plant', NAMESPACE))
    plant_ticks, sim_s, lockstep_wall_s = plant_finished(run_dir)
    result = SoakResult(
        out_dir=out_dir, sim_seconds=float(sim_seconds), ticks=plan.tick_count,
        plant_ticks=plant_ticks,
        control_rate_hz=plan.control_rate_hz, calibration_rtf=calibration_rtf,
        startup_wall_s=startup_wall_s, lockstep_wall_s=lockstep_wall_s,
        rtf=sim_s / lockstep_wall_s, warmup_s=warmup_s, nodes=nodes,
        counts=count_messages(run_dir / 'bag', plan.tick_count, plan.period_ns),
        durations=described_durations(run_dir / 'bag'),
        metrics=json.loads((run_dir / 'metrics.json').read_text(encoding='utf-8')))
    record = {**asdict(result), 'out_dir': str(out_dir), 'dropped': result.dropped,
              'growth_pct': {role: node.growth_pct for role, node in nodes.items()}}
    (out_dir / 'soak.json').write_text(json.dumps(record, indent=1) + '\n', encoding='utf-8')
    return result


def report(result):
    """The figures of a soak, one line each."""
    lines = []
    calibration = ('' if result.calibration_rtf is None
                   else f' (duration from calibration RTF {result.calibration_rtf:.2f})')
    lines.append(f'soak of {SCENARIO}: {result.sim_seconds:g} s sim = {result.ticks} ticks at '
                 f'{result.control_rate_hz:g} Hz{calibration}; lockstep '
                 f'{result.lockstep_wall_s:.1f} s wall (RTF {result.rtf:.2f}), start-up '
                 f'{result.startup_wall_s:.1f} s')
    lines.append(f'RSS (VmRSS), baseline at {result.warmup_s:g} s of lockstep, end = last sample '
                 f'before the plant finished; target growth < {GROWTH_TARGET_PCT:g} %')
    for role in NODES:
        node = result.nodes[role]
        verdict = 'ok' if node.passed else 'FAIL'
        lines.append(f'  {NODES[role]:15s} baseline {node.warmup_kb / 1024:7.1f} MiB, end '
                     f'{node.end_kb / 1024:7.1f} MiB, peak {node.peak_kb / 1024:7.1f} MiB, growth '
                     f'{node.growth_pct:+6.2f} % ({node.slope_kb_per_min:+8.1f} kB/min, '
                     f'{len(node.samples)} samples): {verdict}')
    lines.append(f'bag: {result.ticks} ticks; per lockstep topic count / dropped / extra')
    for topic, count in result.counts.items():
        verdict = 'ok' if count.count == result.ticks and not count.dropped else 'FAIL'
        late = '' if count.stamped else (f' (header-less; {count.late} logged a tick late, '
                                         f'{100.0 * count.late / max(count.count, 1):.1f} %)')
        lines.append(f'  {topic:36s} {count.count:8d} / {count.dropped} / {count.extra}: '
                     f'{verdict}{late}')
    lines.append(f'dropped messages in total: {result.dropped} (target 0); duration_s per '
                 f'node: {result.durations}')
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0,
                        help='lockstep wall time, min (through a calibration run)')
    parser.add_argument('--sim-seconds', type=float, help='sim time, s (no calibration)')
    parser.add_argument('--warmup-s', type=float, default=DEFAULT_WARMUP_S)
    parser.add_argument('--sample-s', type=float, default=DEFAULT_SAMPLE_S)
    parser.add_argument('--calibration-s', type=float, default=DEFAULT_CALIBRATION_S)
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID', os.getpid() % 90 + 1)))
    parser.add_argument('--out', type=Path, help='keep the runs here (default: a temp dir)')
    args = parser.parse_args(argv)
    out_dir = args.out or Path(tempfile.mkdtemp(prefix='soak_'))
    try:
        result = soak(out_dir, args.domain_id, minutes=args.minutes,
                      sim_seconds=args.sim_seconds, warmup_s=args.warmup_s,
                      sample_s=args.sample_s, calibration_s=args.calibration_s)
    except SoakError as error:
        print(f'soak: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'soak: interrupted; the graph was stopped (runs in {out_dir})', file=sys.stderr)
        return 130
    print(report(result))
    print(f'runs in {out_dir}')
    passed = result.dropped == 0 and all(node.passed for node in result.nodes.values()) and all(
        count.count == result.ticks for count in result.counts.values())
    return 0 if passed else 1


if __name__ == '__main__':
    sys.exit(main())
