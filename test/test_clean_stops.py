"""Clean stops, on real processes over real DDS: every node and tool of the graph stopped by
SIGINT (once, twice or three times, 0 to 500 ms apart) or SIGTERM exits 0 and prints no
'FATAL', no Python traceback and no C++ 'terminate called' (issue 10: rclpy's own handlers
shut the context down under running callbacks, and a second SIGINT landing in the
EventsExecutor's teardown aborted the process); so does a node under a `ros2 run`-like parent
that forwards the SIGINT its process group also got, and the whole graph of `vr_uav_bringup`
interrupted mid-run, whose bag is closed. A node whose configuration fails exits 2 with one
sentence.

Signals go out only once a process is up: a RoleNode has published its `description`
(configured; it spins next), the recorder has answered a parameter request (its record loop
serves them), the bag player has delivered a message. The stops of a batch run at once, which
also moves where a second signal lands in the teardown.

Each process has a ROS domain of its own, shared only with the test's probe node for it: what
is tested is a process's own stop. Sixteen processes of one domain leaving at once also test
Fast DDS 2.14.5's teardown under fifteen peers' departures, where it can deadlock (every
hung stop in doc/limitations.md was in such a batch; the graph's own stop, tested below,
keeps peers leaving together).
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

from conftest import SOURCE_ROOT, bad_lines
import pytest
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import METADATA_FILE, BagReader, BagWriter
from vr_uav_msgs_py.ros_node import TEARDOWN_DEADLINE_S

BASE = SOURCE_ROOT / 'config' / 'vr_uav.yaml'
START_TIMEOUT_S = 120.0   # a batch of processes importing scipy at once on two cores
MAX_DOMAIN_ID = 101       # the ids safe on Linux with Fast DDS's port mapping
EXIT_TIMEOUT_S = 60.0     # generous: the recorder drains; a stop normally takes < 1 s
STACKS_AFTER_S = TEARDOWN_DEADLINE_S - 5.0   # a stop still running then: gdb's stacks
INT, TERM = signal.SIGINT, signal.SIGTERM
ROLE_MODULES = {'arcfc_node': 'vr_uav_control.arcfc_node', 'plant_node': 'vr_uav_sim.plant_node',
                'wind_node': 'vr_uav_sim.wind_node',
                'setpoint_node': 'vr_uav_control.setpoint_node',
                'allocator_node': 'vr_uav_control.allocator_node'}
KINDS = (*ROLE_MODULES, 'recorder_node', 'bag_player')
# Alone, the plant's start gate never completes; 0: it waits for ever instead of failing.
EXTRA = {'plant_node': ['-p', 'start_timeout_s:=0.0']}
GAPS_S = (0.0, 0.001, 0.02, 0.05, 0.2, 0.5)
# (signals, gap between two of them in s): 16 stops per kind, started and stopped as a batch.
PATTERNS = ([((INT,), 0.0), ((TERM,), 0.0), ((INT, TERM), 0.02), ((TERM, INT), 0.001)]
            + [((INT, INT), gap) for gap in GAPS_S]
            + [((INT, INT, INT), gap) for gap in GAPS_S])
FORWARDED_PER_KIND = 2
PLAYED_S = 120.0          # s of bag per player topic: longer than any test waits
PLAYED_PERIOD_NS = 100_000_000
# A parent like `ros2 run`: runs the command, forwards SIGINT and SIGTERM to it, and exits
# with its code (a negative one as 256 + code, as sys.exit gives it).
FORWARDER = """
import signal, subprocess, sys
child = subprocess.Popen(sys.argv[1:])
for signum in (signal.SIGINT, signal.SIGTERM):
    signal.signal(signum, lambda signum, frame: child.send_signal(signum))
