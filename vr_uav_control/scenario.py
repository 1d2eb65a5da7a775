"""Config -> the control cores: one builder per control role (controller, allocator,
setpoint), shared by the nodes and the offline runner; the sim roles' builders are
vr_uav_sim.builders.

Every builder takes the flat parameter dict a node resolves (vr_uav_msgs_py.params_file) and
raises ControlError (a ValueError) naming the parameter and the limit.
"""
from dataclasses import dataclass
import math

import numpy as np

from vr_uav_control.allocator import Allocator
from vr_uav_control.controllers import Controller, ControllerGains
from vr_uav_control.errors import ControlError
from vr_uav_control.look_at import inspection_pose, sensor_axis
from vr_uav_control.model import NominalModel
from vr_uav_control.reference import Trajectory, check_pose, unwrapped_goal
from vr_uav_control.safety import DivergenceLimits, ReferenceGuard, SupervisedController
from vr_uav_msgs_py.parameters import (
    CONTROLLER,
    MISSION_COLUMNS,
    MISSION_FEASIBILITY,
    TARGET_COLUMNS,
    TARGET_UNITS,
    section_keys,
    target_limit,
)
from vr_uav_msgs_py.params_file import finite_or_inf, nest
from vr_uav_sim.builders import actuator_params, timing, vehicle
from vr_uav_sim.vehicle import not_set, refuse_unknown, require_finite


def _required(params, name):
    """params[name]; its default is the base config's (config/vr_uav.yaml), nowhere else."""
    if name not in params:
        raise not_set(name, ControlError)
    return params[name]


def build_controller(params):
    kind = params.get('controller', 'arcfc')
    gains = ControllerGains.from_mapping(nest(params, 'gains'))
    return Controller(kind, NominalModel(vehicle(params)), gains, timing(params).control_dt_s,
                      params.get('vehicle_kind', 'vr_uav'))


def build_supervised_controller(params):
    """build_controller behind safety.SupervisedController (divergence.*, reference_max_*)."""
    config = nest(params, 'divergence')
    refuse_unknown(config, section_keys(CONTROLLER, 'divergence'), 'divergence', ControlError)
    limits = DivergenceLimits(finite_or_inf(_required(params, 'divergence.force_n')),
                              finite_or_inf(_required(params, 'divergence.torque_nm')))
    step_m, step_deg = (require_finite(name, _required(params, name), low=0.0,
                                       error=ControlError)
                        for name in ('reference_max_step_m', 'reference_max_step_deg'))
    speed, rate = (require_finite(name, _required(params, name), low=0.0, low_open=True,
                                  error=ControlError)
                   for name in ('reference_recovery_speed_mps', 'reference_recovery_rate_dps'))
    guard = ReferenceGuard(step_m, math.radians(step_deg), speed, math.radians(rate),
                           timing(params).control_dt_s)
    return SupervisedController(build_controller(params), vehicle(params), limits, guard)


def build_allocator(params):
    """The allocator with rotor-failure detection on (vr_uav_control.rotor_fault), the
    annunciated `failed_rotors` out of its W, and the servo rate box if `tilt_rate_box`."""
    control_dt_s = timing(params).control_dt_s
    allocator = Allocator(vehicle(params), actuator_params(params),
                          params.get('vehicle_kind', 'vr_uav'),
                          control_dt_s if params.get('tilt_rate_box', False) else None)
    allocator.enable_detection(control_dt_s)
    failed = params.get('failed_rotors', [])
    if failed:
        allocator.set_failed_rotors(failed)
    return allocator


def mission_poses(params):
    """[(start_s, end_s, q (6,))] from the `mission.*` columns (angles converted to rad)."""
    config = nest(params, 'mission')
    refuse_unknown(config, MISSION_COLUMNS, 'mission', ControlError)
    columns = {name: list(config.get(name, [])) for name in MISSION_COLUMNS}
    lengths = {len(values) for values in columns.values()}
    if len(lengths) != 1:
        raise ControlError('mission.* columns must all have the same length (got '
                           + ', '.join(f'{k}: {len(v)}' for k, v in columns.items()) + ')')
    poses = []
    for row in zip(*(columns[name] for name in MISSION_COLUMNS), strict=True):
        start, end, x, y, z, roll, pitch, yaw = (float(v) for v in row)
        poses.append((start, end, np.array([x, y, z, *np.radians([roll, pitch, yaw])])))
    return poses


@dataclass(frozen=True)
class MissionTarget:
    """One row of the `targets.*` columns (angles in rad)."""

    start_s: float
    end_s: float
    target_m: np.ndarray     # (3,) world, m
    standoff_m: float        # m
    azimuth_rad: float
    elevation_rad: float


