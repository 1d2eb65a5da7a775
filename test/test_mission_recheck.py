"""Issue 21 item 4: the mission re-checked against the rotors that remain
(vr_uav_control.mission), ROS-free: the nearest holdable attitude replaces a pose that three
rotors cannot hold, the reference stays continuous, goals are judged on the degraded vehicle,
and the offline loop and the batched engine re-plan on the same tick."""
import copy
import math

import numpy as np
import pytest

from vr_uav_control.batch import BatchLoop
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.mission import MissionManager, failed_from_command, recheck_sentences, tilted
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_control.reference import check_pose
from vr_uav_msgs_py.params_file import node_parameters
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

PITCH_DEG = 30.0     # holdable on four rotors, not with rotor 2 out (measured below)
MISSION = {'mission.start_s': [0.0, 1.0], 'mission.end_s': [1.0, 3.0],
           'mission.x_m': [0.0, 0.0], 'mission.y_m': [0.0, 0.0], 'mission.z_m': [1.0, 1.0],
           'mission.roll_deg': [0.0, 0.0], 'mission.pitch_deg': [0.0, PITCH_DEG],
           'mission.yaw_deg': [0.0, 0.0]}


def merged(setpoint=None, plant=None, duration_s=3.0, allocator=None):
    runs = resolve_parameters(run_arguments('paper_6_3', '/unused'))
    runs['/**']['duration_s'] = duration_s
    runs.setdefault('/**/setpoint', {}).update(MISSION if setpoint is None else setpoint)
    runs.setdefault('/**/plant', {}).update(plant or {})
    runs.setdefault('/**/allocator', {}).update(allocator or {})
    return runs


def manager(setpoint=None):
    return MissionManager(node_parameters(merged(setpoint), 'setpoint', DEFAULT_NAMESPACE))


def holds(mission, q):
    return check_pose(q[:3], q[3:], mission.allocator, mission.vehicle, mission.geofence) is None


def test_failed_set_is_read_from_the_zero_commands():
    assert failed_from_command([16.5, 0.0, 12.0, 0.001]) == (2,)
    assert failed_from_command([0.0, 1.0, 0.0, 1.0]) == (1, 3)
    assert failed_from_command(np.full(4, 16.49)) == ()


