"""ament_python package `vr_uav_control`: three Python packages, one ROS package.

`ros2 run vr_uav_control EXE` runs `<prefix>/lib/vr_uav_control/EXE`. colcon puts the
console scripts there through setup.cfg; pip ignores setup.cfg's `install_scripts` and puts
them in `bin/`, so the same executables are also shipped as `data_files` wrappers under
`lib/vr_uav_control/` (a plain `pip install .` installs data_files with their exec bits).
"""
from glob import glob
import os
import runpy
import stat
import sys

from setuptools import setup

# The package name, and the executables that `ros2 run vr_uav_control <name>` must find and
# their modules: the roster (vr_uav_msgs_py/roster.py, pure data, read without importing the
# package).
_ROSTER = runpy.run_path(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                      'vr_uav_msgs_py', 'roster.py'))
PACKAGE = _ROSTER['PACKAGE']
ROS_EXECUTABLES = {
    **{role.executable: f'{role.module}:main' for role in _ROSTER['ROLES']},
    **{name: f'{module}:main' for name, module in _ROSTER['OTHER_EXECUTABLES'].items()},
}
# Command-line tools for pip users (bin/ only).
CLI_TOOLS = {
    'vr_uav_offline': 'vr_uav_control.offline:main',
    'vr_uav_bringup': 'vr_uav_control.bringup:main',
    'vr_uav_analyze': 'vr_uav_control.analyze:main',
    'vr_uav_campaign': 'vr_uav_control.campaign:main',
    'vr_uav_tune': 'vr_uav_control.tune:main',
    'vr_uav_compare': 'vr_uav_control.compare:main',
    'vr_uav_bag_recover': 'vr_uav_msgs_py.recover:main',
    'vr_uav_markers': 'vr_uav_control.add_markers:main',
    'vr_uav_render': 'vr_uav_control.render:main',
}


def _ros_exec_wrappers():
    """Write one small launcher per ROS executable into build/ and list them.

    The shebang is the interpreter running this build (the venv's python for a pip install,
    the system python3 under colcon), so `ros2 run` works without an activated venv.
    """
    out_dir = os.path.join('build', 'ros_exec')
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, target in sorted(ROS_EXECUTABLES.items()):
        module, func = target.split(':')
        path = os.path.join(out_dir, name)
        with open(path, 'w', encoding='utf-8') as handle:
            handle.write(
                f'#!{sys.executable}\n'
                f'"""ros2 run {PACKAGE} {name}"""\n'
                'import sys\n\n'
                f'from {module} import {func}\n\n'
                f'sys.exit({func}())\n')
        os.chmod(path, os.stat(path).st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        paths.append(path)
    return paths


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=['vr_uav_control', 'vr_uav_sim', 'vr_uav_msgs_py'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml') + glob('config/*.json'))),
        ('share/' + PACKAGE + '/config/scenarios', sorted(glob('config/scenarios/*.yaml'))),
        ('share/' + PACKAGE + '/config/gains', sorted(glob('config/gains/*.yaml'))),
        ('share/' + PACKAGE + '/config/tuning', sorted(glob('config/tuning/*.yaml'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.py'))),
        ('lib/' + PACKAGE, _ros_exec_wrappers()),
    ],
    python_requires='>=3.10',
    install_requires=[
        'ros-jazzy-rclpy>=7.1',
        'ros-jazzy-common-interfaces>=5.3',
        'ros-jazzy-visualization-msgs>=5.3',   # markers (vr_uav_control.markers_ros)
        'ros-jazzy-rmw-fastrtps-cpp>=8.4',
        'numpy>=1.26',
        'scipy>=1.11',
        'daqp>=0.11',   # the allocator's QP solver (vr_uav_control.allocation_qp)
        'mcap>=1.1',
        'pyyaml>=6.0',
        'matplotlib>=3.9',      # figures; vr_uav_render's GIF through Pillow (its dependency)
        'imageio-ffmpeg>=0.5',  # vr_uav_render's MP4: a registry package that ships ffmpeg
        'foxglove-sdk>=0.30',   # foxglove_node: the Foxglove WebSocket server
    ],
    extras_require={
        # vr_uav_campaign --scheduler: the client and every worker host (test: a LocalCluster).
        'dask': ['dask[distributed]>=2024.8'],
        # `make docs`: the Sphinx + MyST toolchain of doc/ (rosdoc2 layout).
        'docs': ['sphinx>=7.2', 'myst-parser>=2.0'],
        'test': ['pytest>=8.0', 'hypothesis>=6.100', 'ruff>=0.5', 'rosbags>=0.10',
                 'websockets>=12',     # test_foxglove's client
                 'dask[distributed]>=2024.8'],
    },
    zip_safe=True,
    maintainer='vr_uav maintainers',
    maintainer_email='maintainers@vr-uav.invalid',
    description='ARCFC for vector-rotor UAVs: ROS 2 Jazzy nodes over numpy cores.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in
                            sorted({**ROS_EXECUTABLES, **CLI_TOOLS}.items())],
    },
)
