"""vr_uav_tune and the engine's early stop: the objective ranks a diverging and a saturated
run below a good one; a stopped lane's record up to its stop is the full run's and the other
lanes are untouched; a tiny tuning is deterministic for its seed and resumes to the same
result; gains.yaml loads through --params-file (offline runner and a real node)."""
import copy
import json

import numpy as np
import pytest
import yaml

from vr_uav_control import compare, tune, tune_objective
from vr_uav_control.batch import BatchLoop
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.parameters import GAINS
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

DURATION_S = 5.0


def _merged(scenario='paper_6_3', extra=None, **options):
    merged = resolve_parameters(run_arguments(scenario, '/unused', **options))
    merged.setdefault('/**', {})['duration_s'] = DURATION_S
    for section, values in (extra or {}).items():
        merged.setdefault(section, {}).update(values)
    return merged


# good: ARCFC at wind 1; diverging: SMC at wind 4 (its switching gain is far below the
# wind); saturated: ARCFC with a thrust ceiling 1.03 x hover (16.5 N per rotor).
RUNS = {'good': _merged(controller='arcfc'),
        'diverging': _merged(controller='smc', wind_scale=4.0),
        'saturated': _merged(controller='arcfc', extra={'/**': {'actuators.thrust_max_n': 17.0}})}


@pytest.fixture(scope='module')
def full():
    batch = BatchLoop([copy.deepcopy(m) for m in RUNS.values()], DEFAULT_NAMESPACE)
    return batch, dict(zip(RUNS, batch.run(), strict=True))


@pytest.fixture(scope='module')
def stopped():
    batch = BatchLoop([copy.deepcopy(m) for m in RUNS.values()], DEFAULT_NAMESPACE)
    ticks = batch.timing.tick_count
    records = batch.run(**tune_objective.stop_options(ticks))
    return batch, dict(zip(RUNS, records, strict=True))


def _terms(batch, records):
    return {name: tune_objective.run_terms(batch.loops[lane], records[name],
                                           batch.reference_rows[:, :, lane])
            for lane, name in enumerate(RUNS)}


def test_the_runs_are_what_they_claim(full):
    batch, records = full
    terms = _terms(batch, records)
    assert terms['good']['position_m'] < 0.02 and terms['good']['saturated_fraction'] == 0.0
    assert terms['diverging']['position_m'] > 1.0        # lost without the early stop
    assert terms['saturated']['saturated_fraction'] > 0.5
    assert all(t['stopped_tick'] is None for t in terms.values())


def test_the_objective_ranks_diverged_and_saturated_runs_above_a_good_one(full, stopped):
    for batch, records in (full, stopped):
        terms = _terms(batch, records)
        good = tune_objective.run_objective(terms['good'])
        assert good < 5.0
        assert tune_objective.run_objective(terms['diverging']) > 10 * good
        assert tune_objective.run_objective(terms['saturated']) > 5 * good


def test_a_stopped_lane_equals_the_full_run_up_to_its_stop(full, stopped):
    ticks = full[0].timing.tick_count
    for name in RUNS:
        whole, cut = full[1][name], stopped[1][name]
        stop = cut.stopped_tick if cut.stopped_tick is not None else ticks
        for field in ('position_m', 'quaternion_wxyz', 'thrust_n', 'eta_hat', 'unallocated',
                      'failsafe'):
            assert np.array_equal(getattr(cut, field)[:stop], getattr(whole, field)[:stop])
        if cut.stopped_tick is not None:
            assert np.isnan(cut.position_m[stop:]).all()
    assert stopped[1]['good'].stopped_tick is None
    # the diverging run leaves the 1 m bound, the saturated one reaches
    # STOP_SATURATED_FRACTION of its ticks
    diverging = stopped[1]['diverging']
    assert diverging.stopped_tick is not None
    error = np.linalg.norm(diverging.position_m[diverging.stopped_tick - 1]
                           - full[0].reference_rows[diverging.stopped_tick - 1, 0:3, 1])
    assert error <= tune_objective.STOP_POSITION_ERROR_M
    saturated = stopped[1]['saturated']
    assert saturated.stopped_tick is not None
    assert np.sum(np.abs(saturated.unallocated[:saturated.stopped_tick]).max(axis=1)
                  > 1e-6) == int(tune_objective.STOP_SATURATED_FRACTION * ticks)


