"""rclpy_private against the installed rclpy: the release line is TESTED_RCLPY's, and each
function still reaches what it names (command-line overrides, the TimeSource's /clock
subscription, the EventsExecutor, a wait set and a raw take), so an rclpy that moves them
fails here, not in a node."""
from contextlib import contextmanager
import importlib.metadata
import time

from conftest import wait_until as shared_wait_until
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from std_msgs.msg import String

from vr_uav_msgs_py import rclpy_private

NS_PER_S = 1_000_000_000
DEADLINE_S = 10.0   # upper bound of every wait below (discovery on a loaded host), s
POLL_S = 0.01
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


@contextmanager
def private_node(domain, name, args=None, **node_options):
    """A node in a private Context on the test's domain (no signal handlers), torn down."""
    context = Context()
    rclpy.init(args=args, context=context, domain_id=domain,
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context, **node_options)
    try:
        yield node
    finally:
        node.destroy_node()
        context.try_shutdown()


def wait_until(condition, what):
    """Poll `condition()` until true; fail naming `what` after DEADLINE_S."""
    shared_wait_until(condition, what, DEADLINE_S, POLL_S)


def graph_subscribes_clock(node):
    found = node.get_subscriber_names_and_types_by_node(node.get_name(), node.get_namespace())
    return any(topic == '/clock' for topic, _ in found)


def test_the_installed_rclpy_is_the_tested_release_line():
    version = importlib.metadata.version('ros-jazzy-rclpy')
    assert version.startswith(rclpy_private.TESTED_RCLPY + '.'), version


def test_parameter_overrides_hold_the_command_line_parameters(domain):
    args = ['--ros-args', '-p', 'some_name:=1.5']
    with private_node(domain, 'overrides_probe', args=args) as node:
        overrides = rclpy_private.parameter_overrides(node)
        assert 'some_name' in overrides
        assert overrides['some_name'].value == 1.5
        assert not node.has_parameter('some_name')      # given, never declared


def test_drop_time_source_subscription_destroys_the_typed_clock_subscription(domain):
    use_sim_time = [Parameter('use_sim_time', value=True)]
    with private_node(domain, 'clock_probe', parameter_overrides=use_sim_time) as node:
        source = node._time_source
        assert source._clock_sub is not None
        assert [sub.topic_name for sub in node.subscriptions] == ['/clock']
        wait_until(lambda: graph_subscribes_clock(node), 'the /clock subscription in the graph')
        rclpy_private.drop_time_source_subscription(node)
        assert source._clock_sub is None
        assert [sub.topic_name for sub in node.subscriptions] == []
        wait_until(lambda: not graph_subscribes_clock(node), '/clock leaving the graph')
        rclpy_private.drop_time_source_subscription(node)   # again: nothing left to drop
        assert source._clock_sub is None


def test_events_executor_runs_callbacks_on_the_given_context(domain):
    with private_node(domain, 'executor_probe') as node:
        executor = rclpy_private.events_executor(node.context)
        assert type(executor).__name__ == 'EventsExecutor'
        fired = Future()
        timer = node.create_timer(0.01, lambda: fired.set_result(True))
        try:
            executor.add_node(node)
            executor.spin_until_future_complete(fired, timeout_sec=DEADLINE_S)
        finally:
            timer.cancel()
            executor.shutdown()
        assert fired.result() is True


def test_wait_set_and_take_raw_give_the_published_bytes_and_their_info(domain):
    with private_node(domain, 'raw_probe') as node:
        subscription = node.create_subscription(String, 'raw_probe_topic', lambda *_: None,
                                                QOS, raw=True)
        publisher = node.create_publisher(String, 'raw_probe_topic', QOS)
        wait_until(lambda: publisher.get_subscription_count() >= 1, 'the publisher match')
        publisher.publish(String(data='probe 1'))
        with subscription.handle:
            wait_set = rclpy_private.wait_set(1, node.context)
            deadline = time.monotonic() + DEADLINE_S
            while True:
                wait_set.clear_entities()
                wait_set.add_subscription(subscription.handle)
                wait_set.wait(int(0.1 * NS_PER_S))
                if subscription.handle.pointer in wait_set.get_ready_entities('subscription'):
                    break
                assert time.monotonic() < deadline, 'the message never made the wait set ready'
            taken = rclpy_private.take_raw(subscription)
            assert taken is not None
            data, info = taken
            assert isinstance(data, bytes)
            assert deserialize_message(data, String) == String(data='probe 1')
            assert info['publication_sequence_number'] == 1
            assert info['source_timestamp'] > 0
            assert rclpy_private.take_raw(subscription) is None
