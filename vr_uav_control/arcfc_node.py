"""`arcfc_node` (node 'controller'): ARCFC, CFC or SMC (parameter `controller`).

Tick t_k runs once odom(t_k) and reference(t_k) have arrived and, after the first tick, the
allocator/unallocated of the previous tick (its saturation freezes the adaptation, as in
LockstepLoop): generalized_state(odom), reference_from_wire(reference), controller.update.
It publishes wrench_cmd (force N, torque N m about the CoM, `base_link` axes) stamped t_k,
then controller/eta_hat (the estimate used this tick) and controller/constraint_error
(lambda, Eq. 17). Messages are matched by stamp, never "latest".

Gains (`gains.*`) change at run time through the standard parameter services: a candidate
ControllerGains is built in the on-set callback (refused with the ControlError sentence) and
swapped in after the set; eta_hat is kept.
"""
import sys

from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.allocator import is_saturated
from vr_uav_control.controllers import ControllerGains
from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import generalized_state
from vr_uav_control.node_common import (
    DOUBLE,
    DOUBLES,
    LOCKSTEP_QOS,
    SCENARIO,
    STRING,
    WAIT_FOR_RECORDER,
    ParamSpec,
    RoleNode,
    declare_parameters,
    plain,
    publish_description,
    run,
    timing_specs,
    vehicle_specs,
)
from vr_uav_control.params_file import nest
from vr_uav_control.reference import reference_from_wire
from vr_uav_control.scenario import build_controller
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics

GAINS = 'gains.'


def _gain(name, kind, unit, text, low=None):
    return ParamSpec(f'{GAINS}{name}', kind, unit, text, low=low, read_only=False)


SPECS = (
    SCENARIO, WAIT_FOR_RECORDER, *timing_specs(), *vehicle_specs(),
    ParamSpec('controller', STRING, '', 'control law', choices=('arcfc', 'cfc', 'smc')),
    _gain('K', DOUBLES, '1/s', 'servo-constraint gain, 6 entries (Eq. 15)'),
    _gain('nu', DOUBLE, '1/s', 'P2 gain (Eq. 23)', low=0.0),
    _gain('P', DOUBLES, '1', 'diagonal of P > 0, 6 entries (Eq. 21)'),
    _gain('sigma1', DOUBLE, '1', 'adaptation gain (Eq. 61)', low=0.0),
    _gain('sigma2', DOUBLE, '1/s', 'adaptation leakage (Eq. 61)', low=0.0),
    _gain('xi', DOUBLE, '1', 'boundary layer of gamma (Eq. 31)', low=0.0),
    _gain('eta_hat0', DOUBLE, '1', 'initial eta_hat (Eq. 61)', low=0.0),
    _gain('eta_hat_max', DOUBLE, '1', 'clamp on eta_hat (anti-windup)', low=0.0),
    _gain('smc_gamma', DOUBLES, '1/s', 'SMC Gamma, 6 entries (Sec. 6.3)'),
    _gain('smc_xi', DOUBLES, '1', 'SMC switching gain Xi, 6 entries (Sec. 6.3)'),
    _gain('smc_phi', DOUBLES, '1/s', 'SMC Phi, 6 entries (Sec. 6.3)'),
)


class ControllerNode(RoleNode):
    """odom + reference (+ previous unallocated) -> wrench_cmd, eta_hat, constraint_error."""

    ROLE = 'controller'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE, SPECS)
        self.controller = build_controller(self.params)
        self._odometry = {}      # stamp_ns -> (position, quaternion, velocity, omega)
        self._references = {}    # stamp_ns -> reference wire tuple
        self._unallocated = {}   # stamp_ns -> (6,) [force; torque]
        self._previous_ns = None
        self._wrench_pub = self.create_publisher(WrenchStamped, topics.WRENCH_CMD, LOCKSTEP_QOS)
        self._eta_pub = self.create_publisher(Float64, topics.ETA_HAT, LOCKSTEP_QOS)
        self._lambda_pub = self.create_publisher(Float64MultiArray, topics.CONSTRAINT_ERROR,
                                                 LOCKSTEP_QOS)
        self.add_on_set_parameters_callback(self._check_gains)
        self.add_post_set_parameters_callback(self._apply_gains)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self.gate_outputs({topics.WRENCH_CMD: self._wrench_pub, topics.ETA_HAT: self._eta_pub,
                           topics.CONSTRAINT_ERROR: self._lambda_pub},
                          self.params['wait_for_recorder'], self._update)
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, LOCKSTEP_QOS)
        self.create_subscription(MultiDOFJointTrajectory, topics.REFERENCE, self._on_reference,
                                 LOCKSTEP_QOS)
        self.create_subscription(WrenchStamped, topics.UNALLOCATED, self._on_unallocated,
                                 LOCKSTEP_QOS)

    def _on_odom(self, msg):
        stamp_ns, *odometry = conv.odom_from_msg(msg)
        self._odometry[stamp_ns] = odometry
        self._update()

    def _on_reference(self, msg):
        stamp_ns, *wire = conv.reference_from_msg(msg)
        self._references[stamp_ns] = wire
        self._update()

    def _on_unallocated(self, msg):
        stamp_ns, force, torque = conv.wrench_from_msg(msg)
        self._unallocated[stamp_ns] = np.concatenate((force, torque))
        self._update()

    def _update(self):
        """Run the oldest tick whose inputs are all here (at most one can be ready)."""
        if not (self.outputs_matched and self._odometry):
            return
        stamp_ns = min(self._odometry)
        previous = self._previous_ns
        if stamp_ns not in self._references or (
                previous is not None and previous not in self._unallocated):
            return
        saturated = previous is not None and is_saturated(
            self._unallocated.pop(previous))
        q, q_dot = generalized_state(*self._odometry.pop(stamp_ns))
        reference = reference_from_wire(*self._references.pop(stamp_ns))
        control = self.controller.update(q, q_dot, reference, saturated)
        self._previous_ns = stamp_ns
        self._wrench_pub.publish(conv.wrench_to_msg(
            stamp_ns, control.force_body_n, control.torque_body_nm, topics.BODY_FRAME))
        self._eta_pub.publish(conv.float64_to_msg(control.eta_hat))
        self._lambda_pub.publish(conv.float64_array_to_msg(control.constraint_error))

    def _gain_changes(self, parameters):
        return {p.name: plain(p.value) for p in parameters if p.name.startswith(GAINS)}

    def _check_gains(self, parameters):
        """On-set: the new gains must make a valid ControllerGains (judges gains.* only)."""
        changes = self._gain_changes(parameters)
        if changes:
            try:
                ControllerGains.from_mapping(nest({**self.params, **changes}, GAINS[:-1]))
            except ControlError as error:
                return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_gains(self, parameters):
        """Post-set: swap the validated gains into the controller."""
        changes = self._gain_changes(parameters)
        if not changes:
            return
        self.params.update(changes)
        self.controller.set_gains(ControllerGains.from_mapping(nest(self.params, GAINS[:-1])))
        self.get_logger().info('gains changed: ' + ', '.join(
            f'{name} = {value}' for name, value in sorted(changes.items())))


def main(args=None):
    return run(ControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