def test_the_search_stays_inside_the_declared_ranges():
    specs = {spec.name: spec for spec in GAINS}
    for knobs in tune.SEARCH.values():
        for knob in knobs:
            low, high = knob.bounds()
            spec = specs[f'gains.{knob.parameter}']
            assert spec.low < 10 ** low < 10 ** high <= spec.high
            assert high - low == tune.LOG_DECADES


@pytest.fixture(scope='module')
def tiny_set(tmp_path_factory):
    folder = tmp_path_factory.mktemp('tiny')
    (folder / 'short.yaml').write_text('/**:\n  ros__parameters:\n    duration_s: 1.0\n',
                                       encoding='utf-8')
    (folder / 'train.yaml').write_text(yaml.safe_dump({'runs': [
        {'scenario': 'paper_6_3', 'wind_scales': [1.0], 'seeds': [0],
         'params_files': ['short.yaml']}]}), encoding='utf-8')
    return folder / 'train.yaml'


def _tune(out, train, seed=0, budget=10):
    argv = ['--controller', 'cfc', '--budget', str(budget), '--out', str(out), '--train',
            str(train), '--seed', str(seed), '--workers', '1']
    assert tune.main(argv) == 0
    document = json.loads((out / 'tuning.json').read_text(encoding='utf-8'))
    gains = (out / 'gains.yaml').read_text(encoding='utf-8')
    return document, gains


def _without_command(document, gains):
    document = {k: v for k, v in document.items() if k != 'command'}
    return document, [line for line in gains.splitlines() if 'vr_uav_tune --' not in line]


@pytest.fixture(scope='module')
def tiny(tmp_path_factory, tiny_set):
    out = tmp_path_factory.mktemp('tune') / 'a'
    return out, *_tune(out, tiny_set)


def test_a_tiny_tuning_is_deterministic_for_its_seed(tiny, tiny_set, tmp_path):
    _, document, gains = tiny
    assert document['population'] == 5 and document['evaluations_run'] == 10
    assert document['default']['gains']['gains.nu'] == 5.0   # the base config starts it
    again = _tune(tmp_path / 'b', tiny_set)
    assert _without_command(*again) == _without_command(document, gains)
    other = _tune(tmp_path / 'c', tiny_set, seed=1)[0]
    assert [e['x_log10'] for e in other['evaluations'][1:]] != [
        e['x_log10'] for e in document['evaluations'][1:]]
    best = min(document['evaluations'], key=lambda e: e['objective'])
    assert document['best']['objective'] == best['objective']
    assert best['objective'] <= document['default']['objective']
    assert (tiny[0] / 'convergence.png').stat().st_size > 10_000


def test_an_interrupted_tuning_resumes_to_the_same_result(tiny, tiny_set, tmp_path):
    out, document, gains = tiny
    resumed = tmp_path / 'resumed'
    resumed.mkdir()
    (resumed / 'plan.json').write_text((out / 'plan.json').read_text(encoding='utf-8'),
                                       encoding='utf-8')
    lines = (out / tune.CACHE_FILE).read_text(encoding='utf-8').splitlines()
    # a killed tuning: 6 of 10 evaluations on disk and half a line
    (resumed / tune.CACHE_FILE).write_text('\n'.join(lines[:6]) + '\n' + lines[6][:40],
                                           encoding='utf-8')
    again = _tune(resumed, tiny_set)
    assert _without_command(*again) == _without_command(document, gains)
    assert tune.main(['--controller', 'cfc', '--budget', '20', '--out', str(resumed),
                      '--train', str(tiny_set)]) == 2   # another plan is refused


def test_gains_yaml_loads_in_the_offline_runner(tiny):
    out, document, _ = tiny
    merged = resolve_parameters(run_arguments('paper_6_3', '/unused', controller='cfc',
                                              params_files=[out / 'gains.yaml']))
    gains = LockstepLoop(merged, DEFAULT_NAMESPACE).controller.controller.gains
    best = document['best']['gains']
    assert gains.nu == best['gains.nu'] != 5.0
    assert list(gains.K) == best['gains.K']
    assert list(gains.P) == best['gains.P']


