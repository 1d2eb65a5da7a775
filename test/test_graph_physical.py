"""paper_6_3_physical (issue 22) through the six-process graph (`vr_uav_bringup`, lockstep):
the take-off from the ground and a crash run agree with the offline runner on the same
parameter files (odometry to 1e-9, metrics.json equal, the crash marked in both)."""
import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from test_graph import finished, fresh_domain, merged_parameters, odom_rows

from vr_uav_control.offline import run as run_offline

TAKE_OFF = """/**:
  ros__parameters:
    duration_s: 4.0
"""
# 4 x 5 N < 66 N from 2 m up: a crash at ~5 m/s after ~0.8 s.
CRASH = """/**:
  ros__parameters:
    duration_s: 2.0
    initial_position_m: [0.0, 0.0, 2.0]
    actuators:
      thrust_max_n: 5.0
      thrust_min_n: 0.0
/**/setpoint:
  ros__parameters:
    mission_feasibility: warn
    mission:
      z_m: [2.0, 5.0, 5.0, 5.0, 2.0]
"""


def bringup(out_dir, extra_yaml):
    extra = out_dir.parent / f'{out_dir.name}_extra.yaml'
    extra.write_text(extra_yaml, encoding='utf-8')
    env = {**os.environ, 'ROS_DOMAIN_ID': str(fresh_domain()),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    command = [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario',
               'paper_6_3_physical', '--params-file', str(extra), '--out', str(out_dir)]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.mark.parametrize('name, extra', [('take_off', TAKE_OFF), ('crash', CRASH)])
def test_physical_graph_run_equals_the_offline_runner(tmp_path, name, extra):
    graph_dir = tmp_path / name
    finished(bringup(graph_dir, extra))
    offline_dir = tmp_path / f'{name}_offline'
    run_offline(merged_parameters(graph_dir), offline_dir)
    graph, lockstep = odom_rows(graph_dir / 'bag'), odom_rows(offline_dir / 'bag')
    assert graph.shape == lockstep.shape
    np.testing.assert_array_equal(graph[:, 0], lockstep[:, 0])
    assert np.max(np.abs(graph[:, 1:4] - lockstep[:, 1:4])) < 1e-9
    graph_metrics = json.loads((graph_dir / 'metrics.json').read_text())
    assert graph_metrics == json.loads((offline_dir / 'metrics.json').read_text())
    assert graph_metrics['crashed'] is (name == 'crash')
    if name == 'take_off':
        assert graph[-1, 3] > 1.5          # off the ground, toward the 2 m of the take-off
    else:
        assert graph_metrics['crash_speed_mps'] > 4.0
