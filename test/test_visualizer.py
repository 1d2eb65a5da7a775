"""visualizer_node in the graph: the graph's bag carries
`markers` at rate_hz of sim time, rotor discs by the recorded actuator_state tilts, the body at
odom, and the same frames as the offline runner's bag of the same parameter files."""
import json
import os
from pathlib import Path
import subprocess
import sys

import pytest
import test_markers  # the same checks as on the offline bag

from vr_uav_control.offline import run as run_offline
from vr_uav_msgs_py.bag import BagReader
from vr_uav_msgs_py.params_file import read_params_files

DURATION_S = 3.0
MARKERS = '/vr_uav/markers'


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    root = tmp_path_factory.mktemp('viz')
    extra = root / 'short.yaml'
    extra.write_text(f'/**:\n  ros__parameters:\n    duration_s: {DURATION_S}\n',
                     encoding='utf-8')
    env = {**os.environ, 'ROS_DOMAIN_ID': str(os.getpid() % 90 + 5),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    command = [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', 'orchard_row',
               '--params-file', str(extra), '--out', str(root / 'graph')]
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600,
                            check=False)
    assert result.returncode == 0, result.stderr
    json.loads(result.stdout)
    return root / 'graph'


def test_graph_bag_markers_follow_odom_and_realized_tilts(graph_run):
    test_markers.test_markers_fall_at_rate_hz_of_sim_time_and_are_logged_at_their_stamp(
        graph_run / 'bag')
    test_markers.test_rotor_discs_follow_realized_tilts_and_body_follows_odom(
        graph_run / 'bag')


def test_offline_markers_equal_the_graphs(graph_run, tmp_path):
    merged = read_params_files(sorted((graph_run / 'params').glob('*.yaml')))
    run_offline(merged, tmp_path / 'offline')
    # Messages, not bytes: rmw pads the CDR to a multiple of 4 bytes, serialize_message not.
    graph = [(stamp, msg) for _, stamp, msg in BagReader(graph_run / 'bag').messages(MARKERS)]
    offline = [(stamp, msg) for _, stamp, msg in
               BagReader(tmp_path / 'offline' / 'bag').messages(MARKERS)]
    assert len(graph) == round(DURATION_S * 25)
    assert [stamp for stamp, _ in graph] == [stamp for stamp, _ in offline]
    mismatched = [stamp for (stamp, a), (_, b) in zip(graph, offline, strict=True) if a != b]
    assert mismatched == [], f'{len(mismatched)} frames differ, first at {mismatched[:1]}'
