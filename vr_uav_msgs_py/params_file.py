r"""ROS 2 parameter files (`ros__parameters` form) read without ROS, for the offline runner
and the bring-up, resolved exactly as rcl and rclpy (Jazzy) resolve them for a node, so the
offline runner and the node graph read the same values (test_params_resolution checks it
against rclpy).

Reading, as rcl_yaml_param_parser (src/parse.c, parse_key and find_node) does: every file in
command-line order, every document and section of a file in order, goes into ONE table of
sections keyed by the section name as written. Maps above `ros__parameters` join into the
name with '/' (`vr_uav: {controller: {ros__parameters: ...}}` is `vr_uav/controller`). A name
met again (later in a file, or in a later file) adds to its first section parameter by
parameter and keeps that first position. Maps under `ros__parameters` become dotted names
(`gains: {nu: 5.0}` -> `gains.nu`). A name is tokens of letters, digits and `_` (not first
a digit), or `*` or `**`, between '/' (parse.c _validate_name).

Resolving, as rclpy does (src/rclpy/node.cpp, _populate_node_parameters_from_rcl_params): a
section applies to the node whose fully qualified name `/ns/name` fully matches the section
name with '/' prepended if missing and every `/*` replaced by the regular expression
`(/\w+)`: `/*` is one token, `/**` any number of tokens, none included. So `/**` is every
node; `/**/controller` a `controller` in any namespace; `/vr_uav/controller` and
`vr_uav/controller` that node only; a bare `controller` only `/controller` (root namespace),
not `/vr_uav/controller`; `/vr_uav/*` every node directly in /vr_uav; `/*/controller` a
`controller` exactly one namespace deep; `*` the root namespace's nodes; `/vr_uav/**` the
nodes under /vr_uav at any depth and a root node named `vr_uav`. The matching sections apply
in table order, each overriding those before it: the first position decides, not how
specific a name is nor which file wrote last. With `/**/controller` before `/**` in the base
file, the controller reads `/**`'s value even when a later file sets `/**/controller` again.
A command-line `-p name:=value` goes into the `/**` section, `-p node:name:=value` into a
section `node` (root namespace only: not `/vr_uav/node`; rcl's node prefix is one token,
`-p /vr_uav/node:name:=value` is a parse error) (rcl src/rcl/arguments.c,
_rcl_parse_param_rule), in the same table: so by rcl's rules alone a `-p` loses to a section
that first appeared before `/**` (the base file's `/**/controller`). The vr_uav nodes give
their `-p` rules top priority instead (ros_params.command_line_arguments); the pure part of
that, finding the rules in a command line, is command_line_rules and rule_target here.

Refused with one sentence (MsgsError), as rcl refuses them at start-up: a name that is not a
node name, `ros__parameters` that is not a map (`ros__parameters:` alone), a section with
`ros__parameters` and other keys, YAML aliases. Refused because rcl's result would surprise:
a parameter whose later write to the same section changes its type (rcl keeps one value per
type and rclpy reads bool, integer, double, string, then the arrays, first: `a: 1` then
`a: 2.5` stays 1), and an empty map under `ros__parameters`. Not modelled: scalar typing is
PyYAML's (YAML 1.1), and rcl types a few scalars otherwise (`1e3` is a double for rcl, a
string here: write 1.0e+3).
"""
import difflib
import math
from pathlib import Path
import re

import yaml

from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.install import share_directory
from vr_uav_msgs_py.parameters import ROS_PARAMETER_PREFIXES, graph_parameter_names
from vr_uav_msgs_py.roster import PACKAGE, ROLE_NAMES

PARAMS_KEY = 'ros__parameters'
_TOKEN = re.compile(r'[A-Za-z_]\w*|\*\*?', re.ASCII)
# rclpy's order of reading an rcl variant that holds values of several types.
_RCLPY_TYPE_ORDER = ('bool', 'int', 'float', 'str', 'list of bool', 'list of int',
                     'list of float', 'list of str')


class _Pairs(list):
    """A YAML map as [(key as written, value)] in file order, repeated keys kept."""


