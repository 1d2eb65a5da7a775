"""Stepping the truth through one control period, and the hover-hold command: what the plant
flies in place of a lost actuator_cmd (lost_input_policy continue) and the allocator sends for
a non-finite wrench_cmd. The offline loop (vr_uav_control.lockstep) and
plant_node both step through `advance`, so they stay identical.
"""
import numpy as np

from vr_uav_sim.vehicle import ROTOR_COUNT


def advance(plant, sensors, thrust_n, alpha_rad, beta_rad, wind, substeps):
    """One control period: `substeps` plant steps under a held command and wind sample.

    The sensor model gets every plant step's true state when it delays or adds noise, and
    only the period's last one when it is perfect (nothing else can be read).
    """
    if sensors.perfect:
        plant.step(thrust_n, alpha_rad, beta_rad, wind, substeps)
        sensors.push(plant.measurement())
        return
    for _ in range(substeps):
        plant.step(thrust_n, alpha_rad, beta_rad, wind)
        sensors.push(plant.measurement())


def hover_hold_command(vehicle):
    """(thrust_n (4,), alpha_rad (4,), beta_rad (4,)) of the hover-hold failsafe: m g / 4 per
    rotor through the nominal parameters, tilts 0."""
    return (np.full(ROTOR_COUNT, vehicle.hover_thrust_n), np.zeros(ROTOR_COUNT),
            np.zeros(ROTOR_COUNT))


def rotor_speed_radps(thrust_n, thrust_coeff):
    """Rotor speed omega_i = sqrt(F_i) (rad/s), F_i = T_i / s_f the squared speed of thrust T_i
    (N) through the nominal s_f (N/(rad/s)^2): thrust = s_f F_i (Eqs. 8-13)."""
    return np.sqrt(np.maximum(thrust_n, 0.0) / thrust_coeff)
