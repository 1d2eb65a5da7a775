"""Declaring a role's parameters (parameters.ROLE_SPECS) on an rclpy node, and refusing what
no vr_uav node declares. No equations live here.

Default values are the package's base config (config/vr_uav.yaml resolved for the node's
role exactly as `params_file` resolves it, the same file the bring-up passes first), so
`ros2 run` without a params file flies the base config. A parameter the base config does
not set (e.g. the Dryden wind model's `wind.dryden.*`) is declared typed but unset: it stays
out of the flat dict and the core's own default applies, as in the offline runner.
`declare_parameters` returns the flat {dotted name: value} dict the builders take.

Command-line `-p NAME:=VALUE` wins over every params file, wherever it stands on the line.
rcl alone would not do that: it puts `-p` into the `/**` section of the same table as the
files, and a section that first appeared before it (the base config's `/**/controller`)
outranks it (params_file). So each node also gets its process's `-p` rules as node-local
arguments (`command_line_arguments`, rclpy's Node(cli_args=...)): rclpy reads a node's own
arguments after the process-wide ones, so they win, and rcl itself parses their values (the
same YAML typing as `ros2 run` gives). They go through the same declaration, types and
ranges as a file value; a read-only parameter takes its `-p` value at start (read-only means
not settable at run time). A `-p` that cannot take effect in this process is refused with one
sentence (`refuse_stray_rules`): one aimed at another node (`-p controller:gains.nu:=7.0` on
the namespaced controller, whose node prefix rcl resolves to /controller) or one naming a
parameter of another role.
"""
from array import array
import math
from pathlib import Path
import re

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter
import yaml

from vr_uav_msgs_py import rclpy_private
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.parameters import (
    BOOL,
    DOUBLE,
    DOUBLES,
    INTEGER,
    INTEGERS,
    RECORDER_PARAMETERS,
    ROLE_SPECS,
    ROS_PARAMETER_PREFIXES,
    ROS_PARAMETERS,
    STRING,
    STRINGS,
)
from vr_uav_msgs_py.params_file import (
    command_line_rules,
    config_dir,
    node_parameters,
    read_params_files,
    rule_target,
    section_applies,
    unknown_parameter,
    yaml_where,
)

ROS_TYPES = {DOUBLE: Parameter.Type.DOUBLE, INTEGER: Parameter.Type.INTEGER,
             STRING: Parameter.Type.STRING, BOOL: Parameter.Type.BOOL,
             DOUBLES: Parameter.Type.DOUBLE_ARRAY,
             INTEGERS: Parameter.Type.INTEGER_ARRAY, STRINGS: Parameter.Type.STRING_ARRAY}
_TYPE_WORDS = {DOUBLE: 'a floating-point number (write 1.0, not 1)', INTEGER: 'an integer',
               STRING: 'a string', BOOL: 'true or false',
               DOUBLES: 'a list of floating-point numbers (write 1.0, not 1)',
               INTEGERS: 'a list of integers', STRINGS: 'a list of strings'}


def descriptor(spec):
    """The rcl ParameterDescriptor of a ParamSpec: description with unit, range, read-only."""
    text = f'{spec.text} [{spec.unit}]' if spec.unit else spec.text
    result = ParameterDescriptor(description=text, read_only=spec.read_only)
    if spec.choices:
        result.additional_constraints = f'one of: {", ".join(spec.choices)}'
    if spec.low is not None or spec.high is not None:
        low = -math.inf if spec.low is None else spec.low
        high = math.inf if spec.high is None else spec.high
        if spec.type == INTEGER:
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                 step=0)]
        else:
            result.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=0.0)]
    return result


def plain(value):
    """A parameter value as the flat dict holds it (lists for arrays, like params_file)."""
    if isinstance(value, (list, tuple, array)):
        return list(value)
    return value


def base_defaults(role, namespace):
    """{name: value} the package's base config gives node `role` in `namespace`."""
    return node_parameters(read_params_files([config_dir() / 'vr_uav.yaml']), role, namespace)


def declare_parameters(node, role):
    """Declare role's parameters (parameters.ROLE_SPECS[role]) on `node`; return the flat dict
    of every set parameter (+ use_sim_time).

    Raises MsgsError with one sentence naming the parameter and its limit when an override
    has the wrong type, is out of range or is not one of the allowed strings.
    """
    specs = ROLE_SPECS[role]
    _refuse_unknown(node, role, specs)
    defaults = base_defaults(role, node.get_namespace())
    params = {'use_sim_time': node.get_parameter('use_sim_time').value}
    for spec in specs:
        value = _declare(node, spec, defaults.get(spec.name, spec.default))
        if value is not None:
            params[spec.name] = value
    return params


