"""Rotor failure detection from ESC telemetry (issue 21), ROS-free: the allocator node, the
offline runner (LockstepLoop) and the batched engine run this same core.

Each tick k the allocator compares actuator_state(t_k)'s realized rotor speed Omega_i (what
the rotor made over the step before t_k) with the thrust it commanded at tick k-1: the
realized thrust s_f Omega_i^2 (nominal s_f) below KEEP_SHARE of a command above
MIN_COMMAND_N is a suspect tick; WINDOW_TICKS suspect ticks in a row declare the rotor failed
(latched: a failed rotor stays out of the allocation until `failed_rotors` is set again).

The elementwise numpy operations are the same on (4,) arrays (one run) and (4, N) lanes (the
batched engine), so a lane detects on the same tick as its scalar run.

Threshold and window were chosen by measurement (notes/issue21.md): over the existing
scenarios (paper_6_2, paper_6_3 at wind 1-3, paper_6_3_realistic with the rotor lag and noise,
paper_6_3_physical, orchard_row) the smallest realized/commanded share of a healthy rotor after
the start-up and its longest run of ticks below KEEP_SHARE are far from the limits below, and a
total loss is declared WINDOW_TICKS ticks after the first faulted step.
"""
import numpy as np

KEEP_SHARE = 0.5       # 1: realized thrust below this share of the command is suspect
MIN_COMMAND_N = 2.0    # N: commands below this are not judged (no telemetry contrast)
WINDOW_S = 0.05        # s: suspect this long in a row = failed


class RotorFaultDetector:
    """Per-rotor suspect counters; `update` returns the newly failed rotors as a boolean
    array shaped like its inputs ((4,) or (4, N))."""

    def __init__(self, thrust_coeff, control_dt_s, shape=(4,)):
        self.thrust_coeff = thrust_coeff          # N/(rad/s)^2 nominal s_f (float or (N,))
        self.window_ticks = max(1, int(round(WINDOW_S / control_dt_s)))
        self.counts = np.zeros(shape, dtype=int)
        self.failed = np.zeros(shape, dtype=bool)

    def update(self, commanded_thrust_n, realized_speed_radps):
        """One tick: the previous tick's command (N) and this tick's realized speeds (rad/s)."""
        commanded = np.asarray(commanded_thrust_n, dtype=float)
        speed = np.asarray(realized_speed_radps, dtype=float)
        realized = self.thrust_coeff * (speed * speed)
        suspect = (commanded > MIN_COMMAND_N) & (realized < KEEP_SHARE * commanded)
        self.counts = np.where(suspect, self.counts + 1, 0)
        new = (self.counts >= self.window_ticks) & ~self.failed
        self.failed = self.failed | new
        return new

    def reset(self, failed):
        """Set the failed set (an annunciated failed_rotors) and clear the counters."""
        self.failed = np.asarray(failed, dtype=bool).copy()
        self.counts = np.zeros(self.failed.shape, dtype=int)


def check_failed_rotors(value, error):
    """The 1-based rotor numbers of an annunciated `failed_rotors` list as a sorted tuple;
    an entry outside 1-4 or repeated raises `error` (one sentence)."""
    rotors = list(value)
    for rotor in rotors:
        if isinstance(rotor, bool) or int(rotor) != rotor or not 1 <= rotor <= 4:
            raise error(f'failed_rotors entries must be rotor numbers within [1, 4] (got '
                        f'{rotor!r})')
    if len(set(rotors)) != len(rotors):
        raise error(f'failed_rotors must not repeat a rotor (got {rotors})')
    return tuple(sorted(int(r) for r in rotors))
