"""First steps and bad input (issue 24): a params file naming a parameter no vr_uav node
declares, in any section, is refused by every tool with the nodes' sentence before any run
starts; the installed tools and nodes find their share directory without AMENT_PREFIX_PATH.

The tools run as subprocesses (their real exit code and stderr). The bring-up refuses before
it starts a node, so no DDS traffic is made here unless the check is broken.
"""
import os
from pathlib import Path
import subprocess
import sys

from conftest import SOURCE_ROOT
import pytest
import yaml

from vr_uav_msgs_py import install, parameters
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.msg_definitions import message_definition
from vr_uav_msgs_py.parameters import ParamSpec
from vr_uav_msgs_py.params_file import (
    config_dir,
    refuse_unknown_parameters,
    section_node,
    unknown_parameter,
)

NAMESPACE = '/vr_uav'
SENTENCE = 'no vr_uav node declares it'
# (section, parameters, the name refused, the node the sentence names). `faults.rotorr` and
# `faultz`: a group no node declares (the offline stack ignored them before issue 24).
UNKNOWN = (
    ('/**/plant', {'faults': {'rotorr': 3, 'at_ss': 7.3}}, 'faults.at_ss', 'plant'),
    ('/**', {'faultz': 3}, 'faultz', '/**'),
    ('/**/controller', {'gains': {'nuu': 1.0}}, 'gains.nuu', 'controller'),
    ('/vr_uav/wind', {'wind': {'dryden': {'wind_sped_20ft_mps': 1.0}}},
     'wind.dryden.wind_sped_20ft_mps', 'wind'),
    ('/**/setpoint', {'mission': {'x_m': [0.0], 'x_mm': [1.0]}}, 'mission.x_mm', 'setpoint'),
    ('/**/recorder', {'bag_pth': 'x'}, 'bag_pth', 'recorder'),
)


def write_params(path, section, params):
    path.write_text(yaml.safe_dump({section: {'ros__parameters': params}}), encoding='utf-8')
    return path


def the_sentence(path, name, node):
    return f'parameter file {path}: unknown parameter {name} given to node {node}: {SENTENCE}'


# --- the check --------------------------------------------------------------------------

@pytest.mark.parametrize('section, params, name, node', UNKNOWN)
def test_an_unknown_name_in_any_section_is_refused_naming_file_name_and_node(
        tmp_path, section, params, name, node):
    path = write_params(tmp_path / 'bad.yaml', section, params)
    with pytest.raises(MsgsError) as refused:
        refuse_unknown_parameters([config_dir() / 'vr_uav.yaml', path], NAMESPACE)
    assert str(refused.value).startswith(the_sentence(path, name, node)), refused.value


def test_the_closest_declared_name_is_suggested_as_the_nodes_do():
    assert unknown_parameter({'gains.nuu'}, 'controller') == (
        'unknown parameter gains.nuu given to node controller: no vr_uav node declares it; '
        'did you mean gains.nu?')
    assert unknown_parameter({'zzzzzzzz'}, 'plant') == (
        'unknown parameter zzzzzzzz given to node plant: no vr_uav node declares it')
    # the first in sorted order, as the node reports it
    assert unknown_parameter({'b_unknown', 'a_unknown'}, 'plant').startswith(
        'unknown parameter a_unknown ')


def test_declared_names_of_any_node_and_rclpys_own_pass(tmp_path):
    """Every name some node declares is accepted in every section (a `/**/plant` section may
    hold a gain, as plant_node accepts it), and so are rclpy's."""
    every = {spec.name: 1.0 for specs in parameters.ROLE_SPECS.values() for spec in specs}
    every |= dict.fromkeys(parameters.RECORDER_PARAMETERS, 1.0)
    every |= {'use_sim_time': False, 'qos_overrides./clock.publisher.depth': 10}
    for index, section in enumerate(('/**', '/**/plant', '/vr_uav/recorder', '/**/nobody')):
        path = tmp_path / f'{index}.yaml'
        path.write_text(yaml.safe_dump({section: {'ros__parameters': every}}), encoding='utf-8')
        refuse_unknown_parameters([path], NAMESPACE)


def test_the_known_names_are_the_parameter_tables(tmp_path, monkeypatch):
    """A parameter declared in parameters.py is accepted at once, nothing else to update."""
    path = write_params(tmp_path / 'faults.yaml', '/**/plant', {'faults': {'rotorr': 3}})
    with pytest.raises(MsgsError, match='unknown parameter faults.rotorr given to node plant'):
        refuse_unknown_parameters([path], NAMESPACE)
    declared = ParamSpec('faults.rotorr', parameters.INTEGER, '', 'a rotor', low=0, high=3)
    monkeypatch.setitem(parameters.ROLE_SPECS, 'plant', (*parameters.PLANT, declared))
    refuse_unknown_parameters([path], NAMESPACE)


