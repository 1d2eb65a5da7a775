"""The plant's lockstep input book: which inputs of which tick are here, what a refused, a lost
or a returning input makes the plant do, and when a paced tick is due. No ROS, no clock of
its own: every method that needs the wall time takes `now_s` (monotonic s) from the caller,
so it runs the same under a test's simulated time as in plant_node.

Lockstep, tick k at t_k = k * period:
  - a message stamped t_k is kept (the first one per input: a second one is refused);
  - one stamped after t_k is refused: no graph node answers a tick the plant has not published
    (a foreign writer on the domain can);
  - one stamped before t_k is refused (a restarted producer's backlog), unless it is a lost
    input's producer catching up: then the tick is held for it, each newer stale message
    restarting the wait;
  - `take` hands out tick k's inputs once every input not lost is here;
  - `check` (the watchdog) declares an input missing for lockstep_timeout_s lost (one never
    heard yet gets start_timeout_s): abort -> a fail sentence; continue -> its substitute is
    used and the ticks are paced at one per control period of now_s, on a fixed schedule
    (a lag of up to PACE_MAKE_UP_S is made up);
  - a lost or catching-up input rejoins when a message stamped t_k arrives.
Realtime: `unheard` names the inputs that have sent nothing yet (the plant holds the wall
clock until tick 0 has been answered); `take_newest` hands out the newest stamp of each input
received since the last tick, the values held before otherwise (`Input.initial` before any).
"""
from dataclasses import dataclass
import enum
import math

import numpy as np

from vr_uav_msgs_py.parameters import LOST_INPUT_POLICIES
from vr_uav_sim.errors import SimError
from vr_uav_sim.stepping import hover_hold_command
from vr_uav_sim.vehicle import ROTOR_COUNT

# Wall time a paced run that fell behind its schedule makes up by stepping as soon as the
# inputs are here, s: jitter and a slow tick are caught up, a long stall is not.
PACE_MAKE_UP_S = 0.1
HOVER_HOLD = 'hover-hold (m g / 4 per rotor, tilts 0)'
ZERO = 'zero'


@dataclass(frozen=True)
class Input:
    """One input of the plant, by topic (relative name); values are opaque to the book."""

    topic: str
    substitute: object      # what replaces it while lost (lost_input_policy continue)
    substitute_name: str    # how the stall sentence names the substitute
    initial: object         # realtime: what is held before its first message


def plant_inputs(vehicle, command_topic, wrench_topic, velocity_topic):
    """The plant's three inputs, in the order `take` returns their values:
    actuator command (thrust N, alpha rad, beta rad), each (4,); wind wrench (force N,
    torque N m), world, each (3,); air velocity m/s (3,), world. Lost: the hover-hold command
    of `vehicle` (VehicleParams) and zero wind; realtime before any: zero thrust and wind."""
    zero3 = np.zeros(3)
    zero_rotors = np.zeros(ROTOR_COUNT)
    return (Input(command_topic, hover_hold_command(vehicle), HOVER_HOLD, (zero_rotors,) * 3),
            Input(wrench_topic, (zero3, zero3), ZERO, (zero3, zero3)),
            Input(velocity_topic, zero3, ZERO, zero3))


class Level(enum.Enum):
    """Where a report goes."""

    INFO = 'info'       # the log only
    OK = 'ok'           # the log (info) and /diagnostics OK
    ERROR = 'error'     # the log (error) and /diagnostics ERROR


@dataclass(frozen=True)
class Report:
    """One sentence for the log and, at OK and ERROR, /diagnostics ('plant: inputs')."""

    level: Level
    sentence: str


@dataclass(frozen=True)
class Receipt:
    """What became of one message: refused (the reason, naming its stamp and the current
    tick) or used (refused None); reports to make either way."""

    refused: str | None = None
    reports: tuple[Report, ...] = ()


@dataclass(frozen=True)
class Verdict:
    """The watchdog's finding: reports to make, or the sentence to fail with (abort)."""

    reports: tuple[Report, ...] = ()
    fail: str | None = None


