"""The mission after a rotor failure (issue 21), ROS-free: the setpoint node, the offline
runner (LockstepLoop) and the batched engine run this same core.

How the setpoint manager learns the failed set: from the allocator's own actuator_cmd. The
allocator commands exactly 0 N to every rotor it flies without (detected or annunciated
`failed_rotors`) and at least its thrust floor (>= 1 mN) to every other one
(`failed_from_command`), so the zero entries of actuator_cmd(t_k) are the allocator's failed
set at tick k, whatever made it so. The manager applies a change from the next tick: the
reference of t_{k+1} is sampled after the re-check. In lockstep the setpoint node answers
t_{k+1} only once actuator_cmd(t_k) is in (the first of a stamp wins), as the allocator waits
for actuator_state(t_k), so the graph, the offline loop and the batched engine re-plan on the
same tick. No topic is added and nothing is judged twice: the manager follows the allocator's
decision instead of running a second detector beside it.

The re-check (`MissionManager.learn_failed`, at t_s): the manager's own allocator takes the
failed set (`Allocator.set_failed_rotors`), then every mission item that is flown or held at
t_s (the latest one started) or starts later is checked exactly as an external goal is
(reference.check_pose on the remaining rotors). A pose that can no longer be held is
replaced at the same position by the nearest holdable attitude toward level with the same
yaw (a mission pose, a look-at target's inspection pose or a goal alike; a target's sensor
then points off it by about the tilt removed): roll and pitch scaled by the largest share
s in [0, 1] that check_pose accepts (a 1/LEVEL_STEPS grid from s = 1 down, then bisection
to SHARE_TOLERANCE between the first accepted share and the refused one above it). Level
(s = 0) is the last resort, flown even if refused, and said. The trajectory is then
re-planned from t_s: an item under way is cut at t_s (Trajectory.preempt: C2-continuous
from the reference state at t_s) and ends at its planned end, at least MIN_GOAL_DURATION_S
later; a held one gets a segment from t_s timed as a goal (reference.goal_duration); later
items keep their times. Nothing is re-planned when every pose stays holdable (the
reference is bit for bit unchanged). With `mission_feasibility: warn` a refused pose is
said and flown as planned (as at the start). Every replacement is one sentence
(`Replacement.sentence`); `recheck_sentences` is what the setpoint node says of a re-check
(and what the offline bag carries).
"""
from dataclasses import dataclass, replace
import math

import numpy as np

from vr_uav_control.reference import (
    MIN_GOAL_DURATION_S,
    check_pose,
    goal_duration,
)
from vr_uav_control.scenario import (
    MissionItem,
    build_allocator,
    build_mission,
    geofence,
)
from vr_uav_sim.builders import vehicle

LEVEL_STEPS = 100          # grid of the tilt share kept, from 1 down to 0 (steps of 0.01)
SHARE_TOLERANCE = 1e-6     # 1: bisection of the share between accepted and refused


def failed_from_command(thrust_n):
    """The 1-based rotors an actuator_cmd commands exactly 0 N (the allocator's failed set)."""
    return tuple(rotor + 1 for rotor, value in enumerate(np.asarray(thrust_n).tolist())
                 if value == 0.0)


@dataclass(frozen=True)
class Replacement:
    """One pose of the plan that the remaining rotors cannot hold, and what is flown."""

    label: str               # 'mission pose 1', 'target 3', 'the goal'
    planned_q: np.ndarray    # (6,) m, rad: the pose planned
    flown_q: np.ndarray      # (6,) m, rad: the pose flown instead (same position)
    how: str                 # 'toward level', 'level, not holdable' or 'kept' (warn)
    share: float             # 1: share of the planned roll and pitch kept (toward level)
    reason: str              # check_pose's sentence about the planned pose
    failed_rotors: tuple     # 1-based rotors out
    t_s: float               # s, the re-plan's start

    def sentence(self):
        planned, flown = (_attitude_words(q) for q in (self.planned_q, self.flown_q))
        rotors = (f'rotor{"s" if len(self.failed_rotors) > 1 else ""} '
                  + ', '.join(map(str, self.failed_rotors)))
        x, y, z = self.planned_q[:3]
        opening = (f'{self.label} at ({x:.3f}, {y:.3f}, {z:.3f}) m, attitude {planned}, cannot '
                   f'be held with {rotors} out (from t = {self.t_s:.3f} s)')
        if self.how == 'toward level':
            return (f'{opening}: flown at {flown} instead, the nearest holdable attitude '
                    f'toward level ({self.share:.4f} of its roll and pitch)')
        if self.how == 'kept':
            return (f'{opening}: flown as planned (mission_feasibility: warn): '
                    f'{self.reason}')
        return (f'{opening}: flown level ({flown}) as the last resort, though it cannot be '
                f'held either: {self.reason}')

    def values(self, index):
        """setpoint/status key/values of this replacement ({key: str})."""
        names = ('x_m', 'y_m', 'z_m', 'roll_deg', 'pitch_deg', 'yaw_deg')
        flown = [*self.flown_q[:3], *np.degrees(self.flown_q[3:])]
        values = {f'replaced_{index}': self.sentence()}
        values.update({f'replaced_{index}_{name}': f'{value:.6f}'
                       for name, value in zip(names, flown, strict=True)})
        return values


