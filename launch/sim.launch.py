"""The vr_uav graph for ROS installs: the six nodes `vr_uav_bringup` starts, with the same
command lines and after the same checks, both from vr_uav_control.graph_plan (this file only
turns its description into launch_ros Node actions).

    ros2 launch vr_uav_control sim.launch.py scenario:=paper_6_3 controller:=smc bag:=run1

The visualizer (3D markers) starts too unless `viz:=false`; `foxglove:=true` (or a port)
also starts foxglove_node, a Foxglove WebSocket server on 127.0.0.1:8765.

Empty arguments keep the scenario's value. Before any node starts, the bag folder must not
exist, the scenario must exist and every params file must parse; otherwise the launch logs
one sentence ("Caught exception in launch ...: <sentence>") and exits 1 with nothing started.
The parameter files (base, scenario, params_file, overrides.yaml) are written to a fresh
temporary folder, logged at start. The plant ends the run; when it (or any node) exits, the
launch shuts the others down with SIGINT, and the recorder closes the bag; a node that exits
with a non-zero code (before the shutdown began) makes the launch exit 1 too. Unlike the
bring-up, metrics.json is not computed here.
"""
import tempfile

from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.launch_description import LaunchDescription
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from vr_uav_control import graph_plan
from vr_uav_msgs_py.roster import PACKAGE


class NodeFailedError(RuntimeError):
    """A node exited with a non-zero code before the launch began shutting down."""


def _on_exit(role):
    def handler(event, context):
        if event.returncode != 0 and not context.is_shutdown:
            raise NodeFailedError(f'{role} exited with code {event.returncode}')
        return [EmitEvent(event=Shutdown(reason=f'{role} exited'))]
    return handler


def nodes(context):
    """The checks (raising one sentence before any Node action exists), then one Node per
    role and a shutdown of the launch when any of them exits."""
    values = {name: LaunchConfiguration(name).perform(context)
              for name, *_ in graph_plan.LAUNCH_ARGUMENTS}
    options, bag_dir = graph_plan.launch_options(values)
    graph_plan.check_run(options, bag_dir)
    params_dir = tempfile.mkdtemp(prefix='vr_uav_launch_params_')
    commands = graph_plan.prepare(options, bag_dir, params_dir)
    actions = [LogInfo(msg=f'vr_uav: parameter files in {params_dir}, bag {bag_dir}')]
    for command in commands:
        node = Node(package=PACKAGE, executable=command.executable,
                    ros_arguments=list(command.ros_arguments), output='screen')
        actions += [node, RegisterEventHandler(OnProcessExit(target_action=node,
                                                             on_exit=_on_exit(command.role)))]
    return actions


def generate_launch_description():
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, _, default, text in graph_plan.LAUNCH_ARGUMENTS),
        OpaqueFunction(function=nodes),
    ])
