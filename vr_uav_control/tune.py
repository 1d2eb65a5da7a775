"""`vr_uav_tune`: search a controller's gains over a training set of runs.

    vr_uav_tune --controller arcfc --budget 200 --out tuning/arcfc [--train FILE.yaml]
        [--seed S] [--workers N | --scheduler ADDRESS]

The optimizer is scipy's differential evolution (`vectorized=True`, `updating='deferred'`):
each generation's candidates are evaluated together, every candidate on every training run
(a run set, `vr_uav_control.tune_runs`), as lanes of the batched engine in batches over local
worker processes or a Dask cluster (`vr_uav_control.campaign_executors`). The knobs of each
controller (`SEARCH`) are searched log-scaled over [high / 1e4, high] of their parameter's
declared range (vr_uav_msgs_py.parameters.GAINS); the first member of the initial population
is the base config's gains (so the result is never worse than them on the training set), the
others a Latin hypercube. --budget is the number of candidate evaluations (population x
generations <= budget). The objective is the mean over the training runs of each run's J
(`vr_uav_control.tune_objective`; doc/campaigns.md "Tuning").

Writes OUT/plan.json, OUT/evaluations.jsonl (one line per candidate and training run, as
batches return: the same command on the same --out resumes an interrupted tuning, replaying
the search from the cache), then OUT/gains.yaml (a ros__parameters file for --params-file,
vr_uav_bringup and ros2 run), OUT/tuning.json (every evaluation, the best, the objective's
terms) and OUT/convergence.png.
"""
import argparse
import copy
from dataclasses import dataclass
import json
import math
from pathlib import Path
import shlex
import signal
import sys

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from vr_uav_control.batch import BatchLoop
from vr_uav_control.campaign import INTERRUPTED_EXIT, Progress, claim_out
from vr_uav_control.campaign_executors import make_executor, source_fingerprint
from vr_uav_control.errors import ControlError
from vr_uav_control.tune_objective import (
    DEFINITION,
    STOP_POSITION_ERROR_M,
    STOP_SATURATED_FRACTION,
    WEIGHTS,
    evaluate_batch,
    run_objective,
    stop_options,
)
from vr_uav_control.tune_runs import (
    CONTROLLER_SECTION,
    check_runs,
    default_set_file,
    load_run_set,
)
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.parameters import GAINS
from vr_uav_msgs_py.roster import CONTROLLER_KINDS
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
from vr_uav_sim.errors import SimError

LOG_DECADES = 4.0               # a knob is searched over [high / 10^4, high]
MAX_BATCH = 256                 # lanes per batch at most
PLAN_FILE = 'plan.json'
CACHE_FILE = 'evaluations.jsonl'


@dataclass(frozen=True)
class Knob:
    """One searched number: parameter `gains.<parameter>`, the array entries it sets (None:
    a scalar gain)."""

    name: str
    parameter: str
    entries: tuple | None = None

    @property
    def spec(self):
        return next(spec for spec in GAINS if spec.name == f'gains.{self.parameter}')

    def bounds(self):
        """(low, high) of log10 of the value: [high / 10^LOG_DECADES, high]."""
        high = self.spec.high
        return math.log10(high) - LOG_DECADES, math.log10(high)


POSITION, ATTITUDE = (0, 1, 2), (3, 4, 5)
SEARCH = {
    'arcfc': (Knob('K_position', 'K', POSITION), Knob('K_attitude', 'K', ATTITUDE),
              Knob('nu', 'nu'), Knob('P_attitude', 'P', ATTITUDE), Knob('sigma1', 'sigma1'),
              Knob('sigma2', 'sigma2'), Knob('xi', 'xi')),
    'cfc': (Knob('K_position', 'K', POSITION), Knob('K_attitude', 'K', ATTITUDE),
            Knob('nu', 'nu'), Knob('P_attitude', 'P', ATTITUDE)),
    'smc': (Knob('gamma_position', 'smc_gamma', POSITION),
            Knob('gamma_attitude', 'smc_gamma', ATTITUDE),
            Knob('xi_position', 'smc_xi', POSITION), Knob('xi_attitude', 'smc_xi', ATTITUDE),
            Knob('phi_position', 'smc_phi', POSITION),
            Knob('phi_attitude', 'smc_phi', ATTITUDE)),
}


# --- candidates ----------------------------------------------------------------------------

