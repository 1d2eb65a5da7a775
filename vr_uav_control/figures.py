"""Figures 7-12 of Zhou et al. (2026) drawn from recorded flights, plus campaign box plots.

Each `figNN_*(runs, path)` draws one PNG from `runs` (a list of Run: a legend label and a
FlightLog) and returns what it plotted, {(panel, series): (t_s (n,), values (n,))}, in the
units on the axes, so a test can check the plotted data against the bag without pixels. A
figure whose data the runs lack raises MissingDataError with one sentence naming what is missing.
Matplotlib is used through `matplotlib.figure.Figure` (Agg canvas, no pyplot state).
"""
from dataclasses import dataclass

from matplotlib.figure import Figure
import numpy as np

from vr_uav_control.errors import ControlError
from vr_uav_control.flight_data import FlightLog
from vr_uav_control.kinematics import rotation_from_euler
from vr_uav_control.metrics import tracking_errors
from vr_uav_msgs_py import topics

DPI = 100
SIZE_IN = (12.0, 8.0)      # inches: 1200 x 800 px at DPI
# Fixed margins (figure fractions): a layout engine would draw every figure twice.
MARGINS = {'left': 0.08, 'right': 0.98, 'bottom': 0.07, 'top': 0.92, 'hspace': 0.42,
           'wspace': 0.22}
LINE_WIDTH = 0.8           # thin lines: chattering must stay visible (nothing is smoothed)
REFERENCE_STYLE = {'color': 'black', 'linestyle': '--', 'linewidth': 1.0}
VEHICLE_NAMES = {'vr_uav': 'VR-UAV', 'quav': 'QUAV'}
# (panel, pose column, axis label); the paper's panel order (a), (b), ... row by row.
FIG07_PANELS = (('x', 0, 'x (m)'), ('pitch', 4, 'pitch (deg)'), ('y', 1, 'y (m)'),
                ('roll', 3, 'roll (deg)'), ('z', 2, 'z (m)'))
FIG10_PANELS = (('x', 0, 'e_x (m)'), ('roll', 3, 'e_roll (deg)'), ('y', 1, 'e_y (m)'),
                ('pitch', 4, 'e_pitch (deg)'), ('z', 2, 'e_z (m)'), ('yaw', 5, 'e_yaw (deg)'))
ANGLE_COLUMNS = (3, 4, 5)


class MissingDataError(ControlError):
    """The runs lack what a figure needs; the message is one sentence saying what."""


@dataclass(frozen=True)
class Run:
    """One bag as the figures see it: its legend label and its arrays."""

    label: str
    log: FlightLog

    @property
    def controller(self):
        return str(self.log.parameter('controller', 'unknown', node='controller'))

    @property
    def vehicle(self):
        return str(self.log.parameter('vehicle_kind', 'unknown'))

    @property
    def scenario(self):
        return str(self.log.parameter('scenario', 'unknown'))

    def topic(self, relative):
        """Absolute name of a topic of this bag (for sentences)."""
        return topics.full_name(self.log.namespace, relative)


def label_runs(logs):
    """Runs labelled 'CONTROLLER, VEHICLE'; while two labels are equal, every label gets the
    scenario, then the seed, then the wind scale, and finally its position in the list."""
    runs = [Run('', log) for log in logs]
    labels = [f'{run.controller.upper()}, {VEHICLE_NAMES.get(run.vehicle, run.vehicle)}'
              for run in runs]
    extras = (lambda run: run.scenario,
              lambda run: f'seed {run.log.parameter("seed")}',
              lambda run: f'wind x{run.log.parameter("wind_scale", node="wind")}')
    for extra in extras:
        if len(set(labels)) == len(labels):
            break
        labels = [f'{label}, {extra(run)}' for label, run in zip(labels, runs, strict=True)]
    if len(set(labels)) < len(labels):
        labels = [f'{label} #{i + 1}' for i, label in enumerate(labels)]
    return [Run(label, run.log) for label, run in zip(labels, runs, strict=True)]


