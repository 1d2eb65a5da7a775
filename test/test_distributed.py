"""The graph spread over two "hosts": two network namespaces made by the test, joined by one
veth pair. Plant, wind and recorder run in one (A), setpoint, controller and allocator in the
other (B); in each namespace only `lo` and the veth exist, so DDS discovery and traffic cross
that link and nothing else (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, a domain of its own).

1. paper_6_3, shortened, ends by itself with the odometry of the offline runner.
2. The link is cut mid-run (`ip link set ... down`): the plant reports actuator_cmd lost on
   /diagnostics and flies on with hover-hold; when the link is restored actuator_cmd rejoins
   ('is back') and the run ends by itself.

Fast DDS keeps its default transports (UDPv4 + shared memory). Shared memory is only used with
participants of the same host id, which Fast DDS 2.x (Jazzy: 2.14) hashes from the host name
and the IPv4 addresses, so two namespaces count as two hosts; the test checks that no Fast DDS
shared-memory file is mapped on both sides (else the cut would not cut: /dev/shm is shared).

Needs root (`ip netns add`); skipped otherwise, with the reason.
"""
import argparse
import itertools
import json
import os
from pathlib import Path
import queue
import re
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
import yaml

from vr_uav_control import bringup
from vr_uav_control.offline import run as run_offline
from vr_uav_control.offline import write_metrics
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.params_file import node_parameters, read_params_files
from vr_uav_sim.builders import timing

SCENARIO = 'paper_6_3'
SIDE_A = ('recorder', 'plant', 'wind')             # start order within each side
SIDE_B = ('setpoint', 'controller', 'allocator')
EXECUTABLES = dict(bringup.NODES)
DOMAIN_ID = 50 + os.getpid() % 10
PREFIX = f'vru{os.getpid()}'                       # namespace and veth names (<= 15 chars)
SUBNET = f'10.213.{os.getpid() % 250 + 1}'
START_TIMEOUT_S = 120.0     # process start + discovery + start gate, loaded 2-core machine
RUN_TIMEOUT_S = 240.0
CUT_AT_S = 0.5              # s of sim time: cut the link once /clock has passed this
CUT_RUN_S = 10.0            # s of sim time of the cut-link run
DOWN_S = 3.0                # s wall the link stays down after the plant reported the loss
REJOIN_TIMEOUT_S = 90.0     # s wall from restoring the link to 'actuator_cmd is back'
ERROR, OK = 2, 0            # diagnostic_msgs/DiagnosticStatus levels

