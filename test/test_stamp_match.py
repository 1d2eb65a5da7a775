"""The controller's stamp matching (vr_uav_control.stamp_match) in process, no DDS: which tick
runs when, what is refused and said, and that no pending map grows without bound."""
import numpy as np
import pytest

from vr_uav_control.stamp_match import MAX_PENDING, StampMatcher, seconds
from vr_uav_msgs_py import topics

PERIOD_NS = 4_000_000                     # 250 Hz
ODOM, REFERENCE, UNALLOCATED = topics.ODOM, topics.REFERENCE, topics.UNALLOCATED
FREE = (np.zeros(3), np.zeros(3))         # unallocated (force, torque): not saturated
SATURATED = (np.array([0.0, 0.0, 2e-6]), np.zeros(3))   # just above SATURATION_TOLERANCE
AT_TOLERANCE = (np.zeros(3), np.array([1e-6, 0.0, 0.0]))  # not above it


class Graph:
    """A matcher and what it said; odom and reference payloads name their stamp."""

    def __init__(self, realtime=False):
        self.drops = []
        self.matcher = StampMatcher(realtime, lambda topic, reason: self.drops.append(
            (topic, reason)), ODOM, REFERENCE, UNALLOCATED)

    def odom(self, k, tag='odom'):
        self.matcher.odom(k * PERIOD_NS, f'{tag} {k}', 'q', 'v', 'w')

    def reference(self, k, tag='reference'):
        self.matcher.reference(k * PERIOD_NS, f'{tag} {k}', 'quaternion', 'rest')

    def unallocated(self, k, wrench=FREE):
        self.matcher.unallocated(k * PERIOD_NS, *wrench)

    def tick(self):
        """(tick index, odometry tag, reference tag, saturated) of next_tick, or None."""
        tick = self.matcher.next_tick()
        if tick is None:
            return None
        return (tick.stamp_ns // PERIOD_NS, tick.odometry[0], tick.reference[0],
                tick.saturated)


@pytest.mark.parametrize('realtime', [False, True])
@pytest.mark.parametrize('odom_first', [True, False])
def test_in_and_out_of_order_arrival_runs_each_tick_once_its_inputs_are_here(
        realtime, odom_first):
    graph = Graph(realtime)
    ran = []
    for k in range(4):
        first, second = (graph.odom, graph.reference) if odom_first else (
            graph.reference, graph.odom)
        first(k)
        assert graph.tick() is None                  # half a tick is not a tick
        second(k)
        ran.append(graph.tick())
        graph.unallocated(k, SATURATED if k == 1 else FREE)
    assert ran == [(0, 'odom 0', 'reference 0', False), (1, 'odom 1', 'reference 1', False),
                   (2, 'odom 2', 'reference 2', True), (3, 'odom 3', 'reference 3', False)]
    assert graph.drops == []
    # lockstep keeps the last tick's flag for the next tick; realtime holds it outside the map
    assert graph.matcher.sizes() == {ODOM: 0, REFERENCE: 0, UNALLOCATED: 0 if realtime else 1}


def test_the_unallocated_of_tick_k_minus_1_gates_tick_k():
    graph = Graph()
    graph.odom(0)
    graph.reference(0)
    assert graph.tick() == (0, 'odom 0', 'reference 0', False)
    for k in (1, 2):
        graph.odom(k)
        graph.reference(k)
    graph.unallocated(1, SATURATED)                  # not tick 0's: no tick runs
    assert graph.tick() is None
    graph.unallocated(0, AT_TOLERANCE)               # 1e-6 is not above the tolerance
    assert graph.tick() == (1, 'odom 1', 'reference 1', False)
    # Tick 1's unallocated came early (as a transient-local backlog hands it): tick 2 runs.
    assert graph.tick() == (2, 'odom 2', 'reference 2', True)
    assert graph.tick() is None
    assert graph.drops == []


def test_realtime_awaits_no_unallocated_and_holds_the_newest_saturation():
    """A realtime unallocated lost or late does not stall the controller: each complete tick
    runs at once, with the saturation of the newest unallocated received (held)."""
    graph = Graph(realtime=True)
    graph.odom(0)
    graph.reference(0)
    assert graph.tick() == (0, 'odom 0', 'reference 0', False)
    graph.odom(1)
    graph.reference(1)                               # tick 0's unallocated is lost
    assert graph.tick() == (1, 'odom 1', 'reference 1', False)
    graph.unallocated(1, SATURATED)
    graph.odom(2)
    graph.reference(2)
    assert graph.tick() == (2, 'odom 2', 'reference 2', True)
    graph.unallocated(0, FREE)                       # late and older: the newest one stands
    graph.odom(3)
    graph.reference(3)                               # tick 2's unallocated has not come
    assert graph.tick() == (3, 'odom 3', 'reference 3', True)
    graph.unallocated(3, AT_TOLERANCE)
    graph.odom(4)
    graph.reference(4)
    assert graph.tick() == (4, 'odom 4', 'reference 4', False)
    assert graph.drops == []
    # An answer to no command sent yet (stamped ahead of tick 4) is unused; of two answers
    # at one stamp the later one counts.
    graph.unallocated(9, SATURATED)
    graph.odom(5)
    graph.reference(5)
    assert graph.tick() == (5, 'odom 5', 'reference 5', False)
    graph.unallocated(5, SATURATED)
    graph.unallocated(5, FREE)
    graph.odom(6)
    graph.reference(6)
    assert graph.tick() == (6, 'odom 6', 'reference 6', False)
    graph.unallocated(6, FREE)
    graph.unallocated(6, SATURATED)
    graph.odom(7)
    graph.reference(7)
    assert graph.tick() == (7, 'odom 7', 'reference 7', True)