def _figure(rows, cols, title):
    figure = Figure(figsize=SIZE_IN, dpi=DPI)
    axes = figure.subplots(rows, cols, squeeze=False, gridspec_kw=MARGINS).ravel()
    figure.suptitle(title)
    return figure, axes


def _finish(figure, axes, path):
    for ax in axes:
        if ax.has_data():
            ax.set_xlabel('t (s)')
            ax.grid(True, linewidth=0.3)
            ax.legend(fontsize='small')
        else:
            ax.set_visible(False)
    figure.savefig(path, format='png')


def _plot(ax, plotted, panel, label, t_s, values, **style):
    ax.plot(t_s, values, label=label, **({'linewidth': LINE_WIDTH} | style))
    plotted[(panel, label)] = (t_s, values)


def _column(values, column):
    """A pose/reference column in the units on the axes (angles in degrees)."""
    return np.degrees(values[:, column]) if column in ANGLE_COLUMNS else values[:, column]


def _need(runs, field, relative, kind=''):
    """Runs whose `field` is recorded; MissingDataError naming the topic if none.

    runs is never empty (callers select from a non-empty list or raise first); kind is
    the word before 'bag' in the sentence ('VR-UAV ', 'ARCFC ' or '').
    """
    found = [run for run in runs if getattr(run.log, field) is not None]
    if not found:
        raise MissingDataError(f'no {kind}bag has {runs[0].topic(relative)}')
    return found


def _vehicle(runs, vehicle):
    found = [run for run in runs if run.vehicle == vehicle]
    if not found:
        raise MissingDataError(f'no bag of vehicle {vehicle} ({VEHICLE_NAMES[vehicle]}) was given')
    return found


def comparison_runs(runs):
    """VR-UAV runs of the scenario with the most distinct controllers (first on ties):
    the controller comparison of Figs. 10-12."""
    vr_runs = _vehicle(runs, 'vr_uav')
    scenarios = list(dict.fromkeys(run.scenario for run in vr_runs))
    best = max(scenarios, key=lambda name: len({run.controller for run in vr_runs
                                                 if run.scenario == name}))
    return [run for run in vr_runs if run.scenario == best]


def fig07_vr_vs_quav(runs, path):
    """Fig. 7: x, y, z (m) and roll, pitch (deg) of the VR-UAV and the QUAV, reference dashed.

    The first QUAV bag is compared with the first VR-UAV bag of the same scenario and
    controller (else the first VR-UAV bag); the reference drawn is the VR-UAV bag's.
    """
    quav = _need(_vehicle(runs, 'quav'), 'pose', topics.ODOM, 'QUAV ')[0]
    vr_runs = _need(_need(_vehicle(runs, 'vr_uav'), 'pose', topics.ODOM, 'VR-UAV '),
                    'reference', topics.REFERENCE, 'VR-UAV ')
    same = [run for run in vr_runs
            if (run.scenario, run.controller) == (quav.scenario, quav.controller)]
    vr_uav = (same or vr_runs)[0]
    figure, axes = _figure(3, 2, f'Fig. 7: VR-UAV vs QUAV ({vr_uav.label} / {quav.label})')
    plotted = {}
    reference = vr_uav.log.reference
    for ax, (panel, column, ylabel) in zip(axes, FIG07_PANELS, strict=False):
        for run in (vr_uav, quav):
            _plot(ax, plotted, panel, run.label, run.log.pose.time_s,
                  _column(run.log.pose.values, column))
        _plot(ax, plotted, panel, 'reference', reference.time_s,
              _column(reference.values, column), **REFERENCE_STYLE)
        ax.set_ylabel(ylabel)
    _finish(figure, axes, path)
    return plotted


