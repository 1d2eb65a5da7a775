"""Core modules import numpy/scipy only: importing them with rclpy blocked must work."""
import pkgutil
import subprocess
import sys

import vr_uav_control
import vr_uav_sim

# Modules that wire cores to ROS (nodes, bring-up, recorder, player) or to the wire format
# (offline runner, bag analysis) are not cores.
NOT_CORE = ('_node', 'bringup', 'recorder', 'player', 'offline', 'tick_messages', 'flight_log',
            'analyze', 'campaign', 'demo', 'node_common', 'figures', 'report')


def core_modules():
    names = []
    for package in (vr_uav_sim, vr_uav_control):
        for info in pkgutil.iter_modules(package.__path__):
            if not any(marker in info.name for marker in NOT_CORE):
                names.append(f'{package.__name__}.{info.name}')
    return sorted(names)


BLOCKER = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        root = name.split('.')[0]
        if root in ('rclpy', 'rosidl_runtime_py', 'vr_uav_msgs_py') or name.endswith('_msgs'):
            raise ImportError(f'core module imported ROS package {name}')
sys.meta_path.insert(0, Block())
import importlib
for module in sys.argv[1:]:
    importlib.import_module(module)
print('imported', len(sys.argv) - 1)
"""


def test_core_modules_do_not_import_ros():
    modules = core_modules()
    assert 'vr_uav_sim.plant' in modules and 'vr_uav_control.controllers' in modules
    result = subprocess.run([sys.executable, '-c', BLOCKER, *modules], capture_output=True,
                            text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f'imported {len(modules)}'


def test_the_blocker_does_block():
    result = subprocess.run([sys.executable, '-c', BLOCKER, 'vr_uav_msgs_py.conversions'],
                            capture_output=True, text=True, check=False)
    assert result.returncode != 0
    assert 'core module imported ROS package' in result.stderr
