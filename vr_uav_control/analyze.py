"""`vr_uav_analyze`: metrics, a comparison report and the paper's Figs. 7-12 from bags.

    vr_uav_analyze out/latest/6.3_arcfc out/latest/6.3_cfc out/latest/6.3_smc --out report

Each BAG_DIR is a bag folder (metadata.yaml + MCAP) or a run folder holding one in bag/.
Writes OUT/metrics.json (a list, one metrics object per bag, in argument order),
OUT/report.md (comparison table, figures, a sentence per skipped figure) and the PNGs.
"""
import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import os
from pathlib import Path
import sys

from vr_uav_control.errors import ControlError
from vr_uav_control.figures import FIGURES, MissingDataError, label_runs
from vr_uav_control.flight_log import load_flight
from vr_uav_control.inspection_figures import mission_figures
from vr_uav_control.metrics import compute_metrics, finite_or_none
from vr_uav_msgs_py.bag import METADATA_FILE
from vr_uav_msgs_py.errors import MsgsError


def resolve_bag_dir(path):
    """The bag folder of `path`: itself, or path/bag for a run folder (MsgsError if neither)."""
    path = Path(path)
    if (path / METADATA_FILE).is_file():
        return path
    if (path / 'bag' / METADATA_FILE).is_file():
        return path / 'bag'
    if not path.is_dir():
        raise MsgsError(f'{path} does not exist or is not a folder')
    raise MsgsError(f'{path} is not a rosbag2 bag (no {METADATA_FILE}) nor a run folder holding '
                   'one in bag/')


def load_logs(paths, workers):
    """FlightLogs of the bag folders, in order; several bags are read in parallel."""
    bag_dirs = [resolve_bag_dir(path) for path in paths]
    if len(bag_dirs) == 1 or workers <= 1:
        return [load_flight(bag_dir) for bag_dir in bag_dirs]
    with ProcessPoolExecutor(max_workers=min(workers, len(bag_dirs))) as pool:
        return list(pool.map(load_flight, bag_dirs))


def draw_figures(runs, out_dir):
    """Draw every figure the runs allow: ([(file name, caption)], [skip sentence])."""
    drawn, skipped = [], []
    for file_name, caption, draw in FIGURES + mission_figures(runs):
        try:
            draw(runs, out_dir / file_name)
        except MissingDataError as reason:
            skipped.append(f'{file_name} was not drawn: {reason}.')
        else:
            drawn.append((file_name, caption))
    return drawn, skipped


def _mm(values):
    return 'n/a' if values is None else ', '.join(f'{1000 * v:.2f}' for v in values)


def _number(value, digits):
    return 'n/a' if value is None else f'{value:.{digits}f}'


def _largest(values, digits):
    return 'n/a' if values is None else f'{max(values):.{digits}f}'


def _degrees(values):
    return 'n/a' if values is None else ', '.join(f'{v:.3f}' for v in values)


def _drift_mm(drift):
    return _number(None if drift is None else 1000 * drift, 1)


# The one comparison table's columns: (header, cell of a metrics.json dict).
COLUMNS = {
    'scenario': ('scenario', lambda m: str(m['scenario'])),
    'seed': ('seed', lambda m: str(m['seed'])),
    'wind_scale': ('wind scale', lambda m: str(m['wind_scale'])),
    'position': ('RMS pos x, y, z (mm)', lambda m: _mm(m['rms_position_error_m'])),
    'attitude': ('RMS att r, p, y (deg)', lambda m: _degrees(m['rms_attitude_error_deg'])),
    'drift': ('max drift (mm)', lambda m: _drift_mm(m['max_horizontal_drift_m'])),
    'hf': ('thrust HF RMS (N)', lambda m: _largest(m['thrust_hf_rms_n'], 4)),
    'hf_max': ('thrust HF RMS max (N)', lambda m: _largest(m['thrust_hf_rms_n'], 4)),
    'tv': ('thrust TV max (N/s)', lambda m: _largest(m['thrust_total_variation_n_per_s'], 1)),
    'eta': ('eta_hat max', lambda m: _number(m['eta_hat_max'], 3)),
    'saturated': ('saturated', lambda m: _number(m['saturated_fraction'], 3)),
}
# The report's columns (every bag), and the headline the demo prints and README shows.
REPORT_COLUMNS = ('scenario', 'seed', 'wind_scale', 'position', 'attitude', 'drift', 'hf_max',
                  'tv', 'eta', 'saturated')
HEADLINE_COLUMNS = ('position', 'attitude', 'drift', 'hf', 'eta', 'saturated')


def comparison_table(rows, columns=REPORT_COLUMNS, first='bag'):
    """Markdown table of metrics, one row per (label, metrics.json dict) in `rows`."""
    headers = [first] + [COLUMNS[name][0] for name in columns]
    lines = ['| ' + ' | '.join(headers) + ' |', '|---' * len(headers) + '|']
    for label, metrics in rows:
        cells = [label] + [COLUMNS[name][1](metrics) for name in columns]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def report_text(runs, metrics_list, drawn, skipped):
    """report.md: bags, comparison table, figures (relative links), skipped figures."""
    lines = ['# Flight analysis', '', '## Bags', '']
    lines += [f'- **{run.label}**: `{run.log.bag_dir}`' for run in runs]
    lines += ['', '## Comparison', '', comparison_table(
                  [(run.label, metrics) for run, metrics in zip(runs, metrics_list, strict=True)]),
              '',
              'Errors are odometry minus reference at equal stamps over the whole run; '
              'see doc/bags.md "metrics.json".', '', '## Figures', '']
    for file_name, caption in drawn:
        lines += [f'![{caption}]({file_name})', '', f'*{caption}.*', '']
    if skipped:
        lines += ['## Skipped figures', ''] + [f'- {sentence}' for sentence in skipped] + ['']
    return '\n'.join(lines)


def analyze(paths, out_dir, workers=1):
    """Read the bags and write metrics.json, the figures and report.md into out_dir.

    Returns (drawn file names, skip sentences); MsgsError or ControlError on bad input.
    """
    out_dir = Path(out_dir)
    logs = load_logs(paths, workers)
    runs = label_runs(logs)
    metrics_list = [finite_or_none(compute_metrics(log)) for log in logs]
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / 'metrics.json').write_text(json.dumps(metrics_list, indent=2, sort_keys=True)
                                          + '\n', encoding='utf-8')
    drawn, skipped = draw_figures(runs, out_dir)
    (out_dir / 'report.md').write_text(report_text(runs, metrics_list, drawn, skipped),
                                       encoding='utf-8')
    return [file_name for file_name, _ in drawn], skipped


def main(argv=None):
    parser = argparse.ArgumentParser(prog='vr_uav_analyze', description=__doc__.split('\n')[0])
    parser.add_argument('bags', nargs='+', metavar='BAG_DIR',
                        help='bag folder, or run folder holding bag/')
    parser.add_argument('--out', required=True, type=Path, help='output folder')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='processes reading bags in parallel (default: CPU count)')
    args = parser.parse_args(argv)
    try:
        drawn, skipped = analyze(args.bags, args.out, args.workers)
    except (MsgsError, ControlError) as error:
        print(f'vr_uav_analyze: {error}', file=sys.stderr)
        return 2
    for sentence in skipped:
        print(sentence)
    print(f'{args.out}/report.md, metrics.json and {len(drawn)} figures written')
    return 0


if __name__ == '__main__':
    sys.exit(main())
