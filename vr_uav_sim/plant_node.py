"""`plant_node` (node 'plant'): owns simulation time and integrates the true vehicle.

Lockstep (default, `mode: lockstep`), tick k at t_k = k * period:
  1. publish /clock(t_k), odom(t_k) (the sensor model's measurement: pose in `world`, twist in
     `base_link`) and actuator_state(t_k) (the actuators as realized, before stepping);
  2. wait for actuator_cmd, wind/wrench and wind/velocity stamped t_k (kept by stamp, never
     "latest");
  3. step the plant `substeps` RK4 steps to t_{k+1} holding them (stepping.advance,
     the pattern of LockstepLoop.ticks), then tick k+1.
It exits by itself after `duration_s` (code 0). With `ground.enabled`, a crash on the ground
(vr_uav_sim.rotor_physics) is sent once on plant/crash (latched; stamped at the next tick)
and logged; the truth stays frozen to the end. The per-stamp bookkeeping is
vr_uav_sim.input_book.InputBook (pure, tested in-process); this node wires timers, publishing,
logging and /diagnostics to it. Refused, each counted and said on the log and /diagnostics
('plant: wire', vr_uav_msgs_py.wire_guard) with its stamp and the current tick: an input
stamped before the current tick (a restarted producer's backlog; see below for a lost one),
one stamped after it (no graph node answers a tick not yet published; a foreign writer can),
a second one for the current tick (the first wins), one that does not decode or carries NaN
or inf.

Lost inputs: an input of tick k missing for `lockstep_timeout_s` of wall time (an input that
has never delivered a message yet: `start_timeout_s`) is named in one
sentence (log and /diagnostics 'plant: inputs' ERROR). With `lost_input_policy: abort` the
plant then exits with code 1; with `continue` the input is declared lost and no longer
awaited: wind/wrench and wind/velocity are replaced by zero, actuator_cmd by the hover-hold
command (stepping.hover_hold_command), and while anything is lost the ticks are paced at real
time: one per control period of wall time, on a fixed schedule (a wall timer at the control
period asks the book, which keeps the due times and makes up a lag of up to
input_book.PACE_MAKE_UP_S). A lost input rejoins when a message stamped at
the current tick arrives (OK on /diagnostics). A returning producer is usually behind (its
round trip is longer than a paced tick, or it works through the backlog of the ticks it
missed, e.g. after a network partition): its first message stamped before the current tick
makes the plant stop flying on for it and hold the current tick until it catches up (logged);
each further message of it restarts the lockstep_timeout_s wait, and if none comes for that
long it is lost again (ERROR) and the ticks are paced on.

Start gate: tick 0 waits until every lockstep topic has had its publishers and subscribers
for GATE_SETTLE_S (ros_node.missing_endpoints; the recorder too if `wait_for_recorder`)
and the plant's own odom and actuator_state writers have matched their readers and each of
its three inputs has matched a writer (the other producers hold their first output the same
way: ros_node.RoleNode.gate_outputs), and, if `wait_for_recorder`, the recorder has said on
recorder/ready that each of its lockstep readers has matched a writer on its own side;
`start_timeout_s` bounds the wait (0: forever), with a line every 5 s naming what is still
missing. The nodes' lockstep writers and readers are transient local (ros_node.LOCKSTEP_QOS),
so a match that completes after tick 0 still delivers it; the recorder's readers are
volatile, hence its recorder/ready (heard within READY_FRESH_S, so a recorder gone since does
not count).

Realtime (`mode: realtime`): after the same start gate the plant publishes tick 0 and waits
until each input has answered (a matched producer can still be seconds from its first
message under load, and a short run would fly on zero thrust and wind meanwhile), at most
`start_timeout_s` (then the inputs still silent are named, ERROR; `abort` exits 1,
`continue` starts holding zero thrust and wind for them, OK once the last of them answers);
then it steps with those answers
and a wall-clock timer at control_rate_hz publishes tick k and steps with the newest inputs
received so far (zero-order hold). The real-time factor counts from that start.

`latency_log_path` (off when empty) writes, per tick, the wall time in microseconds from the
odom publish to the matching actuator_cmd arriving here.
"""
import sys
import time

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py.ros_node import (
    LOCKSTEP_QOS,
    Diagnostics,
    RoleNode,
    expected_readers,
    missing_endpoints,
    publish_description,
    run,
)
from vr_uav_msgs_py.ros_params import declare_parameters
from vr_uav_msgs_py.wire_guard import finite
from vr_uav_sim.builders import build_plant, fault_params, timing
from vr_uav_sim.errors import SimError
from vr_uav_sim.input_book import InputBook, Level, plant_inputs
from vr_uav_sim.stepping import advance
from vr_uav_sim.wind import WindSample

