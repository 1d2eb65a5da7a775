"""README's "Results (as measured)" table is what `make demo` prints: every row recomputed from
fresh runs of the demo's own scenarios (demo.RUNS; the offline runner and the batched engine
give the graph's trajectories) and formatted by the demo's own table code, compared cell by
cell at the printed precision (a change of one unit in the last digit fails)."""
from concurrent.futures import ProcessPoolExecutor
import json
from pathlib import Path

import pytest

from vr_uav_control import analyze, demo
from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.params_file import node_parameters
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
from vr_uav_sim.builders import timing

README = Path(__file__).resolve().parent.parent / 'README.md'
SECTION = '## Results (as measured)'


def readme_table(text, heading):
    """The first markdown table after `heading`: (header cells, {run: cells})."""
    lines = text.split(heading, 1)[1].splitlines()
    start = next(index for index, line in enumerate(lines) if line.startswith('|'))
    table = []
    for line in lines[start:]:
        if not line.startswith('|'):
            break
        table.append([cell.strip() for cell in line.strip().strip('|').split('|')])
    header, rows = table[0], table[2:]
    return header, {row[0]: row for row in rows}


def _timing(job):
    _, scenario, controller, vehicle, _ = job
    merged = resolve_parameters(run_arguments(scenario, '/unused', controller=controller,
                                              vehicle=vehicle))
    return repr(timing(node_parameters(merged, 'plant', DEFAULT_NAMESPACE)))


def _metrics(jobs):
    """[(run, metrics.json dict)] of runs sharing one timing: several through the batched
    engine (bit-for-bit the scalar loop, test_batch.py; metrics without a bag), one alone
    through the offline runner as `make demo --runner offline` runs it (bag + metrics)."""
    if len(jobs) == 1:
        return [demo.run_offline(jobs[0])]
    merged = [resolve_parameters(run_arguments(scenario, '/unused', controller=controller,
                                               vehicle=vehicle))
              for _, scenario, controller, vehicle, _ in jobs]
    batch = BatchLoop(merged, DEFAULT_NAMESPACE)
    metrics = batch_metrics(batch, batch.run(), DEFAULT_NAMESPACE)
    return [(job[0], json.loads(json.dumps(m))) for job, m in zip(jobs, metrics, strict=True)]


@pytest.fixture(scope='module')
def fresh(tmp_path_factory):
    """(header cells, {run: cells}) of the demo's table from fresh runs of demo.RUNS."""
    root = tmp_path_factory.mktemp('demo')
    jobs = [(name, scenario, controller, vehicle, root / name)
            for name, scenario, controller, vehicle in demo.RUNS]
    groups = {}
    for job in jobs:
        groups.setdefault(_timing(job), []).append(job)
    with ProcessPoolExecutor(max_workers=2) as pool:
        metrics = dict(pair for group in pool.map(_metrics, groups.values()) for pair in group)
    rows = [(name, metrics[name]) for name, *_ in jobs]
    table = analyze.comparison_table(rows, analyze.HEADLINE_COLUMNS, first='run')
    return readme_table(SECTION + '\n' + table, SECTION)


def test_the_readme_table_names_the_command_that_writes_it():
    section = README.read_text(encoding='utf-8').split(SECTION, 1)[1]
    assert 'make demo' in section.split('\n|', 1)[0]


def test_readme_results_rows_are_the_demo_runs_in_order(fresh):
    header, rows = readme_table(README.read_text(encoding='utf-8'), SECTION)
    fresh_header, fresh_rows = fresh
    assert header == fresh_header
    assert list(rows) == [name for name, *_ in demo.RUNS] == list(fresh_rows)


@pytest.mark.parametrize('run', [name for name, *_ in demo.RUNS])
def test_readme_results_row_equals_a_fresh_run(fresh, run):
    header, rows = readme_table(README.read_text(encoding='utf-8'), SECTION)
    fresh_header, fresh_rows = fresh
    assert run in rows, f'README Results has no row {run}'
    for column, written, measured in zip(header, rows[run], fresh_rows[run], strict=True):
        assert written == measured, (f'README Results, row {run}, column {column!r}: '
                                     f'{written!r}, a fresh run gives {measured!r}')
