"""The batched engine: N lockstep runs advanced together, one numpy lane per run.

Each run is built exactly as `LockstepLoop` builds it (the same builders, from its own merged
parameters: seed, wind, uncertainty profile, gains, controller and vehicle kind, sensor and
actuator models), then its numbers are stacked into lanes and every tick runs the shared
equations of the scalar cores (`vr_uav_sim.lanes`) on arrays of shape (N,):

- open-loop inputs come from each run's own scalar objects, sampled once per tick before the
  loop (`vr_uav_control.batch_inputs`, cached per process): the wind (`sample`), the mission
  reference (sample -> wire -> reference, as the graph passes it) and the reference guard (it
  only reads the reference stream), and the sensor noise draws (the same Generator calls,
  drawn ahead);
- the closed loop is vectorized: sensors (delay, noise), Euler kinematics, the supervisor's
  checks, the three control laws (and the QUAV's collective thrust), the pseudo-inverse and
  QUAV allocation, actuator dynamics, RK4 with drag and the time-varying truth, and for
  runs that have them the rotor physics and the ground (vr_uav_sim.rotor_physics: a batch
  with such a run steps every lane both ways and keeps each lane's own);
- a tick where the pseudo-inverse answer of a run breaks a limit (the allocator's inner
  approximation, `allocation_qp.inside_lanes` on lanes) is solved for that run alone by its own
  `Allocator.allocate_limited` (the same QP solver and warm-start state as the scalar run).

So lane i is bit-for-bit the scalar run i (test/test_batch.py). Every run of a batch must
share the timing (control rate, plant step, duration). A lane's RunRecord gives its
FlightLog and metrics.json object without a bag (`vr_uav_control.batch_results`).

Early stop (the tuner only; campaigns and vr_uav_compare run every run to its end):
`run(stop_position_error_m=B, stop_saturated_ticks=S)` retires a lane at the first tick whose
odometry is farther than B m from the reference position (or non-finite), or at which it has
been saturated on S ticks: from that tick on it gets no limited solves (the costly part of a
lost run) and its record rows are NaN; `RunRecord.stopped_tick` says where. Rows before the
stop are the full run's, bit for bit, and the other lanes are unchanged (test/test_tune.py).
"""
from dataclasses import dataclass

import numpy as np

from vr_uav_control.allocation_qp import inside_lanes
from vr_uav_control.allocator import (
    SATURATION_TOLERANCE,
    AllocationRows,
    pinv_allocation_lanes,
    quav_allocation_lanes,
)
from vr_uav_control.batch_inputs import open_loop_inputs, trajectory_inputs
from vr_uav_control.controllers import (
    LawConstants,
    Reference,
    adapted_eta,
    collective_thrust_force,
    constraint_following_acceleration,
    servo_terms,
    smc_acceleration,
)
from vr_uav_control.errors import ControlError
from vr_uav_control.kinematics import generalized_state_lanes
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.mission import failed_from_command
from vr_uav_control.model import body_wrench_values, inverse_dynamics_values, term_lanes
from vr_uav_control.rotor_fault import RotorFaultDetector
from vr_uav_sim import rotor_physics
from vr_uav_sim.actuators import rotor_lag, servo
from vr_uav_sim.lanes import LANES, matvec3_transposed, norm, rotation_values
from vr_uav_sim.plant import physical_inputs, rk4_step, rotor_sums
from vr_uav_sim.sensors import noisy_values
from vr_uav_sim.stepping import rotor_speed_radps
from vr_uav_sim.vehicle import REACTION_SIGNS, clip


def stack(values):
    """Lanes (N,) of one number per run."""
    return np.array(values, dtype=float)


def _lanes_of(array):
    """(N, a, b, ...) -> nested lists [a][b]... of (N,) arrays."""
    if array.ndim == 1:
        return array
    return [_lanes_of(array[:, index]) for index in range(array.shape[1])]