GATE_PERIOD_S = 0.02        # start-gate poll
# The graph must look complete this long before tick 0: the plant sees its own matches only,
# and the other participants' matches (e.g. setpoint -> recorder) settle within this.
GATE_SETTLE_S = 0.5
GATE_REPORT_S = 5.0         # a line naming what is missing, this often
# recorder/ready counts if heard within this (the recorder says it every 0.1 s while so), s
READY_FRESH_S = 0.5
ACK_TIMEOUT = Duration(seconds=2.0)
DIAGNOSTICS_ACK_TIMEOUT = Duration(seconds=5.0)


def _decode_command(data):
    stamp_ns, thrust, alpha, beta, _ = cdr.decode_actuators(data)
    return stamp_ns, (thrust, alpha, beta)


def _decode_wind_wrench(data):
    stamp_ns, force, torque = cdr.decode_wrench(data, topics.WIND_WRENCH)
    return stamp_ns, (force, torque)


# topic -> (message class, decoder of CDR bytes to (stamp_ns, the book's value)); no graph
# node sends NaN or inf, so a message carrying one is dropped and said (wire_guard.finite).
DECODERS = {topics.ACTUATOR_CMD: (JointState, _decode_command),
            topics.WIND_WRENCH: (WrenchStamped, _decode_wind_wrench),
            topics.WIND_VELOCITY: (Vector3Stamped, cdr.decode_vector3)}


