"""The look-at solver, the `targets.*` mission columns and preemptive re-planning, as pure
numpy cores (no DDS): a target's pose points the sensor axis at it within 0.5 deg from the
standoff within 1 cm and holds the limits with the most margin the free angle allows; an
infeasible target is refused with its reason; a preempting segment keeps the reference
C2-continuous."""
import math

from conftest import base_parameters
import numpy as np
import pytest

from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import rotation_from_euler
from vr_uav_control.look_at import (
    inspection_pose,
    line_of_sight,
    pointing_error_rad,
    rotation_about,
    smallest_rotation,
)
from vr_uav_control.reference import Trajectory, check_pose
from vr_uav_control.scenario import build_allocator, build_mission, geofence
from vr_uav_sim.builders import vehicle

PARAMS = base_parameters('setpoint')
ALLOCATOR = build_allocator(PARAMS)
VEHICLE = vehicle(PARAMS)
FENCE = geofence(PARAMS)
WEIGHT = np.array([0.0, 0.0, VEHICLE.mass_kg * VEHICLE.gravity_mps2])
TARGET = np.array([2.0, 3.0, 2.0])
CASES = [  # (sensor axis body, azimuth deg, elevation deg)
    ((1.0, 0.0, 0.0), 30.0, 0.0),
    ((1.0, 0.0, 0.0), 200.0, 45.0),
    ((1.0, 0.0, 0.0), -90.0, -25.0),
    ((0.0, 0.0, -1.0), 90.0, -70.0),       # a downward camera looking steeply down
    ((0.0, 1.0, 0.0), 30.0, -20.0),        # a side camera
    ((1.0, 0.0, -1.0), 0.0, -89.0),        # 45 deg down from the nose, target below
]


def solve(axis, azimuth_deg, elevation_deg, target=TARGET, standoff=1.5, fence=FENCE):
    return inspection_pose(target, standoff, math.radians(azimuth_deg),
                           math.radians(elevation_deg), axis, ALLOCATOR, VEHICLE, fence)


@pytest.mark.parametrize(('axis', 'azimuth', 'elevation'), CASES)
def test_the_pose_points_the_sensor_at_the_target_from_the_standoff(axis, azimuth, elevation):
    inspection = solve(axis, azimuth, elevation)
    q = inspection.q
    assert math.degrees(pointing_error_rad(q, TARGET, axis)) < 0.5
    assert abs(np.linalg.norm(TARGET - q[:3]) - 1.5) < 0.01
    # along the requested line of sight, and within every limit of holding still
    sight = line_of_sight(math.radians(azimuth), math.radians(elevation))
    np.testing.assert_allclose(q[:3], TARGET - 1.5 * sight, atol=1e-12)
    assert check_pose(q[:3], q[3:], ALLOCATOR, VEHICLE, FENCE) is None
    assert abs(q[4]) < math.radians(80.0)
    assert inspection.margin >= 0.0


@pytest.mark.parametrize(('axis', 'azimuth', 'elevation'), CASES)
def test_the_free_angle_is_the_one_with_the_most_margin(axis, azimuth, elevation):
    """No rotation about the line of sight (3600 tried) leaves more of the limits."""
    inspection = solve(axis, azimuth, elevation)
    sight = inspection.line_of_sight
    unit = np.asarray(axis) / np.linalg.norm(axis)
    base = smallest_rotation(unit, sight)
    best = -np.inf
    for phi in np.linspace(-math.pi, math.pi, 3600, endpoint=False):
        rotation = rotation_about(sight, phi) @ base
        if abs(math.asin(rotation[2, 0])) < math.radians(80.0):
            best = max(best, ALLOCATOR.hold_margin(rotation.T @ WEIGHT))
    assert inspection.margin >= best - 1e-6
    held = ALLOCATOR.hold_margin(rotation_from_euler(inspection.q[3:]).T @ WEIGHT)
    assert abs(held - inspection.margin) < 1e-9


