"""The layers import one way: vr_uav_msgs_py <- vr_uav_sim <- vr_uav_control.

Core modules import numpy/scipy (and the pure data modules of vr_uav_msgs_py) only: they
import with rclpy blocked. vr_uav_sim imports with vr_uav_control blocked, vr_uav_msgs_py
with both blocked, and a node module loads none of the heavy stacks it does not use.
"""
import pkgutil
import subprocess
import sys

import pytest

import vr_uav_control
import vr_uav_msgs_py
import vr_uav_sim

# Modules that wire cores to ROS (nodes, bring-up and its graph plan, recorder, player, node
# plumbing) or to the wire format (offline runner, bag analysis, markers as messages) are not
# cores.
NOT_CORE = ('_node', 'bringup', 'graph_plan', 'recorder', 'player', 'offline', 'tick_messages',
            'flight_log', 'analyze', 'campaign', 'tune', 'compare', 'demo', 'figures',
            'report', 'markers_ros', 'add_markers', 'render', 'foxglove')
# vr_uav_msgs_py modules that are plain data or plain YAML: cores may read them.
PURE_MSGS = ('vr_uav_msgs_py.errors', 'vr_uav_msgs_py.install', 'vr_uav_msgs_py.params_file',
             'vr_uav_msgs_py.parameters', 'vr_uav_msgs_py.roster')
# The core blocker: ROS, the message packages and vr_uav_msgs_py except its pure data modules.
CORE_BLOCKED = ('rclpy', 'rosidl_runtime_py', 'vr_uav_msgs_py', '_msgs')
CORE_ALLOWED = ('vr_uav_msgs_py', *PURE_MSGS)

BLOCKER = """
import importlib.abc, sys
blocked = tuple(sys.argv[1].split(','))
allowed = tuple(filter(None, sys.argv[2].split(',')))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name in allowed:
            return None
        if any(name == b or name.startswith(b + '.') for b in blocked) or (
                '_msgs' in blocked and name.endswith('_msgs')):
            raise ImportError(f'blocked import of {name}')
sys.meta_path.insert(0, Block())
import importlib
for module in sys.argv[3:]:
    importlib.import_module(module)
print('imported', len(sys.argv) - 3)
"""


def _modules(package, keep=lambda name: True):
    return sorted(f'{package.__name__}.{info.name}' for info in pkgutil.iter_modules(
        package.__path__) if keep(info.name))


def _import_blocked(blocked, modules, allowed=()):
    return subprocess.run([sys.executable, '-c', BLOCKER, ','.join(blocked), ','.join(allowed),
                           *modules], capture_output=True, text=True, check=False)


def core_modules():
    def is_core(name):
        return not any(marker in name for marker in NOT_CORE)
    return _modules(vr_uav_sim, is_core) + _modules(vr_uav_control, is_core)


def test_core_modules_do_not_import_ros():
    modules = core_modules()
    assert 'vr_uav_sim.plant' in modules and 'vr_uav_control.controllers' in modules
    result = _import_blocked(CORE_BLOCKED, modules + list(PURE_MSGS), allowed=CORE_ALLOWED)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f'imported {len(modules) + len(PURE_MSGS)}'


def test_vr_uav_sim_imports_with_vr_uav_control_blocked():
    modules = _modules(vr_uav_sim)
    assert 'vr_uav_sim.plant_node' in modules and 'vr_uav_sim.wind_node' in modules
    result = _import_blocked(('vr_uav_control',), modules)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f'imported {len(modules)}'


def test_vr_uav_msgs_py_imports_with_both_higher_layers_blocked():
    modules = _modules(vr_uav_msgs_py)
    assert 'vr_uav_msgs_py.recorder_node' in modules and 'vr_uav_msgs_py.ros_node' in modules
    result = _import_blocked(('vr_uav_control', 'vr_uav_sim'), modules)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f'imported {len(modules)}'


@pytest.mark.parametrize('blocked, allowed, module, refused', [
    # conversions builds ROS messages and topics' QoS profiles: it imports rclpy.
    (('rclpy',), (), 'vr_uav_msgs_py.conversions', 'rclpy'),
    # lockstep runs the truth cores (vr_uav_sim.builders; the allocator it imports first
    # already needs vr_uav_sim.actuators).
    (('vr_uav_sim',), (), 'vr_uav_control.lockstep', 'vr_uav_sim'),
    # offline is in an allowed package but reads and writes bags: a non-pure vr_uav_msgs_py
    # submodule (flight_log's vr_uav_msgs_py.cdr today).
    (CORE_BLOCKED, CORE_ALLOWED, 'vr_uav_control.offline', 'vr_uav_msgs_py.'),
])
def test_the_blocker_does_block(blocked, allowed, module, refused):
    """A module that imports a blocked layer fails to import: the blocker is not vacuous."""
    result = _import_blocked(blocked, [module], allowed)
    assert result.returncode != 0, result.stdout
    assert f'blocked import of {refused}' in result.stderr, result.stderr


HEAVY = ('mcap', 'scipy.optimize', 'matplotlib', 'vr_uav_control.offline', 'vr_uav_msgs_py.bag')
LOADED = """
import importlib, sys
importlib.import_module(sys.argv[1])
print(' '.join(name for name in sys.argv[2:] if name in sys.modules))
"""


@pytest.mark.parametrize('module, allowed', [
    ('vr_uav_sim.wind_node', ()),
    ('vr_uav_sim.plant_node', ()),
    # The allocator core solves its constrained QP with scipy.optimize.
    ('vr_uav_control.allocator_node', ('scipy.optimize',)),
    ('vr_uav_control.arcfc_node', ('scipy.optimize',)),
    ('vr_uav_control.setpoint_node', ('scipy.optimize',)),
    ('vr_uav_msgs_py.recorder_node', ('mcap', 'vr_uav_msgs_py.bag')),
])
def test_node_modules_load_only_the_stacks_they_use(module, allowed):
    result = subprocess.run([sys.executable, '-c', LOADED, module, *HEAVY], capture_output=True,
                            text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert set(result.stdout.split()) == set(allowed)
