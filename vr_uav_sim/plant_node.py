"""`plant_node` (node 'plant'): owns simulation time and integrates the true vehicle.

Lockstep (default, `mode: lockstep`), tick k at t_k = k * period:
  1. publish /clock(t_k), odom(t_k) (the sensor model's measurement: pose in `world`, twist in
     `base_link`) and actuator_state(t_k) (the actuators as realized, before stepping);
  2. wait for actuator_cmd, wind/wrench and wind/velocity stamped t_k (kept by stamp, never
     "latest");
  3. step the plant `substeps` RK4 steps to t_{k+1} holding them (lockstep.advance,
     the pattern of LockstepLoop.ticks), then tick k+1.
It exits by itself after `duration_s` (code 0). Inputs stamped before the current tick
(a restarted producer's backlog) are dropped.

Lost inputs: an input of tick k missing for `lockstep_timeout_s` of wall time (an input that
has never delivered a message yet: `start_timeout_s`) is named in one
sentence (log and /diagnostics 'plant: inputs' ERROR). With `lost_input_policy: abort` the
plant then exits with code 1; with `continue` the input is declared lost and no longer
awaited: wind/wrench and wind/velocity are replaced by zero, actuator_cmd by the hover-hold
command (stepping.hover_hold_command), and while anything is lost the ticks are paced at real
time (one control period of wall time each). A lost input rejoins when a message stamped at
the current tick arrives (OK on /diagnostics). A returning producer is usually behind (its
round trip is longer than a paced tick, or it works through the backlog of the ticks it
missed, e.g. after a network partition): its first message stamped before the current tick
makes the plant stop flying on for it and hold the current tick until it catches up (logged);
each further message of it restarts the lockstep_timeout_s wait, and if none comes for that
long it is lost again (ERROR) and the ticks are paced on.

Start gate: tick 0 waits until every lockstep topic has had its publishers and subscribers
for GATE_SETTLE_S (ros_node.missing_endpoints; the recorder too if `wait_for_recorder`)
and the plant's own odom and actuator_state writers have matched their readers (the other
producers hold their first output the same way: ros_node.RoleNode.gate_outputs);
`start_timeout_s` bounds the wait (0: forever), with a line every 5 s naming what is still
missing. Lockstep topics are transient local (ros_node.LOCKSTEP_QOS), so a match that
completes after tick 0 still delivers it.

Realtime (`mode: realtime`): a wall-clock timer at control_rate_hz publishes tick k and steps
with the newest inputs received so far (zero-order hold; zero thrust and wind before any).

`latency_log_path` (off when empty) writes, per tick, the wall time in microseconds from the
odom publish to the matching actuator_cmd arriving here.
"""
import math
import sys
import time

from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.duration import Duration
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from vr_uav_msgs_py import cdr, topics
from vr_uav_msgs_py.parameters import PLANT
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
from vr_uav_sim.builders import build_plant, timing
from vr_uav_sim.stepping import advance, hover_hold_command, rotor_speed_radps
from vr_uav_sim.wind import WindSample

SPECS = PLANT
GATE_PERIOD_S = 0.02        # start-gate poll
# The graph must look complete this long before tick 0: the plant sees its own matches only,
# and the other participants' matches (e.g. setpoint -> recorder) settle within this.
GATE_SETTLE_S = 0.5
GATE_REPORT_S = 5.0         # a line naming what is missing, this often
ACK_TIMEOUT = Duration(seconds=2.0)
DIAGNOSTICS_ACK_TIMEOUT = Duration(seconds=5.0)
_ZERO3 = np.zeros(3)