class _Loader(yaml.SafeLoader):
    """Safe YAML with maps as _Pairs and aliases refused, as rcl reads a parameter file."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.composer.ComposerError(None, None, 'rcl does not support aliases (*name)',
                                              mark)
        return super().compose_node(parent, index)


def _construct_pairs(loader, node):
    pairs = _Pairs()
    for key, value in node.value:
        if not isinstance(key, yaml.ScalarNode):
            raise yaml.constructor.ConstructorError(
                None, None, 'a key must be a name, not a list or a map', key.start_mark)
        pairs.append((key.value, loader.construct_object(value, deep=True)))
    return pairs


_Loader.add_constructor('tag:yaml.org,2002:map', _construct_pairs)


def _flatten(pairs, prefix, out, source, section):
    for key, value in pairs:
        name = f'{prefix}{key}'
        if isinstance(value, _Pairs):
            if not value:
                raise MsgsError(f'{source}: parameter {name} is an empty map (rcl refuses it or '
                                'declares it unset); give it parameters or remove it')
            _flatten(value, name + '.', out, source, section)
        else:
            _check_value(name, value, source)
            if name in out:
                _check_same_type(name, out[name], value, f'{source}, section {section!r}')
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


def _type_name(value):
    if isinstance(value, list):
        return f'list of {type(value[0]).__name__}'
    return type(value).__name__


def _check_same_type(name, old, new, source):
    """MsgsError if `new` overwrites `old` in one section with another type: rcl would keep
    both and rclpy read the one of its first type, not necessarily the later one."""
    old_type, new_type = _type_name(old), _type_name(new)
    if old_type != new_type:
        first = min(old_type, new_type, key=_RCLPY_TYPE_ORDER.index)
        read = old if first == old_type else new
        raise MsgsError(f'{source}: parameter {name} was {old!r} ({old_type}) and is set again '
                        f'as {new!r} ({new_type}); rcl keeps both and the node would read '
                        f'{read!r}: write it the same way everywhere (e.g. 1.0, not 1)')


def _joined(prefix, key):
    """rcl's node name of `key` under the maps `prefix` (parse.c add_name_to_ns)."""
    if not prefix:
        return key
    return prefix + key if prefix.endswith('/') else f'{prefix}/{key}'


def _check_name(name, source):
    tokens = (name[1:] if name.startswith('/') else name).split('/')
    bad = next((token for token in tokens if not _TOKEN.fullmatch(token)), None)
    if bad is not None:
        what = 'an empty token (a repeated or trailing /)' if not bad else f'token {bad!r}'
        raise MsgsError(f'{source}: section {name!r} is not a node name rcl accepts: it has '
                        f'{what}; write tokens of letters, digits and _ (not first a digit), '
                        'or * or **, between /')


def _sections(pairs, prefix, source):
    """(node name as rcl keeps it, parameter pairs) of a document's sections, in file order."""
    for key, section in pairs:
        name = _joined(prefix, key)
        keys = {inner for inner, _ in section} if isinstance(section, _Pairs) else set()
        if keys == {PARAMS_KEY}:
            _check_name(name, source)
            for _, params in section:
                if not isinstance(params, _Pairs):
                    raise MsgsError(f'{source}: section {name!r}: ros__parameters must map '
                                    f'names to values (got {params!r}; rcl refuses it), write '
                                    '{} for none')
                yield name, params
        elif keys and PARAMS_KEY not in keys and all(
                isinstance(inner, _Pairs) for _, inner in section):
            yield from _sections(section, name, source)      # a namespace level
        else:
            raise MsgsError(f'{source}: section {name!r} must hold exactly one key, '
                            'ros__parameters')


def _documents(path):
    """The YAML documents of `path` (rcl reads every one), maps as _Pairs."""
    try:
        return list(yaml.load_all(path.read_text(encoding='utf-8'), Loader=_Loader))
    except FileNotFoundError:
        raise MsgsError(f'parameter file {path} does not exist') from None
    except yaml.YAMLError as error:
        raise MsgsError(f'parameter file {path} is not valid YAML{yaml_where(error)}: '
                        f'{getattr(error, "problem", error)}') from None


def yaml_where(error):
    """' at line L, column C' (1-based) of a yaml.YAMLError's problem, or '' if it has no
    position."""
    mark = getattr(error, 'problem_mark', None)
    return f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''


def read_params_files(paths):
    """{section name as written: {dotted name: value}} over `paths` in order: rcl's one table,
    a name keeping its first position and later writes updating it (module docstring)."""
    merged = {}
    for path in paths:
        path = Path(path)
        for document in _documents(path):
            if document is None:
                continue
            if not isinstance(document, _Pairs):
                raise MsgsError(f'parameter file {path} must map node names to '
                                '{ros__parameters: ...}')
            source = f'parameter file {path}'
            for name, params in _sections(document, '', source):
                _flatten(params, '', merged.setdefault(name, {}), source, name)
    return merged


