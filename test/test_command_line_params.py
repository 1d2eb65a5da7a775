"""`-p NAME:=VALUE` on a node's command line wins over every params file (issue 13).

rcl puts `-p` into the `/**` section of the params table, and rclpy lets the section that
first appeared last win; the base config's `/**/<role>` sections appear before it, so by rcl's
rules alone a typed gain was ignored. The nodes now give their `-p` rules again as node-local
arguments (ros_params.command_line_arguments). These tests run the installed executables the
way `ros2 run` does, with the installed config files (`ros2 pkg prefix --share`), and read the
values back through each node's parameter service.
"""
from pathlib import Path
import signal
import subprocess

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from conftest import ask_parameters
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from vr_uav_msgs_py.params_file import (
    command_line_rules,
    node_parameters,
    read_params_files,
    rule_target,
)
from vr_uav_msgs_py.roster import PACKAGE

START_TIMEOUT_S = 90.0   # a node imports scipy; CI machines are slow
EXIT_TIMEOUT_S = 30.0
NAMESPACE = '/vr_uav'
SHARE_CONFIG = Path(get_package_share_directory(PACKAGE)) / 'config'
FILES = [SHARE_CONFIG / 'vr_uav.yaml', SHARE_CONFIG / 'scenarios' / 'paper_6_3.yaml']


def executable(name):
    return Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE / name


def test_command_line_rules_are_found_as_rcl_finds_them():
    argv = ['exe', '-p', 'not:=ros', '--ros-args', '--params-file', '-p', '-p', 'a:=1',
            '--param', 'controller:b.c:=[1.0, 2.0]', '-r', '-p', '--', '-p', 'x:=2',
            '--ros-args', '--log-level', 'info', '-p', 'd:=true']
    # the value of --params-file and of -r is never a rule, outside --ros-args nothing is
    assert command_line_rules(argv) == ['a:=1', 'controller:b.c:=[1.0, 2.0]', 'd:=true']
    assert rule_target('controller:gains.nu:=7.0') == ('controller', 'gains.nu')
    assert rule_target('gains.nu:=7.0') == (None, 'gains.nu')
    assert rule_target('bag_path:=a:b') == (None, 'bag_path')


# role, executable, {parameter: value typed with -p}. Each role gets a parameter of its own
# `/**/<role>` section (the case rcl alone got wrong), a limit and a read-only parameter.
CASES = [
    ('controller', 'arcfc_node', {'gains.nu': 7.0, 'divergence.force_n': 400.0,
                                  'vehicle.mass_kg': 6.5}),
    ('allocator', 'allocator_node', {'wrench_timeout_s': 2.0, 'actuators.thrust_max_n': 35.0,
                                     'vehicle.arm_length_m': 0.25}),
    ('plant', 'plant_node', {'sensors.delay_s': 0.002, 'actuators.tilt_max_deg': 50.0,
                             'plant_dt_s': 0.0005}),
    ('wind', 'wind_node', {'wind_scale': 1.5, 'wind.model': 'none', 'seed': 3}),
    ('setpoint', 'setpoint_node', {'goal_speed_mps': 2.0,
                                   'geofence_max_m': [40.0, 40.0, 20.0],
                                   'control_rate_hz': 200.0}),
]


def rule(name, value):
    if isinstance(value, list):
        return f'{name}:=[{", ".join(map(repr, value))}]'
    return f'{name}:={value}'


def rcl_alone(files, rules, role):
    """What the node would read by rcl's rules alone: -p into the `/**` section, after the
    files (params_file reproduces rcl and rclpy; test_params_resolution checks it)."""
    table = read_params_files(files)
    table.setdefault('/**', {}).update(rules)
    return node_parameters(table, role, NAMESPACE)