class PlantNode(RoleNode):
    """The truth, the sensor model and sim time; see the module docstring."""

    ROLE = 'plant'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE)
        self.timing = timing(self.params)
        self.plant, self.sensors = build_plant(self.params)
        self.done = Future()
        self.book = InputBook(
            plant_inputs(self.plant.vehicle, topics.ACTUATOR_CMD, topics.WIND_WRENCH,
                         topics.WIND_VELOCITY),
            self.timing.period_ns, lockstep=self.params['mode'] == 'lockstep',
            lockstep_timeout_s=self.params['lockstep_timeout_s'],
            start_timeout_s=self.params['start_timeout_s'],
            lost_input_policy=self.params['lost_input_policy'])
        self._pacer = None          # wall timer stepping the ticks while an input is lost
        self._diagnostics = Diagnostics(self, 'plant: inputs')
        self._latency_us = (np.full(self.timing.tick_count, np.nan)   # nan: not measured
                            if self.params['latency_log_path'] else None)
        self._clock_pub = self.create_publisher(Clock, topics.CLOCK, LOCKSTEP_QOS)
        self._odom_pub = self.create_publisher(Odometry, topics.ODOM, LOCKSTEP_QOS)
        self._state_pub = self.create_publisher(JointState, topics.ACTUATOR_STATE, LOCKSTEP_QOS)
        self._crash_pub = (self.create_publisher(Vector3Stamped, topics.CRASH,
                                                 topics.qos_for(topics.CRASH))
                           if self.plant.ground.enabled else None)
        self._crash_sent = False
        self._description_pub = publish_description(self, self.ROLE, self.params)
        # Inputs arrive as CDR bytes and outputs leave as CDR bytes (vr_uav_msgs_py.cdr).
        self._inputs = {topic: self.subscribe_raw(msg_class, topic, finite(decode, topic),
                                                  self._receiver(topic))
                        for topic, (msg_class, decode) in DECODERS.items()}
        self._ready_sub = None
        self._ready_heard_s = None      # monotonic s of the last recorder/ready
        if self.params['wait_for_recorder']:
            self._ready_sub = self.create_subscription(
                topics.RECORDER_READY_CLASS, topics.RECORDER_READY, self._on_recorder_ready,
                topics.qos_for(topics.RECORDER_READY))
        self._created_s = self._gate_report_s = self._started_s = time.monotonic()
        self._complete_since_s = None
        self._awaiting_answers = False   # realtime: tick 0 is out, not every input answered
        self._silent_at_start = set()    # realtime: inputs started without (continue)
        self._odom_sent_ns = 0
        self._timer = self.wall_timer(GATE_PERIOD_S, self._check_gate)
        self._fault_diagnostics = Diagnostics(self, 'plant: faults')
        self.add_on_set_parameters_callback(self._check_fault)
        self.add_post_set_parameters_callback(self._apply_fault)

    # --- run-time fault injection (issue 21) ------------------------------------------

    @staticmethod
    def _fault_changes(parameters):
        return {p.name: p.value for p in parameters if p.name.startswith('faults.')}

    def _check_fault(self, parameters):
        """On-set: the new faults.* must make a valid RotorFault (one sentence if not)."""
        changes = self._fault_changes(parameters)
        if changes:
            try:
                fault_params({**self.params, **changes})
            except SimError as error:
                return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_fault(self, parameters):
        """Post-set: the truth takes the fault from its next plant step at or after at_s."""
        changes = self._fault_changes(parameters)
        if not changes:
            return
        self.params.update(changes)
        fault = fault_params(self.params)
        self.plant.set_fault(fault)
        sentence = (f'rotor fault set at t = {self.plant.time_s:.3f} s: ' + (
            f'rotor {fault.rotor} makes {fault.thrust_fraction:g} of its commanded thrust '
            f'from t = {fault.at_s:.3f} s' if fault.enabled else 'no fault'))
        self.get_logger().warning(sentence)
        self._fault_diagnostics.report(Diagnostics.WARN if fault.enabled else Diagnostics.OK,
                                       sentence)

    def spin(self):
        super().spin(until=self.done)

    # --- start gate ---------------------------------------------------------------------

    def _on_recorder_ready(self, _msg):
        self._ready_heard_s = time.monotonic()

    def _check_gate(self):
        with_recorder = self.params['wait_for_recorder']
        missing = missing_endpoints(self, with_recorder) + [
            f'{expected_readers(topic, with_recorder)} readers matched on {topic}'
            for topic, publisher in ((topics.ODOM, self._odom_pub),
                                     (topics.ACTUATOR_STATE, self._state_pub))
            if publisher.get_subscription_count() < expected_readers(topic, with_recorder)] + [
            # matched, not only discovered: a realtime run goes at once, whoever is not
            # matched yet misses its first ticks (a 2 s run under load once had no wind)
            f'a writer matched on {topic}' for topic, subscription in self._inputs.items()
            if subscription.get_publisher_count() < 1]
        now = time.monotonic()
        if with_recorder and (self._ready_heard_s is None
                              or now - self._ready_heard_s > READY_FRESH_S):
            missing.append('the recorder ready (each of its lockstep readers matched a '
                           f'writer; {topics.RECORDER_READY})')
        if not missing:
            if self._complete_since_s is None:
                self._complete_since_s = now
            elif now - self._complete_since_s >= GATE_SETTLE_S:
                self._timer.cancel()
                self._start()
            return
        self._complete_since_s = None
        if self._still_waiting(now, self._created_s, f'waiting for: {"; ".join(missing)}'):
            return
        self._fail(f'the lockstep graph was not complete within start_timeout_s = '
                   f'{self.params["start_timeout_s"]} s; missing: {"; ".join(missing)}')

    def _still_waiting(self, now, since_s, sentence):
        """True while a wait begun at since_s (monotonic s) is within start_timeout_s (0:
        forever); says `sentence` every GATE_REPORT_S meanwhile."""
        timeout = self.params['start_timeout_s']
        if timeout and now - since_s > timeout:
            return False
        if now - self._gate_report_s > GATE_REPORT_S:
            self._gate_report_s = now
            self.get_logger().info(sentence)
        return True

    def _start(self):
        self.get_logger().info(f'graph complete: {self.params["mode"]} run of '
                               f'{self.timing.tick_count} ticks')
        self._started_s = time.monotonic()
        if self._ready_sub is not None:     # only the start waits for it
            self.destroy_subscription(self._ready_sub)
            self._ready_sub = None
        self.book.start(self._started_s)
        if self.timing.tick_count == 0:
            self._finish()
        elif not self.book.lockstep:
            self._publish_tick()
            self._awaiting_answers = True
            self._gate_report_s = self._started_s
            self._timer = self.wall_timer(GATE_PERIOD_S, self._await_first_answers)
        else:
            self._timer = self.wall_timer(min(1.0, self.params['lockstep_timeout_s'] / 4),
                                          self._watchdog)
            self._publish_tick()

    # --- inputs -------------------------------------------------------------------------

    def _receiver(self, topic):
        def on_message(stamp_ns, value):
            arrived_ns = time.perf_counter_ns()
            receipt = self.book.receive(topic, stamp_ns, value, time.monotonic())
            if receipt.refused is not None:
                self.wire.drop(topic, receipt.refused)
                return
            if (topic == topics.ACTUATOR_CMD and self._latency_us is not None
                    and stamp_ns == self.book.stamp_ns
                    and self.book.tick < self.timing.tick_count):
                self._latency_us[self.book.tick] = (arrived_ns - self._odom_sent_ns) * 1e-3
            self._say(receipt.reports)
            if self.book.lockstep:
                self._lockstep_step()
            elif self._awaiting_answers and not self.book.unheard:
                self._await_first_answers(last=topic)
            elif topic in self._silent_at_start:
                self._silent_at_start.discard(topic)
                sentence = f'{topic} answered at last (t = {stamp_ns * 1e-9:.3f} s)'
                self.get_logger().info(sentence)
                if not self._silent_at_start:
                    self._diagnostics.report(Diagnostics.OK, sentence)
        return on_message

    def _say(self, reports):
        """Log each report; OK and ERROR ones on /diagnostics too."""
        for report in reports:
            if report.level is Level.ERROR:
                self.get_logger().error(report.sentence)
                self._diagnostics.report(Diagnostics.ERROR, report.sentence)
                continue
            self.get_logger().info(report.sentence)
            if report.level is Level.OK:
                self._diagnostics.report(Diagnostics.OK, report.sentence)
        self._sync_pacer()

    def _sync_pacer(self):
        """While an input is lost a wall timer steps the ticks (a lost input sends nothing);
        the book says when a tick is due."""
        if self.book.pacing and self._pacer is None:
            self._pacer = self.wall_timer(self.timing.control_dt_s, self._lockstep_step)
        elif not self.book.pacing and self._pacer is not None:
            self._pacer.cancel()
            self._pacer = None

    # --- ticks --------------------------------------------------------------------------

    def _publish_tick(self):
        """/clock, odom and actuator_state of the current tick, in that order."""
        stamp_ns = self.book.stamp_ns
        odometry = self.sensors.measure()
        realized = self.plant.actuators
        self._clock_pub.publish(cdr.encode_clock(stamp_ns))
        odom = cdr.encode_odom(stamp_ns, odometry.position_m, odometry.quaternion_wxyz,
                                odometry.velocity_body_mps, odometry.angular_velocity_body_radps)
        self._odom_sent_ns = time.perf_counter_ns()
        self._odom_pub.publish(odom)
        self._state_pub.publish(cdr.encode_actuators(
            stamp_ns, realized.thrust_n, realized.alpha_rad, realized.beta_rad,
            self.plant.rotor_speeds_radps, realized.tilt_rate_radps))

    def _lockstep_step(self):
        """Step to the next tick once the book hands out this one's inputs."""
        if self.done.done():
            return
        values = self.book.take(time.monotonic())
        if values is None:
            return
        self._advance(*values)
        if not self.done.done():
            self._publish_tick()

    def _await_first_answers(self, last=None):
        """Realtime: the wall clock starts once every input has answered tick 0: polled
        (the timeout), and called by the receiver with `last`, the input whose answer
        completed them (every answer comes through it, so the poll never finds them all)."""
        if not self._awaiting_answers or self.done.done():
            return
        unheard = self.book.unheard
        now = time.monotonic()
        if unheard and self._still_waiting(now, self._started_s, 'waiting for the first answer '
                                           f'to tick 0 on: {", ".join(unheard)}'):
            return
        self._awaiting_answers = False
        self._timer.cancel()
        if unheard:
            sentence = (f'no answer to tick 0 on {", ".join(unheard)} within start_timeout_s '
                        f'= {self.params["start_timeout_s"]} s')
            self._diagnostics.report(Diagnostics.ERROR, sentence)
            if self.params['lost_input_policy'] == 'abort':
                self._fail(sentence)
                return
            self.get_logger().error(f'{sentence}; starting with zero thrust and wind in its '
                                    'place (lost_input_policy continue)')
            self._silent_at_start = set(unheard)
        else:
            self.get_logger().info(f'every input answered tick 0 in {now - self._started_s:.3f}'
                                   f' s (the last: {last}): the wall clock starts')
        # This first step flies tick 0's period: the real-time factor counts it.
        self._started_s = now - self.timing.control_dt_s
        self._advance(*self.book.take_newest())
        if not self.done.done():
            self._timer = self.wall_timer(self.timing.control_dt_s, self._realtime_tick)

    def _realtime_tick(self):
        self._publish_tick()
        self._advance(*self.book.take_newest())

    def _advance(self, command, wrench, velocity):
        """Step the plant through one control period; the book's tick has moved on."""
        advance(self.plant, self.sensors, *command, WindSample(*wrench, velocity),
                self.timing.substeps)
        if self.plant.crash is not None and not self._crash_sent:   # once, at the next tick
            self._crash_sent = True
            self._crash_pub.publish(cdr.encode_vector3(
                self.book.stamp_ns, (*self.plant.crash, 0.0), topics.WORLD_FRAME))
            self.get_logger().error(f'crashed on the ground at t = {self.plant.crash[0]:.3f} s '
                                    f'at {self.plant.crash[1]:.2f} m/s: the truth is frozen')
        tick = self.book.tick
        if tick % max(1, round(self.timing.control_rate_hz)) == 0:
            self.get_logger().info(f'progress: t = {tick * self.timing.control_dt_s:.1f} '
                                   f's of {self.params["duration_s"]} s, real-time factor '
                                   f'{self._real_time_factor():.2f}')
        if tick == self.timing.tick_count:
            self._finish()

    def _real_time_factor(self):
        return self.book.tick * self.timing.control_dt_s / max(
            time.monotonic() - self._started_s, 1e-9)

    # --- end ----------------------------------------------------------------------------

    def _watchdog(self):
        if self.done.done():
            return
        verdict = self.book.check(time.monotonic())
        if verdict.fail is not None:
            self._diagnostics.report(Diagnostics.ERROR, verdict.fail)
            self._fail(verdict.fail)
            return
        self._say(verdict.reports)
        if verdict.reports:
            self._lockstep_step()

    def _finish(self):
        wall_s = time.monotonic() - self._started_s
        self._timer.cancel()
        if self._pacer is not None:
            self._pacer.cancel()
        tick = self.book.tick
        self.get_logger().info(f'finished: {tick} ticks, '
                               f'{tick * self.timing.control_dt_s:.3f} s of sim time in '
                               f'{wall_s:.3f} s wall, real-time factor '
                               f'{self._real_time_factor():.3f}')
        if self._latency_us is not None:
            np.savetxt(self.params['latency_log_path'], self._latency_us[:tick], fmt='%.1f',
                       header='odom publish -> actuator_cmd arrival at the plant, us, per tick')
        for publisher in (self._clock_pub, self._odom_pub, self._state_pub):
            publisher.wait_for_all_acked(ACK_TIMEOUT)
        self.done.set_result(True)

    def _fail(self, sentence):
        self.get_logger().error(sentence)
        self._timer.cancel()
        # The process ends next: a /diagnostics status just published must be delivered first
        # (a lost sample is repeated at the next DDS heartbeat, 3 s).
        self._diagnostics.flush(DIAGNOSTICS_ACK_TIMEOUT)
        self.exit_code = 1
        self.done.set_result(False)


def main(args=None):
    return run(PlantNode, args)


if __name__ == '__main__':
    sys.exit(main())
