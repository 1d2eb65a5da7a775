"""Vehicle description shared by the plant (truth) and the allocator (effectiveness).

Table 1 of Zhou et al. (2026) gives m, J, d, g, s_m, s_f. The rotor layout is quad-X with PX4
numbering in FLU body axes (MODEL.md): r1 = (+a, -c, h) front-right, r2 = (-a, +c, h)
rear-left, r3 = (+a, +c, h) front-left, r4 = (-a, -c, h) rear-right, a = c = d / sqrt(2).
"""
from dataclasses import MISSING, dataclass
import math

import numpy as np

from vr_uav_sim.errors import SimError

ROTOR_COUNT = 4
# Eq. 7: rotors 1, 2 spin CCW and push the body clockwise (-), rotors 3, 4 the other way.
REACTION_SIGNS = np.array([-1.0, -1.0, 1.0, 1.0])
_LAYOUT_SIGNS = np.array([[1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0]])


def require_finite(name, value, *, low=None, high=None, low_open=False, error=SimError):
    """Return float(value) after checking it is finite and inside [low, high].

    Raises `error` with one sentence naming `name` and the limit it broke.
    """
    number = float(value)
    if not math.isfinite(number):
        raise error(f'{name} must be a finite number (got {value!r})')
    if low is not None and (number <= low if low_open else number < low):
        raise error(f'{name} must be {">" if low_open else ">="} {low} (got {number!r})')
    if high is not None and number > high:
        raise error(f'{name} must be <= {high} (got {number!r})')
    return number


def require_vector3(name, value, low=None, error=SimError):
    """`value` as three finite floats (each >= low if given), else `error` naming `name`."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = None
    if array is None or array.shape != (3,) or not np.all(np.isfinite(array)):
        raise error(f'{name} must be 3 finite numbers (got {value!r})')
    if low is not None and np.any(array < low):
        raise error(f'{name} must be 3 numbers >= {low} (got {value!r})')
    return tuple(float(x) for x in array)


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body and rotor constants (Table 1 unless noted)."""

    mass_kg: float = 6.73                 # m, Table 1
    inertia_kg_m2: tuple = (0.1534, 0.1694, 0.3209)  # diag(Jxx, Jyy, Jzz), body axes, Table 1
    arm_length_m: float = 0.2             # d, Table 1
    rotor_height_m: float = 0.0           # h, rotor plane above CoM (not in Table 1: ours)
    gravity_mps2: float = 9.8             # g, Table 1
    thrust_coeff: float = 3.447e-5        # s_f, N per (rad/s)^2, Table 1
    torque_coeff: float = 3.447e-6        # s_m, N m per (rad/s)^2, Table 1

    def __post_init__(self):
        require_finite('vehicle.mass_kg', self.mass_kg, low=0.0, low_open=True)
        if len(self.inertia_kg_m2) != 3:
            raise SimError('vehicle.inertia_kg_m2 must have 3 entries (Jxx, Jyy, Jzz)')
        for axis, value in zip('xyz', self.inertia_kg_m2, strict=True):
            require_finite(f'vehicle.inertia_kg_m2[{axis}]', value, low=0.0, low_open=True)
        require_finite('vehicle.arm_length_m', self.arm_length_m, low=0.0, low_open=True)
        require_finite('vehicle.rotor_height_m', self.rotor_height_m)
        require_finite('vehicle.gravity_mps2', self.gravity_mps2, low=0.0)
        require_finite('vehicle.thrust_coeff', self.thrust_coeff, low=0.0, low_open=True)
        require_finite('vehicle.torque_coeff', self.torque_coeff, low=0.0)
        object.__setattr__(self, 'inertia_kg_m2', tuple(float(v) for v in self.inertia_kg_m2))

    @property
    def inertia_matrix(self):
        """J = diag(Jxx, Jyy, Jzz), kg m^2, body axes."""
        return np.diag(self.inertia_kg_m2)

    @property
    def rotor_positions_body_m(self):
        """(4, 3) rotor-frame origins r_Pi in body FLU axes, m (Eq. 5)."""
        half = self.arm_length_m / math.sqrt(2.0)
        positions = np.empty((ROTOR_COUNT, 3))
        positions[:, :2] = _LAYOUT_SIGNS * half
        positions[:, 2] = self.rotor_height_m
        return positions

    @property
    def hover_thrust_n(self):
        """Per-rotor thrust that holds the nominal vehicle level, N."""
        return self.mass_kg * self.gravity_mps2 / ROTOR_COUNT

    @classmethod
    def from_mapping(cls, mapping):
        """Build from a config mapping, refusing unknown keys by name."""
        return build_dataclass(cls, mapping, 'vehicle')


def thrust_directions(alpha_rad, beta_rad):
    """(4, 3) unit thrust directions n_i in body axes for tilts alpha_i, beta_i (Eq. 6).

    R_B^Pi = R_X(beta) R_Y(alpha) as frame rotations; its transpose maps the rotor z axis into
    the body: n = [sin(a) cos(b), -sin(b), cos(a) cos(b)].
    """
    cos_beta = np.cos(beta_rad)
    return np.stack((np.sin(alpha_rad) * cos_beta, -np.sin(beta_rad),
                     np.cos(alpha_rad) * cos_beta), axis=-1)


def clip(values, low, high):
    """np.clip for small arrays at a third of its cost (np.clip's dispatch dominates here)."""
    return np.minimum(np.maximum(values, low), high)


def refuse_unknown(config, known, section, error=SimError):
    """`error` naming the first key of `config` (a section's {name: value}) not in `known`."""
    unknown = sorted(set(config) - set(known))
    if unknown:
        raise error(f'{section}.{unknown[0]} is not a known parameter '
                    f'(allowed: {", ".join(sorted(known))})')


def not_set(name, error=SimError):
    """The `error` for a parameter no file set: its default is the base config's alone."""
    return error(f'{name} is not set (the base config vr_uav.yaml sets it; pass that file '
                 'first)')


def build_dataclass(cls, mapping, section, error=SimError):
    """Instantiate frozen dataclass `cls` from `mapping`; unknown keys raise `error` by name."""
    mapping = dict(mapping or {})
    refuse_unknown(mapping, cls.__dataclass_fields__, section, error)
    missing = sorted(name for name, field in cls.__dataclass_fields__.items()
                     if name not in mapping and field.default is MISSING
                     and field.default_factory is MISSING)
    if missing:
        raise not_set(f'{section}.{missing[0]}', error)
    converted = {key: tuple(value) if isinstance(value, list) else value
                 for key, value in mapping.items()}
    return cls(**converted)