# Runs inside namespace A: prints one JSON line per 'plant: inputs' status on /diagnostics and
# the newest /clock about every 0.2 s of wall time (best effort: it must not slow the plant).
PROBE = """
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from vr_uav_msgs_py import topics
rclpy.init()
node = rclpy.create_node('distributed_probe')
last = [0.0]
def on_clock(msg):
    now = time.monotonic()
    if now - last[0] > 0.2:
        last[0] = now
        print(json.dumps({'clock_s': msg.clock.sec + 1e-9 * msg.clock.nanosec}), flush=True)
def on_diagnostics(msg):
    for status in msg.status:
        if status.name == 'plant: inputs':
            print(json.dumps({'level': int.from_bytes(status.level, 'little'),
                              'message': status.message, 'wall_s': time.monotonic()}),
                  flush=True)
node.create_subscription(Clock, '/clock', on_clock,
                         QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics,
                         topics.qos_for(topics.DIAGNOSTICS))
print(json.dumps({'ready': True}), flush=True)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


class Link:
    """Namespaces A and B joined by veth pair PREFIX a <-> PREFIX b; see the module doc."""

    def __init__(self):
        self.ns = {'A': f'{PREFIX}A', 'B': f'{PREFIX}B'}
        self.veth = {'A': f'{PREFIX}a', 'B': f'{PREFIX}b'}
        self.address = {'A': f'{SUBNET}.1', 'B': f'{SUBNET}.2'}
        self.processes = []

    def create(self):
        for side in 'AB':
            _ip('netns', 'add', self.ns[side])
        _ip('link', 'add', self.veth['A'], 'type', 'veth', 'peer', 'name', self.veth['B'])
        for side in 'AB':
            ns, veth = self.ns[side], self.veth[side]
            _ip('link', 'set', veth, 'netns', ns)
            _ip('-n', ns, 'addr', 'add', f'{self.address[side]}/24', 'dev', veth)
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'link', 'set', veth, 'up')

    def interfaces(self, side):
        lines = _ip('-n', self.ns[side], '-o', 'link', 'show').stdout.splitlines()
        return sorted(line.split(':')[1].strip().split('@')[0] for line in lines)

    def set(self, state):
        """`ip link set VETH up|down` on B's end (the peer's carrier follows)."""
        _ip('netns', 'exec', self.ns['B'], 'ip', 'link', 'set', self.veth['B'], state)

    def popen(self, side, command, env, **kwargs):
        process = subprocess.Popen(['ip', 'netns', 'exec', self.ns[side], *command], env=env,
                                   stdin=subprocess.DEVNULL, start_new_session=True, **kwargs)
        self.processes.append(process)
        return process

    def destroy(self):
        for process in self.processes:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=10)
        for side in 'AB':
            _ip('netns', 'del', self.ns[side], check=False)


@pytest.fixture(scope='module')
def link():
    if os.geteuid() != 0:
        pytest.skip('network namespaces need root (ip netns add); not root')
    if shutil.which('ip') is None:
        pytest.skip('the ip command (iproute2) is not installed')
    made = Link()
    try:
        made.create()
    except subprocess.CalledProcessError as error:
        made.destroy()
        pytest.skip(f'cannot make network namespaces: {error.stderr.strip()}')
    try:
        yield made
    finally:
        made.destroy()


def test_each_namespace_has_only_lo_and_the_veth(link):
    for side in 'AB':
        assert link.interfaces(side) == sorted(['lo', link.veth[side]])


# --- the graph over the link ---------------------------------------------------------------

def node_environment(run_dir):
    env = {name: value for name, value in os.environ.items()
           if name not in ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY',
                           'FASTDDS_BUILTIN_TRANSPORTS', 'FASTRTPS_DEFAULT_PROFILES_FILE')}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', ROS_DOMAIN_ID=str(DOMAIN_ID),
               ROS_LOG_DIR=str(run_dir / 'logs' / 'ros'), RCUTILS_COLORIZED_OUTPUT='0',
               PYTHONUNBUFFERED='1')
    return env


def parameter_files(run_dir, overrides):
    """The bring-up's params files (base, scenario, `overrides` {node or '*': {name: value}},
    then its overrides.yaml with wait_for_recorder: true), in reading order."""
    run_dir.mkdir(parents=True, exist_ok=True)
    extra = run_dir / 'extra.yaml'
    extra.write_text(yaml.safe_dump({('/**' if node == '*' else f'/**/{node}'):
                                     {'ros__parameters': params}
                                     for node, params in overrides.items()}), encoding='utf-8')
    args = argparse.Namespace(scenario=SCENARIO, params_file=[str(extra)], controller=None,
                              vehicle=None, wind_scale=None, seed=None, control_rate=None,
                              mode='lockstep')
    return bringup.parameter_files(args, run_dir / 'params')


class Graph:
    """The six nodes over the link, as vr_uav_bringup runs them on one host."""

    def __init__(self, link, run_dir, overrides):
        self.link = link
        self.run_dir = run_dir
        self.env = node_environment(run_dir)
        files = parameter_files(run_dir, overrides)
        self.ros_args = ['--ros-args', *itertools.chain.from_iterable(
            ('--params-file', str(path)) for path in files),
            '-r', f'__ns:={topics.DEFAULT_NAMESPACE}']
        (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
        self.nodes = {}
        self.probe_lines = queue.Queue()
        self.statuses = []          # 'plant: inputs' statuses read so far
        self.clock_s = 0.0          # newest /clock read so far

    def start_probe(self):
        with open(self.run_dir / 'logs' / 'probe.log', 'w', encoding='utf-8') as log:
            process = self.link.popen('A', [sys.executable, '-c', PROBE], self.env,
                                      stdout=subprocess.PIPE, stderr=log, text=True)

        def read():
            for line in process.stdout:
                self.probe_lines.put(json.loads(line))
        threading.Thread(target=read, daemon=True).start()
        assert 'ready' in self.probe_lines.get(timeout=START_TIMEOUT_S)
        return process

    def start(self):
        for side, roles in (('A', SIDE_A), ('B', SIDE_B)):
            for role in roles:
                extra = (['-p', f'bag_path:={(self.run_dir / "bag").resolve()}']
                         if role == 'recorder' else [])
                command = ['ip', 'netns', 'exec', self.link.ns[side],
                           str(bringup.executable(EXECUTABLES[role])), *self.ros_args, *extra]
                node = bringup.NodeProcess(role, command, self.env,
                                           self.run_dir / 'logs' / f'{role}.log',
                                           lambda line: False)
                self.link.processes.append(node.process)
                self.nodes[role] = node

    def wait_for_plant(self, timeout_s=RUN_TIMEOUT_S):
        """The plant's exit code; AssertionError naming a node that exited first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for role, node in self.nodes.items():
                code = node.process.poll()
                if role == 'plant' and code is not None:
                    return code
                assert code is None, f'{role} exited with {code}: {node.last_line()}'
            time.sleep(0.1)
        raise AssertionError(f'the plant did not finish within {timeout_s} s: '
                             f'{self.nodes["plant"].last_line()}')

    def stop(self):
        return bringup.stop_graph(self.nodes)

    def shared_memory_segments(self, side):
        """Fast DDS shared-memory files mapped by this side's node processes."""
        roles = SIDE_A if side == 'A' else SIDE_B
        found = set()
        for role in roles:
            maps = Path(f'/proc/{self.nodes[role].process.pid}/maps')
            found |= {line.split()[-1] for line in maps.read_text().splitlines()
                      if '/dev/shm/fastrtps' in line}
        return found


