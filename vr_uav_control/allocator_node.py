"""`allocator_node` (node 'allocator'): wrench_cmd -> per-rotor thrust and tilts, with limits.

For each wrench_cmd stamped t_k (`base_link` axes) it publishes actuator_cmd (JointState:
thrust N and rotor speed rad/s per rotor, tilts alpha, beta rad) and allocator/unallocated
(the part of the command the limits refused, `base_link`), both stamped t_k. `vehicle_kind`
quav locks the tilts at 0.

A non-finite wrench_cmd never reaches the rotors: the node publishes the hover-hold command
(thrust m g / 4 per rotor, tilts 0), reports the whole command as unallocated, logs the
sentence and reports it on /diagnostics ('allocator: wrench_cmd', ERROR) when the fault
starts (and OK when it clears).

A limited solve that fails (allocator.FALLBACK: the QP's status was not optimal, its
iterations ran out, or its answer broke a constraint) sends the safe answer (W^+ w clipped into
the limits), logs a warning and publishes a /diagnostics WARN 'allocator: solver' with the
solver's status and the allocator's count `allocator_fallbacks` (metrics.json reads it). Which
limit binds per rotor (thrust floor, thrust ceiling, alpha, beta) is published as the
/diagnostics status 'allocator: saturation' whenever it changes, from the first tick
a limit binds on (PX4 control_allocator_status
style: one key/value per rotor).

Rotor failures (issue 21): the node reads actuator_state (the realized rotor speeds, ESC
telemetry) and judges a rotor failed when its speed stays below the command (rotor_fault,
the same core as the offline runner and the batched engine); in lockstep wrench_cmd(t_k) is
answered once actuator_state(t_k) is in. `failed_rotors` (run-time settable, annunciated) sets
the rotors flown without from the next tick. Each change is one log sentence and a
/diagnostics ERROR ('allocator: rotors') naming the rotors, the time and what the remaining
rotors can no longer do; the hover-hold is computed for the rotors that remain.

In realtime mode a wall-clock watchdog publishes the same hover-hold at the control rate,
stamped with the latest /clock, once no wrench_cmd has come for wrench_timeout_s
('allocator: wrench_cmd stale' ERROR), until wrench_cmd returns (OK); it arms at the first
wrench_cmd stamped after the first one (safety.Watchdog: the plant's hold of tick 0 at the
start is not an outage). In lockstep the plant judges lost inputs (plant_node:
lost_input_policy).
"""
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from sensor_msgs.msg import JointState

from vr_uav_control.allocation_qp import FLAG_NAMES, describe_flags
from vr_uav_control.allocator import FALLBACK, fallback_sentence, judged_failed_sentence
from vr_uav_control.errors import ControlError
from vr_uav_control.rotor_fault import check_failed_rotors
from vr_uav_control.safety import Watchdog
from vr_uav_control.scenario import build_allocator
from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS, Diagnostics, RoleNode, publish_description, run
from vr_uav_msgs_py.ros_params import declare_parameters
from vr_uav_sim.builders import timing, vehicle
from vr_uav_sim.stepping import rotor_speed_radps

STATUS = 'allocator: wrench_cmd'
STALE_STATUS = 'allocator: wrench_cmd stale'
ROTOR_STATUS = conv.ALLOCATOR_ROTORS_STATUS_NAME