class PlantNode(RoleNode):
    """The truth, the sensor model and sim time; see the module docstring."""

    ROLE = 'plant'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE, SPECS)
        self.timing = timing(self.params)
        self.plant, self.sensors = build_plant(self.params)
        self.done = Future()
        self._tick = 0
        self._commands = {}     # stamp_ns -> (thrust N, alpha rad, beta rad), each (4,)
        self._wrenches = {}     # stamp_ns -> (force N, torque N m), world
        self._velocities = {}   # stamp_ns -> air velocity m/s, world
        self._held = ((np.zeros(topics.ROTOR_COUNT),) * 3, WindSample(_ZERO3, _ZERO3, _ZERO3))
        self._inputs = {topics.ACTUATOR_CMD: self._commands, topics.WIND_WRENCH: self._wrenches,
                        topics.WIND_VELOCITY: self._velocities}
        # What a lost input is replaced by (lost_input_policy: continue).
        self._substitutes = {topics.ACTUATOR_CMD: hover_hold_command(self.plant.vehicle),
                             topics.WIND_WRENCH: (_ZERO3, _ZERO3),
                             topics.WIND_VELOCITY: _ZERO3}
        self._lost = set()
        self._heard = set()         # inputs that have delivered at least one message
        self._catching_up = {}      # lost input whose producer is back -> newest stamp_ns
        self._pacer = None          # wall timer stepping the ticks while an input is lost
        self._stepped_s = 0.0       # wall time of the last step (pacing)
        self._diagnostics = Diagnostics(self, 'plant: inputs')
        self._latency_us = (np.full(self.timing.tick_count, np.nan)   # nan: not measured
                            if self.params['latency_log_path'] else None)
        self._clock_pub = self.create_publisher(Clock, topics.CLOCK, LOCKSTEP_QOS)
        self._odom_pub = self.create_publisher(Odometry, topics.ODOM, LOCKSTEP_QOS)
        self._state_pub = self.create_publisher(JointState, topics.ACTUATOR_STATE, LOCKSTEP_QOS)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        # Inputs arrive as CDR bytes and outputs leave as CDR bytes (vr_uav_msgs_py.cdr).
        self.create_subscription(JointState, topics.ACTUATOR_CMD, self._on_command, LOCKSTEP_QOS,
                                 raw=True)
        self.create_subscription(WrenchStamped, topics.WIND_WRENCH, self._on_wind_wrench,
                                 LOCKSTEP_QOS, raw=True)
        self.create_subscription(Vector3Stamped, topics.WIND_VELOCITY, self._on_wind_velocity,
                                 LOCKSTEP_QOS, raw=True)
        self._created_s = self._gate_report_s = self._started_s = time.monotonic()
        self._progress_s = self._created_s
        self._complete_since_s = None
        self._odom_sent_ns = 0
        self._timer = self.wall_timer(GATE_PERIOD_S, self._check_gate)

    def spin(self):
        super().spin(until=self.done)

    # --- start gate ---------------------------------------------------------------------

    def _check_gate(self):
        with_recorder = self.params['wait_for_recorder']
        missing = missing_endpoints(self, with_recorder) + [
            f'{expected_readers(topic, with_recorder)} readers matched on {topic}'
            for topic, publisher in ((topics.ODOM, self._odom_pub),
                                     (topics.ACTUATOR_STATE, self._state_pub))
            if publisher.get_subscription_count() < expected_readers(topic, with_recorder)]
        now = time.monotonic()
        if not missing:
            if self._complete_since_s is None:
                self._complete_since_s = now
            elif now - self._complete_since_s >= GATE_SETTLE_S:
                self._timer.cancel()
                self._start()
            return
        self._complete_since_s = None
        timeout = self.params['start_timeout_s']
        if timeout and now - self._created_s > timeout:
            self._fail(f'the lockstep graph was not complete within start_timeout_s = '
                       f'{timeout} s; missing: {"; ".join(missing)}')
        elif now - self._gate_report_s > GATE_REPORT_S:
            self._gate_report_s = now
            self.get_logger().info(f'waiting for: {"; ".join(missing)}')

    def _start(self):
        self.get_logger().info(f'graph complete: {self.params["mode"]} run of '
                               f'{self.timing.tick_count} ticks')
        self._started_s = self._progress_s = time.monotonic()
        if self.timing.tick_count == 0:
            self._finish()
        elif self.params['mode'] == 'realtime':
            self._timer = self.wall_timer(self.timing.control_dt_s, self._realtime_tick)
        else:
            self._timer = self.wall_timer(min(1.0, self.params['lockstep_timeout_s'] / 4),
                                          self._watchdog)
            self._publish_tick()

    # --- inputs -------------------------------------------------------------------------

    def _on_command(self, data):
        stamp_ns, thrust, alpha, beta, _ = cdr.decode_actuators(data)
        if self._latency_us is not None and stamp_ns == self._stamp_ns():
            self._latency_us[self._tick] = (time.perf_counter_ns() - self._odom_sent_ns) * 1e-3
        self._receive(topics.ACTUATOR_CMD, stamp_ns, (thrust, alpha, beta))

    def _on_wind_wrench(self, data):
        stamp_ns, force, torque = cdr.decode_wrench(data, topics.WIND_WRENCH)
        self._receive(topics.WIND_WRENCH, stamp_ns, (force, torque))

    def _on_wind_velocity(self, data):
        stamp_ns, velocity = cdr.decode_vector3(data)
        self._receive(topics.WIND_VELOCITY, stamp_ns, velocity)

    def _receive(self, topic, stamp_ns, value):
        """Keep an input by stamp (a stale one is dropped), let a lost one rejoin, step."""
        current_ns = self._stamp_ns()
        self._heard.add(topic)
        if self.params['mode'] == 'lockstep' and stamp_ns < current_ns:
            self._catch_up(topic, stamp_ns)
            return
        self._inputs[topic][stamp_ns] = value
        if (topic in self._lost or topic in self._catching_up) and stamp_ns == current_ns:
            self._lost.discard(topic)
            self._catching_up.pop(topic, None)
            self._stop_pacing()
            sentence = f'{topic} is back at t = {stamp_ns * 1e-9:.3f} s'
            if not self._lost and not self._catching_up:
                sentence += '; every input is back, lockstep resumes'
            self.get_logger().info(sentence)
            self._diagnostics.report(Diagnostics.OK, sentence)
        self._lockstep_step()

    def _catch_up(self, topic, stamp_ns):
        """A stale message of a lost input: its producer is back but behind. Hold the current
        tick for it (no substitute any more); each newer stale message restarts the watchdog's
        wait. Any other stale message is dropped."""
        if topic in self._lost:
            self._lost.discard(topic)
            self._stop_pacing()
            self.get_logger().info(
                f'{topic} resumed at t = {stamp_ns * 1e-9:.3f} s, '
                f'{(self._stamp_ns() - stamp_ns) // self.timing.period_ns} ticks behind: '
                f'holding tick {self._tick} until it catches up')
        elif stamp_ns <= self._catching_up.get(topic, stamp_ns):
            return
        self._catching_up[topic] = stamp_ns
        self._progress_s = time.monotonic()

    def _stop_pacing(self):
        if not self._lost and self._pacer is not None:
            self._pacer.cancel()
            self._pacer = None

    # --- ticks --------------------------------------------------------------------------

    def _stamp_ns(self):
        return self._tick * self.timing.period_ns

    def _publish_tick(self):
        """/clock, odom and actuator_state of the current tick, in that order."""
        stamp_ns = self._stamp_ns()
        odometry = self.sensors.measure()
        realized = self.plant.actuators
        self._clock_pub.publish(cdr.encode_clock(stamp_ns))
        odom = cdr.encode_odom(stamp_ns, odometry.position_m, odometry.quaternion_wxyz,
                                odometry.velocity_body_mps, odometry.angular_velocity_body_radps)
        self._odom_sent_ns = time.perf_counter_ns()
        self._odom_pub.publish(odom)
        self._state_pub.publish(cdr.encode_actuators(
            stamp_ns, realized.thrust_n, realized.alpha_rad, realized.beta_rad,
            rotor_speed_radps(realized.thrust_n, self.plant.vehicle.thrust_coeff),
            realized.tilt_rate_radps))

    def _lockstep_step(self):
        """Step to the next tick once the inputs of this one that are not lost are here
        (and, while one is lost, a control period of wall time has passed)."""
        stamp_ns = self._stamp_ns()
        if self.params['mode'] != 'lockstep' or self.done.done() or not all(
                stamp_ns in inputs for topic, inputs in self._inputs.items()
                if topic not in self._lost):
            return
        if self._lost and time.monotonic() - self._stepped_s < self.timing.control_dt_s:
            return
        command, (force, torque), velocity = (
            inputs.pop(stamp_ns) if topic not in self._lost else self._substitutes[topic]
            for topic, inputs in self._inputs.items())
        self._advance(command, WindSample(force, torque, velocity))
        if not self.done.done():
            self._publish_tick()

    def _realtime_tick(self):
        self._publish_tick()
        self._held = self._newest_inputs()
        self._advance(*self._held)

    def _newest_inputs(self):
        """(command, wind) from the newest stamp of each input; the held ones otherwise."""
        command, wind = self._held
        force, torque = wind.force_world_n, wind.torque_world_nm
        velocity = wind.air_velocity_world_mps
        if self._commands:
            command = self._commands[max(self._commands)]
        if self._wrenches:
            force, torque = self._wrenches[max(self._wrenches)]
        if self._velocities:
            velocity = self._velocities[max(self._velocities)]
        for inputs in (self._commands, self._wrenches, self._velocities):
            inputs.clear()
        return command, WindSample(force, torque, velocity)

    def _advance(self, command, wind):
        advance(self.plant, self.sensors, *command, wind, self.timing.substeps)
        self._tick += 1
        self._progress_s = self._stepped_s = time.monotonic()
        if self._tick % max(1, round(self.timing.control_rate_hz)) == 0:
            self.get_logger().info(f'progress: t = {self._tick * self.timing.control_dt_s:.1f} '
                                   f's of {self.params["duration_s"]} s, real-time factor '
                                   f'{self._real_time_factor():.2f}')
        if self._tick == self.timing.tick_count:
            self._finish()

    def _real_time_factor(self):
        return self._tick * self.timing.control_dt_s / max(time.monotonic() - self._started_s,
                                                           1e-9)

    # --- end ----------------------------------------------------------------------------

    def _watchdog(self):
        timeout = self.params['lockstep_timeout_s']
        waited_s = time.monotonic() - self._progress_s
        if self.done.done() or waited_s <= timeout:
            return
        stamp_ns = self._stamp_ns()
        # An input never heard yet is starting up, not lost: its first sample can wait for
        # the writer's DDS heartbeat (3 s) when the match completed just after it was sent.
        # It gets start_timeout_s (0: forever), as the graph did before tick 0.
        start_timeout = self.params['start_timeout_s'] or math.inf
        missing = [topic for topic, inputs in self._inputs.items()
                   if topic not in self._lost and stamp_ns not in inputs
                   and (topic in self._heard or waited_s > start_timeout)]
        if not missing:
            return
        sentence = (f'lockstep stalled at tick {self._tick} (t = {stamp_ns * 1e-9:.3f} s): no '
                    f'{", ".join(missing)} stamped t within lockstep_timeout_s = {timeout} s')
        if self.params['lost_input_policy'] == 'abort':
            self._diagnostics.report(Diagnostics.ERROR, sentence)
            self._fail(sentence)
            return
        substitutes = ', '.join('hover-hold (m g / 4 per rotor, tilts 0)'
                                if topic == topics.ACTUATOR_CMD else 'zero'
                                for topic in missing)
        sentence += (f'; flying on with {substitutes} in its place, paced at real time, until '
                     'it returns (lost_input_policy continue)')
        self.get_logger().error(sentence)
        self._diagnostics.report(Diagnostics.ERROR, sentence)
        self._lost.update(missing)
        for topic in missing:
            self._catching_up.pop(topic, None)
        if self._pacer is None:
            self._pacer = self.wall_timer(self.timing.control_dt_s, self._lockstep_step)
        self._progress_s = time.monotonic()
        self._lockstep_step()

    def _finish(self):
        wall_s = time.monotonic() - self._started_s
        self._timer.cancel()
        if self._pacer is not None:
            self._pacer.cancel()
        self.get_logger().info(f'finished: {self._tick} ticks, '
                               f'{self._tick * self.timing.control_dt_s:.3f} s of sim time in '
                               f'{wall_s:.3f} s wall, real-time factor '
                               f'{self._real_time_factor():.3f}')
        if self._latency_us is not None:
            np.savetxt(self.params['latency_log_path'], self._latency_us[:self._tick], fmt='%.1f',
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