def test_a_section_names_its_one_node_or_itself():
    assert section_node('/**/plant', NAMESPACE) == 'plant'
    assert section_node('/vr_uav/controller', NAMESPACE) == 'controller'
    assert section_node('controller', NAMESPACE) == 'controller'  # root namespace only: none
    assert section_node('/**', NAMESPACE) == '/**'
    assert section_node('/vr_uav/*', NAMESPACE) == '/vr_uav/*'


# --- every tool refuses before any run starts ---------------------------------------------

def tool(module, *argv, env=None, cwd=None):
    environment = {**os.environ, 'PYTHONPATH': str(SOURCE_ROOT)} if env is None else env
    return subprocess.run([sys.executable, '-m', module, *map(str, argv)], env=environment,
                          cwd=cwd, capture_output=True, text=True, timeout=300, check=False)


def run_set(path, scenario_files):
    """A run set of two groups, the second with `scenario_files` (its bad file)."""
    path.write_text(yaml.safe_dump({'runs': [
        {'scenario': 'paper_6_3', 'seeds': [901]},
        {'scenario': 'paper_6_3', 'seeds': [902], 'params_files': scenario_files}]}),
        encoding='utf-8')
    return path


def tool_commands(tmp_path, bad, out):
    """{tool: (module, argv)}, each given the bad file its own way."""
    train = run_set(tmp_path / 'train.yaml', [str(bad)])
    clean_test = tmp_path / 'test.yaml'
    clean_test.write_text(yaml.safe_dump({'runs': [{'scenario': 'paper_6_3', 'seeds': [903]}]}),
                          encoding='utf-8')
    return {
        'vr_uav_offline': ('vr_uav_control.offline', ['--scenario', 'paper_6_3',
                                                      '--params-file', bad, '--out', out]),
        'vr_uav_campaign': ('vr_uav_control.campaign', [
            '--scenario', 'paper_6_3', '--controllers', 'cfc', '--seeds', '1', '--wind-scale', '1',
            '--params-file', bad, '--out', out]),
        'vr_uav_tune': ('vr_uav_control.tune', ['--controller', 'cfc', '--budget', '10',
                                                '--train', train, '--out', out]),
        'vr_uav_compare': ('vr_uav_control.compare', [
            '--set', f'a=cfc:{bad}', '--test', clean_test, '--train', train, '--out', out]),
        'vr_uav_compare (a run set)': ('vr_uav_control.compare', [
            '--set', 'a=cfc', '--test', run_set(tmp_path / 'test2.yaml', [str(bad)]),
            '--train', clean_test, '--out', out]),
        'vr_uav_bringup': ('vr_uav_control.bringup', ['--scenario', 'paper_6_3',
                                                      '--params-file', bad, '--out', out]),
    }


# Each tool with a group no node declares, `faults.*` in the plant's section or `faultz` in
# `/**` (the check itself is the same function for all: every section is tested above).
TOOL_CASES = [('vr_uav_offline', UNKNOWN[0]), ('vr_uav_offline', UNKNOWN[1]),
              ('vr_uav_campaign', UNKNOWN[1]), ('vr_uav_tune', UNKNOWN[0]),
              ('vr_uav_compare', UNKNOWN[1]), ('vr_uav_compare (a run set)', UNKNOWN[0]),
              ('vr_uav_bringup', UNKNOWN[0]), ('vr_uav_bringup', UNKNOWN[1])]


@pytest.mark.parametrize('which, case', TOOL_CASES)
def test_every_tool_refuses_an_unknown_name_with_exit_2_before_any_run(tmp_path, which, case):
    section, params, name, node = case
    bad = write_params(tmp_path / 'experiment.yaml', section, params)
    out = tmp_path / 'out'
    module, argv = tool_commands(tmp_path, bad, out)[which]
    result = tool(module, *argv)
    assert result.returncode == 2, result.stderr
    prog = which.split()[0]
    assert result.stderr.startswith(f'{prog}: {the_sentence(bad, name, node)}'), result.stderr
    assert result.stderr.count('\n') == 1, result.stderr
    assert not out.exists()       # no folder, no bag, no plan: nothing ran


# --- no AMENT_PREFIX_PATH -----------------------------------------------------------------

def installed_environment():
    """This environment without AMENT_PREFIX_PATH and without the source tree on the path:
    what a fresh shell gives the installed console scripts."""
    return {name: value for name, value in os.environ.items()
            if name not in ('AMENT_PREFIX_PATH', 'PYTHONPATH')}