def base_gains(controller, run):
    """{'gains.X': value} of the base config (+ the run's files) for `controller`."""
    section = run.merged(controller)[CONTROLLER_SECTION]
    return {spec.name: section[spec.name] for spec in GAINS if spec.name in section}


def candidate_overrides(knobs, x, base):
    """{'gains.X': value} of candidate x (log10 of each knob) over the base gains."""
    overrides = {}
    for knob, exponent in zip(knobs, x, strict=True):
        name = f'gains.{knob.parameter}'
        value = float(f'{10.0 ** float(exponent):.12g}')   # 12 digits: log10(5) -> 5.0
        if knob.entries is None:
            overrides[name] = value
        else:
            entries = list(overrides.get(name, base[name]))
            for entry in knob.entries:
                entries[entry] = value
            overrides[name] = entries
    return overrides


def default_point(knobs, base):
    """log10 of the base gains per knob (first entry), clipped into the bounds."""
    point = []
    for knob in knobs:
        value = base[f'gains.{knob.parameter}']
        value = value if knob.entries is None else value[knob.entries[0]]
        low, high = knob.bounds()
        point.append(min(max(math.log10(value), low), high))
    return np.array(point)


def population_size(budget, dimensions):
    """Candidates per generation: 10 per dimension, at most budget / 10 (so that a budget
    buys about ten generations), at least 5."""
    return max(5, min(10 * dimensions, budget // 10))


def initial_population(knobs, size, start, seed):
    """(size, d): row 0 the start point, the others a Latin hypercube of the bounds."""
    bounds = np.array([knob.bounds() for knob in knobs])
    sample = qmc.LatinHypercube(d=len(knobs), seed=np.random.default_rng(seed)).random(size)
    population = bounds[:, 0] + sample * (bounds[:, 1] - bounds[:, 0])
    population[0] = start
    return population


def candidate_key(overrides):
    return json.dumps(overrides, sort_keys=True)


# --- the search ----------------------------------------------------------------------------

class Tuner:
    """The objective DE calls (vectorized), its cache on disk and its record."""

    def __init__(self, options, runs, knobs, base):
        self.options = options
        self.runs = runs
        self.knobs = knobs
        self.base = base
        self.cache = load_cache(options.out / CACHE_FILE)
        self.evaluations = []
        self.executor = None
        self.fingerprint = source_fingerprint()
        self.progress = None
        self.stop = None
        self._merged = {}   # run name -> its merged parameters (read once)

    def merged(self, run, overrides):
        if run.name not in self._merged:
            self._merged[run.name] = run.merged(self.options.controller)
        merged = copy.deepcopy(self._merged[run.name])
        merged.setdefault(CONTROLLER_SECTION, {}).update(overrides)
        return merged

    def __call__(self, population):
        """population (d, S) -> J (S,); every candidate on every training run."""
        candidates = [candidate_overrides(self.knobs, x, self.base) for x in population.T]
        keys = [candidate_key(c) for c in candidates]
        missing = [(key, candidate, run) for run in self.runs
                   for key, candidate in zip(keys, candidates, strict=True)
                   if (key, run.name) not in self.cache]
        missing = list({(key, run.name): (key, c, run) for key, c, run in missing}.values())
        if missing:
            self._evaluate(missing)
        values = []
        generation = 0 if not self.evaluations else self.evaluations[-1]['generation'] + 1
        for x, key, candidate in zip(population.T, keys, candidates, strict=True):
            per_run = {run.name: self.cache[(key, run.name)] for run in self.runs}
            value = float(np.mean([run_objective(t) for t in per_run.values()]))
            means = {term: float(np.mean([t[term] for t in per_run.values()]))
                     for term in ('position_m', 'attitude_deg', 'thrust_hf_n',
                                  'saturated_fraction', 'failsafe_fraction',
                                  'diverged_fraction')}
            means['stopped_runs'] = sum(t['stopped_tick'] is not None
                                        for t in per_run.values())
            self.evaluations.append({'index': len(self.evaluations), 'generation': generation,
                                     'x_log10': [float(v) for v in x], 'gains': candidate,
                                     'objective': value, 'terms': means, 'runs': per_run})
            values.append(value)
        return np.array(values)

    def _evaluate(self, missing):
        if self.executor is None:
            self.executor = make_executor(self.options)
            self.executor.check(self.fingerprint)
        if self.stop is None:
            ticks = BatchLoop([self.runs[0].merged(self.options.controller)],
                              DEFAULT_NAMESPACE).timing.tick_count
            self.stop = stop_options(ticks)
        size = max(1, min(MAX_BATCH, math.ceil(len(missing) / self.executor.slots())))
        pending = {}
        try:
            for start in range(0, len(missing), size):
                chunk = missing[start:start + size]
                merged = [self.merged(run, candidate) for _, candidate, run in chunk]
                task = (self.fingerprint, merged, self.stop)
                # evaluate_batch is tune_objective's (importable: Dask pickles it by reference)
                pending[self.executor.submit(task, evaluate_batch)] = chunk
            for future in self.executor.as_completed(list(pending)):
                chunk = pending.pop(future)
                error = future.exception()
                if error is not None:
                    if isinstance(error, ValueError):
                        raise ControlError(f'run {chunk[0][2].name}: {error}') from error
                    raise error
                lines = []
                for (key, _, run), terms in zip(chunk, future.result(), strict=True):
                    self.cache[(key, run.name)] = terms
                    lines.append(json.dumps({'key': key, 'run': run.name, 'terms': terms},
                                            sort_keys=True))
                    self.progress.advance()
                with open(self.options.out / CACHE_FILE, 'a', encoding='utf-8') as handle:
                    handle.write('\n'.join(lines) + '\n')
        except BaseException:
            self.executor.stop(pending)
            raise

    def close(self):
        if self.executor is not None:
            self.executor.close()


def load_cache(path):
    """{(candidate key, run name): terms} of the lines on disk (a cut last line is
    ignored)."""
    cache = {}
    if path.is_file():
        for line in path.read_text(encoding='utf-8').splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue
            cache[(entry['key'], entry['run'])] = entry['terms']
    return cache


def plan_document(options, runs):
    return {'controller': options.controller, 'budget': options.budget, 'seed': options.seed,
            'training_runs': [run.name for run in runs],
            'search': [knob.name for knob in SEARCH[options.controller]],
            'weights': WEIGHTS.__dict__,
            'stop': {'position_error_m': STOP_POSITION_ERROR_M,
                     'saturated_fraction': STOP_SATURATED_FRACTION}}


def check_plan(options, document):
    """OUT/plan.json of this tuning (campaign.claim_out: new, resumed, or refused)."""
    claim_out(options.out, document, 'tuning')


def tune(options):
    """Run the search; returns the tuning document (also written to OUT)."""
    runs = load_run_set(options.train)
    knobs = SEARCH[options.controller]
    check_runs(runs, options.controller)
    base = base_gains(options.controller, runs[0])
    check_plan(options, plan_document(options, runs))
    size = population_size(options.budget, len(knobs))
    if options.budget < size:
        raise ControlError(f'--budget must be >= {size} (one generation of {len(knobs)} '
                           f'knobs); got {options.budget}')
    generations = options.budget // size     # the initial population counts as one
    tuner = Tuner(options, runs, knobs, base)
    tuner.progress = Progress(size * generations * len(runs),
                              done=min(len(tuner.cache), size * generations * len(runs)))
    start = default_point(knobs, base)
    try:
        result = differential_evolution(
            tuner, [knob.bounds() for knob in knobs], maxiter=generations - 1,
            init=initial_population(knobs, size, start, options.seed),
            rng=np.random.default_rng(options.seed), tol=0.0, atol=0.0, polish=False,
            vectorized=True, updating='deferred')
    finally:
        tuner.close()
    best = min(tuner.evaluations, key=lambda e: (e['objective'], e['index']))
    document = {
        'command': options.command, 'controller': options.controller,
        'budget': options.budget, 'seed': options.seed, 'population': size,
        'generations': generations, 'evaluations_run': len(tuner.evaluations),
        'optimizer': f'scipy.optimize.differential_evolution (best1bin, deferred, '
                     f'vectorized; {result.nit} iterations after the initial population)',
        'training_set': str(options.train),
        'training_runs': [run.name for run in runs],
        'objective': {'definition': DEFINITION,
                      'weights': WEIGHTS.__dict__,
                      'stop': {'position_error_m': STOP_POSITION_ERROR_M,
                               'saturated_fraction': STOP_SATURATED_FRACTION}},
        'search_space': [{'knob': knob.name, 'parameter': f'gains.{knob.parameter}',
                          'entries': knob.entries, 'log10_bounds': list(knob.bounds()),
                          'declared_range': [knob.spec.low, knob.spec.high]}
                         for knob in knobs],
        'default': tuner.evaluations[0], 'best': best, 'evaluations': tuner.evaluations}
    out = options.out
    (out / 'tuning.json').write_text(json.dumps(document, indent=1, sort_keys=True) + '\n',
                                     encoding='utf-8')
    (out / 'gains.yaml').write_text(gains_yaml(options, best, tuner.evaluations[0]),
                                    encoding='utf-8')
    convergence_plot(tuner.evaluations, options.controller, out / 'convergence.png')
    return document


def gains_yaml(options, best, default):
    """The ros__parameters file of the best candidate."""
    lines = [f'# {options.controller.upper()} gains tuned by vr_uav_tune '
             '(doc/campaigns.md "Tuning"):',
             f'#   {options.command}',
             f'# objective on the training set: {best["objective"]:.4f} (the base config\'s '
             f'gains: {default["objective"]:.4f}),',
             f'# evaluation {best["index"]} of {options.budget}. Use with --controller '
             f'{options.controller}: --params-file THIS.yaml',
             CONTROLLER_SECTION + ':', '  ros__parameters:', '    gains:']
    for name, value in sorted(best['gains'].items()):
        text = '[' + ', '.join(repr(float(v)) for v in value) + ']' if isinstance(
            value, list) else repr(float(value))
        lines.append(f'      {name.removeprefix("gains.")}: {text}')
    return '\n'.join(lines) + '\n'


def convergence_plot(evaluations, controller, path):
    from matplotlib.figure import Figure
    figure = Figure(figsize=(8, 4.5), dpi=100)
    ax = figure.add_subplot(1, 1, 1)
    values = np.array([e['objective'] for e in evaluations])
    ax.scatter(np.arange(len(values)), values, s=8, color='0.6', label='each candidate')
    ax.plot(np.minimum.accumulate(values), color='C0', label='best so far')
    ax.axhline(values[0], color='C3', linestyle='--', label="base config's gains")
    ax.set_yscale('log')
    ax.set_xlabel('evaluation (candidate on the whole training set)')
    ax.set_ylabel('objective J (log scale)')
    ax.set_title(f'vr_uav_tune {controller}: convergence')
    ax.grid(True, which='both', linewidth=0.3)
    ax.legend()
    figure.savefig(path, format='png')


def parse_arguments(argv):
    parser = argparse.ArgumentParser(prog='vr_uav_tune', description=__doc__.split('\n')[0])
    parser.add_argument('--controller', choices=CONTROLLER_KINDS, required=True)
    parser.add_argument('--budget', type=int, required=True, metavar='N',
                        help='candidate evaluations (each on the whole training set)')
    parser.add_argument('--out', type=Path, required=True)
    parser.add_argument('--train', type=Path, metavar='FILE.yaml',
                        help='training run set (default: config/tuning/train.yaml)')
    parser.add_argument('--seed', type=int, default=0, help="the optimizer's seed")
    parser.add_argument('--workers', type=int, default=2, help='local worker processes')
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run the batches on this Dask distributed scheduler')
    options = parser.parse_args(argv)
    if options.workers < 1 or options.budget < 1:
        parser.error('--workers and --budget must be >= 1')
    options.command = shlex.join(['vr_uav_tune', *(argv if argv is not None
                                                   else sys.argv[1:])])
    return options


def main(argv=None):
    options = parse_arguments(argv)
    # Ctrl-C (or kill -INT) interrupts even when started as a background job of a shell,
    # which starts it with SIGINT ignored.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        if options.train is None:
            options.train = default_set_file('train')
        tune(options)
    except (ControlError, SimError, MsgsError) as error:
        print(f'vr_uav_tune: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        done = len(load_cache(options.out / CACHE_FILE))
        print(f'\nvr_uav_tune: interrupted; {done} run evaluations are on disk in '
              f'{options.out}, the same command resumes the tuning', file=sys.stderr)
        return INTERRUPTED_EXIT
    print(f'{options.out}/gains.yaml, tuning.json and convergence.png written')
    return 0


if __name__ == '__main__':
    sys.exit(main())
