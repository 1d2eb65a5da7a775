"""`vr_uav_compare`: gain sets on a held-out test set, Monte-Carlo statistics and a report.

    vr_uav_compare --out compare/c1 [--set LABEL=CONTROLLER[:GAINS.yaml] ...]
        [--test FILE.yaml] [--train FILE.yaml] [--seeds N] [--workers N | --scheduler ADDRESS]

Every gain set (default: each controller's base-config gains and its shipped tuned gains,
config/gains/<controller>_tuned.yaml; SMC's defaults are the paper's, smc_paper.yaml) flies
every run of the test set (default config/tuning/test.yaml: seeds and wind scales the
training set does not hold, the realistic scenario) to its end on the batched engine (no
early stop), on local processes or a Dask cluster (`vr_uav_control.campaign_executors`). A
test run that is also a training run (config/tuning/train.yaml or --train) is refused.

Writes OUT/plan.json and OUT/runs/<set>/<run>.json as batches return (the same command
resumes; a command with more gain sets on the same OUT keeps the others' runs), then
OUT/compare.json (every run, the statistics), OUT/compare.md (per test cell: mean and
95 % CI of the accuracy, smoothness, saturation and failsafe metrics per gain set, tuned vs
default, the best set per metric; also vr_uav_tune's objective J of each full run) and
OUT/compare_<metric>.png.
`failsafe_ticks` (ticks the supervisor flew hover-hold) comes from the engine's record: the
bag-based metrics.json has no such key.
"""
import argparse
from dataclasses import dataclass
import json
import math
from pathlib import Path
import signal
import sys

import numpy as np

from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.campaign import (
    INTERRUPTED_EXIT,
    MAX_BATCH,
    Progress,
    file_digest,
    write_atomic,
)
from vr_uav_control.campaign_executors import make_executor, source_fingerprint
from vr_uav_control.campaign_report import confidence_interval
from vr_uav_control.errors import ControlError
from vr_uav_control.tune_objective import run_objective
from vr_uav_control.tune_runs import check_runs, default_set_file, load_run_set
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.params_file import config_dir
from vr_uav_msgs_py.roster import CONTROLLER_KINDS
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
from vr_uav_sim.errors import SimError

PLAN_FILE = 'plan.json'
LOST_POSITION_ERROR_M = 1.0   # a run whose max position error exceeds this is "lost"


@dataclass(frozen=True)
class GainSet:
    """A controller with an optional gains file (None: the base config's gains)."""

    label: str
    controller: str
    gains_file: str | None = None


def default_sets():
    gains = config_dir() / 'gains'
    return [GainSet('arcfc_default', 'arcfc'),
            GainSet('arcfc_tuned', 'arcfc', str(gains / 'arcfc_tuned.yaml')),
            GainSet('cfc_default', 'cfc'),
            GainSet('cfc_tuned', 'cfc', str(gains / 'cfc_tuned.yaml')),
            GainSet('smc_paper', 'smc', str(gains / 'smc_paper.yaml')),
            GainSet('smc_tuned', 'smc', str(gains / 'smc_tuned.yaml'))]


def parse_set(text):
    """LABEL=CONTROLLER[:FILE] -> GainSet."""
    label, _, rest = text.partition('=')
    controller, _, path = rest.partition(':')
    if not label or controller not in CONTROLLER_KINDS:
        raise argparse.ArgumentTypeError(f'--set {text!r}: write LABEL=CONTROLLER[:FILE.yaml] '
                                         f'with CONTROLLER one of {", ".join(CONTROLLER_KINDS)}')
    return GainSet(label, controller, str(Path(path).resolve()) if path else None)


def metric_table():
    """(key, column title, digits, per-run value from a result)."""
    return (
        ('position_mm', 'RMS pos norm (mm)', 2,
         lambda r: 1000 * float(np.linalg.norm(r['rms_position_error_m']))),
        ('attitude_deg', 'RMS att norm (deg)', 3,
         lambda r: float(np.linalg.norm(r['rms_attitude_error_deg']))),
        ('thrust_hf_n', 'thrust HF RMS (N)', 4, lambda r: float(np.mean(r['thrust_hf_rms_n']))),
        ('thrust_tv_nps', 'thrust TV (N/s)', 1,
         lambda r: float(np.mean(r['thrust_total_variation_n_per_s']))),
        ('saturated', 'saturated fraction', 4, lambda r: float(r['saturated_fraction'])),
        ('failsafe_ticks', 'failsafe ticks', 1, lambda r: float(r['failsafe_ticks'])),
        ('objective', 'tuning objective J', 3, held_out_objective),
    )


