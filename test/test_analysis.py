"""vr_uav_analyze: exact metrics of a bag of known content, the figures' plotted data, skips
and bad input."""
import json
from pathlib import Path
import re
import struct

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control import analyze, figures
from vr_uav_control.flight_log import graph_stream, load_flight
from vr_uav_control.kinematics import quaternion_from_euler
from vr_uav_control.metrics import compute_metrics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.bag import BagReader, BagWriter
from vr_uav_msgs_py.params_file import description
from vr_uav_msgs_py.topics import JOINT_NAMES, SPIN_JOINTS

RATE_HZ = 100.0
TICKS = 200                     # 2 s at 100 Hz
TICK_NS = 10_000_000
THRUST_COEFF = 3.447e-5         # N/(rad/s)^2
REFERENCE_EULER = np.array([0.1, 0.2, 0.3])   # rad
SQUARE_MEAN_N, SQUARE_AMPLITUDE_N = 16.0, 0.5
RAMP_START_N, RAMP_SLOPE_N = 10.0, 0.01       # N, N per tick
NS = '/vr_uav'
ALL_TOPICS = ('odom', 'reference', 'actuator_cmd', 'unallocated', 'wind', 'eta_hat')


def known_arrays(scale=1.0):
    """Everything the known bag holds, by tick k (arrays of shape (TICKS, ...))."""
    k = np.arange(TICKS)
    t = k / RATE_HZ
    sign = np.where(k % 2 == 0, 1.0, -1.0)
    moving = k < 100
    ref_position = np.column_stack((0.01 * np.minimum(k, 99), np.zeros(TICKS),
                                    np.full(TICKS, 2.0)))
    ref_velocity = np.column_stack((moving * 1.0, np.zeros(TICKS), np.zeros(TICKS)))
    position_error = scale * np.column_stack((
        np.full(TICKS, 0.01), 0.02 * np.sin(np.pi * k / 10), np.where(k < 150, 0.0, -0.03)))
    attitude_error = scale * np.column_stack((
        np.full(TICKS, np.radians(1.0)), np.radians(2.0) * sign, np.zeros(TICKS)))
    thrust = np.column_stack((SQUARE_MEAN_N + SQUARE_AMPLITUDE_N * sign, np.full(TICKS, 16.0),
                              RAMP_START_N + RAMP_SLOPE_N * k, 16.0 + 0.25 * sign))
    unallocated = np.zeros((TICKS, 6))
    unallocated[50:80, 0] = 0.01
    return {
        't': t, 'ref_position': ref_position, 'ref_velocity': ref_velocity,
        'position': ref_position + position_error,
        'euler': REFERENCE_EULER + attitude_error,
        'position_error': position_error, 'attitude_error': attitude_error,
        'thrust': thrust, 'unallocated': unallocated,
        'alpha': 0.1 * np.outer(np.sin(2 * np.pi * t), np.arange(1, 5)),
        'beta': -0.05 * np.outer(np.ones(TICKS), np.arange(1, 5)),
        'wind': np.column_stack((np.outer(np.sin(t), [1.0, 2.0, 3.0]),
                                 np.outer(np.cos(t), [0.1, 0.2, 0.3]))),
        'eta_hat': np.where(k < 100, 0.5 + 0.01 * k, 1.49 - 0.005 * (k - 99)),
    }


def _descriptions(controller, vehicle):
    common = {'scenario': 'known', 'seed': 7, 'vehicle_kind': vehicle,
              'control_rate_hz': RATE_HZ, 'vehicle.thrust_coeff': THRUST_COEFF}
    return [description('plant', common), description('wind', {**common, 'wind_scale': 1.5}),
            description('controller', {**common, 'controller': controller})]