def test_a_forward_sensor_looks_with_zero_roll():
    """Sensor +x: pitch = -elevation, yaw = azimuth, and the free angle is roll 0 (the hold
    tilt is then |pitch| alone: margin 1 - 25/60)."""
    inspection = solve((1.0, 0.0, 0.0), -90.0, -25.0)
    np.testing.assert_allclose(np.degrees(inspection.q[3:]), [0.0, 25.0, -90.0], atol=1e-6)
    assert abs(inspection.margin - (1.0 - 25.0 / 60.0)) < 1e-6


def test_hold_margin_is_the_share_of_the_tilt_limit_left():
    level = ALLOCATOR.hold_margin(WEIGHT)
    tilted = ALLOCATOR.hold_margin(rotation_from_euler(np.radians([0.0, 30.0, 0.0])).T @ WEIGHT)
    beyond = ALLOCATOR.hold_margin(rotation_from_euler(np.radians([0.0, 75.0, 0.0])).T @ WEIGHT)
    assert level == pytest.approx(1.0) and tilted == pytest.approx(0.5)
    assert beyond == pytest.approx(1.0 - 75.0 / 60.0)


@pytest.mark.parametrize(('axis', 'azimuth', 'elevation', 'target', 'reason'), [
    ((1.0, 0.0, 0.0), 90.0, -70.0, TARGET,
     'look-at target (2.000, 3.000, 2.000) m from 1.5 m at azimuth 90.0 deg, elevation -70.0 '
     'deg cannot be inspected: no rotation about the sensor axis can be held at a fixed '
     'position within the 60.0 deg tilt and [0.0, 40.0] N thrust limits (the best attitude, '
     'roll 0.0, pitch 70.0, yaw 90.0 deg, is short by 16.7 % of a limit)'),
    ((1.0, 0.0, 0.0), 0.0, -85.0, TARGET,
     'look-at target (2.000, 3.000, 2.000) m from 1.5 m at azimuth 0.0 deg, elevation -85.0 '
     'deg cannot be inspected: every rotation about the sensor axis needs |pitch| >= 80 deg'),
    ((0.0, 0.0, -1.0), 30.0, 0.0, TARGET,
     'cannot be inspected: no rotation about the sensor axis can be held at a fixed position'),
    ((1.0, 0.0, 0.0), 0.0, 0.0, np.array([50.5, 0.0, 2.0]),
     'look-at target (50.500, 0.000, 2.000) m from 1.5 m at azimuth 0.0 deg, elevation 0.0 '
     'deg cannot be inspected: its inspection x = 49.000 m is outside the geofence'),
    ((1.0, 0.0, 0.0), 0.0, 30.0, np.array([0.0, 0.0, 0.5]),
     'cannot be inspected: its inspection z = -0.250 m is outside the geofence [0.0, 30.0] m'),
    ((0.0, 0.0, 0.0), 0.0, 0.0, TARGET, 'sensor_axis_body must be a nonzero vector'),
])
def test_an_infeasible_target_is_refused_with_the_reason(axis, azimuth, elevation, target,
                                                         reason):
    fence = ((-50.0, -50.0, 0.0), (49.0 - 1e-9, 50.0, 30.0)) if target[0] > 50 else FENCE
    with pytest.raises(ControlError) as error:
        solve(axis, azimuth, elevation, target=target, fence=fence)
    assert reason in str(error.value)


TARGETS = {'targets.start_s': [2.0, 9.0], 'targets.end_s': [7.0, 14.0],
           'targets.x_m': [3.0, 3.0], 'targets.y_m': [1.0, -1.0], 'targets.z_m': [2.0, 2.2],
           'targets.standoff_m': [1.5, 1.5], 'targets.azimuth_deg': [90.0, -90.0],
           'targets.elevation_deg': [0.0, -10.0]}


def mission(**changes):
    params = {**PARAMS, **TARGETS, **changes}
    params.update({'mission.start_s': [0.0], 'mission.end_s': [2.0], 'mission.x_m': [3.0],
                   'mission.y_m': [0.0], 'mission.z_m': [2.0], 'mission.roll_deg': [0.0],
                   'mission.pitch_deg': [0.0], 'mission.yaw_deg': [0.0]})
    return build_mission(params, ALLOCATOR)


