"""The vr_uav graph for ROS installs: the six nodes `vr_uav_bringup` starts, with the same
parameter files (base config, scenario, then the launch arguments as overrides), under the
namespace /vr_uav.

    ros2 launch vr_uav_control sim.launch.py scenario:=paper_6_3 controller:=smc bag:=run1

Empty arguments keep the scenario's value. The plant ends the run; when it (or any node)
exits, the launch shuts the others down with SIGINT, and the recorder closes the bag.
Unlike the bring-up, metrics.json is not computed here.
"""
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.launch_description import LaunchDescription
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from vr_uav_msgs_py.roster import PACKAGE, ROLES

NAMESPACE = 'vr_uav'
ARGUMENTS = (
    ('scenario', 'paper_6_3', 'scenario name in config/scenarios/ or a path to a YAML file'),
    ('controller', '', "arcfc, cfc or smc; empty: the scenario's"),
    ('vehicle', '', "vr_uav or quav; empty: the scenario's"),
    ('wind_scale', '', "multiplies the disturbance; empty: the scenario's"),
    ('seed', '', "root seed of every random draw; empty: the scenario's"),
    ('bag', 'vr_uav_bag', 'folder of the recorded bag (must not exist yet)'),
)


def _argument(context, name):
    return LaunchConfiguration(name).perform(context)


def parameter_files(scenario):
    """[base config, scenario file] from the installed share directory."""
    config = Path(get_package_share_directory(PACKAGE)) / 'config'
    path = Path(scenario)
    if path.suffix not in ('.yaml', '.yml'):
        path = config / 'scenarios' / f'{scenario}.yaml'
    return [str(config / 'vr_uav.yaml'), str(path)]


def overrides(context):
    """{role or '*': {parameter: value}}: the non-empty arguments, as vr_uav_bringup maps its
    options, plus the run settings of every node."""
    table = {'*': {'wait_for_recorder': True, 'mode': 'lockstep'}, 'controller': {}, 'wind': {},
             'recorder': {'bag_path': str(Path(_argument(context, 'bag')).resolve())}}
    for name, role, parameter, kind in (('controller', 'controller', 'controller', str),
                                        ('vehicle', '*', 'vehicle_kind', str),
                                        ('wind_scale', 'wind', 'wind_scale', float),
                                        ('seed', '*', 'seed', int)):
        value = _argument(context, name)
        if value:
            table[role][parameter] = kind(value)
    return table


def nodes(context):
    """One Node per role, and a shutdown of the launch when any of them exits."""
    files = parameter_files(_argument(context, 'scenario'))
    table = overrides(context)
    actions = []
    for role, executable in ((role.name, role.executable) for role in ROLES):
        parameters = [*files, table['*'], table.get(role, {})]
        node = Node(package=PACKAGE, executable=executable, name=role, namespace=NAMESPACE,
                    parameters=[p for p in parameters if p], output='screen')
        actions += [node, RegisterEventHandler(OnProcessExit(
            target_action=node,
            on_exit=[EmitEvent(event=Shutdown(reason=f'{role} exited'))]))]
    return actions


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        OpaqueFunction(function=nodes),
    ])