def test_a_pose_three_rotors_cannot_hold_is_replaced_by_the_nearest_holdable_one():
    mission = manager()
    planned = mission.items[1].q.copy()
    assert holds(mission, planned)                     # four rotors
    before = copy.deepcopy(mission.trajectory)
    t_s = 1.552                                        # under way (1-3 s)
    made = mission.learn_failed((2,), t_s)
    assert holds(mission, planned) is False            # rotor 2 out
    assert [r.label for r in made] == ['mission pose 1'] and made[0].how == 'toward level'
    flown = made[0].flown_q
    np.testing.assert_array_equal(flown[:3], planned[:3])          # same position
    assert flown[5] == planned[5] and flown[3] == 0.0
    # Measured: 0.6861 of the 30 deg pitch, 20.58 deg.
    assert made[0].share == pytest.approx(0.6861, abs=1e-4)
    assert math.degrees(flown[4]) == pytest.approx(20.58, abs=0.01)
    assert holds(mission, flown)
    assert not holds(mission, tilted(planned, made[0].share + 1e-4))   # the nearest
    assert not holds(mission, tilted(planned, made[0].share + 1e-3))
    # Re-planned from t_s: samples before it unchanged, C2-continuous at it, reaches flown.
    for t in (0.0, 0.5, 1.2, 1.548):
        np.testing.assert_array_equal(mission.trajectory.sample(t).q, before.sample(t).q)
    old, new = before.sample(t_s), mission.trajectory.sample(t_s)
    for a, b in ((old.q, new.q), (old.q_dot, new.q_dot), (old.q_ddot, new.q_ddot)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # The tick after: the same motion as planned to within 1e-5 (rates and accelerations
    # continuous), about 1.3 mrad of pitch.
    new_step = mission.trajectory.sample(t_s + 0.004).q - new.q
    old_step = before.sample(t_s + 0.004).q - old.q
    assert np.abs(new_step - old_step).max() < 1e-5
    np.testing.assert_allclose(mission.trajectory.sample(3.0).q, flown, atol=1e-12)
    assert 'flown at (roll 0.00, pitch 20.58, yaw 0.00) deg instead' in made[0].sentence()
    assert mission.learn_failed((2,), 2.0) == []                      # no change, nothing


def test_a_later_pose_is_replaced_and_earlier_segments_stay():
    mission = manager()
    before = copy.deepcopy(mission.trajectory)
    made = mission.learn_failed((4,), 0.5)             # before pose 1 starts
    assert [r.label for r in made] == ['mission pose 1']
    assert mission.items[1].start_s == 1.0 and mission.items[1].end_s == 3.0
    for t in np.arange(0.0, 1.0, 0.1):
        np.testing.assert_array_equal(mission.trajectory.sample(t).q, before.sample(t).q)
    assert holds(mission, mission.trajectory.sample(3.0).q)


def test_nothing_is_replanned_when_every_pose_stays_holdable():
    level = {**MISSION, 'mission.pitch_deg': [0.0, 10.0]}
    mission = manager(level)
    segments = list(mission.trajectory.segments)
    assert mission.learn_failed((2,), 1.552) == []
    assert mission.trajectory.segments == segments


def test_a_held_pose_gets_a_goal_timed_segment():
    mission = manager()
    made = mission.learn_failed((2,), 5.0)             # pose 1 reached at 3 s, held
    assert len(made) == 1
    item = mission.items[1]
    # 9.42 deg at goal_turn_rate_dps 10: 0.94 s, so the 1 s floor
    assert item.start_s == 5.0 and item.end_s == pytest.approx(6.0)
    np.testing.assert_allclose(mission.trajectory.sample(5.0).q,
                               tilted(made[0].planned_q, 1.0), atol=1e-12)
    # ... and from 6 s on it holds the replacement, not the planned pose
    np.testing.assert_allclose(mission.trajectory.sample(6.0).q, made[0].flown_q, atol=1e-9)
    assert not np.allclose(made[0].flown_q, made[0].planned_q)


def test_a_goal_after_the_failure_is_judged_against_the_degraded_vehicle():
    mission = manager()
    goal = np.array([2.0, 0.0, 1.0, 0.0, math.radians(PITCH_DEG), 0.0])
    assert holds(mission, goal)
    mission.learn_failed((2,), 1.0)
    reason = check_pose(goal[:3], goal[3:], mission.allocator, mission.vehicle,
                        mission.geofence)
    assert reason is not None and 'cannot be held at a fixed position' in reason


def test_warn_policy_says_but_flies_the_planned_pose():
    mission = manager({**MISSION, 'mission_feasibility': 'warn'})
    segments = list(mission.trajectory.segments)
    made = mission.learn_failed((2,), 1.552)
    assert [r.how for r in made] == ['kept'] and 'flown as planned' in made[0].sentence()
    assert mission.trajectory.segments == segments


def test_offline_and_batched_runs_re_plan_on_the_same_tick():
    runs = [merged(plant={'faults.rotor': 2, 'faults.at_s': 1.5}),
            merged(plant={'faults.rotor': 2, 'faults.at_s': 1.5},
                   setpoint={**MISSION, 'mission.pitch_deg': [0.0, 10.0]}),
            merged(),
            merged(allocator={'failed_rotors': [2]})]    # annunciated: learned at t = 0.004 s
    scalar = []
    for run in runs:
        loop = LockstepLoop(copy.deepcopy(run), DEFAULT_NAMESPACE)
        ticks = list(loop.ticks())
        scalar.append((loop, np.array([t.odometry.position_m for t in ticks]),
                       np.array([np.concatenate(t.reference_wire[:2]) for t in ticks]),
                       [(t.stamp_ns, said) for t in ticks for said in t.mission_said]))
    loop, _, reference, _ = scalar[0]
    # What the setpoint node says (and the offline bag carries), on the re-plan's tick
    said = [said for *_, said in scalar]
    assert said[0] == [(1_552_000_000, (True, loop.mission.replacements[0].sentence()))]
    assert said[1] == [(1_552_000_000, (False, 'rotors out: 2 (from actuator_cmd) at t = 1.552 '
                                               's: every remaining pose of the plan stays '
                                               'holdable'))]
    assert said[2] == [] and [stamp for stamp, _ in said[3]] == [4_000_000]
    assert [(r.label, r.t_s) for r in loop.mission.replacements] == [('mission pose 1',
                                                                      1.552)]
    # The reference is continuous through the re-plan: no step above a tick's motion.
    steps = np.abs(np.diff(reference, axis=0))
    assert steps.max() < 0.01
    assert scalar[1][0].mission.replacements == [] and scalar[2][0].mission.replacements == []
    annunciated = scalar[3][0].mission.replacements
    assert [(r.label, r.t_s, round(r.share, 4)) for r in annunciated] == [
        ('mission pose 1', 0.004, 0.6861)]
    batch = BatchLoop([copy.deepcopy(run) for run in runs], DEFAULT_NAMESPACE)
    records = batch.run()
    for index, (_, position, wire, _) in enumerate(scalar):
        assert np.max(np.abs(records[index].position_m - position)) <= 1e-9
        np.testing.assert_array_equal(batch.reference_rows[:, 0:7, index], wire)


def test_rotors_back_keep_the_plan_and_say_so():
    mission = manager()
    made = mission.learn_failed((2,), 1.552)
    segments = list(mission.trajectory.segments)
    assert mission.learn_failed((), 2.0) == [] and mission.failed_rotors == ()
    assert mission.trajectory.segments == segments       # a pose replaced stays replaced
    assert recheck_sentences((), 2.0, []) == [(False, (
        'all four rotors flown again (from actuator_cmd) at t = 2.000 s: the plan is kept as '
        'it is (a pose replaced stays replaced)'))]
    assert recheck_sentences((2,), 1.552, made) == [(True, made[0].sentence())]
