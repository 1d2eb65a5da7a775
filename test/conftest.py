"""Test environment: the ament index of this prefix and DDS discovery kept on this host;
the `domain` and `probe` fixtures of the single-node tests."""
import itertools
import os
import sys

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))

_DOMAINS = itertools.count(1)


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
