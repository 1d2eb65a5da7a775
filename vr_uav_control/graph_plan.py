"""What the node graph runs, in one place: `vr_uav_bringup` and `launch/sim.launch.py` both
start the nodes this module describes, with the same command lines, after the same checks.
Pure: no launch, launch_ros or rclpy imports (tests use it without a ROS install).

1. The run's options: the bring-up's command line (`graph_parser`), or the launch arguments
   (`LAUNCH_ARGUMENTS`, `launch_options`) mapped onto the same options and parsed by the
   same parser.
2. The checks, before anything starts (`check_run`): the bag folder must not exist, the
   scenario must exist (a name in config/scenarios/ or a YAML path), every params file must
   exist and parse as rcl would read it (params_file). A failed check is one sentence
   (ControlError or MsgsError).
3. The parameter files (`parameter_files`): copies of the base, scenario and extra files,
   then overrides.yaml (the options, plus every node's `mode` and `wait_for_recorder: true`),
   numbered in the order every node reads them.
4. One NodeCommand per role, in start order (roster.ROLES, the recorder first): executable
   `ros2 run vr_uav_control <executable>` and the words after `--ros-args`:
   `--params-file` each file in order, `-r __ns:=/vr_uav`, and for the recorder
   `-p bag_path:=<bag>`. After the recorder: the visualizer (unless `--no-viz` / `viz:=false`)
   and, with `--foxglove [PORT]` / `foxglove:=true|PORT`, the Foxglove bridge (`-p port:=`);
   no role waits for them, and the bring-up stops them before the recorder.
"""
import argparse
from dataclasses import dataclass
from pathlib import Path
import shutil

import yaml

from vr_uav_control.errors import ControlError
from vr_uav_control.offline import add_scenario_arguments, resolve_parameters
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.params_file import read_params_files, scenario_files
from vr_uav_msgs_py.roster import FOXGLOVE, RECORDER, ROLES, VISUALIZER

NAMESPACE = topics.DEFAULT_NAMESPACE
MODES = ('lockstep', 'realtime')

# (launch argument, bring-up option or None, default, description). Empty: the scenario's.
LAUNCH_ARGUMENTS = (
    ('scenario', '--scenario', 'paper_6_3',
     'scenario name in config/scenarios/ or a path to a YAML file'),
    ('controller', '--controller', '', "arcfc, cfc or smc; empty: the scenario's"),
    ('vehicle', '--vehicle', '', "vr_uav or quav; empty: the scenario's"),
    ('wind_scale', '--wind-scale', '', "multiplies the disturbance; empty: the scenario's"),
    ('seed', '--seed', '', "root seed of every random draw; empty: the scenario's"),
    ('control_rate', '--control-rate', '', "control rate, Hz; empty: the scenario's"),
    ('params_file', '--params-file', '',
     'an extra ros__parameters file, read after the scenario; empty: none'),
    ('mode', '--mode', 'lockstep', 'lockstep or realtime'),
    ('bag', None, 'vr_uav_bag', 'folder of the recorded bag (must not exist yet)'),
    ('viz', None, 'true', 'start visualizer_node (3D markers on `markers`); false: not'),
    ('foxglove', None, 'false',
     'start foxglove_node (Foxglove WebSocket on 127.0.0.1): true (port 8765) or a port; '
     'false or 0: not'),
)
FOXGLOVE_PORT = 8765
FALSE_WORDS = ('false', '0', 'no', 'off')


@dataclass(frozen=True)
class NodeCommand:
    """One node of the graph as it is started."""

    role: str                   # node name (roster.ROLES)
    executable: str             # `ros2 run vr_uav_control <executable>`
    ros_arguments: tuple        # the words after `--ros-args`


