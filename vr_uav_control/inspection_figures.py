"""The look-at inspection figure and what it judges: for each `targets.*` hold of a recorded
mission, the flown sensor axis against the line to the target and the standoff (from odom),
and `fig_inspection`, drawn by vr_uav_analyze only for runs that have targets
(`mission_figures`). The same conventions as vr_uav_control.figures (Run, plotted data
returned, MissingDataError).
"""
from matplotlib.figure import Figure
import numpy as np

from vr_uav_control.figures import DPI, LINE_WIDTH, MARGINS, SIZE_IN, MissingDataError
from vr_uav_control.kinematics import rotation_from_euler

POINTING_TOLERANCE_DEG = 1.0   # a hold inspects its target when the flown sensor axis is
STANDOFF_TOLERANCE_M = 0.05    # within these of the target and of the standoff (ours)
HOLD_WINDOW_S = 1.0            # s, the hold judged: from a target's end_s, at most this long
RAY_STYLE = {'color': 'tab:red', 'linewidth': 1.2}


def _targets(run):
    """[(start_s, end_s, target (3,), standoff_m)] of the setpoint's `targets.*`, or []."""
    columns = [run.log.parameter(f'targets.{name}', node='setpoint')
               for name in ('start_s', 'end_s', 'x_m', 'y_m', 'z_m', 'standoff_m')]
    if any(column is None for column in columns):
        return []
    starts, ends, xs, ys, zs, standoffs = columns
    return [(start, end, np.array([x, y, z]), standoff)
            for start, end, x, y, z, standoff in zip(starts, ends, xs, ys, zs, standoffs,
                                                     strict=True)]


def inspection_holds(run):
    """Per target of a run, what the flown vehicle (odom) did during its hold: the window
    [end_s, end_s + HOLD_WINDOW_S] cut at the next segment's start, the largest angle between
    the flown sensor axis and the line to the target (deg), the largest standoff error (m),
    the mean position and sensor axis. A list of dicts, in target order."""
    targets = _targets(run)
    pose = run.log.pose
    axis = np.asarray(run.log.parameter('sensor_axis_body', [1.0, 0.0, 0.0],
                                        node='setpoint'), dtype=float)
    axis = axis / np.linalg.norm(axis)
    starts = sorted([*(t[0] for t in targets),
                     *run.log.parameter('mission.start_s', [], node='setpoint')])
    holds = []
    for start_s, end_s, target, standoff in targets:
        later = [s for s in starts if s > start_s]
        stop_s = min([end_s + HOLD_WINDOW_S, *later])
        inside = (pose.time_s >= end_s - 1e-9) & (pose.time_s <= stop_s + 1e-9)
        if not np.any(inside):
            raise MissingDataError(f'bag {run.log.bag_dir} has no odometry during the hold '
                                   f'of the target at {target.tolist()} ({end_s}-{stop_s} s)')
        positions = pose.values[inside, :3]
        looking = np.array([rotation_from_euler(w) @ axis for w in pose.values[inside, 3:6]])
        sight = target - positions
        distance = np.linalg.norm(sight, axis=1)
        cosine = np.clip(np.sum(looking * sight, axis=1) / distance, -1.0, 1.0)
        holds.append({'target': target, 'standoff_m': standoff, 'window_s': (end_s, stop_s),
                      'pointing_error_deg': float(np.degrees(np.max(np.arccos(cosine)))),
                      'standoff_error_m': float(np.max(np.abs(distance - standoff))),
                      'position': positions.mean(axis=0), 'axis': looking.mean(axis=0)})
    return holds


def fig_inspection(runs, path):
    """Look-at inspections: top view (x, y) and side view (x, z) of the flown path with the
    targets and the flown sensor axis at each hold (a ray of the standoff's length), and the
    pointing and standoff errors per target against POINTING_TOLERANCE_DEG and
    STANDOFF_TOLERANCE_M. Draws the first run that has targets."""
    found = [run for run in runs if _targets(run) and run.log.pose is not None]
    if not found:
        raise MissingDataError('no bag has look-at targets (targets.*) and odometry')
    run = found[0]
    holds = inspection_holds(run)
    figure = Figure(figsize=SIZE_IN, dpi=DPI)
    grid = figure.add_gridspec(2, 2, **MARGINS)
    top, side = figure.add_subplot(grid[0, 0]), figure.add_subplot(grid[1, 0])
    errors, standoffs = figure.add_subplot(grid[0, 1]), figure.add_subplot(grid[1, 1])
    inspected = sum(h['pointing_error_deg'] <= POINTING_TOLERANCE_DEG
                    and h['standoff_error_m'] <= STANDOFF_TOLERANCE_M for h in holds)
    name = run.label if run.scenario in run.label else f'{run.scenario}, {run.label}'
    figure.suptitle(f'Look-at inspection ({name}): {inspected} of {len(holds)} targets '
                    'inspected')
    plotted = {}
    path_xyz = run.log.pose.values[:, :3]
    for ax, (i, j), names in ((top, (0, 1), ('x (m)', 'y (m)')),
                              (side, (0, 2), ('x (m)', 'z (m)'))):
        ax.plot(path_xyz[:, i], path_xyz[:, j], color='tab:blue', linewidth=LINE_WIDTH,
                label='flown path (odom)')
        plotted[(names[1], 'path')] = (path_xyz[:, i], path_xyz[:, j])
        for index, hold in enumerate(holds):
            start = hold['position']
            end = start + hold['standoff_m'] * hold['axis']
            ax.plot([start[i], end[i]], [start[j], end[j]], **RAY_STYLE,
                    label='sensor axis at the hold' if index == 0 else None)
            ax.plot(hold['target'][i], hold['target'][j], 'o', color='tab:green',
                    markersize=7, label='target' if index == 0 else None)
            ax.annotate(str(index), (hold['target'][i], hold['target'][j]), fontsize='small',
                        xytext=(4, 4), textcoords='offset points')
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(True, linewidth=0.3)
        ax.legend(fontsize='small')
    top.set_title('top view', fontsize='medium')
    side.set_title('side view', fontsize='medium')
    indices = np.arange(len(holds))
    for ax, key, tolerance, label in (
            (errors, 'pointing_error_deg', POINTING_TOLERANCE_DEG, 'max pointing error (deg)'),
            (standoffs, 'standoff_error_m', STANDOFF_TOLERANCE_M, 'max standoff error (m)')):
        values = np.array([hold[key] for hold in holds])
        ax.bar(indices, values, color='tab:blue')
        ax.axhline(tolerance, color='tab:red', linestyle='--', linewidth=1.0,
                   label=f'tolerance {tolerance:g}')
        plotted[(key, 'holds')] = (indices, values)
        ax.set_xticks(indices)
        ax.set_xlabel('target')
        ax.set_ylabel(label)
        ax.set_title(f'during each hold (odom, {HOLD_WINDOW_S:g} s from its end_s)',
                     fontsize='medium')
        ax.grid(True, linewidth=0.3)
        ax.legend(fontsize='small')
    figure.savefig(path, format='png')
    return plotted


INSPECTION_FIGURE = ('fig_inspection.png', 'Look-at inspection: flown path, targets and '
                     'sensor axis at each hold, pointing and standoff errors', fig_inspection)


def mission_figures(runs):
    """The figures of what the runs flew beyond the paper's (drawn only when some run has
    look-at targets, so paper-only analyses are unchanged)."""
    return (INSPECTION_FIGURE,) if any(_targets(run) for run in runs) else ()