def merged_parameters(run_dir):
    return read_params_files(sorted((run_dir / 'params').glob('*.yaml')))


def odom_rows(bag_dir):
    """(n, 4) stamp s, position (rosbags, an independent reader)."""
    name = topics.full_name(topics.DEFAULT_NAMESPACE, topics.ODOM)
    rows = []
    with AnyReader([Path(bag_dir)]) as reader:
        selected = [c for c in reader.connections if c.topic == name]
        for connection, _, raw in reader.messages(selected):
            msg = reader.deserialize(raw, connection.msgtype)
            position = msg.pose.pose.position
            rows.append([msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                         position.x, position.y, position.z])
    return np.array(rows)


def test_scenario_over_the_link_equals_the_offline_runner(link, tmp_path):
    graph = Graph(link, tmp_path / 'graph', {'*': {'duration_s': 4.0}})
    graph.start()
    try:
        code = graph.wait_for_plant()
    finally:
        failures = graph.stop()
    assert code == 0, graph.nodes['plant'].last_line()
    assert not failures
    merged = merged_parameters(graph.run_dir)
    ticks = timing(node_parameters(merged, 'plant', topics.DEFAULT_NAMESPACE)).tick_count
    offline_metrics = run_offline(merged, tmp_path / 'offline')
    distributed = odom_rows(graph.run_dir / 'bag')
    offline = odom_rows(tmp_path / 'offline' / 'bag')
    assert ticks == 1000 and distributed.shape == offline.shape == (ticks, 4)
    np.testing.assert_array_equal(distributed[:, 0], offline[:, 0])
    assert np.max(np.abs(distributed[:, 1:] - offline[:, 1:])) < 1e-9
    assert write_metrics(graph.run_dir) == offline_metrics


