"""Test environment: the ament index of this prefix and DDS discovery kept on this host;
the `domain` and `probe` fixtures of the single-node tests."""
import itertools
import os
from pathlib import Path
import sys
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from vr_uav_msgs_py.params_file import config_dir, node_parameters, read_params_files

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))

_DOMAINS = itertools.count(1)
# What a process that ended badly prints: a FATAL log line, a Python traceback, a C++
# std::terminate.
BAD_MARKS = ('FATAL', 'Traceback', 'terminate called')
# The source tree: node processes started by the recorder tests import from it.
SOURCE_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def domain(monkeypatch):
    """A ROS domain of this test alone, discovery kept on this host (children inherit it)."""
    domain_id = (os.getpid() + 7 * next(_DOMAINS)) % 100 or 99
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain_id


@pytest.fixture
def probe(domain):
    """(node, executor) in a private context on the test's domain."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('test_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()


@pytest.fixture
def child_env(monkeypatch):
    """Environment of this test's processes, set here too: a fresh domain id, this host only."""
    domain_id = (os.getpid() + next(_DOMAINS)) % 100 + 1
    env = {'ROS_DOMAIN_ID': str(domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'AMENT_PREFIX_PATH': sys.prefix}
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    # Children run the same vr_uav_sim as this process, whatever their working directory.
    python_path = os.pathsep.join(filter(None, [str(SOURCE_ROOT), os.environ.get('PYTHONPATH')]))
    return {**os.environ, 'PYTHONPATH': python_path}


@pytest.fixture
def context(child_env):
    """A private rclpy Context on the test's domain, without signal handlers."""
    context = Context()
    rclpy.init(context=context, domain_id=int(child_env['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    yield context
    rclpy.try_shutdown(context=context)


def wait_until(condition, what, timeout_s, poll_s=0.02):
    """Poll `condition()` until true; fail naming `what` after timeout_s (s)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f'{what} did not happen within {timeout_s} s')
        time.sleep(poll_s)


def base_parameters(role, namespace='/vr_uav'):
    """{dotted name: value} that node `role` in `namespace` reads from the base config
    (config/vr_uav.yaml) alone."""
    return node_parameters(read_params_files([config_dir() / 'vr_uav.yaml']), role, namespace)


def bad_lines(text, marks=BAD_MARKS):
    """The lines of `text` (a process's output) holding any of `marks`."""
    return [line for line in text.splitlines() if any(mark in line for mark in marks)]


def thread_nice_values(pid):
    """{thread id: nice value} of a process, from /proc/<pid>/task/<tid>/stat (field 19)."""
    values = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        fields = (task / 'stat').read_text(encoding='ascii').rsplit(')', 1)[1].split()
        values[int(task.name)] = int(fields[16])
    return values


@pytest.fixture(scope='module')
def short_params(tmp_path_factory):
    """A params file shortening any scenario to 2 s (campaign tests)."""
    path = tmp_path_factory.mktemp('params') / 'short.yaml'
    path.write_text('/**:\n  ros__parameters:\n    duration_s: 2.0\n', encoding='utf-8')
    return path


RESEND_S = 2.0   # a service request unanswered this long is sent again, s


def answered(executor, send, timeout_s):
    """The result of the first of the futures `send()` returns that completes: a request sent
    before the server's request reader has matched the client is lost (services are
    volatile; a full suite saw it), so it is sent again every RESEND_S (requests here are
    idempotent); AssertionError after timeout_s."""
    deadline = time.monotonic() + timeout_s
    futures = []
    while not any(future.done() for future in futures):
        assert time.monotonic() < deadline, f'no answer within {timeout_s} s'
        futures.append(send())
        executor.spin_until_future_complete(futures[-1], timeout_sec=RESEND_S)
    return next(future for future in futures if future.done()).result()


def ask_parameters(executor, client, names, timeout_s):
    """The GetParameters response of `client` (an AsyncParameterClient whose services are
    up) for `names` (see `answered`)."""
    return answered(executor, lambda: client.get_parameters(names), timeout_s)