class _RaisingParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are a ControlError, not an exit (for the launch file)."""

    def error(self, message):
        for name, option, _, _ in LAUNCH_ARGUMENTS:
            if option:
                message = message.replace(f'argument {option}', f'launch argument {name}')
        raise ControlError(f'{message}')


def graph_parser(prog, description=None, out=True, raising=False):
    """The options of a graph run: the offline runner's (`--out` if `out`) plus `--mode`.
    raising: errors raise ControlError instead of printing the usage and exiting."""
    kind = _RaisingParser if raising else argparse.ArgumentParser
    parser = kind(prog=prog, description=description)
    add_scenario_arguments(parser, out=out)
    parser.add_argument('--mode', choices=MODES, default='lockstep')
    parser.add_argument('--no-viz', dest='viz', action='store_false',
                        help='do not start visualizer_node (the 3D markers)')
    parser.add_argument('--foxglove', nargs='?', type=_port, const=FOXGLOVE_PORT, default=None,
                        metavar='PORT', help='also start foxglove_node: a Foxglove WebSocket '
                        f'server on 127.0.0.1:PORT (default {FOXGLOVE_PORT}; unauthenticated)')
    return parser


def _port(text):
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f'{text!r} is not a TCP port within [0, 65535]')
    return port


def launch_options(values):
    """(options, bag folder) from {launch argument: text}; ControlError for a bad value."""
    argv = []
    for name, option, _, _ in LAUNCH_ARGUMENTS:
        if option and values.get(name, ''):
            argv += [option, values[name]]
    if values.get('viz', 'true').strip().lower() in FALSE_WORDS:
        argv.append('--no-viz')
    foxglove = values.get('foxglove', 'false').strip().lower()
    if foxglove not in FALSE_WORDS + ('',):
        argv += ['--foxglove'] + ([] if foxglove in ('true', '1', 'yes', 'on') else [foxglove])
    bag = values.get('bag', '')
    if not bag:
        raise ControlError('launch argument bag is empty; give the folder of the bag to write')
    return graph_parser('sim.launch.py', out=False, raising=True).parse_args(argv), Path(bag)


def check_run(options, bag_dir):
    """Raise one sentence if the run cannot start: the bag folder exists, the scenario is
    unknown, or a params file is missing or does not parse. Writes nothing."""
    if Path(bag_dir).exists():
        raise ControlError(f'{bag_dir} already exists; refusing to overwrite a bag')
    resolve_parameters(options)     # the scenario and every file, read as rcl reads them


def parameter_files(options, params_dir):
    """Write params_dir and return its files in reading order (base, scenario, extras,
    overrides)."""
    sources = scenario_files(options.scenario) + [Path(path) for path in options.params_file]
    merged = resolve_parameters(options)
    overrides = _difference(merged, read_params_files(sources))
    overrides.setdefault('/**', {}).update(mode=options.mode, wait_for_recorder=True)
    params_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for index, source in enumerate(sources):
        files.append(params_dir / f'{index:02d}_{Path(source).name}')
        shutil.copyfile(source, files[-1])
    files.append(params_dir / f'{len(sources):02d}_overrides.yaml')
    # The merged table's section names and order: rcl adds a section met again to its first
    # place, as the offline runner's table does (params_file).
    document = {section: {'ros__parameters': nested(params)}
                for section, params in overrides.items()}
    files[-1].write_text('# vr_uav command-line options and run settings\n'
                         + yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    return files


def _difference(merged, base):
    """{section: {name: value}} of `merged` entries that `base` lacks or holds differently."""
    out = {}
    for node, params in merged.items():
        changed = {name: value for name, value in params.items()
                   if base.get(node, {}).get(name, ...) != value}
        if changed:
            out[node] = changed
    return out


def nested(flat):
    """{'a.b': 1} -> {'a': {'b': 1}} (the ros__parameters form)."""
    tree = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        branch = tree
        for parent in parents:
            branch = branch.setdefault(parent, {})
        branch[leaf] = value
    return tree


def node_commands(files, bag_dir, namespace=NAMESPACE, viz=False, foxglove=None):
    """One NodeCommand per role, in start order (recorder first); with `viz` the
    visualizer right after the recorder, with a `foxglove` port the Foxglove bridge after it
    (no role waits for either)."""
    common = [word for path in files for word in ('--params-file', str(path))]
    common += ['-r', f'__ns:={namespace}']
    recorder = ['-p', f'bag_path:={Path(bag_dir).resolve()}']
    roles = list(ROLES)
    if foxglove is not None:
        roles.insert(1, FOXGLOVE)
    if viz:
        roles.insert(1, VISUALIZER)
    extra = {RECORDER: recorder, FOXGLOVE.name: ['-p', f'port:={foxglove}']}
    return tuple(NodeCommand(role.name, role.executable,
                             tuple(common + extra.get(role.name, [])))
                 for role in roles)


def prepare(options, bag_dir, params_dir):
    """check_run, then the parameter files, then the node commands: nothing is written
    before every check passed, and nothing starts before this returns."""
    check_run(options, bag_dir)
    return node_commands(parameter_files(options, Path(params_dir)), bag_dir,
                         viz=getattr(options, 'viz', False),
                         foxglove=getattr(options, 'foxglove', None))