def test_the_installed_offline_runner_needs_no_ament_prefix_path(tmp_path):
    """README's first command from a fresh shell: `.venv/bin/vr_uav_offline --scenario
    paper_6_3 --out X` (installed copy, run outside the source tree)."""
    out = tmp_path / 'X'
    result = subprocess.run([str(Path(sys.prefix) / 'bin' / 'vr_uav_offline'), '--scenario',
                             'paper_6_3', '--out', str(out)], env=installed_environment(),
                            cwd=tmp_path, capture_output=True, text=True, timeout=300,
                            check=False)
    assert result.returncode == 0, result.stderr
    assert (out / 'metrics.json').is_file() and (out / 'bag' / 'metadata.yaml').is_file()
    assert '"scenario": "paper_6_3"' in result.stdout


def test_the_installed_copy_finds_its_share_directory_without_ament_prefix_path(tmp_path):
    """The installed params_file, msg_definitions and bring-up (not this source tree) look
    up the config, a message definition and an executable in a fresh shell's environment."""
    probe = ('from vr_uav_msgs_py.params_file import config_dir\n'
             'from vr_uav_msgs_py.msg_definitions import message_definition\n'
             'from vr_uav_control import bringup\n'
             'print(config_dir()); print(bringup.executable("plant_node"))\n'
             'print(len(message_definition("nav_msgs/msg/Odometry")))\n')
    result = subprocess.run([sys.executable, '-c', probe], env=installed_environment(),
                            cwd=tmp_path, capture_output=True, text=True, timeout=120,
                            check=False)
    assert result.returncode == 0, result.stderr
    config, plant, length = result.stdout.split()
    share = Path(sys.prefix) / 'share' / 'vr_uav_control'
    assert Path(config) == share / 'config' and (share / 'config' / 'vr_uav.yaml').is_file()
    assert Path(plant) == Path(sys.prefix) / 'lib' / 'vr_uav_control' / 'plant_node'
    assert int(length) == len(message_definition('nav_msgs/msg/Odometry'))


def test_an_unset_or_empty_ament_prefix_path_falls_back_to_this_install(monkeypatch):
    for value in (None, ''):
        if value is None:
            monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
        else:
            monkeypatch.setenv('AMENT_PREFIX_PATH', value)
        assert install.share_directory('geometry_msgs') == (
            Path(sys.prefix) / 'share' / 'geometry_msgs')
    # a prefix without the package is passed over
    monkeypatch.setenv('AMENT_PREFIX_PATH', '/nonexistent/prefix')
    assert install.package_prefix('vr_uav_control') == Path(sys.prefix)


MISSING_INSTALL = """
import sys
from pathlib import Path
from vr_uav_control import bringup
from vr_uav_msgs_py import install
install.own_prefixes = lambda: [Path(sys.argv[1])]
sys.exit(bringup.main(sys.argv[2:]))
"""


def test_a_missing_install_is_one_sentence_exit_2(tmp_path, monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    monkeypatch.setattr(install, 'own_prefixes', lambda: [tmp_path])
    with pytest.raises(MsgsError, match=r"^package 'nav_msgs' is not installed in any prefix "
                                        rf'looked in \({tmp_path}: AMENT_PREFIX_PATH, then'):
        install.share_directory('nav_msgs')
    out = tmp_path / 'run'
    environment = {**installed_environment(), 'PYTHONPATH': str(SOURCE_ROOT)}
    result = subprocess.run([sys.executable, '-c', MISSING_INSTALL, str(tmp_path), '--scenario',
                             'paper_6_3', '--out', str(out)], env=environment,
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("vr_uav_bringup: package 'vr_uav_control' is not "
                                    f'installed in any prefix looked in ({tmp_path}: '), (
        result.stderr)
    assert result.stderr.count('\n') == 1 and not out.exists()


def test_the_launch_files_check_refuses_it_too(tmp_path):
    """launch/sim.launch.py runs graph_plan.check_run on its arguments before any node."""
    from vr_uav_control import graph_plan
    bad = write_params(tmp_path / 'experiment.yaml', '/**', {'faultz': 3})
    options, bag = graph_plan.launch_options({'scenario': 'paper_6_3', 'params_file': str(bad),
                                              'bag': str(tmp_path / 'bag')})
    with pytest.raises(MsgsError) as refused:
        graph_plan.check_run(options, bag)
    assert str(refused.value).startswith(the_sentence(bad, 'faultz', '/**'))
    assert not bag.exists()