def unknown_parameter(names, node):
    """The sentence naming the first of `names` (in sorted order) that no vr_uav node
    declares (parameters.graph_parameter_names; rclpy's `qos_overrides.*` are never unknown),
    given to `node`, with the closest declared name suggested; None if every name is known.

    The one check of every entry point: each node (ros_params.declare_parameters) and every
    tool that reads params files (refuse_unknown_parameters). Only a name unknown to the whole
    graph is refused: a `/**` section may set another node's parameter.
    """
    graph = graph_parameter_names()
    strays = sorted(name for name in names
                    if name not in graph and not name.startswith(ROS_PARAMETER_PREFIXES))
    if not strays:
        return None
    close = difflib.get_close_matches(strays[0], sorted(graph), n=1)
    hint = f'; did you mean {close[0]}?' if close else ''
    return f'unknown parameter {strays[0]} given to node {node}: no vr_uav node declares it{hint}'


def section_node(section, namespace):
    """How unknown_parameter names the receiver of `section`: the one vr_uav node of
    `namespace` it applies to, else the section as written (`/**`, or a name that matches
    none of them)."""
    nodes = [node for node in ROLE_NAMES
             if section_applies(section, fully_qualified_name(node, namespace))]
    return nodes[0] if len(nodes) == 1 else section


def refuse_unknown_parameters(paths, namespace):
    """MsgsError (one sentence, naming the file) for the first parameter of any section of
    `paths` that no vr_uav node declares, whichever node the section is for: what the nodes
    refuse at start-up (unknown_parameter), refused by the tools before any run starts."""
    for path in paths:
        for section, params in read_params_files([path]).items():
            problem = unknown_parameter(params, section_node(section, namespace))
            if problem is not None:
                raise MsgsError(f'parameter file {path}: {problem}')


# rcl's ROS-argument flags that take the next word as their value (rcl/arguments.h,
# rcl_parse_arguments): -p/--param, -r/--remap, --params-file, -e/--enclave, --log-level,
# --log-config-file, --log-file-name.
_VALUE_FLAGS = frozenset(('-p', '--param', '-r', '--remap', '--params-file', '-e', '--enclave',
                          '--log-level', '--log-config-file', '--log-file-name'))
_PARAM_FLAGS = ('-p', '--param')
# rcl's optional node prefix of a parameter rule: one token and a colon not followed by '='.
_RULE_TARGET = re.compile(r'([A-Za-z0-9_]+):(?!=)', re.ASCII)


def command_line_rules(argv):
    """The `-p`/`--param` rules (`name:=value` or `node:name:=value`) of argv's ROS arguments,
    in command-line order, found as rcl finds them: the words after a `--ros-args` up to a
    `--` (or the end), each flag taking the next word as its value."""
    rules = []
    ros = False
    index = 0
    while index < len(argv):
        word = argv[index]
        if not ros:
            ros = word == '--ros-args'
        elif word == '--':
            ros = False
        elif word in _VALUE_FLAGS and index + 1 < len(argv):
            if word in _PARAM_FLAGS:
                rules.append(argv[index + 1])
            index += 1
        index += 1
    return rules


def rule_target(rule):
    """(node prefix or None, parameter name) of a `-p` rule: `controller:gains.nu:=7.0` ->
    ('controller', 'gains.nu'), `gains.nu:=7.0` -> (None, 'gains.nu')."""
    match = _RULE_TARGET.match(rule)
    target = match.group(1) if match else None
    rest = rule[match.end():] if match else rule
    return target, rest.split(':=', 1)[0]


def fully_qualified_name(node, namespace):
    """'/ns/node' of node `node` in `namespace` ('/vr_uav'; '/' or '' for the root)."""
    namespace = namespace.strip('/')
    return f'/{namespace}/{node}' if namespace else f'/{node}'


def section_applies(name, fqn):
    """True if section `name` applies to the node `fqn` (rclpy: '/' prepended, every '/*' ->
    '(/\\w+)', full regular-expression match)."""
    pattern = name if name.startswith('/') else '/' + name
    return re.fullmatch(pattern.replace('/*', r'(/\w+)'), fqn, re.ASCII) is not None


def node_parameters(merged, node, namespace):
    """{dotted name: value} node `node` in `namespace` ('/vr_uav', '/' for the root) reads from
    read_params_files' table: the sections that apply to it, in table order, each overriding
    the ones before."""
    fqn = fully_qualified_name(node, namespace)
    params = {}
    for name, section in merged.items():
        if section_applies(name, fqn):
            params.update(section)
    return params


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
    installed share dir (install.share_directory: the ament index, then this install's own
    prefix, so AMENT_PREFIX_PATH need not be set); MsgsError (one sentence) if neither."""
    source = Path(__file__).resolve().parent.parent / 'config'
    if (source / 'vr_uav.yaml').is_file():
        return source
    return share_directory(PACKAGE) / 'config'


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


def description(node, params):
    """The JSON object a node publishes on `description` (transient local): its role and its
    resolved parameters."""
    return {'node': node, 'package': PACKAGE,
            'parameters': {name: params[name] for name in sorted(params)}}
