"""vr_uav_control.markers / markers_ros: the 3D scene every bag carries on `markers`.

Checked in an offline bag (the graph's bag: test_visualizer.py):
frames at rate_hz of sim time, logged at their stamp; each rotor disc's normal is the thrust
direction of the recorded actuator_state tilts of that stamp (1e-6); the body marker's pose is
odom's; the rate's limits.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from vr_uav_control import add_markers, markers
from vr_uav_control.errors import ControlError
from vr_uav_control.markers_ros import marker_pose, markers_by_key
from vr_uav_control.offline import resolve_parameters, run, run_arguments
from vr_uav_msgs_py import cdr
from vr_uav_msgs_py.bag import BagReader
from vr_uav_sim.rotations import rotation_from_quaternion
from vr_uav_sim.vehicle import thrust_directions

DURATION_S = 3.0  # s, the short runs of these tests (test_visualizer too)
MARKERS = '/vr_uav/markers'


def offline_bag(tmp_path, rate_hz=None, scenario='orchard_row'):
    extra = tmp_path / 'short.yaml'
    lines = ['/**:', '  ros__parameters:', f'    duration_s: {DURATION_S}']
    if rate_hz is not None:
        lines += ['/**/visualizer:', '  ros__parameters:', f'    rate_hz: {rate_hz}']
    extra.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    out = tmp_path / f'run_{rate_hz}'
    run(resolve_parameters(run_arguments(scenario, out, params_files=[extra])), out)
    return out / 'bag'


@pytest.fixture(scope='module')
def orchard_bag(tmp_path_factory):
    return offline_bag(tmp_path_factory.mktemp('markers'))


def by_stamp(reader, topic, decode):
    return {decode(data)[0]: decode(data) for _, _, data in reader.raw_messages(topic)}


def test_markers_fall_at_rate_hz_of_sim_time_and_are_logged_at_their_stamp(orchard_bag):
    reader = BagReader(orchard_bag)
    assert reader.topics[MARKERS] == 'visualization_msgs/msg/MarkerArray'
    frames = list(reader.messages(MARKERS))
    stamps = [log_ns for _, log_ns, _ in frames]
    assert stamps == [k * 40_000_000 for k in range(round(DURATION_S * 25))]
    for _, log_ns, msg in frames:
        assert {(m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec) for m in
                msg.markers} == {log_ns}
        assert {m.header.frame_id for m in msg.markers} == {'world'}


def test_rotor_discs_follow_realized_tilts_and_body_follows_odom(orchard_bag):
    reader = BagReader(orchard_bag)
    odom = by_stamp(reader, '/vr_uav/odom', cdr.decode_odom)
    state = by_stamp(reader, '/vr_uav/actuator_state',
                     lambda data: cdr.decode_actuators(data, 'actuator_state'))
    tilted = 0
    for _, stamp_ns, msg in reader.messages(MARKERS):
        _, position, quaternion, _, _ = odom[stamp_ns]
        _, thrust, alpha, beta, _ = state[stamp_ns]
        shapes = markers_by_key(msg)
        body_position, body_quaternion = marker_pose(shapes[('body', 0)])
        np.testing.assert_allclose(body_position, position, atol=1e-12)
        np.testing.assert_allclose(body_quaternion, quaternion, atol=1e-12)
        expected = thrust_directions(alpha, beta) @ rotation_from_quaternion(quaternion).T
        for i in range(4):
            _, disc = marker_pose(shapes[('rotors', i)])
            np.testing.assert_allclose(markers.disc_normal_world(disc), expected[i], atol=1e-6)
            arrow = shapes[('thrust', i)].points
            vector = np.array([arrow[1].x - arrow[0].x, arrow[1].y - arrow[0].y,
                               arrow[1].z - arrow[0].z])
            np.testing.assert_allclose(vector, expected[i] * thrust[i]
                                       * markers.THRUST_SCALE_M_PER_N, atol=1e-9)
        tilted += bool(np.max(np.abs(np.concatenate((alpha, beta)))) > 1e-3)
    assert tilted > 0       # the check saw tilted rotors, not only level ones


def test_rotor_quaternion_z_axis_is_eq6_thrust_direction_over_the_tilt_range():
    angles = np.radians(np.linspace(-89.0, 89.0, 37))
    alpha, beta = np.meshgrid(angles, angles)
    quaternions = markers.rotor_quaternions_body(alpha.ravel(), beta.ravel())
    normals = np.array([markers.disc_normal_world(q) for q in quaternions])
    np.testing.assert_allclose(normals, thrust_directions(alpha.ravel(), beta.ravel()),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize('rate_hz', [7.0, 250.0, 1000.0])
def test_a_frame_falls_at_the_first_tick_at_or_after_each_period(tmp_path, rate_hz):
    bag = offline_bag(tmp_path, rate_hz, scenario='paper_6_2')
    stamps = [log_ns for _, log_ns, _ in BagReader(bag).raw_messages(MARKERS)]
    period = markers.period_ns(rate_hz)
    tick = 4_000_000
    ticks = round(DURATION_S * 250)
    expected = sorted({math.ceil(k * period / tick) * tick for k in range(ticks * tick // period
                                                                          + 1)}
                      & {k * tick for k in range(ticks)})
    assert stamps == expected
    assert len(stamps) == (ticks if rate_hz >= 250 else math.ceil(DURATION_S * rate_hz))


@pytest.mark.parametrize('rate_hz, ok', [(-1.0, False), (0.0, False), (1e-9, True),
                                         (1000.0, True), (1000.0001, False),
                                         (math.inf, False), (math.nan, False)])
def test_rate_limits(rate_hz, ok):
    if ok:
        assert markers.check_rate(rate_hz) == rate_hz
    else:
        with pytest.raises(ControlError, match='rate_hz'):
            markers.check_rate(rate_hz)


def test_vr_uav_markers_rebuilds_the_same_frames_into_a_new_bag(orchard_bag, tmp_path, capsys):
    out = tmp_path / 'with_markers'
    assert add_markers.main([str(orchard_bag), str(out)]) == 0
    old, new = BagReader(orchard_bag), BagReader(out)
    assert new.topics == old.topics and new.message_counts == old.message_counts
    for topic in old.topics:
        if topic != MARKERS:
            assert list(new.raw_messages(topic)) == list(old.raw_messages(topic)), topic
    assert [(t, m) for _, t, m in new.messages(MARKERS)] == [
        (t, m) for _, t, m in old.messages(MARKERS)]
    assert add_markers.main([str(orchard_bag), str(out)]) == 2     # never over a bag
    assert 'already exists' in capsys.readouterr().err


def test_vr_uav_markers_bad_input_is_one_sentence_and_exit_2(tmp_path, capsys):
    assert add_markers.main([str(tmp_path), str(tmp_path / 'out')]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith('vr_uav_markers: ') and error.count('\n') == 0
    assert not (tmp_path / 'out').exists()


def test_the_foxglove_layouts_3d_panel_shows_the_markers_and_follows_base_link(orchard_bag):
    layout = json.loads((Path(__file__).parent.parent / 'config' / 'foxglove_layout.json')
                        .read_text(encoding='utf-8'))
    scene = layout['configById']['3D!vr_uav']
    assert set(scene['topics']) == {MARKERS} and MARKERS in BagReader(orchard_bag).topics
    assert scene['followTf'] == 'base_link' and scene['followMode'] == 'follow-position'
    assert scene['layers']['grid']['frameId'] == 'world'
    assert layout['layout']['first'] == '3D!vr_uav'     # beside the plots


def test_the_status_target_and_the_active_mission_target_are_shown():
    from rclpy.serialization import serialize_message

    from vr_uav_control.markers_ros import MarkerFeed
    from vr_uav_msgs_py import conversions as conv
    config = markers.SceneConfig.from_params({
        'targets.x_m': [1.0, 2.0], 'targets.y_m': [0.0, 0.0], 'targets.z_m': [3.0, 3.0],
        'targets.start_s': [0.0, 5.0], 'targets.end_s': [4.0, 9.0]})
    feed = MarkerFeed(config)
    feed.add_status(serialize_message(conv.setpoint_status_to_msg(
        0, 'look-at', {'target_x_m': '4.5', 'target_y_m': '-1', 'target_z_m': '2'})))
    np.testing.assert_array_equal(feed._status_target, [4.5, -1.0, 2.0])
    feed.add_status(b'\x00\x01\x00\x00')        # not a status: no target, no exception
    assert feed._status_target is None
    state = markers.FrameState(4_000_000_000, np.zeros(3), np.array([1.0, 0, 0, 0]),
                               np.full(4, 16.5), np.zeros(4), np.zeros(4), np.zeros(3),
                               np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([4.5, -1, 2]))
    shapes = {(s.ns, s.id): s for s in markers.frame_shapes(config, state)}
    assert shapes[('targets', 0)].points == ((2.0, 0.0, 3.0),)     # idle
    assert shapes[('targets', 1)].points == ((1.0, 0.0, 3.0),)     # the current one at 4 s
    assert shapes[('targets', 2)].points == ((4.5, -1.0, 2.0),)    # setpoint/status
    for t_s, current in ((0.0, 0), (4.99, 0), (5.0, 1), (9.5, 1)):
        state = markers.FrameState(round(t_s * 1e9), *[getattr(state, name) for name in (
            'position_m', 'quaternion_wxyz', 'thrust_n', 'alpha_rad', 'beta_rad',
            'reference_position_m', 'reference_quaternion_wxyz', 'air_velocity_world_mps')])
        shapes = {(s.ns, s.id): s for s in markers.frame_shapes(config, state)}
        assert shapes[('targets', 1)].points == (tuple(config.targets_m[current]),), t_s
    no_targets = markers.SceneConfig.from_params({})
    assert {(s.ns, s.id): s for s in markers.frame_shapes(no_targets, state)}[
        ('targets', 1)].points == ()
