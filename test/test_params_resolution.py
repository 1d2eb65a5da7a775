"""params_file resolves parameter files as rclpy does: each case's files go to a private rclpy
Context (`--ros-args --params-file ...`, no DDS traffic: init and create_node only), nodes
declare every override, and node_parameters must give the same names, types and values for
every node; what rcl refuses at start-up params_file refuses with one sentence."""
from argparse import Namespace
from array import array
import json
from pathlib import Path
import tempfile

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest
import rclpy
from rclpy.context import Context
from rclpy.signals import SignalHandlerOptions

from vr_uav_control import bringup
from vr_uav_control.offline import resolve_parameters
from vr_uav_msgs_py import rclpy_private, topics
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.params_file import node_parameters, read_params_files, scenario_files
from vr_uav_msgs_py.roster import ROLE_NAMES

# (namespace, node name) of the nodes every case resolves for
NODES = (('/vr_uav', 'controller'), ('/uav2', 'controller'), ('/', 'controller'),
         ('/vr_uav', 'plant'), ('/a/b', 'controller'), ('/', 'vr_uav'))
# declared by every rclpy node; the others are the overrides (files) declared as given
NODE_OWN = ('use_sim_time', 'start_type_description_service')

WILDCARDS = """
/**:
  ros__parameters: {every: 1, who: every, gains: {nu: 1.0, K: [1.0, 2.0]}}
/**/controller:
  ros__parameters: {who: any_controller, gains: {nu: 2.0}}
/vr_uav/controller:
  ros__parameters: {who: vr_uav_controller, only_vr_uav: true}
/uav2/controller:
  ros__parameters: {who: uav2_controller, names: [a, b]}
controller:
  ros__parameters: {bare: 5, who: bare}
/vr_uav/*:
  ros__parameters: {in_vr_uav: 6}
/*/controller:
  ros__parameters: {one_deep: 7}
"*":
  ros__parameters: {root_only: 8}
/vr_uav/**:
  ros__parameters: {under_vr_uav: 9}
vr_uav/controller:
  ros__parameters: {relative: 10}
/**/*:
  ros__parameters: {star_star_star: 11}
"""
BASE = """
/**/controller:
  ros__parameters: {x: 1, gains: {nu: 1.0}}
/**:
  ros__parameters: {x: 2, rate: 250.0}
/vr_uav/controller:
  ros__parameters: {x: 3}
"""
LATER = """
/**/controller:
  ros__parameters: {x: 10, gains: {nu: 5.0, sigma: 0.5}}
/**:
  ros__parameters: {rate: 100.0}
/uav2/controller:
  ros__parameters: {x: 20}
"""
NESTED = """
vr_uav:
  controller:
    ros__parameters:
      gains: {nu: 1.0, deep: {a: 1, b: [true, false]}}
"/":
  uav2:
    controller:
      ros__parameters: {gains: {nu: 2.0}}
/vr_uav/:
  plant:
    ros__parameters: {mass: 6.73}
/**:
  controller:
    ros__parameters: {anywhere: yes}
"""
REPEATED = """
/**:
  ros__parameters:
    gains: {a: 1}
    gains: {b: 2}
/**/controller:
  ros__parameters: {c: 3}
/**:
  ros__parameters: {d: 4, c: 30}
"""
DOCUMENTS = """
/**:
  ros__parameters: {a: 1}
---
/**/controller:
  ros__parameters: {a: 2, b: two}
"""
CASES = {'wildcards': [WILDCARDS], 'two files': [BASE, LATER], 'two files reversed':
         [LATER, BASE], 'nested maps': [NESTED], 'repeated sections': [REPEATED],
         'documents': [DOCUMENTS], 'every case at once': [WILDCARDS, BASE, NESTED, LATER]}


def plain(value):
    """(type name, value) with arrays as lists of those: 1 and 1.0 differ."""
    if isinstance(value, (list, tuple, array)):
        return 'list', [plain(item) for item in value]
    return type(value).__name__, value


def write_files(folder, texts):
    paths = []
    for index, text in enumerate(texts):
        paths.append(Path(folder) / f'{index:02d}.yaml')
        paths[-1].write_text(text, encoding='utf-8')
    return paths


