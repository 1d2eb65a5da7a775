"""vr_uav_campaign's report: the statistics of its runs, OUT/campaign.json, OUT/campaign.md
and the plots.

Per controller and wind scale: mean, its 95 % confidence interval (Student t), sample std
(ddof 1) and worst case of the RMS position (mm) and attitude (deg) error norms, and the
per-axis means; box plots OUT/campaign_rms_position.png and OUT/campaign_rms_attitude.png.
The norms are sqrt(sum of squared per-axis RMS), i.e. the RMS of the error vector's norm.
With SWEEP_MIN_SCALES wind scales or more, campaign.md also gets the sweep plot
OUT/campaign_wind_sweep.png and the wind scales where two controllers' mean curves cross.
"""
import json
import math

import numpy as np
from scipy import stats

from vr_uav_control.figures import campaign_boxplot, campaign_sweep

SWEEP_MIN_SCALES = 3   # wind scales from which campaign.md gets the sweep plot and crossings
SWEEP_PANELS = {'position_mm': 'RMS position error norm (mm)',
                'attitude_deg': 'RMS attitude error norm (deg)'}


def error_norms(metrics, key):
    """Norm of the per-axis RMS errors of one run (m or deg)."""
    return float(np.linalg.norm(metrics[key]))


def group_statistics(jobs, results):
    """[(controller, wind scale, {statistic: value})] in job order; norms in mm and deg."""
    groups = {}
    for job in jobs:
        groups.setdefault((job.controller, job.wind_scale), []).append(results[job])
    rows = []
    for (controller, scale), runs in groups.items():
        position = np.array([1000 * error_norms(m, 'rms_position_error_m') for m in runs])
        attitude = np.array([error_norms(m, 'rms_attitude_error_deg') for m in runs])
        rows.append((controller, scale, {
            'runs': len(runs), 'position_mm': position, 'attitude_deg': attitude,
            'axis_position_mm': 1000 * np.mean([m['rms_position_error_m'] for m in runs], axis=0),
            'axis_attitude_deg': np.mean([m['rms_attitude_error_deg'] for m in runs], axis=0)}))
    return rows