def test_mission_targets_become_inspection_poses_in_time_order():
    trajectory, items, warnings = mission()
    assert [item.label for item in items] == ['mission pose 0', 'target 0', 'target 1']
    assert warnings == []
    for item, target, elevation in ((items[1], [3.0, 1.0, 2.0], 0.0),
                                    (items[2], [3.0, -1.0, 2.2], -10.0)):
        q = trajectory.sample(item.end_s + 0.5).q
        np.testing.assert_allclose(q, item.q, atol=1e-12)   # held after the segment
        assert math.degrees(pointing_error_rad(q, target, (1.0, 0.0, 0.0))) < 0.5
        assert abs(np.linalg.norm(q[:3] - target) - 1.5) < 0.01
        assert math.degrees(q[4]) == pytest.approx(-elevation, abs=1e-6)
    # yaw +90 then -90: the second is planned from +90, no extra turn
    assert math.degrees(items[2].q[5]) == pytest.approx(-90.0, abs=1e-6)


@pytest.mark.parametrize(('changes', 'sentence'), [
    ({'targets.x_m': [3.0]}, 'targets.* columns must all be given, with the same length'),
    ({'targets.standoff_m': [1.5, 0.0]},
     'targets.standoff_m[1] must be within [0.05, 100.0] m (got 0.0)'),
    ({'targets.elevation_deg': [0.0, 95.0]},
     'targets.elevation_deg[1] must be within [-89.0, 89.0] deg (got 95.0)'),
    ({'targets.y_m': [1.0, math.nan]}, 'targets.y_m[1] must be finite (got nan)'),
    ({'targets.end_s': [7.0, 9.0]},
     'targets.end_s[1] must exceed targets.start_s[1] (9.0 s) (got 9.0)'),
    ({'targets.elevation_deg': [0.0, -70.0]}, 'mission target 1: look-at target (3.000, '
     '-1.000, 2.200) m from 1.5 m at azimuth -90.0 deg, elevation -70.0 deg cannot be '
     'inspected: no rotation about the sensor axis'),
])
def test_malformed_or_infeasible_mission_targets_are_refused(changes, sentence):
    with pytest.raises(ControlError) as error:
        mission(**changes)
    assert sentence in str(error.value)


def test_preempting_keeps_the_reference_c2_continuous():
    """A goal at t = 3 s cuts a segment under way and drops the next: position, velocity and
    acceleration equal the old plan's at the switch; the goal is reached at its end."""
    trajectory = Trajectory(np.zeros(6))
    trajectory.add_segment(0.0, 8.0, [10.0, 10.0, 5.0, 0.0, 0.0, 0.0])
    trajectory.add_segment(8.0, 12.0, [10.0, 10.0, 5.0, 0.3, 0.4, 0.0])
    before = trajectory.sample(3.0)
    goal = np.array([1.0, -2.0, 4.0, 0.1, 0.0, 0.5])
    trajectory.preempt(3.0, 9.0, goal)
    after = trajectory.sample(3.0)
    for old, new in ((before.q, after.q), (before.q_dot, after.q_dot),
                     (before.q_ddot, after.q_ddot)):
        np.testing.assert_allclose(new, old, atol=1e-12)
    assert np.linalg.norm(before.q_dot[:3]) > 1.0      # it was moving: a real test
    np.testing.assert_allclose(trajectory.sample(9.0).q, goal, atol=1e-12)
    np.testing.assert_allclose(trajectory.sample(12.0).q, goal, atol=1e-12)  # 2nd dropped
    assert trajectory.end_s == 9.0
    np.testing.assert_allclose(trajectory.sample(2.0).q, Trajectory(np.zeros(6)).sample(0.0).q
                               + _first_segment_at(2.0), atol=1e-12)


def _first_segment_at(t_s):
    """The mission's first segment alone at t_s (earlier samples are untouched)."""
    reference = Trajectory(np.zeros(6))
    reference.add_segment(0.0, 8.0, [10.0, 10.0, 5.0, 0.0, 0.0, 0.0])
    return reference.sample(t_s).q