sys.exit(child.wait())
"""


class Run:
    """One process of a test: its kind, ROS domain, namespace, Popen and log file."""

    def __init__(self, kind, domain, namespace, process, log, label):
        self.kind = kind
        self.domain = domain
        self.namespace = namespace
        self.process = process
        self.log = log
        self.label = label

    def output(self):
        return self.log.read_text(encoding='utf-8', errors='replace')


@pytest.fixture
def launcher(child_env, tmp_path):
    """start(kind, label, forwarded=False) -> Run, each on a domain of its own (after the
    test's), in namespace /stop<n> and its own process group; every group still alive at the
    end is killed."""
    runs = []
    first_domain = int(child_env['ROS_DOMAIN_ID'])

    def start(kind, label, forwarded=False):
        index = len(runs)
        domain = (first_domain + index) % MAX_DOMAIN_ID + 1   # distinct for every run
        namespace = f'/stop{index}'
        if kind == 'bag_player':
            bag = _write_player_bag(tmp_path / f'played{index}', f'{namespace}/chatter')
            command = ['vr_uav_msgs_py.bag_player', str(bag), '--wait-subscribers', '0',
                       '--ros-args', '-r', f'__ns:={namespace}']
        else:
            module = ROLE_MODULES.get(kind, 'vr_uav_msgs_py.recorder_node')
            command = [module, '--ros-args', '--params-file', str(BASE), '-r',
                       f'__ns:={namespace}', *EXTRA.get(kind, [])]
            if kind == 'recorder_node':
                command += ['-p', f'bag_path:={tmp_path / f"bag{index}"}']
        command = [sys.executable, '-m', *command]
        if forwarded:
            command = [sys.executable, '-c', FORWARDER, *command]
        log = tmp_path / f'{index:02d}_{kind}.log'
        with open(log, 'w', encoding='utf-8') as out:
            process = subprocess.Popen(command, env={**child_env, 'ROS_DOMAIN_ID': str(domain)},
                                       stdin=subprocess.DEVNULL, stdout=out,
                                       stderr=subprocess.STDOUT, start_new_session=True)
        runs.append(Run(kind, domain, namespace, process, log, label))
        return runs[-1]

    yield start
    for run in runs:
        if run.process.poll() is None:
            os.killpg(run.process.pid, signal.SIGKILL)
            run.process.wait(timeout=EXIT_TIMEOUT_S)


def _write_player_bag(path, topic):
    """A bag of one String topic, a message every PLAYED_PERIOD_NS for PLAYED_S; its path."""
    with BagWriter(path) as bag:
        for k in range(int(PLAYED_S * 1e9) // PLAYED_PERIOD_NS):
            bag.write_msg(topic, String(data=f'{topic} {k}'), k * PLAYED_PERIOD_NS)
    return path


class Probe:
    """The test's nodes, one per domain, each in a private context: tell when processes are
    up."""

    def __init__(self):
        self._domains = {}   # domain id -> (context, node, executor)

    def close(self):
        for context, node, executor in self._domains.values():
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)

    def wait_up(self, runs):
        """Until every run is up (see the module docstring); fails if one exits first."""
        checks = [self._up_check(run) for run in runs]
        deadline = time.monotonic() + START_TIMEOUT_S
        while not all([check() for check in checks]):   # every check pokes, each time
            for run in runs:
                assert run.process.poll() is None, f'{run.label} exited:\n{run.output()}'
            assert time.monotonic() < deadline, 'not up: ' + ', '.join(
                run.label for run, check in zip(runs, checks, strict=True) if not check())
            for _, _, executor in self._domains.values():
                executor.spin_once(timeout_sec=0.05 / len(self._domains))

    def _node(self, domain):
        """The probe node on `domain`, made at its first use."""
        if domain not in self._domains:
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=domain,
                       signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node('stop_probe', context=context)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            self._domains[domain] = (context, node, executor)
        return self._domains[domain][1]

    def _up_check(self, run):
        node = self._node(run.domain)
        if run.kind == 'recorder_node':
            return self._answers(node, f'{run.namespace}/recorder/get_parameters')
        received = []
        if run.kind == 'bag_player':
            node.create_subscription(String, f'{run.namespace}/chatter', received.append,
                                     topics.qos_for('chatter'))
        else:
            node.create_subscription(String, f'{run.namespace}/{topics.DESCRIPTION}',
                                     received.append, topics.DESCRIPTION_QOS)
        return lambda: bool(received)

    @staticmethod
    def _answers(node, service):
        """A check that asks `service` for a parameter until an answer comes; a request sent
        before the client's response reader matched is lost, so it is repeated."""
        client = node.create_client(GetParameters, service)
        sent = {'future': None, 'at_s': 0.0}

        def check():
            future = sent['future']
            if future is not None and future.done():
                return True
            if client.service_is_ready() and time.monotonic() - sent['at_s'] > 2.0:
                if future is not None:
                    client.remove_pending_request(future)
                sent['future'] = client.call_async(GetParameters.Request(names=['bag_path']))
                sent['at_s'] = time.monotonic()
            return False

        return check


@pytest.fixture
def up_probe():
    """A Probe (this module's: it tells when processes are up), closed after the test."""
    probe = Probe()
    yield probe
    probe.close()


def send(process, signals, gap_s):
    """Send `signals`, gap_s apart, while the process lives."""
    for k, signum in enumerate(signals):
        if k:
            time.sleep(gap_s)
        process.send_signal(signum)     # a no-op once it has exited


def stop_all(runs, plans):
    """Carry out plans [(process, signals, gap_s)] at once, one thread each; then wait."""
    threads = [threading.Thread(target=send, args=plan) for plan in plans]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    # A teardown that hangs ends the process itself at TEARDOWN_DEADLINE_S (exit 1, its
    # Python stacks); gdb's C++ stacks must be taken before that.
    for run in runs:
        try:
            run.process.wait(timeout=STACKS_AFTER_S)
            continue
        except subprocess.TimeoutExpired:
            print(f'{run.label} has not exited after {STACKS_AFTER_S} s; its threads:\n'
                  f'{native_stacks(run.process.pid)}', file=sys.stderr)
        try:
            run.process.wait(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(run.process.pid, signal.SIGKILL)
            run.process.wait()


# gdb's stacks, short: the main thread first, 16 frames a thread, no arguments or sources,
# a frame line cut at STACK_LINE_CHARS (a C++ template's name runs to a thousand).
GDB_STACKS = ('set print frame-arguments none', 'set print frame-info short-location',
              'thread apply all -ascending bt 16')
STACK_LINE_CHARS = 160


def native_stacks(group):
    """gdb's backtrace of every thread of every process in process group `group` (a hung
    stop's Python stack, which the nodes print themselves, ends where C++ code blocks), only
    its thread and frame lines, short enough to be read whole in a CI log."""
    gdb = shutil.which('gdb')
    if gdb is None:
        return '(no gdb on this machine)'
    pids = subprocess.run(['ps', '-o', 'pid=', '-g', str(group)], capture_output=True,
                          text=True, check=False).stdout.split()
    commands = [arg for command in GDB_STACKS for arg in ('-ex', command)]
    lines = []
    for pid in pids:
        lines.append(f'process {pid}:')
        lines += [line[:STACK_LINE_CHARS] for line in subprocess.run(
            [gdb, '-batch', '-p', pid, *commands], capture_output=True, text=True,
            timeout=120, check=False).stdout.splitlines()
            if line.startswith(('Thread ', '#'))]
    return '\n'.join(lines)


def stop_sentence(kind, signum):
    """What `kind` says when stop signal `signum` (the first handled) ends it."""
    if kind == 'recorder_node':
        return 'messages into'      # its closing line: recorded N messages into BAG: counts
    if kind == 'bag_player':
        return f'stopped on {signum.name} after '
    return f'stopping on {signum.name}'


def problems(run, signals):
    """Sentences naming what is wrong with a run stopped by `signals`: exit code, bad lines,
    no stop line. Signals pending at once are handled in signal-number order (SIGINT before
    SIGTERM), so the stop may name any of them."""
    output = run.output()
    found = [f'exit code {run.process.returncode}'] if run.process.returncode != 0 else []
    found += bad_lines(output)
    said = {stop_sentence(run.kind, signum) for signum in signals}
    if not any(sentence in output for sentence in said):
        found.append(f'none of the lines {sorted(said)}')
    return [f'{run.label}: {"; ".join(found)}\n{output[-1500:]}'] if found else []


def label(kind, signals, gap_s):
    return f'{kind} {"+".join(signum.name for signum in signals)} {gap_s * 1e3:g} ms'


@pytest.mark.parametrize('kind', KINDS)
def test_every_signal_pattern_stops_the_node_cleanly(launcher, up_probe, kind):
    """16 processes of `kind` at once, each stopped by its PATTERNS entry."""
    runs = [launcher(kind, label(kind, signals, gap_s)) for signals, gap_s in PATTERNS]
    up_probe.wait_up(runs)
    stop_all(runs, [(run.process, signals, gap_s)
                    for run, (signals, gap_s) in zip(runs, PATTERNS, strict=True)])
    found = [line for run, (signals, _) in zip(runs, PATTERNS, strict=True)
             for line in problems(run, signals)]
    assert not found, '\n'.join(found)


def test_a_sigint_to_the_group_of_a_forwarding_parent_stops_the_node_cleanly(launcher,
                                                                           up_probe):
    """`timeout -s INT ros2 run ...`: the node gets the group's SIGINT and, a moment later,
    the one its parent forwards; the parent exits with the node's code."""
    runs = [launcher(kind, f'forwarded {kind} #{n}', forwarded=True)
            for kind in KINDS for n in range(FORWARDED_PER_KIND)]
    up_probe.wait_up(runs)
    for run in runs:
        os.killpg(run.process.pid, signal.SIGINT)
    stop_all(runs, [])
    found = [line for run in runs for line in problems(run, (INT,))]
    assert not found, '\n'.join(found)


# The bring-up itself, its stop_graph observed: the exit code of every node it stopped (its
# interrupt path says only that the graph was stopped).
BRINGUP = """
import json, sys
from vr_uav_control import bringup
stop_graph = bringup.stop_graph
def observed_stop_graph(graph):
    failures = stop_graph(graph)
    print(json.dumps({'codes': {role: node.process.returncode for role, node in graph.items()},
                      'failures': failures}), flush=True)
    return failures
bringup.stop_graph = observed_stop_graph
sys.exit(bringup.main(sys.argv[1:]))
"""
# The default bring-up's processes: the six roles and the visualizer.
GRAPH_ROLES = ('recorder', 'visualizer', 'plant', 'wind', 'setpoint', 'controller', 'allocator')


def test_the_whole_graph_interrupted_mid_run_stops_cleanly_and_closes_the_bag(
        child_env, tmp_path):
    out = tmp_path / 'run'
    long = tmp_path / 'long.yaml'
    long.write_text('/**:\n  ros__parameters:\n    duration_s: 300.0\n', encoding='utf-8')
    process = subprocess.Popen(
        [sys.executable, '-c', BRINGUP, '--scenario', 'paper_6_3', '--out', str(out),
         '--params-file', str(long)], env=child_env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        plant_log = out / 'logs' / 'plant.log'
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (plant_log.exists() and 'progress: t = 1.0 s' in plant_log.read_text()):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, 'no tick flowed'
            time.sleep(0.1)
        process.send_signal(signal.SIGINT)
        output, errors = process.communicate(timeout=4 * EXIT_TIMEOUT_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 130, errors
    # the bring-up names the sender: this test process, its parent
    assert (f'vr_uav_bringup: interrupted by SIGINT from pid {os.getpid()} (its parent, '
            in errors), errors
    assert '; the graph was stopped' in errors
    assert 'did not stop within' not in errors
    stopped = json.loads(output.splitlines()[-1])
    assert stopped == {'codes': dict.fromkeys(GRAPH_ROLES, 0), 'failures': []}, errors
    for role in GRAPH_ROLES:
        log = (out / 'logs' / f'{role}.log').read_text(encoding='utf-8')
        assert not bad_lines(log), log
        assert ('messages into' if role == 'recorder' else 'stopping on SIGINT') in log, log
    assert (out / 'bag' / METADATA_FILE).exists()
    bag = BagReader(out / 'bag')
    odom = topics.full_name(topics.DEFAULT_NAMESPACE, topics.ODOM)
    assert bag.message_counts[odom] >= 250      # >= 1 s of 250 Hz ticks was flown
    assert sum(1 for _ in bag.raw_messages()) == sum(bag.message_counts.values())


def test_a_node_whose_configuration_fails_exits_2_with_one_sentence(child_env):
    result = subprocess.run(
        [sys.executable, '-m', 'vr_uav_control.arcfc_node', '--ros-args', '-p',
         'controller:=nope'], env=child_env, capture_output=True, text=True,
        timeout=START_TIMEOUT_S, check=False)
    output = result.stdout + result.stderr
    assert result.returncode == 2, output
    # Its one sentence is a FATAL line: only a traceback or a terminate is bad here.
    assert not bad_lines(output, ('Traceback', 'terminate called')), output
    assert output.strip().splitlines() == [output.strip()]
    assert output.startswith('[FATAL]') and output.strip().endswith(
        "controller must be one of arcfc, cfc, smc (got 'nope')"), output


# What is left of a process after its work, blocked in C code that holds the GIL (as rclpy's
# destroy_node does): ctypes.PyDLL calls keep the GIL, so no Python thread could end it.
HANGING_TEARDOWN = """
import ctypes, sys
from vr_uav_msgs_py.ros_node import teardown_deadline
teardown_deadline(float(sys.argv[1]))
ctypes.PyDLL(None).sleep(int(sys.argv[2]))
"""


def test_a_teardown_that_hangs_holding_the_gil_ends_at_its_deadline():
    """Exit 1 with every thread's stack at the deadline (0.5 s), not at the end of the 60 s
    block (then exit 0): the README's bound on the rare rmw teardown hang."""
    done = subprocess.run([sys.executable, '-c', HANGING_TEARDOWN, '0.5', '60'],
                          capture_output=True, text=True, timeout=EXIT_TIMEOUT_S,
                          cwd=SOURCE_ROOT, check=False)
    assert done.returncode == 1, done.stderr
    assert done.stderr.startswith('Timeout (0:00:00.500000)!\n'), done.stderr
    assert '(most recent call first):\n  File "<string>", line 5 in <module>' in done.stderr
