"""Config -> the control cores: one builder per control role (controller, allocator,
setpoint), shared by the nodes and the offline runner; the sim roles' builders are
vr_uav_sim.builders.

Every builder takes the flat parameter dict a node resolves (vr_uav_msgs_py.params_file) and
raises ControlError (a ValueError) naming the parameter and the limit.
"""
import math

import numpy as np

from vr_uav_control.allocator import Allocator
from vr_uav_control.controllers import Controller, ControllerGains
from vr_uav_control.errors import ControlError
from vr_uav_control.model import NominalModel
from vr_uav_control.reference import Trajectory, check_pose
from vr_uav_control.safety import DivergenceLimits, ReferenceGuard, SupervisedController
from vr_uav_msgs_py.parameters import (
    CONTROLLER,
    MISSION_COLUMNS,
    MISSION_FEASIBILITY,
    section_keys,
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
    return Controller(kind, NominalModel(vehicle(params)), gains, timing(params).control_dt_s)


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
    return Allocator(vehicle(params), actuator_params(params),
                     params.get('vehicle_kind', 'vr_uav'))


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


def build_trajectory(params, allocator=None):
    """(Trajectory, warnings) of the mission; every pose is feasibility-checked first.

    `mission_feasibility: enforce` (default) refuses an infeasible pose; `warn` flies it and
    returns the sentence as a warning (the Sec. 6.2 QUAV comparison flies an attitude the QUAV
    cannot hold in place on purpose). External goals are always enforced.
    """
    allocator = allocator or build_allocator(params)
    policy = params.get('mission_feasibility', 'enforce')
    if policy not in MISSION_FEASIBILITY:
        raise ControlError(f'mission_feasibility must be enforce or warn (got {policy!r})')
    config = vehicle(params)
    start = np.concatenate((params.get('initial_position_m', (0.0, 0.0, 0.0)), np.zeros(3)))
    trajectory = Trajectory(start)
    warnings = []
    for index, (start_s, end_s, pose) in enumerate(mission_poses(params)):
        reason = check_pose(pose[:3], pose[3:], allocator, config, geofence(params))
        if reason is not None:
            if policy == 'enforce':
                raise ControlError(f'mission pose {index}: {reason}')
            warnings.append(f'mission pose {index}: {reason}')
        trajectory.add_segment(start_s, end_s, pose)
    return trajectory, warnings


def geofence(params):
    low = params.get('geofence_min_m')
    high = params.get('geofence_max_m')
    if low is None or high is None:
        return None
    return tuple(low), tuple(high)
