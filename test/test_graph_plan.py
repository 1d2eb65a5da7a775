"""graph_plan: the one description of what vr_uav_bringup and launch/sim.launch.py start, and
the checks both make before anything starts (issue 13). No ROS launch install is needed: the
launch file is loaded with stand-ins for `launch`/`launch_ros` that record what it builds (a
structural check of the file; `ros2 launch` itself was checked by hand, see CHANGELOG)."""
from pathlib import Path
import runpy
import sys
import types

import pytest

from vr_uav_control import graph_plan
from vr_uav_control.errors import ControlError
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.roster import ROLES

LAUNCH_FILE = Path(__file__).resolve().parents[1] / 'launch' / 'sim.launch.py'


def bringup_options(*words):
    return graph_plan.graph_parser('vr_uav_bringup').parse_args(
        ['--scenario', 'paper_6_3', '--out', 'unused', *words])


def test_node_commands_start_every_role_with_the_files_in_order(tmp_path):
    files = [tmp_path / 'a.yaml', tmp_path / 'b.yaml']
    commands = graph_plan.node_commands(files, tmp_path / 'bag')
    assert [c.role for c in commands] == [role.name for role in ROLES]
    assert commands[0].role == 'recorder'
    common = ('--params-file', str(files[0]), '--params-file', str(files[1]),
              '-r', '__ns:=/vr_uav')
    for command, role in zip(commands, ROLES, strict=True):
        assert command.executable == role.executable
        extra = ('-p', f'bag_path:={(tmp_path / "bag").resolve()}') if role.name == 'recorder' \
            else ()
        assert command.ros_arguments == common + extra


@pytest.mark.parametrize(('words', 'make_bag', 'sentence'), [
    ([], True, 'already exists; refusing to overwrite a bag'),
    (['--scenario', 'nope'], False, "scenario 'nope' not found"),
    (['--params-file', 'MISSING'], False, 'missing.yaml does not exist'),
    (['--params-file', 'BROKEN'], False, 'is not valid YAML at line 2, column 1'),
    (['--params-file', 'NOT_RCL'], False, "section 'a b' is not a node name rcl accepts"),
])
def test_prepare_checks_before_it_writes_anything(tmp_path, words, make_bag, sentence):
    (tmp_path / 'broken.yaml').write_text('a: [1, 2\n', encoding='utf-8')
    (tmp_path / 'not_rcl.yaml').write_text('a b:\n  ros__parameters: {x: 1}\n',
                                           encoding='utf-8')
    names = {'MISSING': tmp_path / 'missing.yaml', 'BROKEN': tmp_path / 'broken.yaml',
             'NOT_RCL': tmp_path / 'not_rcl.yaml'}
    words = [str(names.get(word, word)) for word in words]
    if make_bag:
        (tmp_path / 'bag').mkdir()
    with pytest.raises((ControlError, MsgsError)) as error:
        graph_plan.prepare(bringup_options(*words), tmp_path / 'bag', tmp_path / 'params')
    assert sentence in str(error.value)
    assert not (tmp_path / 'params').exists()


def test_launch_arguments_give_the_bringup_options(tmp_path):
    extra = tmp_path / 'extra.yaml'
    extra.write_text('/**:\n  ros__parameters:\n    duration_s: 2.0\n', encoding='utf-8')
    options, bag = graph_plan.launch_options({
        'scenario': 'paper_6_3', 'controller': 'smc', 'vehicle': '', 'wind_scale': '2.5',
        'seed': '4', 'control_rate': '', 'params_file': str(extra), 'mode': 'realtime',
        'bag': str(tmp_path / 'bag')})
    expected = bringup_options('--controller', 'smc', '--wind-scale', '2.5', '--seed', '4',
                               '--params-file', str(extra), '--mode', 'realtime')
    assert vars(options) == {k: v for k, v in vars(expected).items() if k != 'out'}
    assert bag == tmp_path / 'bag'
    with pytest.raises(ControlError, match="launch argument controller: invalid choice: 'pid'"):
        graph_plan.launch_options({'scenario': 'paper_6_3', 'controller': 'pid', 'bag': 'b'})
    with pytest.raises(ControlError, match='launch argument wind_scale: invalid float'):
        graph_plan.launch_options({'scenario': 'paper_6_3', 'wind_scale': 'x', 'bag': 'b'})


class _Recorded:
    """Stand-in for a launch class: keeps its arguments."""

    made = []

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs
        _Recorded.made.append(self)