def held_out_objective(result):
    """vr_uav_tune's J of one full run (no early stop) from its results."""
    ticks = round(result['duration_s'] * result['control_rate_hz'])
    if result['rms_position_error_m'] is None or None in result['rms_position_error_m']:
        return math.inf
    return run_objective({
        'position_m': float(np.linalg.norm(result['rms_position_error_m'])),
        'attitude_deg': float(np.linalg.norm(result['rms_attitude_error_deg'])),
        'thrust_hf_n': float(np.mean(result['thrust_hf_rms_n'])),
        'saturated_fraction': result['saturated_fraction'],
        'failsafe_fraction': result['failsafe_ticks'] / ticks, 'stopped_tick': None})


def compare_batch(task):
    """Worker: (client fingerprint, merged parameters of each run) through the batched
    engine, every run to its end; returns each run's metrics plus its failsafe ticks."""
    fingerprint, merged_runs = task
    if source_fingerprint() != fingerprint:
        raise ControlError(f'this worker runs {source_fingerprint()}, the client '
                           f'{fingerprint}; install the same vr_uav on every worker')
    batch = BatchLoop(merged_runs, DEFAULT_NAMESPACE)
    records = batch.run()
    results = batch_metrics(batch, records, DEFAULT_NAMESPACE)
    for result, record in zip(results, records, strict=True):
        result['failsafe_ticks'] = int(np.sum(record.failsafe))
    return results


def _digest(path):
    return None if path is None else file_digest(path, 'gains file')


def plan(options, sets, runs, train):
    """[(set, run)] of the comparison; ControlError on an overlap with training or a changed
    plan. Writes OUT/plan.json."""
    training = {run.key(): run.name for run in train}
    for run in runs:
        if run.key() in training:
            raise ControlError(f'test run {run.name} is also a training run; the held-out '
                               'test set must be disjoint from the training set')
    document = {'sets': [{'label': s.label, 'controller': s.controller,
                          'gains_file': s.gains_file, 'sha256': _digest(s.gains_file)}
                         for s in sets],
                'runs': [run.name for run in runs]}
    path = options.out / PLAN_FILE
    if path.exists():
        previous = json.loads(path.read_text(encoding='utf-8'))
        before = {entry['label']: entry for entry in previous['sets']}
        changed = [entry['label'] for entry in document['sets']
                   if entry['label'] in before and before[entry['label']] != entry]
        if previous['runs'] != document['runs'] or changed:
            what = f'gain set {changed[0]}' if changed else 'the test runs'
            raise ControlError(f'{options.out} holds a comparison with another plan ({what} '
                               'differs); rerun its command to resume it, add gain sets, or '
                               'choose another --out')
        # A comparison may grow by gain sets: the finished runs of the others are kept.
        labels = {entry['label'] for entry in document['sets']}
        document['sets'] += [entry for entry in previous['sets'] if entry['label'] not in labels]
        write_atomic(path, json.dumps(document, indent=2, sort_keys=True) + '\n')
    elif options.out.exists() and any(options.out.iterdir()):
        raise ControlError(f'{options.out} exists and holds no comparison plan ({PLAN_FILE}); '
                           'choose another --out')
    else:
        options.out.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps(document, indent=2, sort_keys=True) + '\n')
    return [(s, run) for s in sets for run in runs]


def result_path(options, gain_set, run):
    return options.out / 'runs' / gain_set.label / f'{run.name}.json'


def execute(options, jobs):
    """{(set label, run name): result}: finished ones from disk, the rest run."""
    results = {}
    for gain_set, run in jobs:
        path = result_path(options, gain_set, run)
        if path.is_file():
            results[(gain_set.label, run.name)] = json.loads(path.read_text(encoding='utf-8'))
    missing = [(s, r) for s, r in jobs if (s.label, r.name) not in results]
    progress = Progress(len(jobs), done=len(results))
    if not missing:
        return results
    # Runs of one test run (one wind field) together, then by gain set: shared inputs.
    missing.sort(key=lambda job: (job[1].name, job[0].label))
    executor = make_executor(options)
    fingerprint = source_fingerprint()
    from vr_uav_control import compare  # by its importable name (Dask pickles by reference)
    pending = {}
    try:
        executor.check(fingerprint)
        size = options.batch or max(1, min(MAX_BATCH, math.ceil(len(missing)
                                                                / executor.slots())))
        for start in range(0, len(missing), size):
            chunk = missing[start:start + size]
            merged = [run.merged(s.controller, params_files=[s.gains_file] if s.gains_file
                                 else []) for s, run in chunk]
            pending[executor.submit((fingerprint, merged), compare.compare_batch)] = chunk
        for future in executor.as_completed(list(pending)):
            chunk = pending.pop(future)
            error = future.exception()
            if error is not None:
                if isinstance(error, ValueError):
                    raise ControlError(f'run {chunk[0][1].name}: {error}') from error
                raise error
            for (gain_set, run), result in zip(chunk, future.result(), strict=True):
                result['gain_set'] = gain_set.label
                result['run'] = run.name
                write_atomic(result_path(options, gain_set, run),
                              json.dumps(result, indent=1, sort_keys=True) + '\n')
                results[(gain_set.label, run.name)] = result
                progress.advance()
    except BaseException:
        executor.stop(pending)
        raise
    finally:
        executor.close()
    return results