_USED = Receipt()
_NOTHING = Verdict()


def _t(stamp_ns):
    return f't = {stamp_ns * 1e-9:.3f} s'


class InputBook:
    """The plant's inputs by stamp for the current tick; see the module docstring.

    inputs: the Input tuple (plant_inputs); period_ns: control period, ns; lockstep: False for
    realtime; lockstep_timeout_s, start_timeout_s (0: forever): wall s; lost_input_policy:
    'continue' or 'abort'.
    """

    def __init__(self, inputs, period_ns, *, lockstep=True, lockstep_timeout_s=math.inf,
                 start_timeout_s=0.0, lost_input_policy='abort'):
        if lost_input_policy not in LOST_INPUT_POLICIES:
            raise SimError(f'lost_input_policy must be one of {", ".join(LOST_INPUT_POLICIES)} '
                           f'(got {lost_input_policy!r})')
        if not period_ns > 0:
            raise SimError(f'the control period must be positive (got {period_ns} ns)')
        self.inputs = tuple(inputs)
        self.period_ns = int(period_ns)
        self.lockstep = lockstep
        self.lockstep_timeout_s = lockstep_timeout_s
        self.start_timeout_s = start_timeout_s
        self.abort = lost_input_policy == 'abort'
        self.tick = 0
        self.lost = set()           # inputs replaced by their substitute
        self._current = {}          # topic -> value stamped at the current tick (lockstep)
        self._newest = {}           # topic -> (stamp_ns, value) since the last tick (realtime)
        self._held = tuple(item.initial for item in self.inputs)
        self._heard = set()         # inputs that have delivered at least one message
        self._catching_up = {}      # lost input whose producer is back -> newest stamp_ns
        self._progress_s = 0.0      # now_s of the last step, start or catch-up message
        self._due_s = None          # now_s the next paced tick is due at; None: not pacing

    @property
    def stamp_ns(self):
        """Stamp of the current tick, ns."""
        return self.tick * self.period_ns

    @property
    def pacing(self):
        """True while an input is lost: the ticks go at one per control period of now_s."""
        return bool(self.lost)

    @property
    def unheard(self):
        """Topics of the inputs that have not delivered a message yet, in `inputs` order."""
        return tuple(item.topic for item in self.inputs if item.topic not in self._heard)

    def start(self, now_s):
        """Tick 0 has been published: the watchdog's wait starts."""
        self._progress_s = now_s

    # --- messages -----------------------------------------------------------------------

    def receive(self, topic, stamp_ns, value, now_s):
        """Book one message of input `topic` stamped `stamp_ns`; a Receipt."""
        self._heard.add(topic)
        if not self.lockstep:
            newest = self._newest.get(topic)
            if newest is None or stamp_ns >= newest[0]:   # a tie: the later one
                self._newest[topic] = (stamp_ns, value)
            return _USED
        if stamp_ns < self.stamp_ns:
            return self._stale(topic, stamp_ns, now_s)
        if stamp_ns > self.stamp_ns:
            return Receipt(refused=f'stamped {_t(stamp_ns)}, ahead of the current '
                                   f'{self._tick_name()}: no graph node answers a tick the '
                                   'plant has not published')
        if topic in self._current:
            return Receipt(refused=f'a second message stamped {_t(stamp_ns)} for the current '
                                   f'tick {self.tick}: the first one is kept')
        self._current[topic] = value
        if topic in self.lost or topic in self._catching_up:
            return Receipt(reports=(self._rejoin(topic, stamp_ns),))
        return _USED

    def _tick_name(self):
        return f'tick {self.tick} ({_t(self.stamp_ns)})'

    def _stale(self, topic, stamp_ns, now_s):
        """A lost input's first stale message: its producer is back but behind; hold the
        current tick for it (no substitute any more). Each newer one restarts the wait."""
        if topic in self.lost:
            self._stop_losing(topic)
            self._catching_up[topic] = stamp_ns
            self._progress_s = now_s
            behind = (self.stamp_ns - stamp_ns) // self.period_ns
            return Receipt(reports=(Report(Level.INFO, (
                f'{topic} resumed at {_t(stamp_ns)}, {behind} ticks behind: holding tick '
                f'{self.tick} until it catches up')),))
        newest_ns = self._catching_up.get(topic)
        if newest_ns is not None and stamp_ns > newest_ns:
            self._catching_up[topic] = stamp_ns
            self._progress_s = now_s
            return _USED
        return Receipt(refused=f'stamped {_t(stamp_ns)}, before the current {self._tick_name()}')

    def _rejoin(self, topic, stamp_ns):
        self._stop_losing(topic)
        self._catching_up.pop(topic, None)
        sentence = f'{topic} is back at {_t(stamp_ns)}'
        if not self.lost and not self._catching_up:
            sentence += '; every input is back, lockstep resumes'
        return Report(Level.OK, sentence)

    def _stop_losing(self, topic):
        self.lost.discard(topic)
        if not self.lost:
            self._due_s = None

    # --- the watchdog -------------------------------------------------------------------

    def check(self, now_s):
        """Declare the inputs lost that the current tick has waited for too long; a Verdict."""
        waited_s = now_s - self._progress_s
        if not self.lockstep or waited_s <= self.lockstep_timeout_s:
            return _NOTHING
        # An input never heard yet is starting up, not lost: its first sample can wait for
        # the writer's DDS heartbeat (3 s) when the match completed just after it was sent.
        # It gets start_timeout_s (0: forever), as the graph did before tick 0.
        start_timeout_s = self.start_timeout_s or math.inf
        missing = [item for item in self.inputs
                   if item.topic not in self.lost and item.topic not in self._current
                   and (item.topic in self._heard or waited_s > start_timeout_s)]
        if not missing:
            return _NOTHING
        sentence = (f'lockstep stalled at {self._tick_name()}: no '
                    f'{", ".join(item.topic for item in missing)} stamped t within '
                    f'lockstep_timeout_s = {self.lockstep_timeout_s} s')
        if self.abort:
            return Verdict(fail=sentence)
        sentence += (f'; flying on with {", ".join(item.substitute_name for item in missing)} '
                     'in its place, paced at real time, until it returns (lost_input_policy '
                     'continue)')
        if not self.lost:
            self._due_s = now_s     # the first paced tick goes now
        for item in missing:
            self.lost.add(item.topic)
            self._catching_up.pop(item.topic, None)
        self._progress_s = now_s
        return Verdict(reports=(Report(Level.ERROR, sentence),))

    # --- ticks --------------------------------------------------------------------------

    def take(self, now_s):
        """Lockstep: the current tick's values (in `inputs` order, substitutes for the lost
        ones) once every input not lost is here and, while pacing, the tick is due; the tick
        then moves on. None: wait."""
        if not self.lockstep:
            raise SimError('take() steps lockstep ticks; a realtime run takes take_newest()')
        if any(item.topic not in self._current for item in self.inputs
               if item.topic not in self.lost):
            return None
        if self._due_s is not None:
            if now_s < self._due_s:
                return None
            # A fixed schedule: the next tick is due a period after this one was due, not after
            # it went (the step and the wait for inputs take time: pacing from the step ran
            # at about half real time). Ticks that went late are made up as fast as their
            # inputs come, up to PACE_MAKE_UP_S of lag; beyond (a stalled machine) the
            # schedule restarts there instead of racing through every missed tick.
            self._due_s = max(self._due_s + self.period_ns * 1e-9, now_s - PACE_MAKE_UP_S)
        values = tuple(item.substitute if item.topic in self.lost else self._current[item.topic]
                       for item in self.inputs)
        self._current.clear()
        self.tick += 1
        self._progress_s = now_s
        return values

    def take_newest(self):
        """Realtime: the values of the newest stamp of each input received since the last
        tick, the held ones otherwise (in `inputs` order); the tick moves on."""
        self._held = tuple(self._newest[item.topic][1] if item.topic in self._newest else held
                           for item, held in zip(self.inputs, self._held, strict=True))
        self._newest.clear()
        self.tick += 1
        return self._held