def recheck_sentences(rotors, t_s, replacements):
    """What is said of a re-check at t_s (learn_failed's `rotors` and answer): [(warn, sentence)],
    one WARN per replacement, or one OK sentence when nothing was replaced."""
    if replacements:
        return [(True, replacement.sentence()) for replacement in replacements]
    if not rotors:
        return [(False, f'all four rotors flown again (from actuator_cmd) at t = {t_s:.3f} s: '
                 'the plan is kept as it is (a pose replaced stays replaced)')]
    return [(False, f'rotors out: {", ".join(map(str, rotors))} (from actuator_cmd) at t = '
             f'{t_s:.3f} s: every remaining pose of the plan stays holdable')]


def _attitude_words(q):
    roll, pitch, yaw = (math.degrees(angle) for angle in q[3:])
    return f'(roll {roll:.2f}, pitch {pitch:.2f}, yaw {yaw:.2f}) deg'


def tilted(q, share):
    """q with its roll and pitch scaled by `share` (yaw and position kept)."""
    scaled = np.array(q, dtype=float)
    scaled[3:5] = share * scaled[3:5]
    return scaled


def nearest_holdable(q, allocator, config, fence):
    """(share, q scaled by it, holdable): the largest share of q's roll and pitch that
    check_pose accepts (module docstring); (0, level, False) when none does."""
    def holds(share):
        pose = tilted(q, share)
        return check_pose(pose[:3], pose[3:], allocator, config, fence) is None

    accepted = None
    for step in range(1, LEVEL_STEPS + 1):
        share = 1.0 - step / LEVEL_STEPS
        if holds(share):
            accepted = share
            break
    if accepted is None:
        return 0.0, tilted(q, 0.0), False
    refused = accepted + 1.0 / LEVEL_STEPS
    while refused - accepted > SHARE_TOLERANCE:
        middle = 0.5 * (accepted + refused)
        if holds(middle):
            accepted = middle
        else:
            refused = middle
    return accepted, tilted(q, accepted), True


class MissionManager:
    """The setpoint manager's plan: the mission (scenario.build_mission) or the goal flown,
    its own allocator, and the re-check against the rotors that remain."""

    def __init__(self, params):
        self.params = params
        self.allocator = build_allocator(params)
        self.vehicle = vehicle(params)
        self.geofence = geofence(params)
        self.policy = params.get('mission_feasibility', 'enforce')
        self.trajectory, self.items, self.warnings = build_mission(params, self.allocator)
        self.mission = list(self.items)      # as planned at the start
        self.replacements = []               # every Replacement so far, in order

    @property
    def failed_rotors(self):
        return self.allocator.failed_rotors

    def fly_goal(self, start_s, end_s, goal_q, label):
        """An external goal preempts: the plan is that one item from now on."""
        self.trajectory.preempt(start_s, end_s, goal_q)
        self.items = [MissionItem(start_s, end_s, np.asarray(goal_q, dtype=float), label)]

    def learn_failed(self, rotors, t_s):
        """The allocator's failed set (1-based) as of t_s: [Replacement] made (said by the
        caller), [] when the set did not change or every pose stays holdable."""
        rotors = tuple(sorted(rotors))
        if rotors == self.allocator.failed_rotors:
            return []
        self.allocator.set_failed_rotors(rotors)
        if not rotors:
            return []
        current = [i for i, item in enumerate(self.items) if item.start_s <= t_s]
        first = current[-1] if current else 0
        made, changed = [], []
        for index in range(first, len(self.items)):
            item = self.items[index]
            reason = check_pose(item.q[:3], item.q[3:], self.allocator, self.vehicle,
                                self.geofence, what=item.label)
            if reason is None:
                continue
            replacement = self._replace(item, reason, rotors, t_s)
            made.append(replacement)
            if not np.array_equal(replacement.flown_q, item.q):
                self.items[index] = replace(item, q=replacement.flown_q)
                changed.append(index)
        if changed:
            self._replan(changed[0], t_s)
        self.replacements += made
        return made

    def _replace(self, item, reason, rotors, t_s):
        def made(q, how, share):
            return Replacement(item.label, item.q.copy(), q, how, share, reason, rotors, t_s)

        if self.policy == 'warn':
            return made(item.q.copy(), 'kept', 1.0)
        share, q, holdable = nearest_holdable(item.q, self.allocator, self.vehicle,
                                              self.geofence)
        return made(q, 'toward level' if holdable else 'level, not holdable', share)

    def _replan(self, first, t_s):
        """Segments from item `first` on, the trajectory unchanged before t_s."""
        trajectory = self.trajectory
        item = self.items[first]
        if item.start_s <= t_s:     # under way or held: from the reference state at t_s
            current_q = trajectory.sample(t_s).q
            if item.end_s > t_s:
                end_s = max(item.end_s, t_s + MIN_GOAL_DURATION_S)
            else:
                end_s = t_s + goal_duration(current_q, item.q, self.params['goal_speed_mps'],
                                            math.radians(self.params['goal_turn_rate_dps']))
            trajectory.preempt(t_s, end_s, item.q)
            self.items[first] = replace(item, start_s=t_s, end_s=end_s)
        else:
            trajectory.drop_from(item.start_s)
            trajectory.add_segment(item.start_s, item.end_s, item.q)
        for later in self.items[first + 1:]:
            trajectory.add_segment(later.start_s, later.end_s, later.q)