def statistics(sets, runs, results):
    """{cell: {set label: {metric: {'mean', 'low', 'high', 'values'}, 'runs', 'lost'}}}."""
    cells = {}
    for run in runs:
        cells.setdefault(run.cell, []).append(run)
    table = {}
    for cell, cell_runs in cells.items():
        table[cell] = {}
        for gain_set in sets:
            rows = [results[(gain_set.label, run.name)] for run in cell_runs]
            entry = {'runs': len(rows),
                     'lost': sum(_lost(row) for row in rows),
                     'failsafe_runs': sum(row['failsafe_ticks'] > 0 for row in rows)}
            for key, _, _, value in metric_table():
                values = np.array([_finite(value(row)) for row in rows])
                low, high = confidence_interval(values)
                entry[key] = {'mean': float(np.mean(values)), 'low': low, 'high': high}
            table[cell][gain_set.label] = entry
    return table


def _finite(value):
    return value if value is not None and math.isfinite(value) else math.inf


def _lost(row):
    worst = row.get('max_position_error_m') or [math.inf]
    return not all(v is not None and v <= LOST_POSITION_ERROR_M for v in worst)


def _cell_text(stat, digits):
    if math.isfinite(stat['low']):
        return f'{stat["mean"]:.{digits}f} [{stat["low"]:.{digits}f}, {stat["high"]:.{digits}f}]'
    return f'{stat["mean"]:.{digits}f}'


def verdict(a, b):
    """'a' / 'b' if its mean is lower and the 95 % CIs do not overlap, else 'tie'."""
    if a['high'] < b['low']:
        return 'a'
    if b['high'] < a['low']:
        return 'b'
    return 'tie'


def report(sets, table):
    """compare.md lines."""
    metrics = metric_table()
    lines = ['# Held-out comparison', '',
             'Mean [95 % CI of the mean, Student t] over the seeds of each cell. Norms: '
             'sqrt(sum of the squared per-axis RMS errors). Thrust HF RMS and total variation: '
             'means of the four rotors. lost: runs whose max position error exceeds '
             f'{LOST_POSITION_ERROR_M:g} m. failsafe ticks: hover-hold ticks of the supervisor '
             '(engine record).', '']
    for cell, per_set in table.items():
        lines += [f'## {cell}', '',
                  '| gain set | runs | lost | ' + ' | '.join(m[1] for m in metrics) + ' |',
                  '|---' * (3 + len(metrics)) + '|']
        for gain_set in sets:
            entry = per_set[gain_set.label]
            lines.append(f'| {gain_set.label} | {entry["runs"]} | {entry["lost"]} | ' + ' | '.join(
                _cell_text(entry[key], digits) for key, _, digits, _ in metrics) + ' |')
        lines.append('')
    lines += ['## Tuned vs default', '',
              'Per controller and cell: the set with the lower mean where the 95 % CIs do not '
              'overlap, else "tie".', '',
              '| controller | cell | ' + ' | '.join(m[1] for m in metrics) + ' |',
              '|---' * (2 + len(metrics)) + '|']
    for controller in CONTROLLER_KINDS:
        default = next((s for s in sets if s.controller == controller and 'tuned' not in
                        s.label), None)
        tuned = next((s for s in sets if s.controller == controller and 'tuned' in s.label),
                     None)
        if default is None or tuned is None:
            continue
        for cell, per_set in table.items():
            words = []
            for key, _, _, _ in metrics:
                side = verdict(per_set[tuned.label][key], per_set[default.label][key])
                words.append({'a': 'tuned', 'b': 'default', 'tie': 'tie'}[side])
            lines.append(f'| {controller} | {cell} | ' + ' | '.join(words) + ' |')
    lines += ['', '## Best gain set per cell and metric', '',
              'The lowest mean; "(CI apart)" when its 95 % CI does not overlap the runner-up\'s.',
              '', '| cell | ' + ' | '.join(m[1] for m in metrics) + ' |',
              '|---' * (1 + len(metrics)) + '|']
    for cell, per_set in table.items():
        words = []
        for key, _, _, _ in metrics:
            ranked = sorted(per_set, key=lambda label: per_set[label][key]['mean'])
            if len(ranked) == 1:
                words.append(f'{ranked[0]} (the only set)')
                continue
            first, second = per_set[ranked[0]][key], per_set[ranked[1]][key]
            if first['mean'] == second['mean']:
                words.append('tie')
                continue
            apart = ' (CI apart)' if verdict(first, second) == 'a' else ''
            words.append(f'{ranked[0]}{apart}')
        lines.append(f'| {cell} | ' + ' | '.join(words) + ' |')
    lines.append('')
    for key, title, _, _ in metrics:
        lines += [f'![{title}](compare_{key}.png)', '']
    return lines


