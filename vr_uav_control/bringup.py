"""`vr_uav_bringup`: a scenario through the six-process node graph, recorded to OUT/bag, with
OUT/metrics.json computed from that bag by the offline runner's code.

    vr_uav_bringup --scenario paper_6_3 --controller smc --out out/graph_smc

1. Parameters resolve as in `vr_uav_offline`. What runs, the checks before anything starts
   and the parameter files are graph_plan's, which launch/sim.launch.py uses too: OUT/params/
   receives copies of the base, scenario and extra files, then overrides.yaml (the options,
   plus every node's `mode` and `wait_for_recorder: true`), numbered in the order every node
   reads them.
2. Every node runs as its own process, recorder first: `<prefix>/lib/vr_uav_control/<exe>
   --ros-args --params-file ... -r __ns:=/vr_uav` (the recorder also gets `bag_path`), with
   ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set, the caller's ROS_DOMAIN_ID and
   AMENT_PREFIX_PATH defaulting to this prefix. Output goes to OUT/logs/<node>.log; the
   plant's progress lines (sim time, real-time factor) are echoed on stderr.
3. The plant ends the run. Then the producers get SIGINT, then the recorder (which drains
   and closes the bag); a process still alive after its grace period gets SIGTERM, then
   SIGKILL, and the bring-up says so. metrics.json is of the graph's own messages: foreign or
   malformed ones in the bag (flight_log) are left out, counted in `skipped_messages`, and
   named in one sentence on stderr.
4. A node that exits early or with an error ends the run: one sentence naming it and its
   last output line, exit code 1.
"""
from collections import deque
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from vr_uav_control.errors import ControlError

# parameter_files: re-exported, the graph tests write their runs' files with it.
from vr_uav_control.graph_plan import graph_parser, parameter_files, prepare  # noqa: F401
from vr_uav_control.offline import write_metrics
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.install import default_ament_prefix_path, package_prefix
from vr_uav_msgs_py.roster import PACKAGE, PRODUCERS, ROLES

# (role, executable) in start order (roster.ROLES); the producers stop before the recorder.
NODES = tuple((role.name, role.executable) for role in ROLES)
STOP_GRACE_S = {'recorder': 10.0}   # SIGINT -> exit, s; others STOP_GRACE_DEFAULT_S
STOP_GRACE_DEFAULT_S = 5.0
ESCALATION_GRACE_S = 3.0            # SIGTERM -> exit, s
POLL_S = 0.05
SUMMARY_KEYS = ('scenario', 'controller', 'vehicle', 'rms_position_error_m',
                'rms_attitude_error_deg', 'max_horizontal_drift_m')


class BringupError(ControlError):
    """The graph failed: one sentence naming the node and what it last said."""


def child_environment(out_dir):
    """The caller's environment (AMENT_PREFIX_PATH already defaulted by main) with the DDS
    and logging defaults of the graph."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_LOG_DIR', str(out_dir / 'logs' / 'ros'))
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


def executable(name):
    """<prefix>/lib/vr_uav_control/<name>, found through the ament index as `ros2 run` does
    (install.package_prefix: then this install's own prefix). An install without it is an
    environment problem, not a failed graph: MsgsError (exit 2)."""
    path = package_prefix(PACKAGE) / 'lib' / PACKAGE / name
    if not os.access(path, os.X_OK):
        raise MsgsError(f'executable {path} is missing; reinstall the package')
    return path


class NodeProcess:
    """One node's process, its output copied to a log file by a reader thread."""

    def __init__(self, role, command, env, log_path, echo):
        self.role = role
        self.lines = deque(maxlen=20)
        self.process = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL,
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        text=True, start_new_session=True)
        self._reader = threading.Thread(target=self._copy, args=(log_path, echo), daemon=True)
        self._reader.start()

    def _copy(self, log_path, echo):
        with open(log_path, 'w', encoding='utf-8') as log:
            for line in self.process.stdout:
                log.write(line)
                log.flush()
                self.lines.append(line.rstrip())
                if echo(line):
                    print(f'vr_uav_bringup: {self.role}: {line.rstrip()}', file=sys.stderr)

    def last_line(self):
        self._reader.join(timeout=1.0)
        return self.lines[-1] if self.lines else '(no output)'

    def stop(self):
        """SIGINT, then SIGTERM, then SIGKILL; returns (exit code, signal that ended it)."""
        grace = STOP_GRACE_S.get(self.role, STOP_GRACE_DEFAULT_S)
        for signum, wait_s in ((signal.SIGINT, grace), (signal.SIGTERM, ESCALATION_GRACE_S),
                               (signal.SIGKILL, None)):
            if self.process.poll() is not None:
                return self.process.returncode, None
            self.process.send_signal(signum)
            try:
                return self.process.wait(timeout=wait_s), signum
            except subprocess.TimeoutExpired:
                print(f'vr_uav_bringup: {self.role} did not stop within {wait_s} s of '
                      f'{signum.name}', file=sys.stderr)
        return self.process.returncode, signal.SIGKILL


