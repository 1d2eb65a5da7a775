"""Run sets: the training and test runs of vr_uav_tune and vr_uav_compare, read from a YAML
file (default config/tuning/train.yaml and test.yaml); a run is a scenario, wind scale, seed,
extra params files and vehicle, and `RunSpec.merged` gives its merged parameters for a
controller, gain overrides applied last.
"""
from dataclasses import dataclass
from pathlib import Path

import yaml

from vr_uav_control.errors import ControlError
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.params_file import config_dir

CONTROLLER_SECTION = '/**/controller'


@dataclass(frozen=True)
class RunSpec:
    """One run of a set: scenario, wind scale, seed, extra params files, vehicle."""

    scenario: str
    wind_scale: float
    seed: int
    params_files: tuple = ()
    vehicle: str | None = None

    @property
    def name(self):
        extra = ''.join(f'_{Path(path).stem}' for path in self.params_files)
        vehicle = f'_{self.vehicle}' if self.vehicle else ''
        return f'{self.scenario}{extra}{vehicle}_w{self.wind_scale:g}_s{self.seed}'

    @property
    def cell(self):
        """The run without its seed (a Monte-Carlo cell)."""
        return self.name.rsplit('_s', 1)[0]

    def key(self):
        return (self.scenario, self.wind_scale, self.seed, self.params_files, self.vehicle)

    def merged(self, controller, params_files=(), overrides=None):
        """Merged parameters of this run flown by `controller`, with extra files and gain
        overrides {'gains.K': [...], ...} applied last."""
        merged = resolve_parameters(run_arguments(
            self.scenario, '/unused', controller=controller, vehicle=self.vehicle,
            wind_scale=float(self.wind_scale), seed=int(self.seed),
            params_files=[*self.params_files, *params_files]))
        if overrides:
            merged.setdefault(CONTROLLER_SECTION, {}).update(overrides)
        return merged


def check_runs(runs, controller, params_files=()):
    """Resolve the parameters of every distinct run of `runs` flown by `controller` with the
    extra `params_files`, so that a bad file of any run (an unknown parameter, a YAML error:
    offline.resolve_parameters) is one sentence before OUT is claimed, not after the first
    batches."""
    seen = set()
    for run in runs:
        key = (run.scenario, run.params_files, run.vehicle)
        if key not in seen:
            seen.add(key)
            run.merged(controller, params_files=params_files)


def default_set_file(name):
    """config/tuning/<name>.yaml of the installed package."""
    return config_dir() / 'tuning' / f'{name}.yaml'


def load_run_set(path, seed_count=None):
    """[RunSpec] of a run-set YAML: `runs:` a list of groups {scenario, wind_scales (default
    [1.0]), seeds (a list, or {first, count}), params_files (relative to the file), vehicle};
    `seed_count` replaces every {first, count} group's count. ControlError naming the
    problem."""
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as error:
        raise ControlError(f'run set {path} cannot be read ({error})') from None
    groups = document.get('runs') if isinstance(document, dict) else None
    if not isinstance(groups, list) or not groups:
        raise ControlError(f'run set {path} must hold a non-empty list `runs:` of groups')
    runs = []
    for index, group in enumerate(groups):
        if not isinstance(group, dict) or 'scenario' not in group or 'seeds' not in group:
            raise ControlError(f'run set {path}: group {index} needs `scenario` and `seeds`')
        seeds = group['seeds']
        if isinstance(seeds, dict):
            count = seed_count if seed_count is not None else seeds.get('count')
            seeds = range(int(seeds['first']), int(seeds['first']) + int(count))
        files = tuple(str((path.parent / name).resolve())
                      for name in group.get('params_files', ()))
        for scale in group.get('wind_scales', [1.0]):
            for seed in seeds:
                runs.append(RunSpec(str(group['scenario']), float(scale), int(seed), files,
                                    group.get('vehicle')))
    if len({run.key() for run in runs}) != len(runs):
        raise ControlError(f'run set {path} lists a run twice')
    return runs
