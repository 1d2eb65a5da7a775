"""Parameter files and config -> core builders: resolution and clear errors."""
import math

import pytest

from vr_uav_control.errors import ControlError
from vr_uav_control.scenario import build_controller, build_trajectory
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.params_file import (
    nest,
    node_parameters,
    read_params_files,
    scenario_files,
    section_applies,
)
from vr_uav_sim.builders import Timing, actuator_params
from vr_uav_sim.errors import SimError

NAMESPACE = '/vr_uav'     # the graph's (topics.DEFAULT_NAMESPACE)


def write(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def test_scenario_overrides_base_and_nests_dotted_names():
    merged = read_params_files(scenario_files('paper_6_3'))
    controller = node_parameters(merged, 'controller', NAMESPACE)
    assert controller['controller'] == 'arcfc'
    assert controller['gains.nu'] == 5.0
    assert node_parameters(merged, 'plant', NAMESPACE)['uncertainty_profile'] == 'paper_6_3'
    assert node_parameters(merged, 'plant', NAMESPACE)['control_rate_hz'] == 250.0
    assert nest(controller, 'gains')['K'] == [2.0, 2.0, 2.0, 5.0, 5.0, 5.0]


def test_every_shipped_scenario_builds(tmp_path):
    for name in ('paper_6_2', 'paper_6_3', 'paper_6_3_realistic'):
        merged = read_params_files(scenario_files(name))
        trajectory, _ = build_trajectory(node_parameters(merged, 'setpoint', NAMESPACE))
        assert trajectory.end_s == 12.0


def test_malformed_yaml_names_file_and_line(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    a: [1.0, 2.0\n')
    with pytest.raises(MsgsError, match=r'p.yaml is not valid YAML at line \d+'):
        read_params_files([path])


def test_section_without_ros_parameters(tmp_path):
    path = write(tmp_path, 'controller:\n  nu: 1.0\n')
    with pytest.raises(MsgsError, match="section 'controller' must hold exactly one key"):
        read_params_files([path])


def test_mixed_type_list_is_refused(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    gains:\n      K: [1, 2.0]\n')
    with pytest.raises(MsgsError, match='parameter gains.K mixes types'):
        read_params_files([path])


def test_unknown_scenario_lists_known_ones():
    with pytest.raises(MsgsError, match="scenario 'nope' not found.*paper_6_2"):
        scenario_files('nope')


@pytest.mark.parametrize('rate, dt, needle', [
    (300.0, 0.001, 'control_rate_hz 300.0 must divide the plant rate 1000 Hz'),
    (2000.0, 0.001, 'control_rate_hz 2000.0 must divide'),
    (-1.0, 0.001, 'control_rate_hz must be > 0'),
    (250.0, math.nan, 'plant_dt_s must be a finite number'),
])
def test_rates_that_do_not_divide(rate, dt, needle):
    with pytest.raises(SimError, match=needle):
        Timing(rate, dt, 20.0)


def test_timing_of_the_default():
    timing = Timing(250.0, 0.001, 20.0)
    assert (timing.substeps, timing.period_ns, timing.tick_count) == (4, 4_000_000, 5000)


def test_nan_gain_from_config_names_it():
    merged = read_params_files(scenario_files('paper_6_3'))
    params = node_parameters(merged, 'controller', NAMESPACE)
    params['gains.sigma2'] = math.nan
    with pytest.raises(ControlError, match='gains.sigma2 must be finite'):
        build_controller(params)


def test_zero_means_no_limit_and_degrees_convert():
    limits = actuator_params({'actuators.tilt_max_deg': 45.0, 'actuators.thrust_max_n': 0.0})
    assert limits.tilt_max_rad == pytest.approx(math.pi / 4)
    assert math.isinf(limits.thrust_max_n)
    with pytest.raises(SimError, match='actuators.max_thrust is not a known parameter'):
        actuator_params({'actuators.max_thrust': 3.0})


def test_infeasible_mission_pose_is_refused_with_the_reason():
    merged = read_params_files(scenario_files('paper_6_3'))
    params = node_parameters(merged, 'setpoint', NAMESPACE)
    params['mission.pitch_deg'] = [0.0, 85.0]
    with pytest.raises(ControlError, match='mission pose 1: goal pitch |85.0| deg must stay '
                                           'below 80 deg'):
        build_trajectory(params)
    params['mission.pitch_deg'] = [0.0, 0.0]
    params['mission.roll_deg'] = [0.0, 70.0]
    with pytest.raises(ControlError, match='cannot be held at a fixed position: it needs tilts '
                                           'beyond the 60.0 deg limit'):
        build_trajectory(params)


@pytest.mark.parametrize(('section', 'fqn', 'applies'), [
    ('/**', '/vr_uav/controller', True), ('**', '/controller', True),
    ('/**/controller', '/vr_uav/controller', True), ('/**/controller', '/controller', True),
    ('/**/controller', '/a/b/controller', True), ('/**/controller', '/vr_uav/plant', False),
    ('/vr_uav/controller', '/vr_uav/controller', True),
    ('vr_uav/controller', '/vr_uav/controller', True),
    ('/vr_uav/controller', '/uav2/controller', False),
    ('controller', '/vr_uav/controller', False), ('controller', '/controller', True),
    ('/vr_uav/*', '/vr_uav/plant', True), ('/vr_uav/*', '/vr_uav/a/plant', False),
    ('/*/controller', '/uav2/controller', True), ('/*/controller', '/controller', False),
    ('/*/controller', '/a/b/controller', False),
    ('*', '/controller', True), ('*', '/vr_uav/controller', False),
    ('/vr_uav/**', '/vr_uav', True), ('/vr_uav/**', '/vr_uav/a/b', True),
    ('/vr_uav/**', '/vr_uav2/x', False),
])
def test_which_sections_apply_to_a_node(section, fqn, applies):
    assert section_applies(section, fqn) is applies


def test_a_section_keeps_its_first_place_whatever_file_writes_it_later(tmp_path):
    base = write(tmp_path, '/**/controller:\n  ros__parameters: {x: 1}\n'
                           '/**:\n  ros__parameters: {x: 2}\n', 'a.yaml')
    later = write(tmp_path, '/**/controller:\n  ros__parameters: {x: 10, y: 10}\n', 'b.yaml')
    merged = read_params_files([base, later])
    assert list(merged) == ['/**/controller', '/**']
    assert node_parameters(merged, 'controller', NAMESPACE) == {'x': 2, 'y': 10}
    assert node_parameters(merged, 'plant', NAMESPACE) == {'x': 2}


def test_maps_above_ros_parameters_join_into_the_node_name(tmp_path):
    path = write(tmp_path, 'vr_uav:\n  controller:\n    ros__parameters: {a: 1}\n'
                           '/:\n  uav2:\n    controller:\n      ros__parameters: {b: 2}\n'
                           '/vr_uav/:\n  plant:\n    ros__parameters: {c: 3}\n')
    merged = read_params_files([path])
    assert merged == {'vr_uav/controller': {'a': 1}, '/uav2/controller': {'b': 2},
                      '/vr_uav/plant': {'c': 3}}
    assert node_parameters(merged, 'controller', '/uav2') == {'b': 2}
    assert node_parameters(merged, 'controller', 'vr_uav') == {'a': 1}
