"""Quadratic aerodynamic drag on the air-relative velocity (turns wind into a wrench).

Body frame B is FLU, world E is z up. The plant calls `drag_wrench_values` inside RK4 (4 times
per 1 ms step), so it does no input checking: DragParams is validated once at construction.
"""
from dataclasses import dataclass, field
import math

import numpy as np

from vr_uav_sim.errors import SimError
from vr_uav_sim.lanes import SCALAR, matvec3, matvec3_transposed
from vr_uav_sim.vehicle import require_vector3

_DRAG = 'aero.drag'


@dataclass(frozen=True)
class DragParams:
    """Drag F_b = 0.5 rho CdA * v_rel_b * |v_rel_b| acting at the centre of pressure.

    The paper has no drag. Project decision for the 6.73 kg, d = 0.2 m quad: side and
    front Cd*A 0.05 m^2 (Cd ~1 on ~0.05 m^2 of frame, battery and motors), top 0.10 m^2
    (rotor disks and arms seen from above). Centre of pressure 5 cm above the CoM.
    """

    air_density_kgpm3: float = 1.225  # rho, ISA sea level, kg/m^3
    drag_area_body_m2: tuple[float, float, float] = (0.05, 0.05, 0.10)  # Cd*A per B axis, m^2
    center_of_pressure_body_m: tuple[float, float, float] = (0.0, 0.0, 0.05)  # from CoM, B, m
    half_rho_cda_body: tuple[float, float, float] = field(init=False, compare=False)  # N s2/m2
    _enabled: bool = field(init=False, repr=False, compare=False)  # any coefficient > 0

    def __post_init__(self):
        density = self.air_density_kgpm3
        try:
            density = float(density)
        except (TypeError, ValueError):
            density = math.nan
        if not (math.isfinite(density) and density >= 0.0):
            raise SimError(f'{_DRAG}.air_density_kgpm3 must be a finite number >= 0 '
                           f'(got {self.air_density_kgpm3!r})')
        area = require_vector3(f'{_DRAG}.drag_area_body_m2', self.drag_area_body_m2, low=0.0)
        centre = require_vector3(f'{_DRAG}.center_of_pressure_body_m',
                                 self.center_of_pressure_body_m)
        coefficient = tuple(0.5 * density * a for a in area)
        object.__setattr__(self, 'air_density_kgpm3', density)
        object.__setattr__(self, 'drag_area_body_m2', area)
        object.__setattr__(self, 'center_of_pressure_body_m', centre)
        object.__setattr__(self, 'half_rho_cda_body', coefficient)
        object.__setattr__(self, '_enabled', any(c > 0.0 for c in coefficient))

    @classmethod
    def zero(cls) -> 'DragParams':
        """No drag at all (the paper's scenarios)."""
        return cls(drag_area_body_m2=(0.0, 0.0, 0.0))

    @property
    def enabled(self) -> bool:
        """True when some axis has a non-zero drag coefficient."""
        return self._enabled


def drag_wrench(params: DragParams, air_velocity_world: np.ndarray, velocity_world: np.ndarray,
                rotation_body_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drag (force_world_n (3,), torque_body_nm (3,)) on the vehicle.

    air_velocity_world (3,) and velocity_world (3,) in m/s, world axes;
    rotation_body_to_world (3,3) = R_B^E. v_rel_b = R^T (v_air - v);
    F_b = 0.5 rho CdA * v_rel_b |v_rel_b|; torque_b = r_cp x F_b; force returned as R F_b.
    Zero exactly when the vehicle moves with the air (still air does NOT mean no drag).
    """
    if not params.enabled:
        return np.zeros(3), np.zeros(3)
    force, torque = drag_wrench_values(
        SCALAR, (params.half_rho_cda_body, params.center_of_pressure_body_m),
        np.asarray(air_velocity_world, dtype=float).tolist(),
        np.asarray(velocity_world, dtype=float).tolist(),
        np.asarray(rotation_body_to_world, dtype=float).ravel().tolist())
    return np.array(force), np.array(torque)


def drag_wrench_values(ops, drag, air_velocity_world, velocity_world, rotation):
    """`drag_wrench` on numbers (floats or lanes, vr_uav_sim.lanes): drag = (0.5 rho CdA (3,),
    centre of pressure (3,)), velocities 3 numbers each, rotation R_B^E 9 numbers row-major.
    Returns (force world (3), torque body (3)); exactly zero when the air moves with the
    vehicle."""
    coefficients, centre = drag
    (ax, ay, az), (vx, vy, vz) = air_velocity_world, velocity_world
    bx, by, bz = matvec3_transposed(rotation, (ax - vx, ay - vy, az - vz))   # v_rel_b = R^T v
    speed = ops.sqrt(bx * bx + by * by + bz * bz)
    kx, ky, kz = coefficients
    fx, fy, fz = kx * bx * speed, ky * by * speed, kz * bz * speed
    rx, ry, rz = centre
    torque_body = (ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx)
    return matvec3(rotation, (fx, fy, fz)), torque_body
