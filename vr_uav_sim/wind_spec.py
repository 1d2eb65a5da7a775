"""A wind model from a scenario's nested mapping (`make_wind`): which model, its parameters
by name (unknown keys refused), the wind_scale applied to its velocities and wrench, and the
seed of each part. The models themselves are vr_uav_sim.wind.
"""
from collections.abc import Mapping, Sequence
from dataclasses import fields, replace

import numpy as np

from vr_uav_sim.dryden import DrydenParams, DrydenTurbulence
from vr_uav_sim.errors import SimError
from vr_uav_sim.vehicle import require_vector3
from vr_uav_sim.wind import (
    CompositeWind,
    ConstantWind,
    GustParams,
    NoWind,
    OneMinusCosineGust,
    PaperWindParams,
    PaperWindProfile,
    Seed,
    WindModel,
    check_seed,
    checked_number,
)

_VELOCITY_KEYS = ('amplitude_world_mps', 'wind_speed_20ft_mps', 'mean_wind_world_mps',
                  'sigma_u_mps', 'sigma_v_mps', 'sigma_w_mps')


def _keys(spec: Mapping, path: str, allowed: Sequence[str]) -> dict:
    """The spec without 'model', checked against `allowed`; lists become tuples."""
    unknown = sorted(set(spec) - set(allowed) - {'model'}, key=str)
    if unknown:
        raise SimError(f'{path}.{unknown[0]} is not a key of model {spec["model"]!r} '
                       f'(allowed: {", ".join(("model", *allowed))})')
    return {k: tuple(v) if isinstance(v, list) else v for k, v in spec.items() if k != 'model'}


def _scaled(params, scale: float):
    """The params dataclass with every velocity-valued field multiplied by scale."""
    changes = {}
    for name in _VELOCITY_KEYS:
        value = getattr(params, name, None)
        if value is not None:
            changes[name] = tuple(scale * x for x in value) if isinstance(value, tuple) \
                else scale * value
    return replace(params, **changes)


def _param_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


def _build(spec, dt_s: float, seed: Seed, scale: float, path: str) -> WindModel:
    if not isinstance(spec, Mapping) or 'model' not in spec:
        raise SimError(f'{path} must be a mapping with a "model" key (got {spec!r})')
    model = spec['model']
    if not isinstance(model, str) or model not in _BUILDERS:
        raise SimError(f'{path}.model must be one of {", ".join(sorted(_BUILDERS))} '
                       f'(got {model!r})')
    return _BUILDERS[model](spec, dt_s, seed, scale, path)


def _build_paper(spec, dt_s, seed, scale, path):
    params = PaperWindParams(**_keys(spec, path, _param_names(PaperWindParams)))
    return PaperWindProfile(replace(params, scale=params.scale * scale), seed)


def _build_dryden(spec, dt_s, seed, scale, path):
    params = _scaled(DrydenParams(**_keys(spec, path, _param_names(DrydenParams))), scale)
    turbulence = DrydenTurbulence(params, dt_s, seed)
    return CompositeWind((ConstantWind(params.mean_wind_world_mps), turbulence))


def _build_gust(spec, dt_s, seed, scale, path):
    params = GustParams(**_keys(spec, path, _param_names(GustParams)))
    return OneMinusCosineGust(_scaled(params, scale))


def _build_constant(spec, dt_s, seed, scale, path):
    velocity = _keys(spec, path, ('velocity_world_mps',)).get('velocity_world_mps',
                                                               (0.0, 0.0, 0.0))
    return ConstantWind(scale * np.array(require_vector3(f'{path}.velocity_world_mps', velocity)))


def _build_none(spec, dt_s, seed, scale, path):
    _keys(spec, path, ())
    return NoWind()


def _build_composite(spec, dt_s, seed, scale, path):
    parts = _keys(spec, path, ('parts',)).get('parts', ())
    if not isinstance(parts, Sequence) or isinstance(parts, str):
        raise SimError(f'{path}.parts must be a list of wind models (got {parts!r})')
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    children = root.spawn(len(parts))  # child i depends only on (seed, i)
    return CompositeWind([_build(part, dt_s, child, scale, f'{path}.parts[{index}]')
                          for index, (part, child) in enumerate(zip(parts, children,
                                                                    strict=True))])


_BUILDERS = {'paper_profile': _build_paper, 'dryden': _build_dryden, 'gust': _build_gust,
             'constant': _build_constant, 'none': _build_none, 'composite': _build_composite}


def make_wind(spec: Mapping, dt_s: float, seed: int, scale: float = 1.0) -> WindModel:
    """A wind model from a scenario mapping such as {'model': 'paper_profile', ...}.

    Models: none, constant, paper_profile, dryden (mean + turbulence), gust, composite
    (key 'parts'). `scale` multiplies the paper wrench and every velocity of the physical
    models (Dryden's V and so its time constants L/V follow the scaled mean wind).
    """
    dt_s = checked_number('wind.dt_s', dt_s, 0.0, strict=True)
    scale = checked_number('wind.scale', scale, 0.0)
    return _build(spec, dt_s, check_seed('wind.seed', seed), scale, 'wind')
