"""The lockstep loop of INTERFACES.md in one Python process (no DDS).

Tick k at t_k = k * period: the plant's odometry (after sensor delay/noise), the wind sample
and the reference for t_k go to the controller, which also sees whether the allocation of
tick k-1 saturated; its wrench goes to the allocator; the plant then integrates
`substeps` RK4 steps to t_{k+1} holding the actuator command and the wind. When the
allocator's command of tick k changes the set of rotors it flies without, the setpoint's
mission is re-checked against them and re-planned from t_{k+1} (vr_uav_control.mission).
The node graph runs the same cores in the same order, matched by stamp, so both give the
same trajectory.
"""
from dataclasses import dataclass

import numpy as np

from vr_uav_control.allocator import Allocation, judged_failed_sentence
from vr_uav_control.controllers import ControlOutput
from vr_uav_control.kinematics import generalized_state
from vr_uav_control.mission import MissionManager, failed_from_command, recheck_sentences
from vr_uav_control.reference import reference_from_wire, reference_to_wire
from vr_uav_control.scenario import build_allocator, build_supervised_controller
from vr_uav_msgs_py.params_file import node_parameters
from vr_uav_msgs_py.roster import SIMULATED_ROLES
from vr_uav_sim.builders import build_plant, build_wind, timing
from vr_uav_sim.sensors import Measurement
from vr_uav_sim.stepping import advance
from vr_uav_sim.wind import WindSample


@dataclass(frozen=True)
class ActuatorState:
    thrust_n: np.ndarray        # (4,) realized thrust, N (through the nominal s_f)
    alpha_rad: np.ndarray       # (4,)
    beta_rad: np.ndarray        # (4,)
    tilt_rate_radps: np.ndarray  # (2, 4) alpha and beta rates
    rotor_speed_radps: np.ndarray = None  # (4,) Plant.rotor_speeds_radps (motor model or sqrt F_i)


@dataclass(frozen=True)
class Tick:
    """Everything the graph publishes for one tick (the recorder's view of t_k)."""

    index: int
    stamp_ns: int
    odometry: Measurement
    reference_wire: tuple          # see reference.reference_to_wire
    wind: WindSample
    control: ControlOutput
    allocation: Allocation
    actuator_state: ActuatorState
    rotors_judged: str | None = None   # the allocator's sentence when it judged rotors failed
    mission_said: tuple = ()   # (warn, sentence) of the setpoint's re-check from this tick on


class LockstepLoop:
    """Builds every core from merged parameter files (read_params_files), each role's
    parameters resolved for its node in `namespace`, and runs the scenario tick by tick."""

    def __init__(self, merged_params, namespace):
        self.params = {node: node_parameters(merged_params, node, namespace)
                       for node in SIMULATED_ROLES}
        self.timing = timing(self.params['plant'])
        self.plant, self.sensors = build_plant(self.params['plant'])
        self.wind = build_wind(self.params['wind'])
        self.mission = MissionManager(self.params['setpoint'])
        self.trajectory, self.warnings = self.mission.trajectory, self.mission.warnings
        self.controller = build_supervised_controller(self.params['controller'])
        self.allocator = build_allocator(self.params['allocator'])

    def ticks(self):
        """Yield one Tick per control period until the scenario's duration.

        The cores' bound methods are looked up once: at 1 kHz the loop's own overhead is a
        visible share of a tick.
        """
        period_ns = self.timing.period_ns
        saturated = False
        plant, sensors = self.plant, self.sensors
        substeps, measure = self.timing.substeps, sensors.measure
        sample_wind, sample_reference = self.wind.sample, self.trajectory.sample
        update, allocate = self.controller.update, self.allocator.allocate
        observe = self.allocator.observe
        realized = plant.actuators
        said = ()   # the re-check made at tick k, said by the setpoint node at t_k+1
        for index in range(self.timing.tick_count):
            stamp_ns = index * period_ns
            t_s = stamp_ns * 1e-9
            odometry = measure()
            wind = sample_wind(t_s)
            wire = reference_to_wire(sample_reference(t_s))
            q, q_dot = generalized_state(odometry.position_m, odometry.quaternion_wxyz,
                                         odometry.velocity_body_mps,
                                         odometry.angular_velocity_body_radps)
            control, _ = update(q, q_dot, reference_from_wire(*wire), saturated)
            speeds = plant.rotor_speeds_radps
            judged = observe(t_s, speeds)   # actuator_state(t_k) against tick k-1's command
            allocation = allocate(control.force_body_n, control.torque_body_nm)
            saturated = allocation.saturated
            failed = failed_from_command(allocation.thrust_n)
            state = ActuatorState(realized.thrust_n, realized.alpha_rad, realized.beta_rad,
                                  realized.tilt_rate_radps, speeds)
            tick = Tick(index, stamp_ns, odometry, wire, wind, control, allocation, state,
                        judged_failed_sentence(judged, t_s, self.allocator.capability)
                        if judged else None, said)
            said = ()
            if failed != self.mission.failed_rotors:   # the setpoint's re-check, from t_k+1
                next_s = (stamp_ns + period_ns) * 1e-9
                said = tuple(recheck_sentences(failed, next_s,
                                               self.mission.learn_failed(failed, next_s)))
            yield tick
            advance(plant, sensors, allocation.thrust_n, allocation.alpha_rad,
                    allocation.beta_rad, wind, substeps)
