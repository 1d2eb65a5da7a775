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
