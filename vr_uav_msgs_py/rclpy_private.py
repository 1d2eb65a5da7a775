"""The one place that touches rclpy's private or experimental API (rclpy 7.1, ROS 2 Jazzy).

Each function names what it reaches and why no public API serves; test_rclpy_private checks
every one against the installed rclpy, so an rclpy that moves them fails there, not in a
node. TESTED_RCLPY is the release line it was written and tested against.
"""
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

TESTED_RCLPY = '7.1'


# The C extension's error type: rclpy.init raises it for ROS arguments rcl cannot parse
# (e.g. a malformed `-p` rule); rclpy exports it under no public name.
RCLError = _rclpy.RCLError


def parameter_overrides(node):
    """{name: Parameter} the command line and params files gave `node` (declared or not).

    rclpy keeps them in Node._parameter_overrides and has no public getter; the unknown-
    parameter check needs the names nobody declared.
    """
    return node._parameter_overrides


def drop_time_source_subscription(node):
    """Destroy the typed /clock subscription of the node's TimeSource (use_sim_time).

    rclpy has no public getter for Node._time_source or TimeSource._clock_sub; the node then
    takes /clock raw and sets the same ROS time override (RoleNode.follow_sim_clock).
    """
    source = node._time_source
    if source._clock_sub is not None:
        node.destroy_subscription(source._clock_sub)
        source._clock_sub = None


def events_executor(context):
    """rclpy's EventsExecutor (rclpy.experimental in Jazzy) on `context`."""
    return EventsExecutor(context=context)


def wait_set(subscription_count, context):
    """An rcl wait set for `subscription_count` subscriptions (rclpy's C extension): the
    recorder takes queued messages itself instead of through an executor callback."""
    return _rclpy.WaitSet(subscription_count, 0, 0, 0, 0, 0, context.handle)


def take_raw(subscription):
    """(CDR bytes, message info dict) of the next queued message of a raw subscription, or
    None; the info has 'source_timestamp' and 'publication_sequence_number'."""
    return subscription.handle.take_message(subscription.msg_type, True)