def test_realtime_failsafe_answers_give_the_flag_after_an_outage():
    """A saturated last tick before an odom outage; the allocator answers the failsafe
    wrenches (hover-hold, not saturated): the first tick after the outage is not frozen."""
    graph = Graph(realtime=True)
    graph.odom(0)
    graph.reference(0)
    assert graph.tick() == (0, 'odom 0', 'reference 0', False)
    graph.unallocated(0, SATURATED)
    graph.matcher.failsafe(0)        # the clock stands at tick 0
    graph.unallocated(0, FREE)       # the allocator's answer to the hover-hold
    graph.odom(1)
    graph.reference(1)
    assert graph.tick() == (1, 'odom 1', 'reference 1', False)


def test_a_stale_odom_or_reference_is_refused_with_its_sentence():
    graph = Graph()
    for k in (1, 2):
        graph.odom(k)
        graph.reference(k)
        graph.tick()
        graph.unallocated(k)
    graph.odom(1)                                    # older than the tick answered
    graph.reference(2)                               # the tick answered itself
    graph.odom(2)
    assert graph.drops == [
        (ODOM, 'odom stamped t = 0.004 s is not after the tick already answered '
               '(t = 0.008 s)'),
        (REFERENCE, 'reference stamped t = 0.008 s is not after the tick already answered '
                    '(t = 0.008 s)'),
        (ODOM, 'odom stamped t = 0.008 s is not after the tick already answered '
               '(t = 0.008 s)')]
    assert graph.matcher.sizes() == {ODOM: 0, REFERENCE: 0, UNALLOCATED: 1}
    graph.odom(3)
    graph.reference(3)
    assert graph.tick() == (3, 'odom 3', 'reference 3', False)


def test_the_first_message_of_a_stamp_wins():
    graph = Graph()
    graph.odom(0)
    graph.odom(0, 'second odom')
    graph.reference(0)
    graph.reference(0, 'second reference')
    assert graph.tick() == (0, 'odom 0', 'reference 0', False)
    graph.unallocated(0, SATURATED)
    graph.unallocated(0, FREE)                       # the allocator's answer, repeated
    graph.odom(1)
    graph.reference(1)
    assert graph.tick() == (1, 'odom 1', 'reference 1', True)
    assert graph.drops == [(ODOM, 'a second odom stamped t = 0.000 s: the first one is kept'),
                           (REFERENCE, 'a second reference stamped t = 0.000 s: the first '
                                       'one is kept')]


def test_a_restarted_controller_drops_odom_older_than_its_first_reference():
    graph = Graph()
    for k in range(4):                               # the odom backlog, from tick 0
        graph.odom(k)
    assert graph.tick() is None                      # no reference yet: odom 0 may get its own
    graph.reference(2)                               # the reference backlog starts at tick 2
    assert graph.tick() == (2, 'odom 2', 'reference 2', False)
    assert graph.drops == [
        (ODOM, 'odom stamped t = 0.000 s gets no reference: t = 0.008 s came and they '
               'arrive in stamp order'),
        (ODOM, 'odom stamped t = 0.004 s gets no reference: t = 0.008 s came and they '
               'arrive in stamp order')]
    graph.unallocated(2)
    graph.reference(3)
    assert graph.tick() == (3, 'odom 3', 'reference 3', False)


def test_references_older_than_the_first_odom_are_dropped_once_a_tick_passes_them():
    graph = Graph()
    for k in range(3):                               # the reference backlog, from tick 0
        graph.reference(k)
    graph.odom(2)
    assert graph.tick() == (2, 'odom 2', 'reference 2', False)
    assert graph.drops == [
        (REFERENCE, 'reference stamped t = 0.000 s got no odom before the tick t = 0.008 s '
                    'was answered'),
        (REFERENCE, 'reference stamped t = 0.004 s got no odom before the tick t = 0.008 s '
                    'was answered')]
    assert graph.matcher.sizes() == {ODOM: 0, REFERENCE: 0, UNALLOCATED: 0}