class AllocatorNode(RoleNode):
    """wrench_cmd(t_k) -> actuator_cmd(t_k), allocator/unallocated(t_k)."""

    ROLE = 'allocator'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        self.allocator = build_allocator(self.params)
        config = vehicle(self.params)
        self._thrust_coeff = config.thrust_coeff
        self._holding = False
        self._stale = False
        self._pending = []      # wrench_cmd messages held until the output gate opens
        self._command_pub = self.create_publisher(JointState, topics.ACTUATOR_CMD, LOCKSTEP_QOS)
        self._unallocated_pub = self.create_publisher(WrenchStamped, topics.UNALLOCATED,
                                                      LOCKSTEP_QOS)
        self._diagnostics = Diagnostics(self, STATUS)
        self._stale_diagnostics = Diagnostics(self, STALE_STATUS)
        self._status_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                 topics.qos_for(topics.DIAGNOSTICS))
        # The per-rotor saturation flags last published: none bind at the start, so a run
        # that never saturates publishes no saturation status.
        self._binding = (0,) * topics.ROTOR_COUNT
        self._watchdog = Watchdog(self.params['wrench_timeout_s'])
        if self.params['mode'] == 'realtime':
            self._watchdog_timer = self.wall_timer(timing(self.params).control_dt_s,
                                                   self._check_fresh)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self.gate_outputs({topics.ACTUATOR_CMD: self._command_pub,
                           topics.UNALLOCATED: self._unallocated_pub},
                          self.params['wait_for_recorder'], self._allocate_pending)
        self._answered_ns = -1  # lockstep: the newest wrench_cmd stamp answered
        self._speeds = {}       # lockstep: actuator_state stamp -> realized rotor speeds
        self._parked = {}       # lockstep: wrench_cmd waiting for its tick's actuator_state
        self._latest_speed = None
        self._rotor_diagnostics = Diagnostics(self, ROTOR_STATUS)
        self.add_on_set_parameters_callback(self._check_failed_rotors)
        self.add_post_set_parameters_callback(self._apply_failed_rotors)
        self.subscribe_raw(JointState, topics.ACTUATOR_STATE, cdr.decode_actuators,
                           self._on_state)
        # wrench_cmd arrives as CDR bytes (decoded in the wire guard) and the outputs leave as
        # CDR bytes (vr_uav_msgs_py.cdr).
        self.subscribe_raw(WrenchStamped, topics.WRENCH_CMD, cdr.decode_wrench, self._on_wrench)

    def _on_wrench(self, stamp_ns, force, torque):
        """One wrench_cmd per tick, in stamp order: in lockstep a stamp at or before the one
        answered last is another writer's or a replay, and is refused (wire guard)."""
        if self.params['mode'] == 'lockstep':
            if stamp_ns <= self._answered_ns:
                self.wire.drop(topics.WRENCH_CMD, f'stamped t = {stamp_ns * 1e-9:.3f} s, not '
                               f'after the tick already answered (t = '
                               f'{self._answered_ns * 1e-9:.3f} s)')
                return
            self._answered_ns = stamp_ns
        self._watchdog.feed(time.monotonic(), stamp_ns)
        if self._stale:
            self._stale = False
            self.get_logger().info('wrench_cmd is back')
            self._stale_diagnostics.report(Diagnostics.OK, 'wrench_cmd is back')
        if not self.outputs_matched:
            self._pending.append((stamp_ns, force, torque))
            return
        self._allocate(stamp_ns, force, torque)

    def _allocate_pending(self):
        for wrench in self._pending:
            self._allocate(*wrench)
        self._pending.clear()

    def _on_state(self, stamp_ns, thrust, alpha, beta, speed):
        """actuator_state(t_k): kept for wrench_cmd(t_k) (lockstep) or as the newest."""
        self._latest_speed = speed
        if self.params['mode'] != 'lockstep':
            return
        if stamp_ns <= self._answered_ns and stamp_ns not in self._parked:
            return                               # a tick already answered (stale, replayed)
        self._speeds.setdefault(stamp_ns, speed)   # the first of a stamp wins
        parked = self._parked.pop(stamp_ns, None)
        if parked is not None:
            self._allocate(stamp_ns, *parked)

    def _observe(self, stamp_ns, force, torque):
        """The detector's look at this tick's actuator_state; False: wait for it (lockstep)."""
        if self.params['mode'] == 'lockstep':
            speed = self._speeds.pop(stamp_ns, None)
            for old in [s for s in self._speeds if s < stamp_ns]:
                del self._speeds[old]
            if speed is None:
                self._parked[stamp_ns] = (force, torque)
                return False
        else:   # realtime: each actuator_state is judged once (a stale one never again)
            speed, self._latest_speed = self._latest_speed, None
        if speed is not None:
            rotors = self.allocator.observe(stamp_ns * 1e-9, speed)
            if rotors:
                self._say_rotors(judged_failed_sentence(rotors, stamp_ns * 1e-9,
                                                        self.allocator.capability), stamp_ns)
        return True

    def _say_rotors(self, sentence, stamp_ns=None):
        """Log and /diagnostics 'allocator: rotors', stamped stamp_ns (the tick judged, as the
        offline bag has it) or, for a parameter set between ticks, the node's sim time."""
        if self.allocator.failed_rotors:
            self.get_logger().error(sentence)
            self._rotor_diagnostics.report(Diagnostics.ERROR, sentence, stamp_ns)
        else:
            self.get_logger().info(sentence)
            self._rotor_diagnostics.report(Diagnostics.OK, sentence, stamp_ns)

    def _check_failed_rotors(self, parameters):
        """On-set: failed_rotors entries within 1-4, no repeats (one sentence if not)."""
        for parameter in parameters:
            if parameter.name == 'failed_rotors':
                try:
                    check_failed_rotors(list(parameter.value), ControlError)
                except ControlError as error:
                    return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_failed_rotors(self, parameters):
        """Post-set: the allocator flies without them from the next tick."""
        for parameter in parameters:
            if parameter.name == 'failed_rotors':
                self.allocator.set_failed_rotors(list(parameter.value))
                rotors = list(self.allocator.failed_rotors)
                self._say_rotors(f'failed_rotors set to {rotors} after t = '
                                 f'{max(self._answered_ns, 0) * 1e-9:.3f} s: '
                                 f'{self.allocator.capability}')

    def _allocate(self, stamp_ns, force, torque):
        if not self._observe(stamp_ns, force, torque):
            return
        try:
            allocation = self.allocator.allocate(force, torque)
        except ControlError as error:
            self._hold_hover(stamp_ns, force, torque, error)
            return
        if self._holding:
            self._holding = False
            self._diagnostics.report(Diagnostics.OK, 'wrench_cmd is finite again')
        self._publish(stamp_ns, allocation.thrust_n, allocation.alpha_rad, allocation.beta_rad,
                      allocation.unallocated[:3], allocation.unallocated[3:])
        if allocation.status.startswith(FALLBACK):
            self._report_fallback(stamp_ns, allocation.status.removeprefix(FALLBACK))
        if allocation.binding is not None:
            self._report_binding(stamp_ns, allocation.binding)

    def _report_fallback(self, stamp_ns, solver_status):
        fallbacks = self.allocator.fallbacks
        sentence = fallback_sentence(solver_status, stamp_ns, fallbacks)
        self.get_logger().warning(sentence, throttle_duration_sec=1.0)
        self._status_pub.publish(conv.allocator_fallback_to_msg(
            stamp_ns, sentence, solver_status, fallbacks, self.get_namespace()))

    def _report_binding(self, stamp_ns, flags):
        """The per-rotor saturation status, when it changed since the last one."""
        binding = tuple(int(flag) for flag in flags)
        if binding == self._binding:
            return
        self._binding = binding
        rotor_limits = [' + '.join(name for bit, name in FLAG_NAMES if flag & bit)
                        for flag in binding]
        self._status_pub.publish(conv.allocator_saturation_to_msg(
            stamp_ns, describe_flags(binding), rotor_limits, self.get_namespace()))

    def _hold_hover(self, stamp_ns, force, torque, error):
        thrust, alpha, beta = self.allocator.hover_hold()
        self._publish(stamp_ns, thrust, alpha, beta, force, torque)
        sentence = f'{error}: holding {self._hover_words()} at t = {stamp_ns * 1e-9:.3f} s'
        self.get_logger().error(sentence, throttle_duration_sec=1.0)
        if not self._holding:
            self._holding = True
            self._diagnostics.report(Diagnostics.ERROR, sentence)

    def _hover_words(self):
        """'hover thrust 16.489 N per rotor with tilts 0', or the remaining rotors' hover."""
        thrust, alpha, beta = self.allocator.hover_hold()
        if not self.allocator.failed_rotors:
            return f'hover thrust {thrust[0]:.3f} N per rotor with tilts 0'
        return (f'hover on the remaining rotors (thrust {", ".join(f"{t:.3f}" for t in thrust)} '
                f'N, alpha {", ".join(f"{a:.3f}" for a in alpha)} rad, beta '
                f'{", ".join(f"{b:.3f}" for b in beta)} rad)')

    def _check_fresh(self):
        """Realtime watchdog: hover-hold while wrench_cmd is older than wrench_timeout_s."""
        now_s = time.monotonic()
        if not self._watchdog.expired(now_s):
            return
        thrust, alpha, beta = self.allocator.hover_hold()
        sentence = (f'no wrench_cmd for {self._watchdog.age_s(now_s):.2f} s (limit '
                    f'wrench_timeout_s = {self._watchdog.timeout_s} s): holding '
                    f'{self._hover_words()}')
        self.get_logger().error(sentence, throttle_duration_sec=1.0)
        if not self._stale:
            self._stale = True
            self._stale_diagnostics.report(Diagnostics.ERROR, sentence)
        self._publish_command(self.get_clock().now().nanoseconds, thrust, alpha, beta)

    def _publish_command(self, stamp_ns, thrust, alpha, beta):
        self._command_pub.publish(cdr.encode_actuators(
            stamp_ns, thrust, alpha, beta, rotor_speed_radps(thrust, self._thrust_coeff)))

    def _publish(self, stamp_ns, thrust, alpha, beta, unallocated_force, unallocated_torque):
        self._publish_command(stamp_ns, thrust, alpha, beta)
        self._unallocated_pub.publish(cdr.encode_wrench(
            stamp_ns, unallocated_force, unallocated_torque, topics.BODY_FRAME))


def main(args=None):
    return run(AllocatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