def mission_targets(params):
    """[MissionTarget] from the `targets.*` columns; ControlError (one sentence) when they
    are malformed: unequal lengths, an entry out of its range (parameters.TARGET_UNITS)."""
    config = nest(params, 'targets')
    refuse_unknown(config, TARGET_COLUMNS, 'targets', ControlError)
    if not config:
        return []
    columns = {name: [float(v) for v in config.get(name, [])] for name in TARGET_COLUMNS}
    lengths = {len(values) for values in columns.values()}
    if len(lengths) != 1:
        raise ControlError('targets.* columns must all be given, with the same length (got '
                           + ', '.join(f'{k}: {len(v)}' for k, v in columns.items()) + ')')
    for name, values in columns.items():
        _, low, high = TARGET_UNITS[name]
        for index, value in enumerate(values):
            inside = math.isfinite(value) and (low is None or value >= low) and (
                high is None or value <= high)
            if not inside:
                limit = target_limit(name) if low is not None else 'finite'
                raise ControlError(f'targets.{name}[{index}] must be {limit} (got {value})')
    rows = []
    for index, row in enumerate(zip(*(columns[name] for name in TARGET_COLUMNS), strict=True)):
        start, end, x, y, z, standoff, azimuth, elevation = row
        if not end > start:
            raise ControlError(f'targets.end_s[{index}] must exceed targets.start_s[{index}] '
                               f'({start} s) (got {end})')
        rows.append(MissionTarget(start, end, np.array([x, y, z]), standoff,
                                  math.radians(azimuth), math.radians(elevation)))
    return rows


@dataclass(frozen=True)
class MissionItem:
    """One segment of the mission as planned: a pose of `mission.*` or a look-at target."""

    start_s: float
    end_s: float
    q: np.ndarray            # (6,) target pose, m and rad (Euler angles unwrapped for targets)
    label: str               # 'mission pose i' or 'target i'
    target: MissionTarget | None = None


def sensor_axis_param(params):
    """The unit body axis of `sensor_axis_body` (default +x)."""
    return sensor_axis(params.get('sensor_axis_body', (1.0, 0.0, 0.0)))


def build_mission(params, allocator=None):
    """(Trajectory, [MissionItem] in flight order, warnings) of `mission.*` and `targets.*`.

    Poses and targets are merged by start time (a pose first at equal starts). Every pose is
    feasibility-checked first: `mission_feasibility: enforce` (default) refuses an infeasible
    pose; `warn` flies it and returns the sentence as a warning (the Sec. 6.2 QUAV comparison
    flies an attitude the QUAV cannot hold in place on purpose). A target is turned into its
    inspection pose (look_at.inspection_pose) and one no pose can inspect is always refused,
    as are external goals.
    """
    allocator = allocator or build_allocator(params)
    policy = params.get('mission_feasibility', 'enforce')
    if policy not in MISSION_FEASIBILITY:
        raise ControlError(f'mission_feasibility must be enforce or warn (got {policy!r})')
    config = vehicle(params)
    fence = geofence(params)
    start = np.concatenate((params.get('initial_position_m', (0.0, 0.0, 0.0)), np.zeros(3)))
    trajectory = Trajectory(start)
    warnings = []
    rows = [(start_s, 0, index, pose) for index, (start_s, _, pose)
            in enumerate(mission_poses(params))]
    ends = [end_s for _, end_s, _ in mission_poses(params)]
    targets = mission_targets(params)
    axis = sensor_axis_param(params) if targets else None
    rows += [(target.start_s, 1, index, target) for index, target in enumerate(targets)]
    items = []
    for start_s, kind, index, row in sorted(rows, key=lambda r: (r[0], r[1], r[2])):
        if kind == 0:
            pose, end_s, label = row, ends[index], f'mission pose {index}'
            reason = check_pose(pose[:3], pose[3:], allocator, config, fence)
            if reason is not None:
                if policy == 'enforce':
                    raise ControlError(f'{label}: {reason}')
                warnings.append(f'{label}: {reason}')
        else:
            label, end_s = f'target {index}', row.end_s
            try:
                inspection = inspection_pose(row.target_m, row.standoff_m, row.azimuth_rad,
                                             row.elevation_rad, axis, allocator, config, fence)
            except ControlError as error:
                raise ControlError(f'mission {label}: {error}') from None
            pose = unwrapped_goal(trajectory.sample(start_s).q, inspection.q)
        trajectory.add_segment(start_s, end_s, pose)
        items.append(MissionItem(start_s, end_s, pose, label, row if kind else None))
    return trajectory, items, warnings


def build_trajectory(params, allocator=None):
    """(Trajectory, warnings) of the mission (build_mission without its items)."""
    trajectory, _, warnings = build_mission(params, allocator)
    return trajectory, warnings


def geofence(params):
    low = params.get('geofence_min_m')
    high = params.get('geofence_max_m')
    if low is None or high is None:
        return None
    return tuple(low), tuple(high)
