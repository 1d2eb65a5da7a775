"""The bring-up names who interrupted it (issue 24: a clean run under test ended "interrupted;
the graph was stopped", exit 130, and nothing said where the signal came from).

bringup.SignalWatch blocks SIGINT and SIGTERM in every thread and takes them with
sigwaitinfo, so the sender's pid and command line are known; the main thread still gets a
KeyboardInterrupt wherever it is; a child started through NodeProcess's guard takes its stop
signals itself. No DDS: the "graph" here is one `sleep`.
"""
import os
from pathlib import Path
import signal
import subprocess
import sys

from conftest import SOURCE_ROOT
import pytest

from vr_uav_control.bringup import COMMAND_CHARS

# A bring-up-like process: the watch, one child started as NodeProcess starts a node, then a
# wait that only a signal ends; prints the child's blocked-signal mask and what the watch saw.
WATCHED = """
import signal, subprocess, sys, time
from vr_uav_control import bringup
signal.signal(signal.SIGINT, signal.default_int_handler)
signal.signal(signal.SIGTERM, bringup._interrupt)
watch = bringup.SignalWatch().start()
with bringup._children_take_stop_signals():
    child = subprocess.Popen(['sleep', '600'])
blocked = [line for line in open(f'/proc/{child.pid}/status') if line.startswith('SigBlk')]
try:   # before the line the test waits for: its signal may land while print returns
    print('child', child.pid, int(blocked[0].split()[1], 16), flush=True)
    while True:
        time.sleep(0.05)
except KeyboardInterrupt:
    print('interrupted by', watch.sender, flush=True)
finally:
    child.kill()
    child.wait()
"""
# A process that is not the bring-up's parent: it signals the pid it is given.
STRAY = ('import os, signal, sys, time; os.kill(int(sys.argv[1]), getattr(signal, sys.argv[2]));'
         ' time.sleep(60)')
SIGNAL_BITS = (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1))


def start_watched():
    process = subprocess.Popen([sys.executable, '-c', WATCHED], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True,
                               env={**os.environ, 'PYTHONPATH': str(SOURCE_ROOT)})
    words = process.stdout.readline().split()     # waits for the watch to be up
    assert words[:1] == ['child'], process.communicate()
    return process, int(words[2])


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_from_the_parent_is_named_with_its_pid(signum):
    process, child_mask = start_watched()
    assert child_mask & SIGNAL_BITS == 0      # the child takes SIGINT and SIGTERM itself
    process.send_signal(signum)
    output, errors = process.communicate(timeout=60)
    assert process.returncode == 0, errors
    command = Path('/proc/self/cmdline').read_bytes().replace(b'\0', b' ').decode().strip()
    assert output.strip() == (f'interrupted by {signum.name} from pid {os.getpid()} (its '
                              f'parent, {command[:COMMAND_CHARS]})')


def test_a_stray_signal_from_another_process_is_named_with_its_command_line():
    """The old failure mode: a SIGTERM from a process that has nothing to do with the run
    (a stale pid, a broad pkill); the bring-up said only 'interrupted'."""
    process, _ = start_watched()
    # A long last argument: the sentence cuts the command line at COMMAND_CHARS wherever the
    # interpreter lives (CI's clone sits deeper than a developer's; the cut once hid the end).
    padding = 'stray-marker-' + 'x' * COMMAND_CHARS
    stray = subprocess.Popen([sys.executable, '-c', STRAY, str(process.pid), 'SIGTERM', padding])
    try:
        output, errors = process.communicate(timeout=60)
    finally:
        stray.kill()
        stray.wait()
    assert process.returncode == 0, errors
    command = f'{sys.executable} -c {STRAY} {process.pid} SIGTERM {padding}'
    assert output.strip() == (f'interrupted by SIGTERM from pid {stray.pid} '
                              f'({command[:COMMAND_CHARS]})')


def test_sender_words_of_a_terminal_and_of_a_gone_process():
    from vr_uav_control.bringup import SI_KERNEL, sender_words

    class Info:
        si_signo = signal.SIGINT
        si_code = SI_KERNEL
        si_pid = 0

    assert sender_words(Info) == "SIGINT from the kernel (a terminal's Ctrl-C)"
    gone = subprocess.Popen(['true'])
    gone.wait()     # reaped: its /proc entry is gone
    Info.si_code, Info.si_pid, Info.si_signo = 0, gone.pid, signal.SIGTERM
    assert sender_words(Info) == f'SIGTERM from pid {gone.pid} (exited since)'


def test_a_stop_signal_while_the_graph_is_stopped_still_stops_every_node():
    """A SIGINT that comes while stop_graph stops the nodes (a test's, once, after the plant
    had finished) is raised only after every node is stopped: each node runs in a session of
    its own, and one left running (the recorder, stopped last) would run on forever."""
    from vr_uav_control.bringup import stop_graph

    class Node:
        def __init__(self, role, interrupts):
            self.role, self.interrupts, self.stops = role, interrupts, 0

        def stop(self):
            self.stops += 1
            if self.interrupts:
                self.interrupts -= 1
                raise KeyboardInterrupt
            return 0, signal.SIGINT

    graph = {role: Node(role, 1 if role == 'controller' else 0)
             for role in ('recorder', 'visualizer', 'plant', 'wind', 'setpoint', 'controller',
                          'allocator')}
    with pytest.raises(KeyboardInterrupt):
        stop_graph(graph)
    assert {role: node.stops for role, node in graph.items()} == {
        role: 2 if role == 'controller' else 1 for role in graph}
