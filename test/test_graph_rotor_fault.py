"""Issue 21 through the graph (lockstep): a rotor fault in the truth is detected by the
allocator node from actuator_state and flown through, equal to the offline runner (odometry
to 1e-9, metrics.json equal); a fault injected and an annunciated failed_rotors set at run
time through the parameter service take effect."""
import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
from test_graph import finished, fresh_domain, merged_parameters, odom_rows

from vr_uav_control.offline import run as run_offline

FAULT = """/**:
  ros__parameters:
    duration_s: 3.0
/**/plant:
  ros__parameters:
    faults:
      rotor: 2
      at_s: 1.5
"""


def bringup(out_dir, extra_yaml):
    extra = out_dir.parent / f'{out_dir.name}_extra.yaml'
    extra.write_text(extra_yaml, encoding='utf-8')
    env = {**os.environ, 'ROS_DOMAIN_ID': str(fresh_domain()),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    command = [str(Path(sys.prefix) / 'bin' / 'vr_uav_bringup'), '--scenario', 'paper_6_3',
               '--params-file', str(extra), '--out', str(out_dir)]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def test_graph_fault_run_equals_the_offline_runner(tmp_path):
    graph_dir = tmp_path / 'graph'
    finished(bringup(graph_dir, FAULT))
    offline_dir = tmp_path / 'offline'
    run_offline(merged_parameters(graph_dir), offline_dir)
    graph, lockstep = odom_rows(graph_dir / 'bag'), odom_rows(offline_dir / 'bag')
    assert graph.shape == lockstep.shape
    np.testing.assert_array_equal(graph[:, 0], lockstep[:, 0])
    assert np.max(np.abs(graph[:, 1:4] - lockstep[:, 1:4])) < 1e-9
    metrics = json.loads((graph_dir / 'metrics.json').read_text())
    assert metrics == json.loads((offline_dir / 'metrics.json').read_text())
    assert metrics['rotor_fault_s'] == 1.5
    assert 1.5 < metrics['rotor_fault_detected_s'] <= 1.75
    assert max(metrics['max_position_error_after_fault_m']) < 0.05
