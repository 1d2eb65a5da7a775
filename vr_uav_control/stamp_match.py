"""The controller's stamp matching (arcfc_node) without ROS: which tick runs next.

Tick t_k runs once odom(t_k) and reference(t_k) are here. Messages are matched by stamp,
never "latest"; at most one tick is ready per call of `next_tick`. The allocation's
saturation (allocator/unallocated) freezes the adaptation, as in LockstepLoop:

Lockstep: after the first tick, a tick also waits for the unallocated of the tick answered
before it (the next one waits for this one's). The oldest pending odom runs next.
References arrive in stamp order, so an odom older than a reference already here never gets
its own (the first odom and reference a (re)started controller takes need not be of the same
tick): it is dropped.
Realtime: the newest odom that has its reference runs; older pending odom and references are
discarded, so a controller that fell behind (its output gate opened late, the machine
paused) is current again at once. It awaits no unallocated: the newest one received gives
the saturation (held; not saturated before any). A realtime reader is volatile, and an
unallocated lost or late (a reader that matched its writer just after it was sent) stalled
the controller until DDS repaired it (1.4 s of a 2 s run once).

Refused on arrival, each said in one sentence to `drop(topic, reason)`: an odom or reference
stamped at or before the tick already answered (stale, or a repeat of that tick), and a
second odom or reference of a stamp still pending (the first one wins). allocator/unallocated
is the allocator's answer to the controller's own commands. Lockstep: one that no tick can
await (older than the tick answered or the failsafe commanded, or a repeat: the first one
wins) is discarded without a word, since the failsafe's answers repeat while the clock
stands. Realtime: the newest one gives the flag (a tie: the later one); one stamped after
every command sent so far answers none and is unused.

Memory is bounded: answering tick t_k discards everything pending older than t_k (a lockstep
reference left so is said), a failsafe wrench at t (`failsafe`, realtime odom watchdog)
everything older than t (the answers to failsafe wrenches during an odom outage were kept
forever before), and no map holds more than MAX_PENDING (the oldest is dropped and said).
No ROS and no clock reads: the caller passes stamps (ns of the sender's header).
"""
from dataclasses import dataclass

import numpy as np

from vr_uav_control.allocator import is_saturated

# Pending messages per input at most: twice the depth of the lockstep QoS (1000,
# vr_uav_msgs_py.topics.LOCKSTEP_QOS), since a (re)started controller may be handed that
# many odom and references at once by transient-local writers.
MAX_PENDING = 2000


@dataclass(frozen=True)
class Tick:
    """The inputs of one controller tick, matched by stamp."""

    stamp_ns: int          # ns, t_k (odom and reference header stamp)
    odometry: tuple        # (position m world, quaternion wxyz body -> world, velocity m/s
    #                        base_link, omega rad/s base_link), as cdr.decode_odom
    reference: tuple       # reference wire tuple (reference.reference_from_wire's arguments)
    saturated: bool        # lockstep: the allocation of the tick answered before saturated;
    #                        realtime: the newest allocation received saturated (False first)


def seconds(stamp_ns):
    """'t = 0.004 s' for a stamp in ns: at least ms digits, every nonzero digit kept."""
    sign = '-' if stamp_ns < 0 else ''
    whole, ns = divmod(abs(int(stamp_ns)), 1_000_000_000)
    fraction = f'{ns:09d}'.rstrip('0').ljust(3, '0')
    return f't = {sign}{whole}.{fraction} s'


