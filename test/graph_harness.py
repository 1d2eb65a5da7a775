"""The six node processes of the graph started as `vr_uav_bringup` starts them, but one by one,
so that a test can kill, stop and restart any of them; and a probe node on the graph's domain.

`Graph` writes the bring-up's parameter files (bringup.parameter_files: base, scenario, the
test's extra file, overrides with `mode` and `wait_for_recorder: true`) and runs each node as
`<prefix>/lib/vr_uav_control/<exe> --ros-args --params-file ... -r __ns:=/vr_uav` (the
recorder with `-p bag_path:=ROOT/bag`), output in ROOT/logs/<role>.log (<role>.<n>.log for the
n-th restart). `Probe` spins a private rclpy context and waits for conditions by polling.
"""
from argparse import Namespace
import os
import signal
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
import yaml

from vr_uav_control import bringup, graph_plan
from vr_uav_msgs_py import topics

DEADLINE_S = 60.0      # generous: a node imports scipy, the machine may be loaded
START_DEADLINE_S = 120.0   # six processes starting at once on two cores
NAMESPACE = topics.DEFAULT_NAMESPACE
CALLBACKS_PER_CHECK = 20   # a probe's callbacks between two looks at the awaited condition


def absolute(topic):
    return topics.full_name(NAMESPACE, topic)


def _selector(node):
    return '/**' if node == '*' else f'/**/{node}'


class Graph:
    """The graph's processes under `root`; `overrides` = {node or '*': {dotted name: value}}."""

    def __init__(self, root, domain_id, overrides, scenario='paper_6_3', mode='lockstep'):
        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        extra = root / 'test_overrides.yaml'
        extra.write_text(yaml.safe_dump({
            _selector(node): {'ros__parameters': graph_plan.nested(params)}
            for node, params in overrides.items()}), encoding='utf-8')
        args = Namespace(scenario=scenario, controller=None, vehicle=None, wind_scale=None,
                         seed=None, control_rate=None, params_file=[str(extra)], out=root,
                         mode=mode)
        self.files = bringup.parameter_files(args, root / 'params')
        self.env = {**bringup.child_environment(root), 'ROS_DOMAIN_ID': str(domain_id),
                    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                    'AMENT_PREFIX_PATH': os.environ.get('AMENT_PREFIX_PATH', sys.prefix)}
        self.bag = (root / 'bag').resolve()
        self.nodes = {}         # role -> the NodeProcess running it now (or last)
        self._started = []      # every NodeProcess, for the clean-up
        self._logs = {}         # role -> its log files, in start order
        (root / 'logs').mkdir(exist_ok=True)

    def command(self, role):
        """The command line bringup.start_graph gives `role` (graph_plan.node_commands)."""
        commands = {command.role: command
                    for command in graph_plan.node_commands(self.files, self.bag, NAMESPACE)}
        return [str(bringup.executable(commands[role].executable)), '--ros-args',
                *commands[role].ros_arguments]

    def start(self, *roles):
        """Start `roles` (all six, recorder first, when none are named)."""
        for role in roles or [role for role, _ in bringup.NODES]:
            logs = self._logs.setdefault(role, [])
            suffix = f'.{len(logs)}' if logs else ''
            logs.append(self.root / 'logs' / f'{role}{suffix}.log')
            node = bringup.NodeProcess(role, self.command(role), self.env, logs[-1],
                                       lambda line: False)
            self.nodes[role] = node
            self._started.append(node)

    def signal(self, role, signum):
        self.nodes[role].process.send_signal(signum)

    def kill(self, role):
        """SIGKILL `role` and reap it."""
        self.signal(role, signal.SIGKILL)
        self.nodes[role].process.wait(timeout=DEADLINE_S)

    def returncode(self, role):
        return self.nodes[role].process.poll()

    def log(self, role):
        """Everything `role` printed so far, over all its starts."""
        return ''.join(path.read_text(encoding='utf-8') for path in self._logs.get(role, [])
                       if path.exists())

    def check_running(self, *roles):
        """AssertionError naming a node of `roles` (default: all) that has exited."""
        for role, node in self.nodes.items():
            if roles and role not in roles:
                continue
            code = node.process.poll()
            assert code is None, (f'{role} exited with code {code}: {node.last_line()}\n'
                                  f'{self.log(role)[-3000:]}')

    def log_tails(self, roles, lines=12):
        """The last `lines` lines of each of `roles`' logs (all roles when empty), for a
        failure's message: what the nodes said when a wait timed out."""
        return ''.join(f'\n--- {role} log, last {lines} lines:\n'
                       + '\n'.join(self.log(role).splitlines()[-lines:])
                       for role in (roles or self.nodes))

    def close(self):
        """SIGKILL every process still running (a stopped one too)."""
        for node in self._started:
            if node.process.poll() is None:
                node.process.kill()
            node.process.wait(timeout=DEADLINE_S)


class Probe:
    """A test node in a private context on the graph's domain."""

    def __init__(self, domain_id, name='fault_probe'):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def record(self, topic, msg_class, qos, with_info=False):
        """A list that receives every message on `topic` (absolute name); with_info: each as
        (message, rclpy's message info dict: 'source_timestamp' = the publisher's system
        clock at publishing, ns, ...)."""
        received = []
        callback = ((lambda msg, info: received.append((msg, info))) if with_info
                    else received.append)
        self.node.create_subscription(msg_class, topic, callback, qos)
        return received

    def spin_until(self, condition, what, graph=None, running=(), timeout_s=DEADLINE_S):
        """Spin until condition() is true; AssertionError after timeout_s, or as soon as a
        node of `running` (in `graph`) has exited."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if graph is not None and running:
                graph.check_running(*running)
            assert time.monotonic() < deadline, (f'timed out after {timeout_s} s: {what}'
                                                 + (graph.log_tails(running) if graph else ''))
            self.executor.spin_once(timeout_sec=0.02)
            for _ in range(CALLBACKS_PER_CHECK - 1):    # keep up with 250 Hz topics
                self.executor.spin_once(timeout_sec=0.0)

    def spin_for_log(self, graph, role, text, running=(), timeout_s=START_DEADLINE_S):
        """Spin until `role`'s log holds `text`."""
        self.spin_until(lambda: text in graph.log(role), f'{role} logs {text!r}', graph,
                        running, timeout_s)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