def test_gains_yaml_loads_in_a_real_node(tiny, context, child_env):
    from test_command_line_params import FILES, NAMESPACE, run_and_read
    out, document, _ = tiny
    best = document['best']['gains']
    files = [word for path in [*FILES, out / 'gains.yaml'] for word in ('--params-file',
                                                                         str(path))]
    values = run_and_read(context, child_env, 'arcfc_node', f'{NAMESPACE}/controller',
                          [*files, '-r', f'__ns:={NAMESPACE}'], list(best))
    assert values == best


def test_compare_refuses_a_test_run_of_the_training_set(tiny_set, tmp_path, capsys):
    argv = ['--out', str(tmp_path / 'c'), '--test', str(tiny_set), '--train', str(tiny_set),
            '--set', 'a=cfc']
    assert compare.main(argv) == 2
    assert 'is also a training run' in capsys.readouterr().err


def test_compare_reports_a_single_gain_set_as_the_best_of_its_cells():
    stat = {'mean': 2.0, 'low': 1.0, 'high': 3.0}
    table = {'cell_a': {'only': {'runs': 3, 'lost': 0, **{key: stat for key, *_ in
                                                           compare.metric_table()}}}}
    lines = compare.report([compare.GainSet('only', 'cfc')], table)
    best = lines[lines.index('## Best gain set per cell and metric') + 6]
    assert best == '| cell_a | ' + ' | '.join(['only (the only set)'] * 7) + ' |'


def test_compare_reports_the_statistics_of_its_runs(tiny, tmp_path):
    out, _, _ = tiny
    folder = tmp_path / 'sets'
    folder.mkdir()
    # 2 s: the wind (and with it the seed) acts from 1 s on
    (folder / 'short.yaml').write_text('/**:\n  ros__parameters:\n    duration_s: 2.0\n',
                                       encoding='utf-8')
    (folder / 'test.yaml').write_text(yaml.safe_dump({'runs': [
        {'scenario': 'paper_6_3', 'wind_scales': [1.5], 'seeds': {'first': 100, 'count': 9},
         'params_files': ['short.yaml']}]}), encoding='utf-8')
    report = tmp_path / 'report'
    argv = ['--out', str(report), '--test', str(folder / 'test.yaml'), '--seeds', '3',
            '--set', 'cfc_default=cfc', '--set', f'cfc_tuned=cfc:{out / "gains.yaml"}',
            '--workers', '1']
    assert compare.main(argv) == 0
    document = json.loads((report / 'compare.json').read_text(encoding='utf-8'))
    assert len(document['runs']) == 6   # --seeds 3 replaced the file's 9
    cell = 'paper_6_3_short_w1.5'
    for label in ('cfc_default', 'cfc_tuned'):
        runs = [json.loads(path.read_text(encoding='utf-8'))
                for path in sorted((report / 'runs' / label).glob('*.json'))]
        assert [r['seed'] for r in runs] == [100, 101, 102]
        position = [1000 * np.linalg.norm(r['rms_position_error_m']) for r in runs]
        stats = document['statistics'][cell][label]['position_mm']
        assert stats['mean'] == pytest.approx(np.mean(position), rel=1e-12)
        assert stats['low'] < stats['mean'] < stats['high']
        assert all(r['failsafe_ticks'] == 0 for r in runs)
    default, tuned = (document['statistics'][cell][k]['position_mm']['mean']
                      for k in ('cfc_default', 'cfc_tuned'))
    assert default != tuned    # the tuned file was flown
    text = (report / 'compare.md').read_text(encoding='utf-8')
    assert f'## {cell}' in text and f'{default:.2f} [' in text
    assert (report / 'compare_position_mm.png').stat().st_size > 10_000
    stamps = {p: p.stat().st_mtime_ns for p in (report / 'runs').rglob('*.json')}
    assert compare.main(argv) == 0    # resumed: nothing rerun
    assert stamps == {p: p.stat().st_mtime_ns for p in (report / 'runs').rglob('*.json')}
    # more gain sets on the same OUT: the finished ones are kept, the new one runs
    assert compare.main([*argv, '--set', 'smc=smc']) == 0
    assert stamps == {p: p.stat().st_mtime_ns for p in (report / 'runs').rglob('*.json')
                      if 'smc' not in p.parts}
    document = json.loads((report / 'compare.json').read_text(encoding='utf-8'))
    assert set(document['statistics'][cell]) == {'cfc_default', 'cfc_tuned', 'smc'}
