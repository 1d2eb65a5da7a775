"""ROS 2 parameter files (`ros__parameters` form) read without ROS, for the offline runner
and the bring-up, resolved exactly as the nodes will see them.

Keys are node names: `/**` (every node), `/**/NAME`, `NAME` or `/NS/NAME`. Nested maps under
`ros__parameters` become dotted names (`gains: {nu: 5.0}` -> `gains.nu`), as rcl does.
Later files override earlier ones, key by key.
"""
import math
from pathlib import Path

import yaml

from vr_uav_msgs_py.errors import MsgsError


def _flatten(mapping, prefix, out, source):
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            _flatten(value, name + '.', out, source)
        else:
            _check_value(name, value, source)
            out[name] = value


def _check_value(name, value, source):
    values = value if isinstance(value, list) else [value]
    if value is None or (isinstance(value, list) and not value):
        raise MsgsError(f'{source}: parameter {name} has no value (null or empty list)')
    kinds = {type(v) for v in values}
    if kinds - {bool, int, float, str}:
        raise MsgsError(f'{source}: parameter {name} must be a bool, number, string or a '
                           f'list of one of those (got {value!r})')
    if isinstance(value, list) and len(kinds) > 1:
        names = sorted(kind.__name__ for kind in kinds)
        raise MsgsError(f'{source}: parameter {name} mixes types {names}; write every '
                           'element the same way (e.g. 1.0, not 1)')


def _node_of(key):
    """Node name a top-level key applies to ('*' for every node)."""
    if key in ('/**', '**'):
        return '*'
    return key.rstrip('/').split('/')[-1]


def read_params_files(paths):
    """{node name or '*': {dotted name: value}} merged over `paths` in order."""
    merged = {}
    for path in paths:
        path = Path(path)
        try:
            document = yaml.safe_load(path.read_text(encoding='utf-8'))
        except FileNotFoundError:
            raise MsgsError(f'parameter file {path} does not exist') from None
        except yaml.YAMLError as error:
            mark = getattr(error, 'problem_mark', None)
            where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            raise MsgsError(f'parameter file {path} is not valid YAML{where}: '
                               f'{getattr(error, "problem", error)}') from None
        if document is None:
            continue
        if not isinstance(document, dict):
            raise MsgsError(f'parameter file {path} must map node names to '
                               '{ros__parameters: ...}')
        for key, section in document.items():
            if not isinstance(section, dict) or set(section) != {'ros__parameters'}:
                raise MsgsError(f'parameter file {path}: section {key!r} must hold exactly '
                                   'one key, ros__parameters')
            params = merged.setdefault(_node_of(str(key)), {})
            _flatten(section['ros__parameters'] or {}, '', params, f'parameter file {path}')
    return merged


def node_parameters(merged, node):
    """Parameters node `node` resolves: the `/**` section overlaid by its own."""
    return {**merged.get('*', {}), **merged.get(node, {})}


def nest(params, prefix):
    """{'a.b': 1, 'a.c': 2}, 'a' -> {'b': 1, 'c': 2} (one level, dotted tails kept)."""
    head = prefix + '.'
    return {name[len(head):]: value for name, value in params.items() if name.startswith(head)}


def finite_or_inf(value, zero_means_inf=True):
    """Config convention: 0 disables a bandwidth, rate or limit (ROS YAML has no inf)."""
    number = float(value)
    return math.inf if zero_means_inf and number == 0.0 else number


def config_dir():
    """The package's config/ folder: the source tree's when run from a checkout, else the
    installed share dir (found through the ament index, as ros2 does)."""
    source = Path(__file__).resolve().parent.parent / 'config'
    if (source / 'vr_uav.yaml').is_file():
        return source
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        return Path(get_package_share_directory('vr_uav_control')) / 'config'
    except (PackageNotFoundError, ValueError, KeyError) as error:
        raise MsgsError('cannot find the vr_uav_control config folder: not in a source '
                           'checkout and not in the ament index (is AMENT_PREFIX_PATH set to '
                           f'the install prefix?): {error}') from None


def scenario_files(scenario):
    """[base config, scenario file] for a scenario name or a path to a YAML file."""
    base = config_dir()
    candidate = Path(scenario)
    if candidate.suffix in ('.yaml', '.yml'):
        path = candidate
    else:
        path = base / 'scenarios' / f'{scenario}.yaml'
    if not path.is_file():
        known = sorted(p.stem for p in (base / 'scenarios').glob('*.yaml'))
        raise MsgsError(f'scenario {scenario!r} not found (no {path}); known scenarios: '
                           f'{", ".join(known)}')
    return [base / 'vr_uav.yaml', path]
