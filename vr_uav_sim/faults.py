"""Rotor fault injection in the truth (issue 21): from `at_s` on, rotor `rotor` (PX4 numbering
1-4; 0 = none) produces `thrust_fraction` of its commanded thrust, and with it of its drag
torque (both scale with F_i, Eqs. 9, 12); its tilt servos still work.

The plant multiplies the realized thrust of each rotor by `factors(t_s)` after the actuator
model (the rotor lag still acts on the command; the fault acts on what the rotor makes). With
the motor model (rotor.*) the reduced thrust is the speed command, so the motor's speed, the
gyroscopics and the rotor drag follow it. The same factors multiply the batched engine's lanes.
"""
from dataclasses import dataclass
import math

from vr_uav_sim.errors import SimError

ROTORS = 4


@dataclass(frozen=True)
class RotorFault:
    rotor: int = 0                 # 1-4 (PX4 numbering), 0 = no fault
    at_s: float = 0.0              # s, sim time the fault starts
    thrust_fraction: float = 0.0   # 1, share of the commanded thrust left (0 = total loss)

    def __post_init__(self):
        if not _is_integer(self.rotor) or not 0 <= self.rotor <= ROTORS:
            raise SimError(f'faults.rotor must be an integer within [0, {ROTORS}] (0 = none; '
                           f'got {self.rotor!r})')
        if not _is_number(self.at_s) or not math.isfinite(self.at_s) or self.at_s < 0.0:
            raise SimError(f'faults.at_s must be a finite time >= 0 s (got {self.at_s!r})')
        if not _is_number(self.thrust_fraction) or not 0.0 <= self.thrust_fraction <= 1.0:
            raise SimError(f'faults.thrust_fraction must be within [0, 1] (got '
                           f'{self.thrust_fraction!r})')
        object.__setattr__(self, 'rotor', int(self.rotor))
        object.__setattr__(self, 'at_s', float(self.at_s))
        object.__setattr__(self, 'thrust_fraction', float(self.thrust_fraction))

    @property
    def enabled(self):
        return self.rotor != 0

    def active(self, t_s):
        """True from at_s on (a plant step starting at t_s >= at_s is faulted)."""
        return self.rotor != 0 and t_s >= self.at_s

    def factors(self, t_s):
        """The 4 thrust multipliers at sim time t_s (1.0 for healthy rotors)."""
        factors = [1.0] * ROTORS
        if self.active(t_s):
            factors[self.rotor - 1] = self.thrust_fraction
        return factors


def _is_integer(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def fault_from_config(config):
    """RotorFault from the nested `faults` section ({} = none)."""
    unknown = set(config) - {'rotor', 'at_s', 'thrust_fraction'}
    if unknown:
        raise SimError(f'faults has no parameter {sorted(unknown)[0]!r} (known: rotor, at_s, '
                       f'thrust_fraction)')
    return RotorFault(config.get('rotor', 0), config.get('at_s', 0.0),
                      config.get('thrust_fraction', 0.0))