def read_back(context, node_name, names, process):
    """{name: value} from the node's parameter service (waits for the service)."""
    node = rclpy.create_node('param_reader', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = AsyncParameterClient(node, node_name)
        if not client.wait_for_services(timeout_sec=START_TIMEOUT_S):
            process.kill()
            raise AssertionError(f'{node_name} never offered its parameter services: '
                                 f'{process.communicate()[0]}')
        answer = ask_parameters(executor, client, names, EXIT_TIMEOUT_S)
        return {name: parameter_value_to_python(value)
                for name, value in zip(names, answer.values, strict=True)}
    finally:
        executor.shutdown()
        node.destroy_node()


def run_and_read(context, child_env, exe, node_name, arguments, names):
    process = subprocess.Popen([str(executable(exe)), '--ros-args', *arguments],
                               env=child_env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        values = read_back(context, node_name, names, process)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        output = process.communicate(timeout=EXIT_TIMEOUT_S)[0]
    assert process.returncode == 0, output
    return values


@pytest.mark.parametrize(('role', 'exe', 'typed'), CASES, ids=[case[0] for case in CASES])
def test_p_after_params_file_takes_effect(context, child_env, role, exe, typed):
    rules = [word for name, value in typed.items() for word in ('-p', rule(name, value))]
    base = rcl_alone(FILES, {}, role)
    alone = rcl_alone(FILES, typed, role)
    # the premise: the files set other values, and rcl alone keeps the first one's
    assert all(base[name] != value for name, value in typed.items()), base
    assert alone[next(iter(typed))] == base[next(iter(typed))]
    files = [word for path in FILES for word in ('--params-file', str(path))]
    values = run_and_read(context, child_env, exe, f'{NAMESPACE}/{role}',
                          [*files, *rules, '-r', f'__ns:={NAMESPACE}'], list(typed))
    assert values == typed


def test_p_before_params_file_takes_effect_too(context, child_env):
    """A `/**` parameter typed before the files: rcl alone lets the base file's later `/**`
    write win (same section, later value)."""
    files = [word for path in FILES for word in ('--params-file', str(path))]
    values = run_and_read(context, child_env, 'arcfc_node', f'{NAMESPACE}/controller',
                          ['-p', 'vehicle.mass_kg:=6.5', '-p', 'gains.nu:=7.0', *files,
                           '-r', f'__ns:={NAMESPACE}'], ['vehicle.mass_kg', 'gains.nu'])
    assert values == {'vehicle.mass_kg': 6.5, 'gains.nu': 7.0}


def test_recorder_p_outranks_its_section(context, child_env, tmp_path):
    extra = tmp_path / 'recorder.yaml'
    extra.write_text('/**/recorder:\n  ros__parameters:\n    drain_timeout_s: 2.0\n'
                     '    chunk_size_bytes: 2097152\n', encoding='utf-8')
    typed = {'bag_path': str(tmp_path / 'bag'), 'drain_timeout_s': 0.25,
             'chunk_size_bytes': 1048576}
    files = [*FILES, extra]
    assert rcl_alone(files, typed, 'recorder')['drain_timeout_s'] == 2.0   # the premise
    values = run_and_read(
        context, child_env, 'recorder_node', f'{NAMESPACE}/recorder',
        [*(word for path in files for word in ('--params-file', str(path))),
         *(word for name, value in typed.items() for word in ('-p', rule(name, value))),
         '-r', f'__ns:={NAMESPACE}'], list(typed))
    assert values == typed


@pytest.mark.parametrize(('exe', 'rules', 'sentence'), [
    ('arcfc_node', ['gains.nu:=-1.0'], 'gains.nu must be within [0.0, 100.0] 1/s (got -1.0)'),
    ('allocator_node', ['actuators.tilt_max_deg:=120.0'],
     'actuators.tilt_max_deg must be within [0.0, 90.0] deg (got 120.0)'),
    ('arcfc_node', ['controller:gains.nu:=7.0'],
     '-p controller:gains.nu:=7.0 is addressed to node /controller (rcl reads the prefix '
     'before ":" as one node name in the root namespace), not to this node '
     '/vr_uav/controller; write -p gains.nu:=7.0'),
    ('plant_node', ['gains.nu:=7.0'],
     '-p gains.nu:=7.0: node plant has no parameter gains.nu (it is a parameter of '
     'controller); give it to that node'),
    ('recorder_node', ['bag_path:=BAG', 'gains.nu:=7.0'],
     '-p gains.nu:=7.0: node recorder has no parameter gains.nu'),
    ('arcfc_node', ['/vr_uav/controller:gains.nu:=7.0'],
     "the ROS arguments cannot be parsed: Couldn't parse parameter override rule: "
     "'-p /vr_uav/controller:gains.nu:=7.0'; a parameter rule is -p NAME:=VALUE (or "
     'NODE:NAME:=VALUE, NODE one name without /)'),
])
def test_a_p_that_cannot_take_effect_is_refused(child_env, tmp_path, exe, rules, sentence):
    files = [word for path in FILES for word in ('--params-file', str(path))]
    words = [word for text in rules
             for word in ('-p', text.replace('BAG', str(tmp_path / 'bag')))]
    result = subprocess.run([str(executable(exe)), '--ros-args', *files, *words,
                             '-r', f'__ns:={NAMESPACE}'], env=child_env, capture_output=True,
                            text=True, timeout=START_TIMEOUT_S, check=False)
    output = result.stdout + result.stderr
    assert result.returncode == 2, output
    assert sentence in output and 'Traceback' not in output, output
    assert not (tmp_path / 'bag').exists()
