"""The batched engine's open-loop inputs: every run's wind samples, flown reference and sensor
noise draws of every tick, from the run's own scalar objects (what `LockstepLoop` asks them,
in the same order), stacked into lanes.

The wind and the reference are cached per process under what they depend on only (the wind:
the wind node's parameters and the timing; the reference: the trajectory, the timing and the
reference guard), so the runs of one wind field or one mission share them (a campaign
batches the controllers of one wind field together); at most OPEN_LOOP_CACHE_SIZE entries
are kept, the oldest dropped first.
"""
import json

import numpy as np

from vr_uav_control.reference import reference_from_wire, reference_to_wire

NOISE_DRAWS = 12   # per tick of a noisy sensor: attitude, position, velocity, rate (3 each)
OPEN_LOOP_CACHE_SIZE = 256   # runs' open-loop inputs kept per process (a few MB each)
_OPEN_LOOP = {}


def open_loop_inputs(loops, ticks):
    """(wind (ticks, 9, N): force, torque, air velocity; reference rows (ticks, 10, N): the
    wire's position, quaternion, velocity; flown (ticks, 18, N): q, q_dot, q_ddot after the
    reference guard; unguided (ticks, N): no reference accepted yet; noise draws (ticks,
    NOISE_DRAWS, N), None when no sensor is noisy) of the N runs `loops`."""
    size = len(loops)
    wind = np.zeros((ticks, 9, size))
    reference_rows = np.zeros((ticks, 10, size))
    flown = np.zeros((ticks, 18, size))
    unguided = np.zeros((ticks, size), dtype=bool)
    # Noise draws only when some sensor is noisy (12 floats a tick a run otherwise unused).
    noisy = any(not loop.sensors.perfect for loop in loops)
    noise = np.zeros((ticks, NOISE_DRAWS, size)) if noisy else None
    for lane, loop in enumerate(loops):
        wind[:, :, lane] = _cached(_wind_key(loop), wind_rows, loop)
        rows, flown_rows, unguided_rows = _cached(_reference_key(loop), reference_inputs, loop)
        reference_rows[:, :, lane] = rows
        flown[:, :, lane] = flown_rows
        unguided[:, lane] = unguided_rows
        if not loop.sensors.perfect:
            noise[:, :, lane] = loop.sensors.noise_draws(ticks)
    return wind, reference_rows, flown, unguided, noise


def _cached(key, compute, loop):
    """compute(loop) once per key in this process (oldest entries dropped past the size)."""
    if key not in _OPEN_LOOP:
        if len(_OPEN_LOOP) >= OPEN_LOOP_CACHE_SIZE:
            _OPEN_LOOP.pop(next(iter(_OPEN_LOOP)))
        _OPEN_LOOP[key] = compute(loop)
    return _OPEN_LOOP[key]


def _timing_key(loop):
    return repr(loop.timing)


def _wind_key(loop):
    """The wind samples depend on the wind node's parameters (model, scale, seed) and the
    timing only."""
    return ('wind', _timing_key(loop), json.dumps(loop.params['wind'], sort_keys=True))


def _reference_key(loop):
    """The flown reference depends on the trajectory (its hold pose and segments), the timing
    and the controller's reference guard only."""
    guard = loop.controller.guard
    trajectory = loop.trajectory
    segments = tuple((segment.start_s, segment.end_s, segment.coefficients.tobytes())
                     for segment in trajectory.segments)
    return ('reference', _timing_key(loop), trajectory.hold_q.tobytes(), segments,
            guard.max_step_m, guard.max_step_rad, guard.slew_m, guard.slew_rad)


def wind_rows(loop):
    """(ticks, 9): force, torque and air velocity (world) of every tick's wind sample."""
    period_ns = loop.timing.period_ns
    if hasattr(loop.wind, 'rows'):   # a pure function of t with a many-times form
        return loop.wind.rows(np.arange(loop.timing.tick_count) * period_ns * 1e-9)
    rows = np.zeros((loop.timing.tick_count, 9))
    for index in range(loop.timing.tick_count):
        wind = loop.wind.sample(index * period_ns * 1e-9)
        rows[index] = (*wind.force_world_n, *wind.torque_world_nm, *wind.air_velocity_world_mps)
    return rows


def reference_inputs(loop):
    """(wire rows (ticks, 10): position, quaternion, velocity; flown (ticks, 18): q, q_dot,
    q_ddot after the reference guard; unguided (ticks,): no reference accepted yet)."""
    return trajectory_inputs(loop.trajectory, loop.controller.guard, loop.timing)


def trajectory_inputs(trajectory, guard, timing, first=0):
    """reference_inputs of `trajectory` through `guard` for the ticks from `first` on (the
    guard as it was after tick first - 1): rows of ticks - first ticks."""
    ticks, period_ns = timing.tick_count, timing.period_ns
    rows, flown = np.zeros((ticks - first, 10)), np.zeros((ticks - first, 18))
    unguided = np.zeros(ticks - first, dtype=bool)
    for index in range(first, ticks):
        wire = reference_to_wire(trajectory.sample(index * period_ns * 1e-9))
        row = index - first
        rows[row] = np.concatenate(wire[:3])
        accepted, _ = guard.check(reference_from_wire(*wire))
        if accepted is None:
            unguided[row] = True
        else:
            flown[row] = np.concatenate((accepted.q, accepted.q_dot, accepted.q_ddot))
    return rows, flown, unguided

