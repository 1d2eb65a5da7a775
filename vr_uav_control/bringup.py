"""`vr_uav_bringup`: a scenario through the node graph (six lockstep roles and the
visualizer), recorded to OUT/bag, with OUT/metrics.json computed from that bag by the offline
runner's code.

    vr_uav_bringup --scenario paper_6_3 --controller smc --out out/graph_smc

The visualizer (3D markers on `markers`, recorded) runs beside the six unless `--no-viz`;
`--foxglove [PORT]` adds foxglove_node (a Foxglove WebSocket server on 127.0.0.1:PORT, 8765).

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
5. SIGINT or SIGTERM stops the graph (exit 130) and the bring-up names the sender: the two
   signals are blocked in every thread and taken by one thread (`SignalWatch`, sigwaitinfo),
   which knows the sending pid and reads its command line, then raises them in the main
   thread as before; a stray signal (issue 24: a clean test run ended "interrupted") says
   where it came from. A signal that comes while the graph is being stopped (after the plant
   finished, or after a first signal) lets the stop finish: every node is stopped.
"""
import _thread
from collections import deque
from contextlib import contextmanager
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

# Light imports only: main() blocks SIGINT and SIGTERM (SignalWatch) before graph_plan and
# offline load numpy, whose threads inherit the mask then; a thread made before it (OpenBLAS')
# would take a stop signal without its sender.
from vr_uav_control.errors import ControlError
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.install import default_ament_prefix_path, package_prefix
from vr_uav_msgs_py.roster import FOXGLOVE, PACKAGE, PRODUCERS, ROLES, VISUALIZER

# graph_plan's, re-exported (the graph tests write their runs' files with parameter_files).
_FROM_GRAPH_PLAN = ('graph_parser', 'parameter_files', 'prepare')
# (role, executable) in start order (roster.ROLES); the producers stop before the recorder.
NODES = tuple((role.name, role.executable) for role in ROLES)
STOP_GRACE_S = {'recorder': 10.0}   # SIGINT -> exit, s; others STOP_GRACE_DEFAULT_S
STOP_GRACE_DEFAULT_S = 5.0
ESCALATION_GRACE_S = 3.0            # SIGTERM -> exit, s
POLL_S = 0.05
SUMMARY_KEYS = ('scenario', 'controller', 'vehicle', 'rms_position_error_m',
                'rms_attitude_error_deg', 'max_horizontal_drift_m')


def __getattr__(name):
    """graph_plan's graph_parser, parameter_files and prepare, imported on first use."""
    if name in _FROM_GRAPH_PLAN:
        from vr_uav_control import graph_plan
        return getattr(graph_plan, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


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


STOP_SIGNALS = frozenset((signal.SIGINT, signal.SIGTERM))
SI_KERNEL = 0x80                    # siginfo si_code of a signal the kernel sent (a tty's ^C)


class SignalWatch:
    """SIGINT and SIGTERM, with their sender: blocked in every thread (start() runs before
    any other thread exists, and threads inherit the mask), taken by one thread with
    sigwaitinfo, which records who sent it (`sender`) and raises it in the main thread
    (_thread.interrupt_main: the Python handler runs there, KeyboardInterrupt wherever the
    main thread is, exactly as an unblocked signal would)."""

    def __init__(self):
        self.sender = None     # words naming the first signal and its sender; None before

    def start(self):
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        threading.Thread(target=self._watch, name='signal watch', daemon=True).start()
        return self

    def _watch(self):
        while True:
            info = signal.sigwaitinfo(STOP_SIGNALS)
            if self.sender is None:
                self.sender = sender_words(info)
            _thread.interrupt_main(info.si_signo)


COMMAND_CHARS = 160   # a sender's command line is cut to this many characters in the sentence


def sender_words(info):
    """'SIGTERM from pid 123 (pkill -f vr_uav_bringup)' of a siginfo (signal.sigwaitinfo)."""
    name = signal.Signals(info.si_signo).name
    if info.si_code == SI_KERNEL:
        return f"{name} from the kernel (a terminal's Ctrl-C)"
    try:
        words = Path(f'/proc/{info.si_pid}/cmdline').read_bytes().replace(b'\0', b' ')
        command = words.decode(errors='replace').strip()[:COMMAND_CHARS] or 'no command line'
    except OSError:
        command = 'exited since'
    parent = 'its parent, ' if info.si_pid == os.getppid() else ''
    return f'{name} from pid {info.si_pid} ({parent}{command})'


@contextmanager
def _children_take_stop_signals():
    """A child started here gets this thread's signal mask: with SIGINT and SIGTERM
    unblocked, if a SignalWatch blocked them (a node must take its stop signals)."""
    blocked = STOP_SIGNALS & signal.pthread_sigmask(signal.SIG_BLOCK, ())
    if blocked:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, blocked)
    try:
        yield
    finally:
        if blocked:
            signal.pthread_sigmask(signal.SIG_BLOCK, blocked)


class NodeProcess:
    """One node's process, its output copied to a log file by a reader thread."""

    def __init__(self, role, command, env, log_path, echo):
        self.role = role
        self.lines = deque(maxlen=20)
        with _children_take_stop_signals():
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
    recorder; returns the sentences of nodes that failed.

    A stop signal (KeyboardInterrupt) that comes while the graph is being stopped does not cut
    the stop short: the node being stopped is stopped again (its second SIGINT: the recorder
    then ends its drain) and every later one still is; the interrupt is raised after. Each
    node runs in a session of its own, so one left running would run on forever (a test's
    SIGINT during the stop once left a recorder recording for an hour).
    """
    failures, interrupted = [], None
    for roles in (('plant',), PRODUCERS, (VISUALIZER.name, FOXGLOVE.name), ('recorder',)):
        for role in (role for role in roles if role in graph):
            node = graph[role]
            while True:
                try:
                    code, signum = node.stop()
                    break
                except KeyboardInterrupt as interrupt:
                    interrupted = interrupt
            if signum not in (None, signal.SIGINT):
                failures.append(f'{role} had to be stopped with {signum.name}')
            elif code != 0:
                failures.append(f'{role} exited with code {code}: {node.last_line()}')
    if interrupted is not None:
        raise interrupted
    return failures


def run(args):
    """The whole bring-up; returns the metrics. Raises BringupError, ControlError, MsgsError."""
    out_dir = Path(args.out)
    if (out_dir / 'bag').exists():     # graph_plan.check_run says it too; exit code 1 here
        raise BringupError(f'{out_dir / "bag"} already exists; refusing to overwrite a bag')
    for _, name in NODES:       # the install is complete before anything is written
        executable(name)
    from vr_uav_control.graph_plan import prepare
    from vr_uav_control.offline import write_metrics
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
    """The bring-up's process (it keeps SIGINT and SIGTERM blocked for the watch: run it in
    a process of its own, as the console script and the tests do)."""
    # Explicitly: a shell starts a background job with SIGINT ignored, and Python then keeps
    # it ignored; the bring-up must still stop its graph on SIGINT.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    watch = SignalWatch().start()   # before numpy's threads (graph_plan imports it)
    from vr_uav_control.graph_plan import graph_parser
    args = graph_parser('vr_uav_bringup', __doc__.split('\n')[0]).parse_args(argv)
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
        by = f' by {watch.sender}' if watch.sender else ''
        print(f'vr_uav_bringup: interrupted{by}; the graph was stopped', file=sys.stderr)
        return 130
    print(json.dumps({key: metrics[key] for key in SUMMARY_KEYS}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