def _stub_launch(monkeypatch):
    """`launch` and `launch_ros` modules whose classes record their arguments."""
    def kind(name):
        return type(name, (_Recorded,), {})

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context.values[self.name]

    modules = {
        'launch': {}, 'launch.actions': {name: kind(name) for name in (
            'DeclareLaunchArgument', 'EmitEvent', 'LogInfo', 'OpaqueFunction',
            'RegisterEventHandler')},
        'launch.event_handlers': {'OnProcessExit': kind('OnProcessExit')},
        'launch.events': {'Shutdown': kind('Shutdown')},
        'launch.launch_description': {'LaunchDescription': kind('LaunchDescription')},
        'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration},
        'launch_ros': {}, 'launch_ros.actions': {'Node': kind('Node')},
    }
    for name, members in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(members)
        monkeypatch.setitem(sys.modules, name, module)
    _Recorded.made = []


def _launch(monkeypatch, values):
    """Run sim.launch.py's OpaqueFunction with `values`; returns the Node stand-ins made."""
    _stub_launch(monkeypatch)
    namespace = runpy.run_path(str(LAUNCH_FILE))
    description = namespace['generate_launch_description']()
    opaque = [item for item in description.args[0] if type(item).__name__ == 'OpaqueFunction']
    defaults = {item.args[0]: item.kwargs['default_value'] for item in description.args[0]
                if type(item).__name__ == 'DeclareLaunchArgument'}
    context = types.SimpleNamespace(values={**defaults, **values})
    opaque[0].kwargs['function'](context)
    return [item for item in _Recorded.made if type(item).__name__ == 'Node']


def test_the_launch_file_starts_graph_plans_commands(monkeypatch, tmp_path):
    bag = tmp_path / 'bag'
    nodes = _launch(monkeypatch, {'controller': 'smc', 'bag': str(bag)})
    bringup = graph_plan.prepare(bringup_options('--controller', 'smc'), bag,
                                 tmp_path / 'params')
    assert [node.kwargs['executable'] for node in nodes] == [c.executable for c in bringup]
    for node, command in zip(nodes, bringup, strict=True):
        launched = node.kwargs['ros_arguments']
        # the same words; the launch's files are copies in its own folder, same names
        assert [Path(word).name if word.endswith('.yaml') else word for word in launched] \
            == [Path(word).name if word.endswith('.yaml') else word
                for word in command.ros_arguments]
        for word, ours in zip(launched, command.ros_arguments, strict=True):
            if word.endswith('.yaml'):
                assert Path(word).read_text() == Path(ours).read_text()
        assert set(node.kwargs) == {'package', 'executable', 'ros_arguments', 'output'}


@pytest.mark.parametrize(('values', 'sentence'), [
    ({'bag': 'EXISTING'}, 'already exists; refusing to overwrite a bag'),
    ({'scenario': 'nope'}, "scenario 'nope' not found"),
    ({'params_file': 'MISSING'}, 'missing.yaml does not exist'),
])
def test_the_launch_file_checks_before_any_node(monkeypatch, tmp_path, values, sentence):
    (tmp_path / 'existing').mkdir()
    names = {'EXISTING': str(tmp_path / 'existing'), 'MISSING': str(tmp_path / 'missing.yaml')}
    values = {'bag': str(tmp_path / 'bag'),
              **{key: names.get(value, value) for key, value in values.items()}}
    with pytest.raises((ControlError, MsgsError)) as error:
        _launch(monkeypatch, values)
    assert sentence in str(error.value)
    assert not [item for item in _Recorded.made if type(item).__name__ == 'Node']


def test_viewers_join_the_commands_after_the_recorder(tmp_path):
    files = [tmp_path / 'a.yaml']
    plain = [c.role for c in graph_plan.node_commands(files, tmp_path / 'bag')]
    both = graph_plan.node_commands(files, tmp_path / 'bag', viz=True, foxglove=9000)
    assert [c.role for c in both] == [plain[0], 'visualizer', 'foxglove', *plain[1:]]
    assert both[2].executable == 'foxglove_node' and both[2].ros_arguments[-2:] == (
        '-p', 'port:=9000')

    def options(**values):
        found, _ = graph_plan.launch_options({'scenario': 'paper_6_2', 'bag': 'b', **values})
        return found.viz, found.foxglove

    assert options(viz='false', foxglove='true') == (False, 8765)
    assert options(foxglove='9001') == (True, 9001)
    assert options() == (True, None)
    assert options(foxglove='0') == (True, None)      # 0 is false here, as for viz
    assert options(foxglove='1') == (True, 8765) and options(foxglove='65535') == (True, 65535)
    for port in ('-1', '65536', 'x'):
        with pytest.raises(ControlError, match='TCP port'):
            options(foxglove=port)
