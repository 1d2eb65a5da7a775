"""The orchard-row mission (config/scenarios/orchard_row.yaml) through the offline runner:
every target's pose is computed by the look-at solver, the flown sensor axis (odometry, under
cross-row wind) points at each target within 1 deg from the standoff within 5 cm during its
hold, and the inspection figure is drawn from the bag (make demo flies it through the graph)."""
import math

import numpy as np
import pytest

from vr_uav_control import inspection_figures
from vr_uav_control.analyze import analyze
from vr_uav_control.figures import Run
from vr_uav_control.flight_log import load_flight
from vr_uav_control.inspection_figures import inspection_holds
from vr_uav_control.look_at import pointing_error_rad
from vr_uav_control.offline import resolve_parameters, run, run_arguments
from vr_uav_control.scenario import build_mission
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.params_file import node_parameters


@pytest.fixture(scope='module')
def orchard(tmp_path_factory):
    out = tmp_path_factory.mktemp('orchard') / 'run'
    merged = resolve_parameters(run_arguments('orchard_row', out))
    metrics = run(merged, out)
    return out, merged, metrics


def test_the_mission_targets_both_sides_of_the_row_within_the_limits(orchard):
    _, merged, _ = orchard
    params = node_parameters(merged, 'setpoint', topics.DEFAULT_NAMESPACE)
    _, items, _ = build_mission(params)
    targets = [item for item in items if item.target is not None]
    assert len(targets) == 6
    assert {np.sign(item.target.target_m[1]) for item in targets} == {-1.0, 1.0}
    heights = [item.target.target_m[2] for item in targets]
    assert 1.5 <= min(heights) and max(heights) <= 2.5
    for item in targets:
        assert math.degrees(pointing_error_rad(item.q, item.target.target_m, (1, 0, 0))) < 0.5
        assert abs(np.linalg.norm(item.q[:3] - item.target.target_m) - 1.2) < 0.01
        assert abs(item.q[1]) < 0.2                  # every hold is in the alley


def test_every_target_is_inspected_by_the_flown_vehicle(orchard, tmp_path):
    out, _, metrics = orchard
    log = load_flight(out / 'bag')
    holds = inspection_holds(Run('orchard', log))
    assert len(holds) == 6
    for hold in holds:
        assert hold['pointing_error_deg'] < inspection_figures.POINTING_TOLERANCE_DEG, hold
        assert hold['standoff_error_m'] < inspection_figures.STANDOFF_TOLERANCE_M, hold
        assert hold['window_s'][1] - hold['window_s'][0] == pytest.approx(1.0)
    assert max(metrics['rms_position_error_m']) < 0.01
    assert metrics['saturated_fraction'] == 0.0
    drawn, skipped = analyze([out], tmp_path / 'report')
    assert 'fig_inspection.png' in drawn
    report = (tmp_path / 'report' / 'report.md').read_text(encoding='utf-8')
    assert '![Look-at inspection' in report
    plotted = inspection_figures.fig_inspection([Run('orchard', log)], tmp_path / 'f.png')
    np.testing.assert_allclose(plotted[('pointing_error_deg', 'holds')][1],
                               [hold['pointing_error_deg'] for hold in holds])


def test_paper_analyses_draw_no_inspection_figures(orchard):
    """Only runs with targets.* get the inspection figure (paper reports are unchanged)."""
    out, _, _ = orchard
    log = load_flight(out / 'bag')
    assert inspection_figures.mission_figures([Run('orchard', log)]) == (
        inspection_figures.INSPECTION_FIGURE,)
    paper = Run('paper', type(log)(log.bag_dir, log.namespace, {
        node: {k: v for k, v in params.items() if not k.startswith('targets.')}
        for node, params in log.descriptions.items()}, pose=log.pose))
    assert inspection_figures.mission_figures([paper]) == ()