def _refuse_unknown(node, role, specs):
    """MsgsError naming an override (-p or --params-file) that no vr_uav node declares
    (params_file.unknown_parameter, the check the tools make of their params files too).

    Files may set `/**` values for other nodes, so only a name unknown to the whole graph is
    refused: a misspelt gain would otherwise be ignored silently and the default flown.
    """
    known = {spec.name for spec in specs}
    given = set(rclpy_private.parameter_overrides(node)) - known
    problem = unknown_parameter(given, role)
    if problem is not None:
        raise MsgsError(problem)


def command_line_arguments(argv):
    """Node-local rclpy cli_args that repeat argv's `-p` rules (None without any): given to
    the node itself, they outrank every params file (module docstring)."""
    rules = command_line_rules(argv)
    if not rules:
        return None
    return ['--ros-args', *(word for rule in rules for word in ('-p', rule))]


def refuse_stray_rules(node, role, declared, argv):
    """MsgsError naming the first `-p` rule of argv that cannot take effect on `node`.

    `declared`: the names the role declares. A rule aimed at another node (rcl's one-token
    node prefix names a root-namespace node) or naming another role's parameter would be
    ignored silently in this one-node process; a name no vr_uav node declares is left to the
    unknown-parameter check, which suggests the closest name.
    """
    fqn = node.get_fully_qualified_name()
    for rule in command_line_rules(argv):
        target, name = rule_target(rule)
        if target is not None and not section_applies(target, fqn):
            raise MsgsError(f'-p {rule} is addressed to node /{target} (rcl reads the prefix '
                            f'before ":" as one node name in the root namespace), not to this '
                            f'node {fqn}; write -p {rule[len(target) + 1:]}')
        if name in declared or name in ROS_PARAMETERS or name.startswith(
                ROS_PARAMETER_PREFIXES):
            continue
        owners = [other for other, specs in ROLE_SPECS.items()
                  if any(spec.name == name for spec in specs)]
        if name in RECORDER_PARAMETERS:
            owners.append('recorder')
        if owners:
            raise MsgsError(f'-p {rule}: node {role} has no parameter {name} (it is a '
                            f'parameter of {", ".join(owners)}); give it to that node')


def _declare(node, spec, default):
    kind = ROS_TYPES[spec.type]
    if default is not None and Parameter.Type.from_parameter_value(default) != kind:
        raise MsgsError(f'{spec.name} in the base config {config_dir() / "vr_uav.yaml"} '
                        f'must be {_TYPE_WORDS[spec.type]} (got {default!r})')
    try:
        value = plain(node.declare_parameter(
            spec.name, kind if default is None else default, descriptor(spec)).value)
    except InvalidParameterTypeException as error:
        got = re.search(r"to '(.*)' of type '(\w+)'", str(error))
        detail = f' (got {got.group(1)}, {got.group(2).lower()})' if got else ''
        raise MsgsError(f'{spec.name} must be {_TYPE_WORDS[spec.type]}{detail}') from None
    except InvalidParameterValueException as error:
        raise MsgsError(_range_sentence(spec, str(error))) from None
    if spec.choices and value is not None and value not in spec.choices:
        raise MsgsError(f'{spec.name} must be one of {", ".join(spec.choices)} '
                        f'(got {value!r})')
    return value


def _range_sentence(spec, message):
    got = re.search(r'value \((.*)\) for parameter', message)
    value = got.group(1) if got else '?'
    finite = '' if value.lstrip('-') not in ('nan', 'inf') else 'a finite number '
    return f'{spec.name} must be {finite}{spec.limit()} (got {value})'


def params_file_problem(argv):
    """One sentence if a --params-file of `argv` cannot be read or is not YAML, else None.

    Checked before rclpy.init, whose parser answers a YAML error with a C-level message and
    an rcl log line but no line number.
    """
    files = [argv[index + 1] for index, word in enumerate(argv[:-1]) if word == '--params-file']
    for path in files:
        try:
            yaml.safe_load(Path(path).read_text(encoding='utf-8'))
        except OSError as problem:
            return f'--params-file {path} cannot be read ({problem.strerror})'
        except yaml.YAMLError as problem:
            what = getattr(problem, 'problem', None) or str(problem)
            context, start = (getattr(problem, name, None) for name in ('context',
                                                                         'context_mark'))
            if context and start:
                what += f' ({context} that started at line {start.line + 1})'
            return f'--params-file {path} is not valid YAML{yaml_where(problem)}: {what}'
    return None


def ros_arguments_sentence(error):
    """One sentence for rclpy.init's RCLError on ROS arguments rcl cannot parse: rcl's reason
    without its source locations, and the `-p` forms rcl accepts."""
    reason = str(error).split('. Error:')[0].removeprefix('failed to initialize rcl: ')
    return (f'the ROS arguments cannot be parsed: {reason}; a parameter rule is -p NAME:=VALUE '
            '(or NODE:NAME:=VALUE, NODE one name without /)')