def rclpy_parameters(paths, nodes, domain):
    """{(namespace, name): {name: (type, value)}} the nodes of one private context declare
    from the overrides of `paths`."""
    context = Context()
    args = ['--ros-args', *(word for path in paths for word in ('--params-file', str(path)))]
    rclpy.init(context=context, args=args, domain_id=domain,
               signal_handler_options=SignalHandlerOptions.NO)
    resolved = {}
    try:
        for namespace, name in nodes:
            node = rclpy.create_node(name, namespace=namespace, context=context,
                                     automatically_declare_parameters_from_overrides=True,
                                     start_parameter_services=False)
            try:
                declared = node.get_parameters_by_prefix('')
                given = rclpy_private.parameter_overrides(node)
                assert set(declared) - set(given) <= set(NODE_OWN)
                resolved[namespace, name] = {key: plain(declared[key].value) for key in given}
            finally:
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return resolved


def ours(paths, nodes):
    merged = read_params_files(paths)
    return {(namespace, name): {key: plain(value) for key, value in
                                node_parameters(merged, name, namespace).items()}
            for namespace, name in nodes}


def assert_same(expected, actual):
    for node, parameters in expected.items():
        assert actual[node] == parameters, node


@pytest.mark.parametrize('case', CASES)
def test_resolution_equals_rclpy(case, domain, tmp_path):
    paths = write_files(tmp_path, CASES[case])
    assert_same(rclpy_parameters(paths, NODES, domain), ours(paths, NODES))


def test_the_first_place_of_a_section_decides_not_the_later_file(domain, tmp_path):
    """rcl's table keeps `/**/controller` before `/**` (BASE), so LATER's x: 10 loses."""
    paths = write_files(tmp_path, [BASE, LATER])
    expected = rclpy_parameters(paths, NODES[:3], domain)
    assert expected['/vr_uav', 'controller']['x'] == ('int', 3)
    assert expected['/uav2', 'controller']['x'] == ('int', 20)
    assert expected['/', 'controller']['x'] == ('int', 2)
    assert expected['/', 'controller']['gains.nu'] == ('float', 5.0)
    assert_same(expected, ours(paths, NODES[:3]))


def test_a_bare_name_is_the_root_namespace_only(domain, tmp_path):
    paths = write_files(tmp_path, [WILDCARDS])
    expected = rclpy_parameters(paths, NODES, domain)
    assert 'bare' not in expected['/vr_uav', 'controller']
    assert expected['/', 'controller']['who'] == ('str', 'bare')
    assert expected['/vr_uav', 'controller']['who'] == ('str', 'vr_uav_controller')
    assert 'under_vr_uav' in expected['/', 'vr_uav']
    assert_same(expected, ours(paths, NODES))


def test_shipped_scenarios_resolve_like_the_graph(domain):
    nodes = [(topics.DEFAULT_NAMESPACE, role) for role in ROLE_NAMES]
    for scenario in ('paper_6_2', 'paper_6_3', 'paper_6_3_realistic'):
        paths = scenario_files(scenario)
        expected = rclpy_parameters(paths, nodes, domain)
        assert len(expected[topics.DEFAULT_NAMESPACE, 'controller']) > 20
        assert_same(expected, ours(paths, nodes))


def test_the_bringup_files_give_the_graph_the_offline_parameters(domain, tmp_path):
    """vr_uav_bringup's OUT/params/ read by rclpy == the offline runner's resolution."""
    extra = write_files(tmp_path, ['/vr_uav/controller:\n  ros__parameters:\n    gains:\n'
                                   '      nu: 4.0\n/**:\n  ros__parameters: {duration_s: 3.0}\n'])
    args = Namespace(scenario='paper_6_3', controller='smc', vehicle='quav', wind_scale=2.0,
                     seed=3, control_rate=125.0, params_file=[str(extra[0])],
                     out=tmp_path / 'out', mode='lockstep')
    files = bringup.parameter_files(args, tmp_path / 'params')
    merged = resolve_parameters(args)
    nodes = [(topics.DEFAULT_NAMESPACE, role) for role in ROLE_NAMES]
    graph = rclpy_parameters(files, nodes, domain)
    for node in nodes:
        offline = {key: plain(value) for key, value in
                   node_parameters(merged, node[1], node[0]).items()}
        assert graph[node] == {**offline, 'wait_for_recorder': ('bool', True)}, node
    controller = graph[topics.DEFAULT_NAMESPACE, 'controller']
    assert (controller['controller'], controller['gains.nu'], controller['seed']) == (
        ('str', 'smc'), ('float', 4.0), ('int', 3))
    assert graph[topics.DEFAULT_NAMESPACE, 'wind']['wind_scale'] == ('float', 2.0)


SECTION = st.sampled_from(['/**', '**', '/**/controller', '/vr_uav/controller',
                           'vr_uav/controller', '/uav2/controller', 'controller', '/controller',
                           '/vr_uav/*', '/*/controller', '*', '/vr_uav/**', '/**/*', '/*',
                           '/**/plant', '/a/*/controller', '/**/b/controller'])