def run(graph, answer=True):
    """The stamps of the ticks ready now (each answered with a free unallocated if `answer`)."""
    ran = []
    tick = graph.tick()
    while tick is not None:
        ran.append(tick[0])
        if answer:
            graph.unallocated(tick[0])
        tick = graph.tick()
    return ran


@pytest.mark.parametrize(('realtime', 'ran'), [
    (False, [[0, 1], [2], [], [3, 4]]), (True, [[1], [2], [4], []])])
def test_realtime_runs_the_newest_complete_tick_and_lockstep_the_oldest(realtime, ran):
    graph = Graph(realtime)
    for k in range(3):
        graph.odom(k)
    graph.reference(0)
    graph.reference(1)                               # reference 2 is late
    first = run(graph)
    graph.reference(2)
    second = run(graph, answer=False)
    for k in (3, 4):            # lockstep awaits tick 2's unallocated; realtime awaits none
        graph.odom(k)
        graph.reference(k)
    third = run(graph)
    assert graph.matcher.sizes() == (
        {ODOM: 0, REFERENCE: 0, UNALLOCATED: 0} if realtime else
        {ODOM: 2, REFERENCE: 2, UNALLOCATED: 0})
    graph.unallocated(2)
    assert [first, second, third, run(graph)] == ran
    assert graph.drops == []                         # realtime skips by design, unsaid


def fly(graph, ticks):
    """Ticks 0..ticks-1 flown normally; the index of the next tick."""
    for k in range(ticks):
        graph.odom(k)
        graph.reference(k)
        assert graph.tick()[0] == k
        graph.unallocated(k)
    return ticks


@pytest.mark.parametrize('clock_runs', [True, False])
def test_every_map_stays_bounded_over_10000_ticks_of_odom_outage(clock_runs):
    # Realtime odom outage: the setpoint answers every /clock, the watchdog commands the
    # failsafe wrench stamped with the node's clock at each control period, the allocator
    # answers each. The clock runs (odom alone is lost) or stands (the plant is stopped).
    graph = Graph(realtime=True)
    start = fly(graph, 10)
    largest = dict.fromkeys((ODOM, REFERENCE, UNALLOCATED), 0)

    def measure():
        for topic, size in graph.matcher.sizes().items():
            largest[topic] = max(largest[topic], size)

    for k in range(start, start + 10_000):
        now = k if clock_runs else start
        if clock_runs:
            graph.reference(k)
            measure()
        graph.matcher.failsafe(now * PERIOD_NS)
        measure()
        graph.unallocated(now)
        measure()
    # The reference of tick k waits beside tick k-1's until the failsafe at k.
    assert largest == {ODOM: 0, REFERENCE: 2 if clock_runs else 0, UNALLOCATED: 0}
    # Odom returns: the first complete tick runs at once (no unallocated awaited).
    back = start + 10_000 if clock_runs else start
    graph.odom(back)
    graph.reference(back)
    assert graph.tick() == (back, f'odom {back}', f'reference {back}', False)
    assert graph.drops == []


@pytest.mark.parametrize('realtime', [False, True])
def test_odom_without_references_is_capped_at_max_pending(realtime):
    graph = Graph(realtime)
    start = fly(graph, 3)
    count = MAX_PENDING + 500
    for k in range(start, start + count):            # the setpoint is dead
        graph.odom(k)
        assert graph.tick() is None
    assert graph.matcher.sizes() == {ODOM: MAX_PENDING, REFERENCE: 0,
                                     UNALLOCATED: 0 if realtime else 1}
    assert len(graph.drops) == 500
    assert graph.drops[0] == (ODOM, f'odom stamped t = 0.012 s dropped unanswered: more than '
                                    f'{MAX_PENDING} odom messages pending')
    assert graph.drops[-1][1].startswith('odom stamped t = 2.008 s dropped unanswered')
    newest = start + count - 1
    graph.reference(newest)                          # the setpoint is back
    assert graph.tick() == (newest, f'odom {newest}', f'reference {newest}', False)
    # Lockstep says each odom left without its reference; realtime skips them unsaid.
    assert len(graph.drops) == 500 + (0 if realtime else MAX_PENDING - 1)


def test_max_pending_holds_two_transient_local_backlogs():
    assert MAX_PENDING == 2 * topics.LOCKSTEP_QOS.depth


@pytest.mark.parametrize(('stamp_ns', 'text'), [
    (0, 't = 0.000 s'), (4_000_000, 't = 0.004 s'), (12_000_000_000, 't = 12.000 s'),
    (4_500_000, 't = 0.0045 s'), (1_000_000_001, 't = 1.000000001 s'),
    (-4_000_000, 't = -0.004 s')])
def test_stamps_are_said_in_seconds_with_every_digit(stamp_ns, text):
    assert seconds(stamp_ns) == text