@dataclass
class RunRecord:
    """What a run's metrics read, per tick (the bag topics flight_log turns into a FlightLog):
    odom position (n, 3) and quaternion (n, 4), commanded thrust (n, 4), eta_hat (n,) and the
    unallocated wrench (n, 6); engine-only: `failsafe` (n,) ticks the supervisor sent
    hover-hold, `stopped_tick` the tick an early stop retired the run at (None: ran to the
    end; its rows from there on are NaN)."""

    position_m: np.ndarray
    quaternion_wxyz: np.ndarray
    thrust_n: np.ndarray
    eta_hat: np.ndarray
    unallocated: np.ndarray
    failsafe: np.ndarray = None
    stopped_tick: int | None = None
    crash: tuple | None = None   # (tick of plant/crash, crash s, touch-down speed m/s)

    def head(self, ticks):
        """The record of the first `ticks` ticks."""
        return RunRecord(self.position_m[:ticks], self.quaternion_wxyz[:ticks],
                         self.thrust_n[:ticks], self.eta_hat[:ticks], self.unallocated[:ticks],
                         None if self.failsafe is None else self.failsafe[:ticks],
                         self.stopped_tick,
                         self.crash if self.crash is None or self.crash[0] < ticks else None)


class BatchLoop:
    """N runs, each from its merged parameters (read_params_files + the runner's options),
    resolved for its nodes in `namespace`; `run()` advances them all to the end."""

    def __init__(self, merged_runs, namespace):
        if not merged_runs:
            raise ControlError('a batch needs at least one run')
        self.loops = [LockstepLoop(merged, namespace) for merged in merged_runs]
        self.timing = self.loops[0].timing
        for index, loop in enumerate(self.loops):
            if loop.timing != self.timing:
                raise ControlError(f'batch run {index}: its timing {loop.timing} differs from '
                                   f'run 0 ({self.timing}); a batch shares one timing')
        self.size = len(self.loops)
        (self.wind, self.reference_rows, self.flown, self.unguided,
         self.noise) = open_loop_inputs(self.loops, self.timing.tick_count)
        self._stack_plant()
        self._stack_control()

    # --- set-up -----------------------------------------------------------------------

    def _stack_plant(self):
        plants = [loop.plant for loop in self.loops]
        self.x = [np.array(lane) for lane in _lanes_of(np.array([p.state for p in plants]))]
        vehicles = [plant.vehicle for plant in plants]
        self.rotor_positions = _lanes_of(np.array([v.rotor_positions_body_m for v in vehicles]))
        self.signs = REACTION_SIGNS.tolist()
        self.inv_sf = stack([1.0 / v.thrust_coeff for v in vehicles])
        self.gravity = stack([v.gravity_mps2 for v in vehicles])
        self.truth_terms = [
            [stack([getattr(term, name) for term in terms]) for name in
             ('base', 'amplitude', 'frequency_radps', 'phase_rad')]
            for terms in zip(*(p.uncertainty.terms() for p in plants), strict=True)]
        drag = [p.drag_values for p in plants]
        self.drag_enabled = np.array([terms is not None for terms in drag])
        zero = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        coefficients = np.array([(terms or zero)[0] for terms in drag])
        centre = np.array([(terms or zero)[1] for terms in drag])
        self.drag = ((tuple(coefficients.T), tuple(centre.T), self.drag_enabled)
                     if self.drag_enabled.any() else None)
        actuators = [plant.actuators for plant in plants]
        self.thrust_limits = (stack([a.params.thrust_min_n for a in actuators])[:, None],
                              stack([a.params.thrust_max_n for a in actuators])[:, None])
        self.tilt_max = stack([a.params.tilt_max_rad for a in actuators])[:, None]
        self.rotor_blend = stack([a.rotor_blend for a in actuators])[:, None]
        self.tilt_blend = stack([a.tilt_blend for a in actuators])[:, None]
        self.tilt_step_max = stack([a.tilt_step_max_rad for a in actuators])[:, None]
        self.ideal = np.array([a.params.ideal for a in actuators])[:, None]
        self.locked = np.array([a.locked_tilts for a in actuators])[:, None]
        self.all_ideal = bool(self.ideal.all())
        self.realized = [np.array([getattr(a, name) for a in actuators])
                         for name in ('thrust_n', 'alpha_rad', 'beta_rad')]
        sensors = [loop.sensors for loop in self.loops]
        self.perfect = np.array([s.perfect for s in sensors])
        self.delay_steps = np.array([s.delay_steps for s in sensors])
        depth = int(self.delay_steps.max()) + 1
        self._stack_physics(plants)
        self._stack_faults(plants)
        self.history = np.zeros((depth, 13, self.size))     # ring of true samples
        self.history[0] = np.array([_sample_values(s.oldest) for s in sensors]).T
        self.pushes = 1
        self._steps = 0   # plant steps taken (t = steps x plant_dt_s, as Plant.time_s)

    def _stack_physics(self, plants):
        """The rotor physics and ground lanes (vr_uav_sim.rotor_physics; Plant._physical_step)."""
        self.physical = np.array([p.physical for p in plants])
        self.grounded = np.array([p.ground.enabled for p in plants])
        self.any_physics = bool(self.physical.any() or self.grounded.any())
        self.rotor_values = tuple(stack(values) for values in zip(
            *(p.rotor.values() for p in plants), strict=True))
        self.ideal_motor = self.rotor_values[2] == 0.0
        self.speed_limits = tuple(stack(values) for values in zip(
            *(p._speed_limits for p in plants), strict=True))
        self.spins = [-sign for sign in self.signs]
        self.speeds = list(np.array([p._speeds for p in plants]).T)       # 4 lanes, rad/s
        self.tilt_rates = tuple(list(np.array([p._tilt_rates[axis] for p in plants]).T)
                                for axis in (0, 1))
        self.ground_height = stack([p.ground.height_m if p.ground.enabled else np.nan
                                    for p in plants])
        self.crash_speed = stack([p.ground.crash_speed_mps for p in plants])
        self.crashed = np.zeros(self.size, dtype=bool)
        self.crash_tick = np.full(self.size, -1)   # the tick plant/crash is stamped at
        self.crash_s = np.full(self.size, np.nan)
        self.crash_speed_mps = np.full(self.size, np.nan)

    def _stack_faults(self, plants):
        """The rotor fault lanes (vr_uav_sim.faults; Plant._faulted): rotor (N,), at_s (N,),
        thrust_fraction (N,)."""
        faults = [p.fault for p in plants]
        self.any_fault = any(f.enabled for f in faults)
        self.fault_rotor = np.array([f.rotor for f in faults])[:, None]          # (N, 1)
        self.fault_at = np.array([f.at_s for f in faults])[:, None]
        self.fault_fraction = np.array([f.thrust_fraction for f in faults])[:, None]
        self.fault_factors = np.ones((self.size, 4))

    def _faulted(self, thrust):
        """Plant._faulted on (N, 4) realized thrusts at the current plant step."""
        if not self.any_fault:
            return thrust
        t_s = self._steps * self.timing.plant_dt_s
        hit = (self.fault_rotor == np.arange(1, 5)[None, :]) & (t_s >= self.fault_at)
        self.fault_factors = np.where(hit, self.fault_fraction, 1.0)
        return thrust * self.fault_factors

    def _stack_control(self):
        controllers = [loop.controller for loop in self.loops]
        laws = [c.controller.law for c in controllers]
        self.law = LawConstants(*(
            _lanes_of(np.array([getattr(law, name) for law in laws]))
            for name in LawConstants.__dataclass_fields__))
        kinds = [c.controller.kind for c in controllers]
        self.is_arcfc = np.array([kind == 'arcfc' for kind in kinds])
        self.is_smc = np.array([kind == 'smc' for kind in kinds])
        self.quav_control = np.array([c.controller.vehicle_kind == 'quav' for c in controllers])
        models = [c.controller.model.constants() for c in controllers]
        self.model = (stack([m[0] for m in models]),
                      _lanes_of(np.array([m[1] for m in models])),
                      stack([m[2] for m in models]),
                      _lanes_of(np.array([m[3] for m in models])))
        self.eta_hat = stack([c.controller.eta_hat for c in controllers])
        self.eta_hat0 = stack([c.controller.gains.eta_hat0 for c in controllers])
        self.force_limit = stack([c.limits.force_n for c in controllers])
        self.torque_limit = stack([c.limits.torque_nm for c in controllers])
        self.failsafe_force = _lanes_of(np.array([c.failsafe_wrench[0] for c in controllers]))
        allocators = [loop.allocator for loop in self.loops]
        self.allocators = allocators
        self.is_quav = np.array([a.vehicle_kind == 'quav' for a in allocators])
        self.rows = AllocationRows(*(
            _lanes_of(np.array([getattr(a.rows, name) for a in allocators]))
            for name in ('pinv', 'effectiveness', 'quav_inverse', 'quav_map')))
        self.alloc_thrust = (stack([a.limit_rows.thrust_min_n for a in allocators]),
                             stack([a.limits.thrust_max_n for a in allocators]))
        # Rotor failure detection (vr_uav_control.rotor_fault) on (4, N) lanes; a lane with
        # failed rotors (detected or annunciated) is allocated by its own scalar allocator.
        self.thrust_coeff = stack([loop.plant.vehicle.thrust_coeff for loop in self.loops])
        self.detector = RotorFaultDetector(
            stack([a._vehicle.thrust_coeff for a in allocators]),
            self.timing.control_dt_s, shape=(4, self.size))
        self.degraded = np.array([bool(a.failed_rotors) for a in allocators])
        # (4, N): the rotors each lane's mission flies without (its re-check's last set); a
        # lane is re-checked only on a tick whose 0 N rotors differ from it.
        self.mission_failed = np.zeros((4, self.size), dtype=bool)
        for lane, loop in enumerate(self.loops):
            self.mission_failed[[r - 1 for r in loop.mission.failed_rotors], lane] = True
        # A lane whose allocator keeps a servo rate box (history: its previous command) is
        # allocated by its own scalar allocator every tick, like a degraded lane.
        self.boxed = np.array([a.tilt_step_rad is not None for a in allocators])
        for lane, allocator in enumerate(allocators):
            self.detector.failed[:, lane] = [r in allocator.failed_rotors for r in range(1, 5)]
        self.previous_thrust = None
        groups = {}
        for lane, allocator in enumerate(allocators):
            groups.setdefault(allocator.limits, (allocator.limit_rows, []))[1].append(lane)
        self.limit_groups = [(rows, np.isin(np.arange(self.size), lanes))
                             for rows, lanes in groups.values()]

    # --- the loop ---------------------------------------------------------------------

    def run(self, stop_position_error_m=None, stop_saturated_ticks=None):
        """Advance every run to the end (or to its early stop, module docstring); returns
        one RunRecord per run."""
        ticks = self.timing.tick_count
        record = {name: np.zeros((ticks, width, self.size)) for name, width in (
            ('position', 3), ('quaternion', 4), ('thrust', 4), ('unallocated', 6))}
        record['eta_hat'] = np.zeros((ticks, self.size))
        record['failsafe'] = np.zeros((ticks, self.size), dtype=bool)
        saturated = np.zeros(self.size, dtype=bool)
        self._active = np.ones(self.size, dtype=bool)
        stopped = np.full(self.size, -1)
        saturated_ticks = np.zeros(self.size, dtype=int)
        with np.errstate(all='ignore'):
            for index in range(ticks):
                position, quaternion, velocity, rate = self._measure(index)
                retire = np.zeros(self.size, dtype=bool)
                if stop_position_error_m is not None:   # NaN odometry is retired too
                    error = norm(list(position - self.reference_rows[index, 0:3]), LANES)
                    retire |= ~(error <= stop_position_error_m)
                if stop_saturated_ticks is not None:
                    retire |= saturated_ticks >= stop_saturated_ticks
                retire &= self._active
                if retire.any():
                    stopped[retire] = index
                    self._active = self._active & ~retire
                    if not self._active.any():
                        break
                record['position'][index] = position
                record['quaternion'][index] = quaternion
                force, torque, eta_out = self._control(index, position, quaternion, velocity,
                                                       rate, saturated)
                record['eta_hat'][index] = eta_out
                record['failsafe'][index] = self.failsafe
                self._observe(index)
                thrust, alpha, beta, unallocated = self._allocate(force, torque)
                self.previous_thrust = thrust
                self._recheck(index, thrust)
                record['thrust'][index] = thrust
                record['unallocated'][index] = unallocated
                saturated = _saturated(unallocated)
                saturated_ticks += saturated
                self._advance(index, thrust, alpha, beta)
                self.crash_tick = np.where(self.crashed & (self.crash_tick < 0), index + 1,
                                           self.crash_tick)
        records = []
        for lane in range(self.size):
            stop = int(stopped[lane]) if stopped[lane] >= 0 else None
            rows = [record[name][:, :, lane] for name in ('position', 'quaternion', 'thrust')]
            rows += [record['eta_hat'][:, lane], record['unallocated'][:, :, lane]]
            if stop is not None:
                for values in rows:
                    values[stop:] = np.nan
            crash = (None if self.crash_tick[lane] < 0 else (
                int(self.crash_tick[lane]), float(self.crash_s[lane]),
                float(self.crash_speed_mps[lane])))
            records.append(RunRecord(*rows, record['failsafe'][:, lane], stop, crash))
        return records

    def _measure(self, index):
        """The odometry every run's controller reads at tick `index` (SensorModel.measure)."""
        depth = len(self.history)
        slot = np.maximum(self.pushes - 1 - self.delay_steps, 0) % depth
        true = self.history[slot, :, np.arange(self.size)].T         # (13, N)
        position, quaternion, velocity, rate = true[0:3], true[3:7], true[7:10], true[10:13]
        if self.perfect.all():
            return position, quaternion, velocity, rate
        noise = self.noise[index]
        noisy = noisy_values(LANES, list(position), list(quaternion), list(velocity),
                             list(rate), list(noise[0:3]), list(noise[3:6]), list(noise[6:9]),
                             list(noise[9:12]))
        return tuple(np.where(self.perfect, true_part, np.array(noisy_part))
                     for true_part, noisy_part in zip((position, quaternion, velocity, rate),
                                                      noisy, strict=True))

    def _control(self, index, position, quaternion, velocity, rate, saturated):
        """SupervisedController.update on lanes: (force (3, N), torque (3, N), the tick's
        published eta_hat (N,)); updates the adaptive state."""
        q, q_dot = generalized_state_lanes(LANES, list(position), list(quaternion),
                                           list(velocity), list(rate))
        law = self.law
        flown = self.flown[index]
        reference_q, reference_q_dot, reference_q_ddot = (list(flown[0:6]), list(flown[6:12]),
                                                          list(flown[12:18]))
        error, error_rate, constraint_error, c = servo_terms(
            q, q_dot, reference_q, reference_q_dot, reference_q_ddot, law.K)
        mass, inertia, bias, rotation, torque_map = term_lanes(LANES, *self.model, q[3:],
                                                               q_dot[3:])
        eta = self.eta_hat
        acceleration_cfc = constraint_following_acceleration(LANES, law, False, c,
                                                             constraint_error, eta)
        acceleration_arcfc = constraint_following_acceleration(LANES, law, True, c,
                                                               constraint_error, eta)
        acceleration_smc = smc_acceleration(LANES, law, reference_q_ddot, error, error_rate)
        acceleration = [np.where(self.is_smc, s, np.where(self.is_arcfc, a, f)) for f, a, s in
                        zip(acceleration_cfc, acceleration_arcfc, acceleration_smc, strict=True)]
        command = inverse_dynamics_values(mass, inertia, bias, acceleration)
        adapted = np.where(self.is_arcfc,
                           adapted_eta(LANES, law, constraint_error, eta, saturated), eta)
        force, torque = body_wrench_values(command, rotation, torque_map)
        if self.quav_control.any():   # Controller.update: the QUAV's collective thrust
            force = [np.where(self.quav_control, quav, value) for quav, value in
                     zip(collective_thrust_force(LANES, command, rotation), force, strict=True)]
        force, torque = np.array(force), np.array(torque)
        # The supervisor (safety.SupervisedController): odom, reference, divergence.
        odom_ok = np.isfinite(np.array(q)).all(axis=0) & np.isfinite(np.array(q_dot)).all(axis=0)
        ran = odom_ok & ~self.unguided[index]
        finite = (np.isfinite(force).all(axis=0) & np.isfinite(torque).all(axis=0)
                  & np.isfinite(np.array(constraint_error)).all(axis=0) & np.isfinite(adapted))
        diverged = ran & ~(finite & ~(norm(list(force), LANES) > self.force_limit)
                           & ~(norm(list(torque), LANES) > self.torque_limit))
        eta_next = np.where(ran, np.where(diverged, self.eta_hat0, adapted), eta)
        healthy = ran & ~diverged
        published = np.where(healthy, eta, eta_next)
        self.eta_hat = eta_next
        force = np.where(healthy, force, np.array(self.failsafe_force))
        torque = np.where(healthy, torque, 0.0)
        self.failsafe = ~healthy   # the tick's hover-hold lanes (RunRecord.failsafe)
        return force, torque, published

    def _observe(self, index):
        """Allocator.observe on lanes: actuator_state(t_k)'s realized speeds (Plant.
        rotor_speeds_radps) against the command of tick k-1."""
        if self.previous_thrust is None:
            return
        speed = rotor_speed_radps(self.realized[0].T * self.fault_factors.T, self.thrust_coeff)
        if self.physical.any():
            speed = np.where(self.physical, np.array(self.speeds), speed)
        new = self.detector.update(self.previous_thrust, speed)
        for lane in np.flatnonzero(new.any(axis=0)):
            allocator = self.allocators[lane]
            rotors = tuple(int(i) + 1 for i in np.flatnonzero(new[:, lane]))
            allocator.detected += [(index * self.timing.period_ns * 1e-9, r) for r in rotors]
            allocator.set_failed_rotors(sorted(set(allocator.failed_rotors) | set(rotors)))
            self.detector.failed[:, lane] = [r in allocator.failed_rotors for r in range(1, 5)]
            self.detector.counts[:, lane] = 0
            self.degraded[lane] = True

    def _recheck(self, index, thrust):
        """LockstepLoop's mission re-check: a lane whose command of tick `index` changes the
        set of rotors flown without (0 N, mission.failed_from_command) has its mission
        re-checked from the next tick; if a pose was replaced, its reference rows from that
        tick on are sampled again from the re-planned trajectory through its reference guard,
        resumed from the pose it flew at this tick (the rows before are unchanged)."""
        zero = thrust == 0.0
        changed = np.any(zero != self.mission_failed, axis=0) & self._active
        if not changed.any():
            return
        ticks = self.timing.tick_count
        for lane in np.flatnonzero(changed):   # a retired lane's rows are NaN anyway
            mission = self.loops[lane].mission
            self.mission_failed[:, lane] = zero[:, lane]
            failed = failed_from_command(thrust[:, lane])
            if not mission.learn_failed(failed, (index + 1) * self.timing.period_ns * 1e-9):
                continue
            if index + 1 >= ticks:
                continue
            flown = self.flown[index, :, lane]
            accepted = (None if self.unguided[index, lane] else
                        Reference(flown[0:6].copy(), flown[6:12].copy(), flown[12:18].copy()))
            rows, flown_rows, unguided = trajectory_inputs(
                mission.trajectory, self.loops[lane].controller.guard.fresh(accepted),
                self.timing, index + 1)
            self.reference_rows[index + 1:, :, lane] = rows
            self.flown[index + 1:, :, lane] = flown_rows
            self.unguided[index + 1:, lane] = unguided

    def _allocate(self, force, torque):
        """Allocator.allocate on lanes: (thrust, alpha, beta (4, N) each, unallocated (6, N))."""
        wrench = list(np.concatenate((force, torque)))
        u, (thrust, alpha, beta), unallocated = pinv_allocation_lanes(LANES, self.rows, wrench)
        within = np.zeros(self.size, dtype=bool)
        for limit_rows, lanes in self.limit_groups:   # Allocator.allocate's own test
            within = np.where(lanes, inside_lanes(LANES, limit_rows, u, thrust), within)
        thrust, alpha, beta, unallocated = (np.array(v) for v in (thrust, alpha, beta,
                                                                   unallocated))
        low, high = self.alloc_thrust
        if self.is_quav.any():
            quav_thrust, quav_unallocated = quav_allocation_lanes(LANES, self.rows, wrench,
                                                                  low, high)
            thrust = np.where(self.is_quav, np.array(quav_thrust), thrust)
            alpha = np.where(self.is_quav, 0.0, alpha)
            beta = np.where(self.is_quav, 0.0, beta)
            unallocated = np.where(self.is_quav, np.array(quav_unallocated), unallocated)
        for lane in np.flatnonzero((self.degraded | self.boxed) & self._active):   # allocate
            degraded = self.allocators[lane].allocate(force[:, lane], torque[:, lane])
            thrust[:, lane], alpha[:, lane], beta[:, lane] = (
                degraded.thrust_n, degraded.alpha_rad, degraded.beta_rad)
            unallocated[:, lane] = degraded.unallocated
        for lane in np.flatnonzero(~within & ~self.is_quav & self._active & ~self.degraded
                                   & ~self.boxed):
            limited = self.allocators[lane].allocate_limited(
                np.array([value[lane] for value in wrench]), np.array([v[lane] for v in u]))
            thrust[:, lane], alpha[:, lane], beta[:, lane] = (
                limited.thrust_n, limited.alpha_rad, limited.beta_rad)
            unallocated[:, lane] = limited.unallocated
        return thrust, alpha, beta, unallocated

    def _advance(self, index, thrust_cmd, alpha_cmd, beta_cmd):
        """stepping.advance on lanes: `substeps` plant steps under the held command and the
        tick's wind, the sensors' history pushed after each step."""
        wind = self.wind[index]
        disturbance = (tuple(wind[0:3]), tuple(wind[3:6]), tuple(wind[6:9]))
        thrust_cmd, alpha_cmd, beta_cmd = thrust_cmd.T, alpha_cmd.T, beta_cmd.T   # (N, 4)
        record_every_step = not self.perfect.all()
        if self.any_physics:
            for step in range(self.timing.substeps):
                self._physical_step(thrust_cmd, alpha_cmd, beta_cmd, disturbance)
                if record_every_step or step == self.timing.substeps - 1:
                    self._push()
            return
        for step in range(self.timing.substeps):
            if step == 0 or not self.all_ideal or self.any_fault:
                thrust, alpha, beta = self._actuators(thrust_cmd, alpha_cmd, beta_cmd)
                sums = rotor_sums(LANES, self.rotor_positions, self.signs, self.inv_sf,
                                  *(list(values.T) for values in (self._faulted(thrust),
                                                                  alpha, beta)))
            dt_s = self.timing.plant_dt_s
            self.x = rk4_step(LANES, self.x, self._steps * dt_s, dt_s, self._truth_at, sums,
                              disturbance, self.drag, self.gravity)
            self._steps += 1
            if record_every_step or step == self.timing.substeps - 1:
                self._push()

    _active = True   # lanes not retired by an early stop (run)

    def _physical_step(self, thrust_cmd, alpha_cmd, beta_cmd, disturbance):
        """Plant._physical_step on lanes (a batch with some physical or grounded run): every
        lane takes the paper step, physical lanes the rotor_physics step in its place, then
        the ground rule; a crashed lane's truth stays frozen."""
        dt_s = self.timing.plant_dt_s
        start_tilts = (list(self.realized[1].T), list(self.realized[2].T))
        thrust, alpha, beta = self._actuators(thrust_cmd, alpha_cmd, beta_cmd)
        thrust, alpha, beta = (list(values.T) for values in (self._faulted(thrust), alpha, beta))
        sums = rotor_sums(LANES, self.rotor_positions, self.signs, self.inv_sf, thrust, alpha,
                          beta)
        t0_s = self._steps * dt_s
        before = self.x
        x = rk4_step(LANES, before, t0_s, dt_s, self._truth_at, sums, disturbance, self.drag,
                     self.gravity)
        if self.physical.any():
            commands, held, rates = physical_inputs(
                LANES, self.rotor_positions, self.spins, self.inv_sf, self.speed_limits,
                thrust, start_tilts, (alpha, beta), self.tilt_rates, dt_s)
            speeds = [np.where(self.ideal_motor, command, speed)
                      for command, speed in zip(commands, self.speeds, strict=True)]
            physical = rotor_physics.rk4_step(LANES, before + speeds, t0_s, dt_s,
                                              self._truth_at, held, disturbance, self.drag,
                                              self.gravity, self.rotor_values)
            x = [np.where(self.physical, p, o) for p, o in zip(physical[:13], x, strict=True)]
            self.speeds = [np.where(self.physical, p, o) for p, o in zip(
                physical[13:], self.speeds, strict=True)]
            self.tilt_rates = rates
        if self.grounded.any():
            x, touched, speed = rotor_physics.ground_contact(LANES, x, self.ground_height)
            crash = touched & (speed > self.crash_speed) & ~self.crashed
            self.crash_s = np.where(crash, (self._steps + 1) * dt_s, self.crash_s)
            self.crash_speed_mps = np.where(crash, speed, self.crash_speed_mps)
            frozen = self.crashed
            self.crashed = self.crashed | crash
            x = [np.where(frozen, old, new) for old, new in zip(before, x, strict=True)]
        self.x = x
        self._steps += 1

    def _actuators(self, thrust_cmd, alpha_cmd, beta_cmd):
        """ActuatorModel.step on (N, 4) arrays; returns the realized (thrust, alpha, beta)."""
        low, high = self.thrust_limits
        target = clip(thrust_cmd, low, high)
        thrust, alpha, beta = self.realized
        ideal_alpha = clip(alpha_cmd, -self.tilt_max, self.tilt_max)
        ideal_beta = clip(beta_cmd, -self.tilt_max, self.tilt_max)
        if self.all_ideal:
            thrust = target
            alpha = np.where(self.locked, alpha, ideal_alpha)
            beta = np.where(self.locked, beta, ideal_beta)
        else:
            lag_alpha, _ = servo(alpha, alpha_cmd, self.tilt_max, self.tilt_blend,
                                 self.tilt_step_max, self.timing.plant_dt_s)
            lag_beta, _ = servo(beta, beta_cmd, self.tilt_max, self.tilt_blend,
                                self.tilt_step_max, self.timing.plant_dt_s)
            thrust = np.where(self.ideal, target, rotor_lag(thrust, target, self.rotor_blend))
            alpha = np.where(self.locked, alpha, np.where(self.ideal, ideal_alpha, lag_alpha))
            beta = np.where(self.locked, beta, np.where(self.ideal, ideal_beta, lag_beta))
        self.realized = [thrust, alpha, beta]
        return thrust, alpha, beta

    def _truth_at(self, t_s):
        """The true (m, Jxx, Jyy, Jzz, s_f, s_m) lanes at t_s (SinusoidTerm.at)."""
        return [base + amplitude * np.sin(frequency * t_s + phase)
                for base, amplitude, frequency, phase in self.truth_terms]

    def _push(self):
        """SensorModel.push of every run's true sample (Plant.measurement)."""
        x = self.x
        velocity_body = matvec3_transposed(rotation_values(x[6:10]), x[3:6])
        slot = self.pushes % len(self.history)
        self.history[slot] = np.array((*x[0:3], *x[6:10], *velocity_body, *x[10:13]))
        self.pushes += 1


def _sample_values(sample):
    """A Measurement as 13 numbers: position, quaternion, body velocity, body rates."""
    return np.concatenate((sample.position_m, sample.quaternion_wxyz, sample.velocity_body_mps,
                           sample.angular_velocity_body_radps))


def _saturated(unallocated):
    """allocator.is_saturated per lane: max |unallocated| > tolerance and no NaN."""
    return (np.abs(unallocated).max(axis=0) > SATURATION_TOLERANCE) & ~np.isnan(
        unallocated).any(axis=0)
