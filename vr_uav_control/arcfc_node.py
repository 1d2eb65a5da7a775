"""`arcfc_node` (node 'controller'): ARCFC, CFC or SMC (parameter `controller`).

Tick t_k runs once odom(t_k) and reference(t_k) have arrived and, in lockstep after the first
tick, the allocator/unallocated of the previous tick (its saturation freezes the adaptation,
as in LockstepLoop): generalized_state(odom), reference_from_wire(reference), controller.update.
It publishes wrench_cmd (force N, torque N m about the CoM, `base_link` axes) stamped t_k,
then controller/eta_hat (the estimate used this tick) and controller/constraint_error
(lambda, Eq. 17), which the recorder logs at the wrench_cmd's stamp. Messages are matched
by stamp, never "latest" (stamp_match.StampMatcher: a stale or repeated odom or reference is
refused and said, as a malformed message is, on the log and on /diagnostics 'controller:
wire'). In realtime mode the inputs are volatile (a restarted controller is not handed a
transient-local backlog; the outputs are advertised only once the odom and reference readers
have matched a writer, so tick 0 is not lost to them), the newest complete tick runs, older
ones are dropped (a controller that fell behind does not stay behind), and no tick waits for
an unallocated: the newest one received gives the saturation (a lost one does not stall the
controller).

Gains (`gains.*`) change at run time through the standard parameter services: a candidate
ControllerGains is built in the on-set callback (refused with the ControlError sentence) and
swapped in after the set; eta_hat is kept.

Safety (safety.SupervisedController, the same as the offline loop's): a non-finite odom, a
reference that jumps by more than reference_max_step_m / _deg (a held pose slews toward the
stream at reference_recovery_*) and a diverged output or eta_hat (reset to eta_hat0) each
get one log sentence and a /diagnostics entry ('controller: reference' WARN, 'controller:
fault' ERROR; OK when it clears); the failsafe wrench is hover-hold, body force (0, 0, m g),
so every published value is finite. In realtime mode a wall-clock watchdog commands the
same hover-hold at the control rate when no odom has come for odom_timeout_s ('controller:
odom' ERROR) until odom returns; it arms at the first odom stamped after the first one
(safety.Watchdog: the plant's hold of tick 0 at the start is not an outage).
"""
import functools
import sys
import time

from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_control.controllers import ControllerGains
from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import generalized_state
from vr_uav_control.reference import reference_from_wire
from vr_uav_control.safety import Watchdog
from vr_uav_control.scenario import build_supervised_controller
from vr_uav_control.stamp_match import StampMatcher
from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py.params_file import nest
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS, Diagnostics, RoleNode, publish_description, run
from vr_uav_msgs_py.ros_params import declare_parameters, plain
from vr_uav_sim.builders import timing

GAINS = 'gains.'