def confidence_interval(values, level=0.95):
    """(low, high) of the mean's two-sided Student-t interval; (nan, nan) for one value."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return math.nan, math.nan
    half = (stats.t.ppf(0.5 + level / 2.0, len(values) - 1) * np.std(values, ddof=1)
            / math.sqrt(len(values)))
    return float(np.mean(values) - half), float(np.mean(values) + half)


def _spread(values, digits):
    std = f'{np.std(values, ddof=1):.{digits}f}' if len(values) > 1 else 'n/a'
    low, high = confidence_interval(values)
    interval = f'{low:.{digits}f} .. {high:.{digits}f}' if len(values) > 1 else 'n/a'
    return f'{np.mean(values):.{digits}f} | {interval} | {std} | {np.max(values):.{digits}f}'


def campaign_table(rows):
    """Markdown table of group_statistics (95 % CI: Student t of the mean; std: sample std,
    ddof 1; worst: the largest)."""
    lines = ['| controller | wind scale | runs | RMS pos norm mean (mm) | 95 % CI | std | worst '
             '| RMS att norm mean (deg) | 95 % CI | std | worst | mean RMS pos x, y, z (mm) | '
             'mean RMS att r, p, y (deg) |', '|---' * 13 + '|']
    for controller, scale, cell in rows:
        lines.append(
            f'| {controller} | {scale:g} | {cell["runs"]} | '
            f'{_spread(cell["position_mm"], 3)} | {_spread(cell["attitude_deg"], 4)} | '
            f'{", ".join(f"{v:.3f}" for v in cell["axis_position_mm"])} | '
            f'{", ".join(f"{v:.4f}" for v in cell["axis_attitude_deg"])} |')
    return '\n'.join(lines)


def write_outputs(options, jobs, results):
    """campaign.json, campaign.md and the two box plots in options.out."""
    out = options.out
    (out / 'campaign.json').write_text(json.dumps([results[job] for job in jobs], indent=2,
                                                  sort_keys=True) + '\n', encoding='utf-8')
    rows = group_statistics(jobs, results)
    seeds = f'seeds 0..{options.seeds - 1}'
    text = [f'# Campaign: {options.scenario}', '',
            f'{len(jobs)} offline runs ({", ".join(options.controllers)}; wind scale '
            f'{", ".join(f"{s:g}" for s in options.wind_scale)}; {seeds}); run folders in runs/.',
            '', campaign_table(rows), '',
            'Norms: sqrt(sum of the squared per-axis RMS errors); 95 % CI: Student-t interval '
            'of the mean over the seeds; std: sample std (ddof 1); worst: the largest over the '
            'seeds.', '',
            '![RMS position error norm](campaign_rms_position.png)', '',
            '![RMS attitude error norm](campaign_rms_attitude.png)', '']
    if len(options.wind_scale) >= SWEEP_MIN_SCALES:
        text += sweep_section(options, rows)
    (out / 'campaign.md').write_text('\n'.join(text), encoding='utf-8')
    labels = {(c, s): f'{c.upper()}\nw={s:g}' for c, s, _ in rows}
    for key, ylabel, file_name in (('position_mm', 'RMS position error norm (mm)',
                                    'campaign_rms_position.png'),
                                   ('attitude_deg', 'RMS attitude error norm (deg)',
                                    'campaign_rms_attitude.png')):
        campaign_boxplot({labels[(c, s)]: stats[key] for c, s, stats in rows}, ylabel,
                         f'{options.scenario}: {ylabel.split(" (")[0]} over {seeds}',
                         out / file_name)


def sweep_series(rows):
    """{controller: (scales, {panel: (mean, 95 % CI low, high)})} of the error norms."""
    series = {}
    for controller, scale, cell in rows:
        scales, panels = series.setdefault(controller, ([], {label: ([], [], []) for label in
                                                            SWEEP_PANELS.values()}))
        scales.append(scale)
        for key, label in SWEEP_PANELS.items():
            mean, low, high = panels[label]
            mean.append(float(np.mean(cell[key])))
            interval = confidence_interval(cell[key])
            low.append(interval[0])
            high.append(interval[1])
    return series


def crossings(series, label):
    """[(controller a, controller b, wind scale)] where the two mean curves of `label` cross
    (a sign change of their difference between grid points, linearly interpolated)."""
    found = []
    controllers = list(series)
    for index, first in enumerate(controllers):
        for second in controllers[index + 1:]:
            scales = series[first][0]
            gap = np.subtract(series[first][1][label][0], series[second][1][label][0])
            for k in range(len(scales) - 1):
                if gap[k] == 0.0:
                    found.append((first, second, scales[k]))
                elif gap[k] * gap[k + 1] < 0.0:
                    found.append((first, second, scales[k] + (scales[k + 1] - scales[k])
                                  * gap[k] / (gap[k] - gap[k + 1])))
    return found


def sweep_section(options, rows):
    """campaign.md lines of a sweep over wind scales: the crossings and the plot."""
    series = sweep_series(rows)
    campaign_sweep(series, f'{options.scenario}: error norms vs wind scale (mean, 95 % CI)',
                   options.out / 'campaign_wind_sweep.png')
    lines = ['## Where the mean curves cross', '',
             '| curve | controllers | wind scale |', '|---|---|---|']
    for label in SWEEP_PANELS.values():
        for first, second, scale in crossings(series, label):
            lines.append(f'| {label} | {first} = {second} | {scale:.3f} |')
    return [*lines, '', 'Linear interpolation between neighbouring grid scales.', '',
            '![Error norms vs wind scale](campaign_wind_sweep.png)', '']
