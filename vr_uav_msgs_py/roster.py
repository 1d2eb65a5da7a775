"""The graph's ROS package, its roster and the kinds its parameters select: pure data,
importing only the standard library (setup.py runs this file without the package).

setup.py (package name, executables), the bring-up and the launch file (what to start, in
which order), the offline runner (which roles it plays), the parameter table (choices) and the
tools' command-line options all read these tables, so a role or a kind is named in one place.
"""
from typing import NamedTuple

# The one ROS package of the three Python packages: `ros2 run PACKAGE ...`, its share dir.
PACKAGE = 'vr_uav_control'


class Role(NamedTuple):
    name: str           # node name, and the key of its section in a params file
    executable: str     # `ros2 run vr_uav_control <executable>`
    module: str         # module whose main() runs it
    producer: bool      # answers the plant's lockstep ticks (stopped before the recorder)


# Start order: the recorder first (it must see every message), the plant last of the sim.
ROLES = (
    Role('recorder', 'recorder_node', 'vr_uav_msgs_py.recorder_node', False),
    Role('plant', 'plant_node', 'vr_uav_sim.plant_node', False),
    Role('wind', 'wind_node', 'vr_uav_sim.wind_node', True),
    Role('setpoint', 'setpoint_node', 'vr_uav_control.setpoint_node', True),
    Role('controller', 'arcfc_node', 'vr_uav_control.arcfc_node', True),
    Role('allocator', 'allocator_node', 'vr_uav_control.allocator_node', True),
)
ROLE_NAMES = tuple(role.name for role in ROLES)
RECORDER = 'recorder'
# The roles the offline runner plays in one loop (all but the recorder, whose bag it writes).
SIMULATED_ROLES = tuple(name for name in ROLE_NAMES if name != RECORDER)
PRODUCERS = tuple(role.name for role in ROLES if role.producer)
# Executables that are not roles of the graph.
OTHER_EXECUTABLES = {'bag_player': 'vr_uav_msgs_py.bag_player',
                     'visualizer_node': 'vr_uav_control.visualizer_node',
                     'foxglove_node': 'vr_uav_control.foxglove_node'}
# Started by the bring-up and the launch after the graph's roles unless `--no-viz` /
# `viz:=false`: it answers no tick (no one waits for it), so it is not in ROLES.
VISUALIZER = Role('visualizer', 'visualizer_node', 'vr_uav_control.visualizer_node', False)
# Started with `--foxglove [PORT]` / `foxglove:=true`: the Foxglove WebSocket bridge.
FOXGLOVE = Role('foxglove', 'foxglove_node', 'vr_uav_control.foxglove_node', False)

# `controller` parameter: the control laws (Sec. 4: ARCFC Eq. 28, its CFC baseline P1 + P2,
# and the Sec. 6.3 SMC baseline).
CONTROLLER_KINDS = ('arcfc', 'cfc', 'smc')
# `vehicle_kind` parameter: tilting rotors, or the conventional quadrotor (tilts locked at 0).
VEHICLE_KINDS = ('vr_uav', 'quav')
