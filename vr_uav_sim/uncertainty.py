"""True (time-varying) plant parameters: the Section 6.3 uncertainty profile.

Each parameter is base + amplitude * sin(frequency * t + phase). The paper prints the phases
as bare numbers (sin(3t + 20)); we read them as radians, as a sine's argument is.
"""
from dataclasses import dataclass
import math

from vr_uav_sim.errors import SimError
from vr_uav_sim.vehicle import VehicleParams, require_finite

PROFILES = ('none', 'paper_6_3')


@dataclass(frozen=True)
class SinusoidTerm:
    """value(t) = base + amplitude * sin(frequency_radps * t + phase_rad)."""

    base: float
    amplitude: float = 0.0
    frequency_radps: float = 0.0
    phase_rad: float = 0.0

    def at(self, t_s):
        if self.amplitude == 0.0:
            return self.base
        return self.base + self.amplitude * math.sin(self.frequency_radps * t_s + self.phase_rad)


@dataclass(frozen=True)
class TrueParams:
    """The plant's parameters at one instant."""

    mass_kg: float
    inertia_kg_m2: tuple      # (Jxx, Jyy, Jzz), body axes
    thrust_coeff: float       # s_f, N per (rad/s)^2
    torque_coeff: float       # s_m, N m per (rad/s)^2


@dataclass(frozen=True)
class UncertaintyProfile:
    """Time-varying truth; `constant` is True when no term varies (nominal plant)."""

    mass_kg: SinusoidTerm
    jxx: SinusoidTerm
    jyy: SinusoidTerm
    jzz: SinusoidTerm
    thrust_coeff: SinusoidTerm
    torque_coeff: SinusoidTerm

    @property
    def constant(self):
        return all(term.amplitude == 0.0 for term in self.terms())

    def terms(self):
        """(m, Jxx, Jyy, Jzz, s_f, s_m): the order the plant reads the truth in."""
        return (self.mass_kg, self.jxx, self.jyy, self.jzz, self.thrust_coeff, self.torque_coeff)

    def at(self, t_s):
        """TrueParams at time t_s (s)."""
        return TrueParams(self.mass_kg.at(t_s), (self.jxx.at(t_s), self.jyy.at(t_s),
                                                  self.jzz.at(t_s)),
                          self.thrust_coeff.at(t_s), self.torque_coeff.at(t_s))


def nominal_profile(vehicle: VehicleParams):
    """The plant equals the model (Table 1), as in Section 6.2."""
    jxx, jyy, jzz = vehicle.inertia_kg_m2
    return UncertaintyProfile(SinusoidTerm(vehicle.mass_kg), SinusoidTerm(jxx),
                              SinusoidTerm(jyy), SinusoidTerm(jzz),
                              SinusoidTerm(vehicle.thrust_coeff),
                              SinusoidTerm(vehicle.torque_coeff))


def paper_6_3_profile():
    """Section 6.3: m_u, J_u, s_m,u and s_f,u (phases in radians)."""
    return UncertaintyProfile(
        mass_kg=SinusoidTerm(6.73, 0.2, 2.0),
        jxx=SinusoidTerm(0.153, 0.003, 3.0, 20.0),
        jyy=SinusoidTerm(0.17, 0.003, 2.0, 30.0),
        jzz=SinusoidTerm(0.32, 0.003, 1.0, 45.0),
        torque_coeff=SinusoidTerm(3.447e-6, 3.447e-6, 1.0),
        thrust_coeff=SinusoidTerm(3.447e-5, 3.447e-7, 1.0, 45.0),
    )


def make_profile(name, vehicle: VehicleParams):
    """Profile by name: 'none' (nominal truth) or 'paper_6_3'."""
    if name == 'none':
        return nominal_profile(vehicle)
    if name == 'paper_6_3':
        return paper_6_3_profile()
    raise SimError(f'uncertainty.profile must be one of {", ".join(PROFILES)} (got {name!r})')


def check_positive(profile: UncertaintyProfile):
    """Refuse a profile whose mass or inertia can reach zero (base <= |amplitude|)."""
    for name in ('mass_kg', 'jxx', 'jyy', 'jzz', 'thrust_coeff'):
        term = getattr(profile, name)
        require_finite(f'uncertainty.{name}.base', term.base)
        if term.base - abs(term.amplitude) <= 0.0:
            raise SimError(f'uncertainty.{name} must stay > 0: base {term.base} must exceed '
                           f'|amplitude| {abs(term.amplitude)}')