def _tick_messages(data, k, stamp, included):
    messages = []
    if 'odom' in included:
        messages.append(('odom', conv.odom_to_msg(
            stamp, data['position'][k], quaternion_from_euler(data['euler'][k]), np.zeros(3),
            np.zeros(3))))
    if 'reference' in included:
        messages.append(('reference', conv.reference_to_msg(
            stamp, data['ref_position'][k], quaternion_from_euler(REFERENCE_EULER),
            data['ref_velocity'][k], np.zeros(3), np.zeros(3), np.zeros(3))))
    if 'actuator_cmd' in included:
        messages.append(('actuator_cmd', conv.actuators_to_msg(
            stamp, data['thrust'][k], data['alpha'][k], data['beta'][k], np.zeros(4))))
    if 'unallocated' in included:
        messages.append(('allocator/unallocated', conv.wrench_to_msg(
            stamp, data['unallocated'][k, :3], data['unallocated'][k, 3:], 'base_link')))
    if 'wind' in included:
        messages.append(('wind/wrench', conv.wrench_to_msg(
            stamp, data['wind'][k, :3], data['wind'][k, 3:], 'world')))
    if 'eta_hat' in included:
        messages.append(('controller/eta_hat', conv.float64_to_msg(data['eta_hat'][k])))
    return messages


def write_known_bag(bag_dir, controller='arcfc', vehicle='vr_uav', scale=1.0,
                    included=ALL_TOPICS, extra=lambda k: ()):
    """A bag of TICKS ticks holding known_arrays(scale); returns those arrays.

    extra(k): (relative topic, rclpy message or CDR bytes, log time ns) written after tick
    k's messages.
    """
    data = known_arrays(scale)
    with BagWriter(bag_dir) as bag:
        for document in _descriptions(controller, vehicle):
            bag.write_msg(f'{NS}/description', conv.description_to_msg(document), 0)
        for k in range(TICKS):
            stamp = k * TICK_NS
            bag.write_msg('/clock', conv.clock_to_msg(stamp), stamp)
            for topic, msg in _tick_messages(data, k, stamp, included):
                bag.write_msg(f'{NS}/{topic}', msg, stamp)
            for topic, msg, log_time_ns in extra(k):
                if isinstance(msg, bytes):
                    bag.write(f'{NS}/{topic}', msg, log_time_ns)
                else:
                    bag.write_msg(f'{NS}/{topic}', msg, log_time_ns)
    return data


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """{label: (bag_dir, known arrays)} of three bags: ARCFC and SMC VR-UAV, CFC QUAV."""
    root = tmp_path_factory.mktemp('analysis')
    specs = {'ARCFC, VR-UAV': ('arcfc', 'vr_uav', 1.0), 'SMC, VR-UAV': ('smc', 'vr_uav', 2.0),
             'CFC, QUAV': ('cfc', 'quav', 3.0)}
    return {label: (root / controller / 'bag', write_known_bag(root / controller / 'bag',
                                                               controller, vehicle, scale))
            for label, (controller, vehicle, scale) in specs.items()}


@pytest.fixture(scope='module')
def runs(bags):
    return figures.label_runs([load_flight(bag_dir) for bag_dir, _ in bags.values()])