class ControllerNode(RoleNode):
    """odom + reference (+ previous unallocated) -> wrench_cmd, eta_hat, constraint_error."""

    ROLE = 'controller'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        self.supervisor = build_supervised_controller(self.params)
        self.controller = self.supervisor.controller
        self._faults = {}        # diagnostics status -> sentence while the fault lasts
        realtime = self.params['mode'] == 'realtime'
        # Refused and unanswered inputs are counted and said as malformed ones are.
        self._matcher = StampMatcher(realtime, self.wire.drop, topics.ODOM, topics.REFERENCE,
                                     topics.UNALLOCATED)
        self._wrench_pub = self._eta_pub = self._lambda_pub = None   # _advertise
        self.add_on_set_parameters_callback(self._check_gains)
        self.add_post_set_parameters_callback(self._apply_gains)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self._diagnostics = {name: Diagnostics(self, f'controller: {name}')
                             for name in ('reference', 'fault', 'odom')}
        self._odom_watchdog = Watchdog(self.params['odom_timeout_s'])
        if realtime:
            self._watchdog_timer = self.wall_timer(timing(self.params).control_dt_s,
                                                   self._check_odom)
        # Realtime: volatile inputs. A transient-local reader that joins late (a restarted
        # controller) is handed up to 1000 old ticks (4 s) and would fly them first.
        inputs_qos = topics.LOCKSTEP_QOS if realtime else LOCKSTEP_QOS
        # Inputs arrive as CDR bytes and outputs leave as CDR bytes (vr_uav_msgs_py.cdr); one
        # that does not decode is dropped and said (RoleNode.subscribe_raw). A non-finite
        # odom decodes: the supervisor answers it with hover-hold.
        self._tick_inputs = (
            self.subscribe_raw(Odometry, topics.ODOM, cdr.decode_odom, self._on_odom,
                               inputs_qos),
            self.subscribe_raw(MultiDOFJointTrajectory, topics.REFERENCE, cdr.decode_reference,
                               self._on_reference, inputs_qos))
        self.subscribe_raw(WrenchStamped, topics.UNALLOCATED,
                           functools.partial(cdr.decode_wrench, topic=topics.UNALLOCATED),
                           self._on_unallocated, inputs_qos)
        if realtime:
            self.once(self._inputs_have_writers, self._advertise)
        else:
            self._advertise()

    def _advertise(self):
        """Create the outputs; the first tick waits until they match their readers."""
        self._wrench_pub = self.create_publisher(WrenchStamped, topics.WRENCH_CMD, LOCKSTEP_QOS)
        self._eta_pub = self.create_publisher(Float64, topics.ETA_HAT, LOCKSTEP_QOS)
        self._lambda_pub = self.create_publisher(Float64MultiArray, topics.CONSTRAINT_ERROR,
                                                 LOCKSTEP_QOS)
        self.gate_outputs({topics.WRENCH_CMD: self._wrench_pub, topics.ETA_HAT: self._eta_pub,
                           topics.CONSTRAINT_ERROR: self._lambda_pub},
                          self.params['wait_for_recorder'], self._update)

    def _inputs_have_writers(self):
        """Realtime: the outputs are advertised once the odom and reference readers have each
        matched a writer, reader side.

        These readers are volatile. DDS matching is not symmetric: the plant's odom writer can
        have matched this reader (the plant's start gate counts that) while this reader has
        not matched the writer yet, and then tick 0 is lost to it (a volatile reader is not
        handed what it missed), while the plant holds tick 0 until every input has answered
        it (start_timeout_s). The plant's start gate also waits until it sees a wrench_cmd
        writer, so advertising wrench_cmd only now puts the reader's match before tick 0.
        """
        return all(reader.get_publisher_count() >= 1 for reader in self._tick_inputs)

    def _on_odom(self, stamp_ns, *odometry):
        self._odom_watchdog.feed(time.monotonic(), stamp_ns)
        self._report('odom', None, 'odom is back')
        self._matcher.odom(stamp_ns, *odometry)
        self._update()

    def _on_reference(self, stamp_ns, *wire):
        self._matcher.reference(stamp_ns, *wire)
        self._update()

    def _on_unallocated(self, stamp_ns, force, torque):
        self._matcher.unallocated(stamp_ns, force, torque)
        self._update()

    def _update(self):
        """Run the tick the matcher has ready, if any (at most one is)."""
        tick = self._matcher.next_tick() if self.outputs_matched else None
        if tick is None:
            return
        stamp_ns = tick.stamp_ns
        q, q_dot = generalized_state(*tick.odometry)
        reference = reference_from_wire(*tick.reference)
        control, supervision = self.supervisor.update(q, q_dot, reference, tick.saturated)
        # Sentences are built only on a tick with something to say (a reason, or a fault to
        # clear), not 250 times a second.
        if supervision.reference_reason or supervision.fault_reason or self._faults:
            self._report_supervision(stamp_ns, supervision)
        # wrench_cmd first (the allocator waits for it), then the header-less two: the
        # recorder logs them at the stamp of the wrench_cmd published just before them
        # (topics.HEADERLESS_COMPANIONS).
        self._wrench_pub.publish(cdr.encode_wrench(
            stamp_ns, control.force_body_n, control.torque_body_nm, topics.BODY_FRAME))
        self._eta_pub.publish(cdr.encode_float64(control.eta_hat))
        self._lambda_pub.publish(cdr.encode_float64_array(control.constraint_error))

    def _report_supervision(self, stamp_ns, supervision):
        """The reference and fault statuses of one tick (see _report)."""
        at = f' at t = {stamp_ns * 1e-9:.3f} s'
        self._report('reference', supervision.reference_reason and (
            f'{supervision.reference_reason}{at}: holding the pose, slewing toward the '
            'stream at reference_recovery_speed_mps / _rate_dps'),
            'reference accepted again', Diagnostics.WARN)
        reset = f', eta_hat reset to {self.controller.eta_hat}' if supervision.reset else ''
        self._report('fault', supervision.fault_reason and (
            f'{supervision.fault_reason}{at}: hover-hold commanded{reset}'),
            'controller output is sane again')

    def _report(self, name, sentence, cleared, level=Diagnostics.ERROR):
        """Log + /diagnostics when fault `name` starts (sentence) or clears (sentence None);
        a fault that lasts is said once."""
        if sentence is not None:
            if name in self._faults:
                return
            self._faults[name] = sentence
            # one call site per severity: rclpy refuses to change it between calls of one site
            if level == Diagnostics.ERROR:
                self.get_logger().error(sentence)
            else:
                self.get_logger().warn(sentence)
            self._diagnostics[name].report(level, sentence)
        elif self._faults.pop(name, None) is not None:
            self.get_logger().info(cleared)
            self._diagnostics[name].report(Diagnostics.OK, cleared)

    def _check_odom(self):
        """Realtime watchdog: hover-hold while odom is older than odom_timeout_s (wall)."""
        now_s = time.monotonic()
        if not self._odom_watchdog.expired(now_s):
            return
        stamp_ns = self.get_clock().now().nanoseconds
        # the unallocated of a tick before the gap is not awaited; older inputs are dropped
        self._matcher.failsafe(stamp_ns)
        self._report('odom', f'no odom for {self._odom_watchdog.age_s(now_s):.2f} s (limit '
                     f'odom_timeout_s = {self._odom_watchdog.timeout_s} s): hover-hold '
                     'commanded', None)
        force, torque = self.supervisor.failsafe_wrench
        if self._wrench_pub is not None:    # None: not advertised yet, nobody to hear it
            self._wrench_pub.publish(cdr.encode_wrench(stamp_ns, force, torque,
                                                        topics.BODY_FRAME))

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