def start_graph(out_dir, commands, env):
    """Start every node of graph_plan's NodeCommands (recorder first); returns
    {role: NodeProcess}."""
    logs = out_dir / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    graph = {}
    for command in commands:
        graph[command.role] = NodeProcess(
            command.role, [str(executable(command.executable)), '--ros-args',
                           *command.ros_arguments],
            env, logs / f'{command.role}.log', _echo_filter(command.role))
    return graph


def _echo_filter(role):
    if role != 'plant':
        return lambda line: False
    return lambda line: 'progress:' in line or 'finished:' in line


def wait_for_plant(graph):
    """Until the plant exits; BringupError if it fails or another node exits first."""
    while True:
        for role, node in graph.items():
            code = node.process.poll()
            if code is None:
                continue
            if role == 'plant' and code == 0:
                return
            when = '' if role == 'plant' else ' before the plant finished'
            raise BringupError(f'{role} exited with code {code}{when}: {node.last_line()}')
        time.sleep(POLL_S)


def stop_graph(graph):
    """The plant (if a failure or an interrupt left it running), the producers, then the
    recorder; returns the sentences of nodes that failed."""
    failures = []
    for roles in (('plant',), PRODUCERS, ('recorder',)):
        for role in roles:
            node = graph[role]
            code, signum = node.stop()
            if signum not in (None, signal.SIGINT):
                failures.append(f'{role} had to be stopped with {signum.name}')
            elif code != 0:
                failures.append(f'{role} exited with code {code}: {node.last_line()}')
    return failures


def run(args):
    """The whole bring-up; returns the metrics. Raises BringupError, ControlError, MsgsError."""
    out_dir = Path(args.out)
    if (out_dir / 'bag').exists():     # graph_plan.check_run says it too; exit code 1 here
        raise BringupError(f'{out_dir / "bag"} already exists; refusing to overwrite a bag')
    for _, name in NODES:       # the install is complete before anything is written
        executable(name)
    commands = prepare(args, out_dir / 'bag', out_dir / 'params')
    graph = start_graph(out_dir, commands, child_environment(out_dir))
    try:
        wait_for_plant(graph)
    except BaseException:
        stop_graph(graph)
        raise
    failures = stop_graph(graph)
    if failures:
        raise BringupError('; '.join(failures))
    metrics = write_metrics(out_dir)
    skipped = skipped_sentence(metrics)
    if skipped:
        print(f'vr_uav_bringup: {skipped}', file=sys.stderr)
    return metrics


def skipped_sentence(metrics):
    """One sentence naming the messages metrics.json left out (its `skipped_messages`: a
    foreign writer's, malformed ones, and e.g. realtime mode's hover-hold repeats of the last
    stamp), or '' when there were none."""
    skipped = metrics.get('skipped_messages') or {}
    if not skipped:
        return ''
    per_topic = [f'{topic} ' + ', '.join(f'{reasons[reason]} {reason}'
                                         for reason in sorted(reasons))
                 for topic, reasons in sorted(skipped.items())]
    return ('metrics.json leaves out messages of the bag that are not one per tick in stamp '
            "order (a foreign writer's, malformed ones, repeated or stale stamps): "
            + '; '.join(per_topic))


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None):
    args = graph_parser('vr_uav_bringup', __doc__.split('\n')[0]).parse_args(argv)
    # Explicitly: a shell starts a background job with SIGINT ignored, and Python then keeps
    # it ignored; the bring-up must still stop its graph on SIGINT.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        default_ament_prefix_path()     # the nodes' ament index: this install's prefix
        metrics = run(args)
    except BringupError as error:   # before its base class: a failed graph is exit 1
        print(f'vr_uav_bringup: {error}', file=sys.stderr)
        return 1
    except (ControlError, MsgsError, ValueError) as error:
        print(f'vr_uav_bringup: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('vr_uav_bringup: interrupted; the graph was stopped', file=sys.stderr)
        return 130
    print(json.dumps({key: metrics[key] for key in SUMMARY_KEYS}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