def bar_figure(sets, table, key, title, path):
    """Grouped bars: cells on x, one bar per gain set, mean with its 95 % CI (log y)."""
    from matplotlib.figure import Figure
    cells = list(table)
    figure = Figure(figsize=(max(8, 1.6 * len(cells)), 4.8), dpi=100)
    ax = figure.add_subplot(1, 1, 1)
    width = 0.8 / len(sets)
    for index, gain_set in enumerate(sets):
        stats = [table[cell][gain_set.label][key] for cell in cells]
        mean = np.array([s['mean'] for s in stats])
        low = np.array([s['low'] if math.isfinite(s['low']) else s['mean'] for s in stats])
        high = np.array([s['high'] if math.isfinite(s['high']) else s['mean'] for s in stats])
        positions = np.arange(len(cells)) + (index - (len(sets) - 1) / 2) * width
        shown = np.where(np.isfinite(mean), mean, np.nan)
        ax.bar(positions, shown, width, label=gain_set.label,
               yerr=np.vstack((np.maximum(shown - low, 0), np.maximum(high - shown, 0))),
               capsize=2)
    ax.set_xticks(np.arange(len(cells)), cells, rotation=15, fontsize=8)
    if any(table[c][s.label][key]['mean'] > 0 for c in cells for s in sets):
        ax.set_yscale('log')
    ax.set_ylabel(f'{title} (log scale)')
    ax.set_title(f'held-out test set: {title}, mean and 95 % CI')
    ax.grid(True, which='both', axis='y', linewidth=0.3)
    ax.legend(fontsize=7, ncol=3)
    figure.tight_layout()
    figure.savefig(path, format='png')


def write_outputs(options, sets, runs, results):
    table = statistics(sets, runs, results)
    document = {'sets': [s.__dict__ for s in sets], 'statistics': table,
                'runs': [results[(s.label, r.name)] for s in sets for r in runs]}
    (options.out / 'compare.json').write_text(json.dumps(document, indent=1, sort_keys=True)
                                              + '\n', encoding='utf-8')
    (options.out / 'compare.md').write_text('\n'.join(report(sets, table)), encoding='utf-8')
    for key, title, _, _ in metric_table():
        bar_figure(sets, table, key, title, options.out / f'compare_{key}.png')
    return table


def parse_arguments(argv):
    parser = argparse.ArgumentParser(prog='vr_uav_compare', description=__doc__.split('\n')[0])
    parser.add_argument('--out', type=Path, required=True)
    parser.add_argument('--set', dest='sets', action='append', type=parse_set,
                        metavar='LABEL=CONTROLLER[:FILE.yaml]',
                        help='a gain set (repeatable; default: the six shipped sets)')
    parser.add_argument('--test', type=Path, help='test run set (default config/tuning/test.yaml)')
    parser.add_argument('--train', type=Path,
                        help='training run set it must not overlap (default '
                             'config/tuning/train.yaml)')
    parser.add_argument('--seeds', type=int, metavar='N',
                        help='seeds per cell (replaces the counts of the test file)')
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--scheduler', metavar='ADDRESS')
    parser.add_argument('--batch', type=int, metavar='N')
    options = parser.parse_args(argv)
    if options.workers < 1 or (options.seeds is not None and options.seeds < 1):
        parser.error('--workers and --seeds must be >= 1')
    return options


def main(argv=None):
    options = parse_arguments(argv)
    signal.signal(signal.SIGINT, signal.default_int_handler)   # also as a background job
    jobs = []
    try:
        sets = options.sets or default_sets()
        if len({s.label for s in sets}) != len(sets):
            raise ControlError('--set labels must be distinct')
        runs = load_run_set(options.test or default_set_file('test'), options.seeds)
        train = load_run_set(options.train or default_set_file('train'))
        for gain_set in sets:
            check_runs(runs, gain_set.controller,
                       [gain_set.gains_file] if gain_set.gains_file else [])
        jobs = plan(options, sets, runs, train)
        results = execute(options, jobs)
        write_outputs(options, sets, runs, results)
    except (ControlError, SimError, MsgsError) as error:
        print(f'vr_uav_compare: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        done = sum(result_path(options, s, r).is_file() for s, r in jobs)
        print(f'\nvr_uav_compare: interrupted; {done} of {len(jobs)} runs are on disk in '
              f'{options.out}, the same command resumes it', file=sys.stderr)
        return INTERRUPTED_EXIT
    print(f'{options.out}/compare.md, compare.json and figures written ({len(jobs)} runs)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