def fig08_tilt_angles(runs, path):
    """Fig. 8: commanded tilts alpha_i and beta_i (deg) of one VR-UAV bag: the one of the
    QUAV's scenario and controller (the Sec. 6.2 pair of Fig. 7) if any, else the first."""
    tilted = _need(_vehicle(runs, 'vr_uav'), 'tilt_cmd', topics.ACTUATOR_CMD, 'VR-UAV ')
    pairs = {(run.scenario, run.controller) for run in runs if run.vehicle == 'quav'}
    run = next((run for run in tilted if (run.scenario, run.controller) in pairs), tilted[0])
    figure, axes = _figure(2, 1, f'Fig. 8: tilt angles of the VR-UAV rotors ({run.label})')
    plotted = {}
    tilts = run.log.tilt_cmd
    for half, (ax, name) in enumerate(zip(axes, ('alpha', 'beta'), strict=True)):
        for rotor in range(topics.ROTOR_COUNT):
            column = half * topics.ROTOR_COUNT + rotor
            _plot(ax, plotted, name, f'{name}_{rotor + 1}', tilts.time_s,
                  np.degrees(tilts.values[:, column]))
        ax.set_ylabel(f'{name}_i (deg)')
    _finish(figure, axes, path)
    return plotted


def fig09_wind(runs, path):
    """Fig. 9: disturbance force (N) and torque (N m), world axes, of the first bag whose
    wind/wrench is not all zero (else the first bag that has one)."""
    windy = _need(runs, 'wind_wrench', topics.WIND_WRENCH)
    run = next((run for run in windy if np.any(run.log.wind_wrench.values)), windy[0])
    figure, axes = _figure(2, 1, f'Fig. 9: wind disturbance ({run.label})')
    plotted = {}
    wrench = run.log.wind_wrench
    for half, (ax, name, unit) in enumerate(zip(axes, ('force', 'torque'), ('N', 'N m'),
                                                      strict=True)):
        for axis, letter in enumerate('xyz'):
            _plot(ax, plotted, name, f'{name} {letter}', wrench.time_s,
                  wrench.values[:, 3 * half + axis])
        ax.set_ylabel(f'{name} ({unit}), world')
    _finish(figure, axes, path)
    return plotted


def fig10_tracking_errors(runs, path):
    """Fig. 10: position (m) and attitude (deg) tracking errors, one line per controller."""
    compared = _need(_need(comparison_runs(runs), 'pose', topics.ODOM, 'VR-UAV '),
                     'reference', topics.REFERENCE, 'VR-UAV ')
    figure, axes = _figure(3, 2, f'Fig. 10: tracking errors ({compared[0].scenario})')
    plotted = {}
    for run in compared:
        stamps, position_error, attitude_error, _ = tracking_errors(run.log)
        errors = np.hstack((position_error, attitude_error))
        for ax, (panel, column, _) in zip(axes, FIG10_PANELS, strict=True):
            _plot(ax, plotted, panel, run.label, stamps * 1e-9, _column(errors, column))
    for ax, (_, _, ylabel) in zip(axes, FIG10_PANELS, strict=True):
        ax.axhline(0.0, **REFERENCE_STYLE)
        ax.set_ylabel(ylabel)
    _finish(figure, axes, path)
    return plotted


def _thrust_coeff(run):
    value = run.log.parameter('vehicle.thrust_coeff')
    if value is None:
        raise MissingDataError(f'the description of bag {run.log.bag_dir} has no '
                            'vehicle.thrust_coeff, needed to turn thrust into F_i')
    return float(value)


def fig11_thrust_inputs(runs, path):
    """Fig. 11: control inputs F_i = thrust_i / s_f ((rad/s)^2, the squared rotor speed of
    the paper) of actuator_cmd, one line per controller, unsmoothed."""
    compared = _need(comparison_runs(runs), 'thrust_cmd', topics.ACTUATOR_CMD, 'VR-UAV ')
    figure, axes = _figure(2, 2, f'Fig. 11: control inputs ({compared[0].scenario})')
    plotted = {}
    # The smoothest input is drawn on top, so SMC's chattering does not hide the others.
    variation = [np.abs(np.diff(run.log.thrust_cmd.values, axis=0)).sum() for run in compared]
    layers = np.argsort(np.argsort(variation)[::-1])
    for run, layer in zip(compared, layers, strict=True):
        thrust = run.log.thrust_cmd
        inputs = thrust.values / _thrust_coeff(run)
        for rotor, ax in enumerate(axes):
            _plot(ax, plotted, f'F{rotor + 1}', run.label, thrust.time_s, inputs[:, rotor],
                  zorder=2 + layer)
    for rotor, ax in enumerate(axes):
        ax.set_ylabel(f'F_{rotor + 1} ((rad/s)^2)')
    _finish(figure, axes, path)
    return plotted