def read_probe(graph, line):
    if 'level' in line:
        graph.statuses.append(line)
    graph.clock_s = max(graph.clock_s, line.get('clock_s', 0.0))


def next_line(graph, deadline_s, wanted, what):
    """The first probe line (after those already read) for which wanted(line) holds."""
    while True:
        left = deadline_s - time.monotonic()
        plant = graph.nodes['plant']
        assert left > 0, f'no {what} in time; plant: {plant.last_line()}'
        code = plant.process.poll()
        assert code is None or not graph.probe_lines.empty(), (
            f'the plant exited with {code} before {what}: {plant.last_line()}')
        try:
            line = graph.probe_lines.get(timeout=min(left, 1.0))
        except queue.Empty:
            continue
        read_probe(graph, line)
        if wanted(line):
            return line


def drain_probe(graph):
    while not graph.probe_lines.empty():
        read_probe(graph, graph.probe_lines.get())


def test_cut_link_engages_the_failsafe_and_the_input_rejoins(link, tmp_path):
    graph = Graph(link, tmp_path / 'graph', {'*': {'duration_s': CUT_RUN_S},
                                              'plant': {'lockstep_timeout_s': 1.0}})
    probe = graph.start_probe()
    graph.start()
    try:
        next_line(graph, time.monotonic() + START_TIMEOUT_S,
                  lambda line: line.get('clock_s', 0.0) >= CUT_AT_S, f'/clock at {CUT_AT_S} s')
        shared = graph.shared_memory_segments('A') & graph.shared_memory_segments('B')
        assert not shared, ('Fast DDS shared memory crosses the namespaces (set '
                            f'FASTDDS_BUILTIN_TRANSPORTS=UDPv4): {sorted(shared)}')
        link.set('down')
        cut_s = time.monotonic()
        print(f'\nlink down at /clock {graph.clock_s:.3f} s')
        lost = next_line(graph, cut_s + 30.0, lambda line: 'actuator_cmd' in line.get(
            'message', ''), 'actuator_cmd lost')
        print(f'{lost["wall_s"] - cut_s:.2f} s later: {lost["message"]}')
        stalled = re.match(r'lockstep stalled at tick \d+ \(t = (\d+\.\d+) s\): no '
                           r'actuator_cmd stamped t within lockstep_timeout_s = 1.0 s; flying '
                           r'on with hover-hold \(m g / 4 per rotor, tilts 0\) in its place',
                           lost['message'])
        assert lost['level'] == ERROR and stalled, lost
        assert float(stalled.group(1)) >= CUT_AT_S
        lost_clock_s = graph.clock_s
        time.sleep(DOWN_S)
        drain_probe(graph)
        # flying on: the ticks go on, paced at real time, while the link is down
        assert graph.clock_s >= lost_clock_s + 0.2, (lost_clock_s, graph.clock_s)
        print(f'link up at /clock {graph.clock_s:.3f} s')
        link.set('up')
        restored_s = time.monotonic()
        back = next_line(graph, restored_s + REJOIN_TIMEOUT_S, lambda line: line.get(
            'level') == OK and 'actuator_cmd is back' in line['message'], 'actuator_cmd back')
        print(f'{back["wall_s"] - restored_s:.2f} s later: {back["message"]}')
        code = graph.wait_for_plant()
    finally:
        failures = graph.stop()
        probe.kill()
    assert code == 0, graph.nodes['plant'].last_line()
    assert not failures
    log = (graph.run_dir / 'logs' / 'plant.log').read_text(encoding='utf-8').splitlines()
    print('plant:', *(line for line in log if 'progress:' not in line), sep='\n  ')