def test_metrics_of_the_known_bag_are_exact(bags):
    metrics = compute_metrics(load_flight(bags['ARCFC, VR-UAV'][0]))
    assert {key: metrics[key] for key in ('scenario', 'controller', 'vehicle', 'seed',
                                          'wind_scale', 'duration_s', 'control_rate_hz')} == {
        'scenario': 'known', 'controller': 'arcfc', 'vehicle': 'vr_uav', 'seed': 7,
        'wind_scale': 1.5, 'duration_s': 2.0, 'control_rate_hz': RATE_HZ}
    close = dict(rtol=1e-9, atol=1e-12)
    # constant 10 mm; sine of 20 mm over 10 whole periods; -30 mm over the last quarter
    np.testing.assert_allclose(metrics['rms_position_error_m'],
                               [0.01, 0.02 / np.sqrt(2), 0.03 * np.sqrt(0.25)], **close)
    np.testing.assert_allclose(metrics['max_position_error_m'], [0.01, 0.02, 0.03], **close)
    np.testing.assert_allclose(metrics['rms_attitude_error_deg'], [1.0, 2.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(metrics['max_attitude_error_deg'], [1.0, 2.0, 0.0], atol=1e-9)
    # after the reference stops (tick 100) the sine peaks at tick 105
    np.testing.assert_allclose(metrics['max_horizontal_drift_m'], np.hypot(0.01, 0.02), **close)
    # 5-sample centred mean (50 ms at 100 Hz, edges padded with the end value): an alternating
    # +-a deviates by 4a/5 inside, 2a/5 and 6a/5 at either end; a ramp of slope b by 3b/5 and
    # b/5 at either end only.
    square = np.sqrt((196 * 16 + 2 * 4 + 2 * 36) / 25 / TICKS)
    ramp = np.sqrt((2 * 9 + 2 * 1) / 25 / TICKS)
    np.testing.assert_allclose(
        metrics['thrust_hf_rms_n'],
        [SQUARE_AMPLITUDE_N * square, 0.0, RAMP_SLOPE_N * ramp, 0.25 * square], **close)
    # |diff| summed over the span (TICKS - 1) / RATE_HZ
    np.testing.assert_allclose(metrics['thrust_total_variation_n_per_s'],
                               [2 * SQUARE_AMPLITUDE_N * RATE_HZ, 0.0, RAMP_SLOPE_N * RATE_HZ,
                                2 * 0.25 * RATE_HZ], **close)
    assert metrics['eta_hat_max'] == pytest.approx(1.49, abs=1e-12)
    assert metrics['eta_hat_final'] == pytest.approx(0.99, abs=1e-12)
    assert metrics['saturated_fraction'] == 30 / TICKS


def _foreign_messages(k):
    """(relative topic, rclpy message or CDR bytes, log time ns) a foreign node adds after tick
    k's messages; each comment names why the analysis skips it."""
    stamp = k * TICK_NS
    nan4 = np.full(4, np.nan)
    three = JointState(name=['a', 'b', 'c'], position=[1.0] * 3, velocity=[1.0] * 3,
                       effort=[1.0] * 3)
    three.header.stamp = conv.stamp_to_msg(stamp + TICK_NS)
    no_point = MultiDOFJointTrajectory()
    no_point.header.stamp = conv.stamp_to_msg(stamp)
    odom = conv.odom_to_msg(stamp, [9.0, 9.0, 9.0], [1, 0, 0, 0], np.zeros(3), np.zeros(3))
    wind = conv.wrench_to_msg(stamp + TICK_NS, [50.0, 0, 0], [0, 0, 0], 'world')
    return {
        20: [('odom', conv.odom_to_msg(0, [9.0] * 3, [1, 0, 0, 0], np.zeros(3), np.zeros(3)),
              0)],                                                      # duplicate stamp
        30: [('odom', odom, stamp),                                     # duplicate stamp
             ('controller/eta_hat', conv.float64_to_msg(99.0), stamp)],  # duplicate stamp
        40: [('odom', serialize_message(odom)[:60], stamp)],            # malformed: cut
        50: [('odom', conv.odom_to_msg(150 * TICK_NS, [9.0] * 3, [1, 0, 0, 0], np.zeros(3),
                                       np.zeros(3)), 150 * TICK_NS)],  # duplicate: ahead
        # written before the graph's own tick k + 1: refused by content, not by order
        60: [('actuator_cmd', three, stamp + TICK_NS),                  # malformed: 3 joints
             ('actuator_cmd', conv.actuators_to_msg(stamp + TICK_NS, nan4, nan4, nan4, nan4),
              stamp + TICK_NS),                                         # malformed: NaN
             ('actuator_cmd', JointState(), 0),                         # malformed: empty
             ('wind/wrench', wind, stamp + TICK_NS)],                   # duplicate stamp
        70: [('reference', no_point, stamp),                            # malformed: no point
             ('wind/wrench', conv.wrench_to_msg(stamp + 5, [0, 0, 0], [0, 0, 0], 'world'),
              stamp + 5),                                               # off the ticks: kept
             ('wind/wrench', b'\x00\x00\x00\x00' + b'\xff' * 40, 0)],   # malformed: bytes
        80: [('wind/wrench', conv.wrench_to_msg(3 * TICK_NS + 1, [0, 0, 0], [0, 0, 0],
                                                'world'), 3 * TICK_NS)],  # out of order
    }.get(k, [])


def test_foreign_and_malformed_messages_are_skipped_with_counts_and_the_metrics_stay(
        bags, tmp_path):
    """The known ARCFC bag with a foreign node's messages in it: every one is skipped and
    counted by reason, except the one stamped between two ticks (a limit of the rule), and
    the metrics are the clean bag's."""
    bag_dir = tmp_path / 'bag'
    data = write_known_bag(bag_dir, 'arcfc', 'vr_uav', 1.0, extra=_foreign_messages)
    log = load_flight(bag_dir)
    assert log.skipped == {
        f'{NS}/odom': {'duplicate stamp': 3, 'malformed': 1},
        f'{NS}/controller/eta_hat': {'duplicate stamp': 1},
        f'{NS}/actuator_cmd': {'malformed': 3},
        f'{NS}/reference': {'malformed': 1},
        f'{NS}/wind/wrench': {'duplicate stamp': 1, 'malformed': 1, 'out of order': 1}}
    assert len(log.wind_wrench) == TICKS + 1   # the message stamped between two ticks
    clean = compute_metrics(load_flight(bags['ARCFC, VR-UAV'][0]))
    metrics = compute_metrics(log)
    assert metrics.pop('skipped_messages') == log.skipped
    assert clean.pop('skipped_messages') == {}
    assert metrics == clean
    np.testing.assert_array_equal(log.thrust_cmd.values, data['thrust'])


@pytest.mark.parametrize(('stamps', 'kept', 'skipped'), [
    ([1, 2, 3], [0, 1, 2], {}),
    ([], [], {}),
    ([1, 2, 2, 3], [0, 1, 3], {'duplicate stamp': 1}),        # the first one wins
    ([1, 2, 9, 3, 4, 5], [0, 1, 3, 4, 5], {'out of order': 1}),  # ahead
    ([1, 2, 3, 0, 4], [0, 1, 2, 4], {'out of order': 1}),      # stale
    ([5, 1, 2, 3, 6], [1, 2, 3, 4], {'out of order': 1}),      # ahead, first of all
    ([1, 3, 3, 2, 4, 1], [0, 1, 4], {'duplicate stamp': 2, 'out of order': 1}),
])
def test_the_graph_stream_is_the_longest_run_of_growing_first_stamps(stamps, kept, skipped):
    positions, counts = graph_stream(stamps)
    assert positions.tolist() == kept
    assert counts == skipped


def png_size(path):
    """(width, height) px of a PNG, after checking its signature and IHDR chunk."""
    head = Path(path).read_bytes()[:24]
    assert head[:8] == b'\x89PNG\r\n\x1a\n'
    assert head[12:16] == b'IHDR'
    return struct.unpack('>II', head[16:24])


def _assert_series(plotted, key, t_s, values):
    assert key in plotted, f'{key} not plotted; plotted: {sorted(plotted)}'
    np.testing.assert_allclose(plotted[key][0], t_s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plotted[key][1], values, rtol=1e-12, atol=1e-9)


def test_labels_come_from_the_descriptions(runs):
    assert [run.label for run in runs] == ['ARCFC, VR-UAV', 'SMC, VR-UAV', 'CFC, QUAV']


def test_fig07_plots_both_vehicles_and_the_reference(runs, bags, tmp_path):
    plotted = figures.fig07_vr_vs_quav(runs, tmp_path / 'f.png')
    vr, quav = bags['ARCFC, VR-UAV'][1], bags['CFC, QUAV'][1]
    _assert_series(plotted, ('x', 'CFC, QUAV'), quav['t'], quav['position'][:, 0])
    _assert_series(plotted, ('z', 'ARCFC, VR-UAV'), vr['t'], vr['position'][:, 2])
    _assert_series(plotted, ('pitch', 'CFC, QUAV'), quav['t'], np.degrees(quav['euler'][:, 1]))
    _assert_series(plotted, ('roll', 'reference'), vr['t'],
                   np.full(TICKS, np.degrees(REFERENCE_EULER[0])))
    assert {panel for panel, _ in plotted} == {'x', 'y', 'z', 'roll', 'pitch'}
    assert png_size(tmp_path / 'f.png') >= (600, 400)


def test_fig08_plots_the_tilts_in_degrees(runs, bags, tmp_path):
    plotted = figures.fig08_tilt_angles(runs, tmp_path / 'f.png')
    known = bags['ARCFC, VR-UAV'][1]
    for i in range(4):
        _assert_series(plotted, ('alpha', f'alpha_{i + 1}'), known['t'],
                       np.degrees(known['alpha'][:, i]))
        _assert_series(plotted, ('beta', f'beta_{i + 1}'), known['t'],
                       np.degrees(known['beta'][:, i]))


def test_fig09_plots_the_wind_wrench(runs, bags, tmp_path):
    plotted = figures.fig09_wind(runs, tmp_path / 'f.png')
    known = bags['ARCFC, VR-UAV'][1]
    for axis, letter in enumerate('xyz'):
        _assert_series(plotted, ('force', f'force {letter}'), known['t'], known['wind'][:, axis])
        _assert_series(plotted, ('torque', f'torque {letter}'), known['t'],
                       known['wind'][:, 3 + axis])


def test_fig10_plots_the_six_errors_of_each_vr_uav_controller(runs, bags, tmp_path):
    plotted = figures.fig10_tracking_errors(runs, tmp_path / 'f.png')
    for label in ('ARCFC, VR-UAV', 'SMC, VR-UAV'):
        known = bags[label][1]
        for axis, panel in enumerate(('x', 'y', 'z')):
            _assert_series(plotted, (panel, label), known['t'], known['position_error'][:, axis])
        for axis, panel in enumerate(('roll', 'pitch', 'yaw')):
            _assert_series(plotted, (panel, label), known['t'],
                           np.degrees(known['attitude_error'][:, axis]))
    assert not any(label == 'CFC, QUAV' for _, label in plotted)


def test_fig11_plots_thrust_over_the_thrust_coefficient_unsmoothed(runs, bags, tmp_path):
    plotted = figures.fig11_thrust_inputs(runs, tmp_path / 'f.png')
    known = bags['SMC, VR-UAV'][1]
    for rotor in range(4):
        _assert_series(plotted, (f'F{rotor + 1}', 'SMC, VR-UAV'), known['t'],
                       known['thrust'][:, rotor] / THRUST_COEFF)


def test_fig12_plots_eta_hat_of_arcfc_only(runs, bags, tmp_path):
    plotted = figures.fig12_eta_hat(runs, tmp_path / 'f.png')
    known = bags['ARCFC, VR-UAV'][1]
    assert list(plotted) == [('eta_hat', 'ARCFC, VR-UAV')]
    _assert_series(plotted, ('eta_hat', 'ARCFC, VR-UAV'), known['t'], known['eta_hat'])


def test_analyze_writes_metrics_report_and_every_figure(bags, tmp_path, capsys):
    bag_dirs = [bag_dir for bag_dir, _ in bags.values()]
    # a run folder (holding bag/) is accepted as well as the bag folder itself
    argv = [str(bag_dirs[0].parent), *map(str, bag_dirs[1:]), '--out', str(tmp_path / 'r'),
            '--workers', '2']
    assert analyze.main(argv) == 0
    metrics = json.loads((tmp_path / 'r' / 'metrics.json').read_text())
    expected = [compute_metrics(load_flight(bag_dir)) for bag_dir in bag_dirs]
    assert [m['controller'] for m in metrics] == ['arcfc', 'smc', 'cfc']
    assert [set(m) for m in metrics] == [set(e) for e in expected]
    assert metrics[0]['rms_position_error_m'] == expected[0]['rms_position_error_m']
    report = (tmp_path / 'r' / 'report.md').read_text()
    for file_name, caption, _ in figures.FIGURES:
        assert png_size(tmp_path / 'r' / file_name) >= (600, 400)
        assert f'![{caption}]({file_name})' in report
    assert '| ARCFC, VR-UAV | known | 7 | 1.5 | 10.00, 14.14, 15.00 | 1.000, 2.000, 0.000 |' in (
        report)
    assert 'was not drawn' not in report


def test_missing_topics_skip_their_figures_with_one_sentence(tmp_path, capsys):
    bag_dir = tmp_path / 'run' / 'bag'
    write_known_bag(bag_dir, included=('odom', 'reference', 'actuator_cmd', 'unallocated'))
    assert analyze.main([str(bag_dir), '--out', str(tmp_path / 'r'), '--workers', '1']) == 0
    sentences = [
        'fig07_vr_vs_quav.png was not drawn: no bag of vehicle quav (QUAV) was given.',
        'fig09_wind.png was not drawn: no bag has /vr_uav/wind/wrench.',
        'fig12_eta_hat.png was not drawn: no ARCFC bag has /vr_uav/controller/eta_hat.']
    report = (tmp_path / 'r' / 'report.md').read_text()
    printed = capsys.readouterr().out
    for sentence in sentences:
        assert f'- {sentence}' in report
        assert sentence in printed
    drawn = {path.name for path in (tmp_path / 'r').glob('*.png')}
    assert drawn == {'fig08_tilt_angles.png', 'fig10_tracking_errors.png',
                     'fig11_thrust_inputs.png'}


def _one_sentence(stderr):
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith('vr_uav_analyze: ')
    return lines[0]


def test_a_corrupt_bag_exits_2_with_one_sentence(tmp_path, capsys):
    bag_dir = tmp_path / 'bag'
    write_known_bag(bag_dir)
    mcap = bag_dir / 'bag_0.mcap'
    mcap.write_bytes(mcap.read_bytes()[:-200])
    assert analyze.main([str(bag_dir), '--out', str(tmp_path / 'r')]) == 2
    line = _one_sentence(capsys.readouterr().err)
    assert 'is truncated or corrupt' in line and str(mcap) in line
    assert not (tmp_path / 'r').exists()


def test_a_foreign_folder_exits_2_with_one_sentence(tmp_path, capsys):
    (tmp_path / 'photos').mkdir()
    (tmp_path / 'photos' / 'a.txt').write_text('not a bag')
    assert analyze.main([str(tmp_path / 'photos'), '--out', str(tmp_path / 'r')]) == 2
    line = _one_sentence(capsys.readouterr().err)
    assert line == (f'vr_uav_analyze: {tmp_path / "photos"} is not a rosbag2 bag (no '
                    'metadata.yaml) nor a run folder holding one in bag/')


def _resolve(msg, field_path):
    """Value of a Foxglove message path's field part ('pose.position.x', 'effort[3]')."""
    value = msg
    for step in re.finditer(r'([A-Za-z_]\w*)(?:\[(\d+)\])?', field_path):
        value = getattr(value, step.group(1))
        if step.group(2) is not None:
            value = value[int(step.group(2))]
    return value


def _panels(node):
    if isinstance(node, str):
        return [node]
    return _panels(node['first']) + _panels(node['second'])


def test_foxglove_layout_paths_resolve_on_a_recorded_bag(bags):
    layout = json.loads((Path(__file__).parent.parent / 'config' / 'foxglove_layout.json')
                        .read_text(encoding='utf-8'))
    assert sorted(_panels(layout['layout'])) == sorted(layout['configById'])
    reader = BagReader(bags['ARCFC, VR-UAV'][0])
    first = {}
    for topic, _, msg in reader.messages():
        first.setdefault(topic, msg)
    resolved = []
    plots = [panel for name, panel in layout['configById'].items() if name.startswith('Plot!')]
    for panel in plots:
        for series in panel['paths']:
            topic, _, field_path = series['value'].partition('.')
            value = _resolve(first[topic], field_path.split('.@')[0])
            resolved.append(series['value'])
            assert not isinstance(value, (str, bytes))
    # the tilt series are JointState positions of rotorI_alpha / rotorI_beta, in that order
    tilts = [s['value'] for s in layout['configById']['Plot!tilts']['paths']]
    assert [int(re.search(r'position\[(\d+)\]', v).group(1)) for v in tilts] == [
        JOINT_NAMES.index(f'rotor{i}_{axis}') for i in range(1, 5) for axis in ('alpha', 'beta')]
    thrusts = [s['value'] for s in layout['configById']['Plot!thrusts']['paths']]
    assert thrusts == [f'/vr_uav/actuator_cmd.effort[{JOINT_NAMES.index(name)}]'
                       for name in SPIN_JOINTS]
    assert len(resolved) == 25  # 6 position, 6 attitude, 4 thrust, 8 tilt, eta_hat
    # besides the plots, one 3D panel (its topics: test_markers, on a bag that has them)
    assert sorted(layout['configById']) == sorted(['3D!vr_uav', *(
        name for name in layout['configById'] if name.startswith('Plot!'))])