class StampMatcher:
    """Pending odom, references and saturation flags keyed by stamp; hands out ready ticks.

    `realtime` picks the newest-first rule (see the module docstring); `drop(topic, reason)`
    is told every message refused or dropped unanswered (the node's WireGuard.drop); the
    three topic names are the ones the sentences and `drop` name.
    """

    def __init__(self, realtime, drop, odom_topic, reference_topic, unallocated_topic):
        self.realtime = realtime
        self._drop = drop
        self._topics = (odom_topic, reference_topic, unallocated_topic)
        self._odometry = {}      # stamp_ns -> odometry tuple
        self._references = {}    # stamp_ns -> reference wire tuple
        self._saturated = {}     # stamp_ns -> the allocation of that tick saturated (bool)
        self._previous_ns = None  # the tick whose unallocated the next tick awaits
        self._answered_ns = None  # the newest tick answered
        self._failsafe_ns = None  # the newest failsafe wrench's stamp
        self._held = (None, False)  # realtime: (stamp_ns, saturated) of the newest unallocated

    def sizes(self):
        """{topic: messages pending} of the three inputs."""
        odom, reference, unallocated = self._topics
        return {odom: len(self._odometry), reference: len(self._references),
                unallocated: len(self._saturated)}

    def odom(self, stamp_ns, *odometry):
        """An odom (cdr.decode_odom's tuple) arrived."""
        self._add(self._odometry, self._topics[0], stamp_ns, odometry)

    def reference(self, stamp_ns, *wire):
        """A reference (cdr.decode_reference's tuple) arrived."""
        self._add(self._references, self._topics[1], stamp_ns, wire)

    def unallocated(self, stamp_ns, force, torque):
        """An allocator/unallocated arrived: force (3,) N, torque (3,) N m, base_link."""
        if self.realtime:
            newest_ns, _ = self._held
            # an answer to no command sent yet (a foreign writer) would pin the flag: unused
            sent_ns = self._commanded_ns()
            if sent_ns is not None and stamp_ns <= sent_ns and (
                    newest_ns is None or stamp_ns >= newest_ns):   # a tie: the later one
                self._held = (stamp_ns, is_saturated(np.concatenate((force, torque))))
            return
        floor = self._commanded_ns()
        if (floor is not None and stamp_ns < floor) or stamp_ns in self._saturated:
            return
        self._saturated[stamp_ns] = is_saturated(np.concatenate((force, torque)))
        self._bound(self._saturated, self._topics[2])

    def _commanded_ns(self):
        """Stamp (ns) of the newest command sent, a tick answered or a failsafe; None before."""
        return max((s for s in (self._answered_ns, self._failsafe_ns) if s is not None),
                   default=None)

    def failsafe(self, stamp_ns):
        """A failsafe wrench stamped stamp_ns went out (realtime odom watchdog): the next tick
        awaits no unallocated, and what is pending older than stamp_ns is discarded."""
        self._previous_ns = None
        if self._failsafe_ns is None or stamp_ns > self._failsafe_ns:
            self._failsafe_ns = stamp_ns
        for pending in (self._odometry, self._references, self._saturated):
            _discard_before(pending, self._failsafe_ns)

    def next_tick(self):
        """The Tick ready to run (taken out of the pending maps), or None."""
        if not self._odometry:
            return None
        if self.realtime:
            stamp_ns = self._newest_complete()
            if stamp_ns is None:
                return None
            saturated = self._held[1]
        else:
            stamp_ns = self._oldest_odom()
            previous = self._previous_ns
            if stamp_ns is None or stamp_ns not in self._references or (
                    previous is not None and previous not in self._saturated):
                return None
            saturated = previous is not None and self._saturated.pop(previous)
        tick = Tick(stamp_ns, self._odometry.pop(stamp_ns), self._references.pop(stamp_ns),
                    saturated)
        self._answer(stamp_ns)
        return tick

    def _add(self, pending, topic, stamp_ns, value):
        if self._answered_ns is not None and stamp_ns <= self._answered_ns:
            self._drop(topic, f'{topic} stamped {seconds(stamp_ns)} is not after the tick '
                              f'already answered ({seconds(self._answered_ns)})')
        elif stamp_ns in pending:
            self._drop(topic, f'a second {topic} stamped {seconds(stamp_ns)}: the first one '
                              'is kept')
        else:
            pending[stamp_ns] = value
            self._bound(pending, topic)

    def _bound(self, pending, topic):
        if len(pending) > MAX_PENDING:
            oldest = min(pending)
            del pending[oldest]
            self._drop(topic, f'{topic} stamped {seconds(oldest)} dropped unanswered: more '
                              f'than {MAX_PENDING} {topic} messages pending')

    def _oldest_odom(self):
        """Lockstep: the oldest odom, once those that never get a reference are dropped."""
        odometry, references = self._odometry, self._references
        while odometry:
            stamp_ns = min(odometry)
            if stamp_ns in references or not references or max(references) < stamp_ns:
                return stamp_ns
            del odometry[stamp_ns]
            self._drop(self._topics[0], f'{self._topics[0]} stamped {seconds(stamp_ns)} gets '
                                        f'no {self._topics[1]}: {seconds(max(references))} '
                                        'came and they arrive in stamp order')
        return None

    def _newest_complete(self):
        """Realtime: the newest odom with its reference; older odom and references go."""
        complete = [stamp_ns for stamp_ns in self._odometry if stamp_ns in self._references]
        if not complete:
            return None
        newest = max(complete)
        _discard_before(self._odometry, newest)
        _discard_before(self._references, newest)
        return newest

    def _answer(self, stamp_ns):
        """Tick stamp_ns is answered: its unallocated is awaited, nothing older is."""
        self._previous_ns = self._answered_ns = stamp_ns
        # No odom is older: the oldest ran (lockstep), or the older ones went (realtime).
        _discard_before(self._saturated, stamp_ns)
        for left in _discard_before(self._references, stamp_ns):
            self._drop(self._topics[1], f'{self._topics[1]} stamped {seconds(left)} got no '
                                        f'{self._topics[0]} before the tick '
                                        f'{seconds(stamp_ns)} was answered')


def _discard_before(pending, stamp_ns):
    """Remove the entries of `pending` stamped before stamp_ns; their stamps, oldest first."""
    old = sorted(stamp for stamp in pending if stamp < stamp_ns)
    for stamp in old:
        del pending[stamp]
    return old