def fig12_eta_hat(runs, path):
    """Fig. 12: the adaptive parameter eta_hat (dimensionless) of every ARCFC bag."""
    arcfc = [run for run in comparison_runs(runs) if run.controller == 'arcfc']
    if not arcfc:
        raise MissingDataError('no VR-UAV bag of controller arcfc (ARCFC) was given')
    arcfc = _need(arcfc, 'eta_hat', topics.ETA_HAT, 'ARCFC ')
    figure, axes = _figure(1, 1, 'Fig. 12: adaptive parameter under ARCFC')
    plotted = {}
    for run in arcfc:
        _plot(axes[0], plotted, 'eta_hat', run.label, run.log.eta_hat.time_s,
              run.log.eta_hat.values[:, 0])
    axes[0].set_ylabel('eta_hat (-)')
    _finish(figure, axes, path)
    return plotted


# File name, caption and function of each paper figure, in the paper's order.
FIGURES = (
    ('fig07_vr_vs_quav.png', 'Fig. 7: VR-UAV vs QUAV position and attitude under CFC',
     fig07_vr_vs_quav),
    ('fig08_tilt_angles.png', 'Fig. 8: tilt angles of the VR-UAV actuators', fig08_tilt_angles),
    ('fig09_wind.png', 'Fig. 9: wind disturbance force and torque', fig09_wind),
    ('fig10_tracking_errors.png', 'Fig. 10: tracking errors per controller',
     fig10_tracking_errors),
    ('fig11_thrust_inputs.png', 'Fig. 11: control inputs F_i per controller',
     fig11_thrust_inputs),
    ('fig12_eta_hat.png', 'Fig. 12: adaptive parameter eta_hat under ARCFC', fig12_eta_hat),
)


# --- look-at inspections -------------------------------------------------------------------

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


def campaign_boxplot(groups, ylabel, title, path):
    """Box plot of {group label: values (n,)} on a log axis; returns the plotted groups."""
    figure, axes = _figure(1, 1, title)
    ax = axes[0]
    labels = list(groups)
    ax.boxplot([np.asarray(groups[label]) for label in labels], tick_labels=labels)
    ax.set_yscale('log')
    ax.set_ylabel(f'{ylabel} (log scale)')
    ax.set_xlabel('controller, wind scale')
    ax.grid(True, which='both', linewidth=0.3)
    figure.savefig(path, format='png')
    return {label: np.asarray(groups[label]) for label in labels}


def campaign_sweep(series, title, path):
    """Mean and 95 % CI band of the error norms against the wind scale, one line per
    controller: series = {controller: (scales (k,), {panel ylabel: (mean (k,), low (k,),
    high (k,))})}, two panels (position, attitude) on log axes."""
    panels = list(next(iter(series.values()))[1])
    figure, axes = _figure(len(panels), 1, title)
    for ax, ylabel in zip(axes, panels, strict=True):
        for controller, (scales, values) in series.items():
            mean, low, high = values[ylabel]
            line, = ax.plot(scales, mean, label=controller.upper())
            ax.fill_between(scales, low, high, color=line.get_color(), alpha=0.25,
                            linewidth=0)
        ax.set_yscale('log')
        ax.set_ylabel(f'{ylabel} (log scale)')
        ax.grid(True, which='both', linewidth=0.3)
        ax.legend()
    axes[-1].set_xlabel('wind scale')
    figure.savefig(path, format='png')
    return series