# One type per name: rcl keeps one value per type, so a type change is refused (below).
VALUES = {'a': st.integers(-5, 5), 'b': st.sampled_from([0.5, -1.5, 2.0, 3.25]),
          's': st.sampled_from(['arcfc', 'smc', 'x y']), 'f': st.booleans(),
          'v': st.lists(st.sampled_from([0.5, 1.0, -2.0]), min_size=1, max_size=3)}
NESTED_VALUES = {'a': st.integers(-5, 5), 'b': st.sampled_from([0.25, 4.0])}
PARAMETERS = st.fixed_dictionaries({}, optional={
    **VALUES, 'gains': st.fixed_dictionaries({}, optional=NESTED_VALUES).filter(bool)})
FILES = st.lists(st.lists(st.tuples(SECTION, PARAMETERS), min_size=1, max_size=4),
                 min_size=1, max_size=3)


def render(sections):
    """A file's text; JSON flow maps and quoted names are YAML, repeated names kept."""
    return ''.join(f'{json.dumps(name)}:\n  ros__parameters: {json.dumps(parameters)}\n'
                   for name, parameters in sections)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(files=FILES)
def test_generated_files_resolve_like_rclpy(domain, files):
    with tempfile.TemporaryDirectory() as folder:
        paths = write_files(folder, [render(sections) for sections in files])
        assert_same(rclpy_parameters(paths, NODES, domain), ours(paths, NODES))


@pytest.mark.parametrize(('text', 'sentence'), [
    ('a-b:\n  ros__parameters: {x: 1}\n', "section 'a-b' is not a node name rcl accepts: "
                                          "it has token 'a-b'"),
    ('/vr_uav/1x:\n  ros__parameters: {x: 1}\n', "token '1x'"),
    ('/vr_uav//controller:\n  ros__parameters: {x: 1}\n',
     'it has an empty token \\(a repeated or trailing /\\)'),
    ('/vr_*/controller:\n  ros__parameters: {x: 1}\n', "token 'vr_\\*'"),
    ('/vr_uav/:\n  ros__parameters: {x: 1}\n', "section '/vr_uav/' is not a node name"),
    ('/**:\n  ros__parameters:\n', "section '/\\*\\*': ros__parameters must map names to "
                                   'values \\(got None; rcl refuses it\\)'),
    ('/**:\n  ros__parameters:\n    g: {}\n    a: 1\n', 'parameter g is an empty map'),
    ('vr_uav:\n  ros__parameters: {a: 1}\n  controller:\n    ros__parameters: {b: 2}\n',
     "section 'vr_uav' must hold exactly one key, ros__parameters"),
    ('/**:\n  ros__parameters:\n    a: &one 1\n    b: *one\n',
     'not valid YAML at line 4, column 8: rcl does not support aliases'),
])
def test_what_rcl_refuses_is_refused_with_one_sentence(domain, tmp_path, text, sentence):
    paths = write_files(tmp_path, [text])
    with pytest.raises(Exception, match="Couldn't parse params file"):
        rclpy_parameters(paths, NODES[:1], domain)
    with pytest.raises(MsgsError, match=sentence):
        read_params_files(paths)


@pytest.mark.parametrize(('texts', 'rclpy_reads', 'sentence'), [
    (['/**:\n  ros__parameters: {a: 1}\n', '/**:\n  ros__parameters: {a: 2.5}\n'],
     ('int', 1), r'section \'/\*\*\'.*parameter a was 1 \(int\) and is set again as 2.5 '
                 r'\(float\); rcl keeps both and the node would read 1'),
    (['/**:\n  ros__parameters: {a: [1, 2]}\n/**:\n  ros__parameters: {a: x}\n'],
     ('str', 'x'), r"parameter a was \[1, 2\] \(list of int\) and is set again as 'x' \(str\); "
                   r"rcl keeps both and the node would read 'x'"),
])
def test_a_type_change_in_one_section_is_refused(domain, tmp_path, texts, rclpy_reads,
                                                 sentence):
    """rcl keeps one value per type in a section and rclpy reads them in a fixed type order,
    so the later value may be ignored: refused rather than guessed."""
    paths = write_files(tmp_path, texts)
    assert rclpy_parameters(paths, NODES[:1], domain)[NODES[0]]['a'] == rclpy_reads
    with pytest.raises(MsgsError, match=sentence):
        read_params_files(paths)
