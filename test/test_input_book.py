"""The plant's input book in-process, on a simulated wall clock (no DDS): every path the fault
tests (test_faults) reach only through killed and restarted processes, with exact values and
sentences; and the plant node's input decoders."""
import numpy as np
import pytest

from vr_uav_msgs_py import cdr
from vr_uav_msgs_py.topics import ACTUATOR_CMD, WIND_VELOCITY, WIND_WRENCH
from vr_uav_msgs_py.wire_guard import finite
from vr_uav_sim.errors import SimError
from vr_uav_sim.input_book import (
    PACE_MAKE_UP_S,
    InputBook,
    Level,
    Receipt,
    Report,
    Verdict,
    plant_inputs,
)
from vr_uav_sim.plant_node import DECODERS
from vr_uav_sim.vehicle import VehicleParams

PERIOD_NS = 4_000_000           # 250 Hz
PERIOD_S = PERIOD_NS * 1e-9
TIMEOUT_S = 4.0                 # lockstep_timeout_s
START_TIMEOUT_S = 60.0
HOVER_N = 6.73 * 9.8 / 4        # Table 1 m g / 4 per rotor
TOPICS = (ACTUATOR_CMD, WIND_WRENCH, WIND_VELOCITY)
RESUMES = '; every input is back, lockstep resumes'


def book(policy='continue', lockstep=True, start_timeout_s=START_TIMEOUT_S, period_ns=PERIOD_NS):
    made = InputBook(plant_inputs(VehicleParams(), *TOPICS), period_ns, lockstep=lockstep,
                     lockstep_timeout_s=TIMEOUT_S, start_timeout_s=start_timeout_s,
                     lost_input_policy=policy)
    made.start(0.0)
    return made


def value(topic, tick):
    """A distinct value of each input at each tick."""
    if topic == ACTUATOR_CMD:
        return (np.full(4, 10.0 + tick), np.full(4, 0.01 * tick), np.full(4, -0.02 * tick))
    if topic == WIND_WRENCH:
        return (np.array([tick, 1.0, 2.0]), np.array([0.0, 0.0, -tick]))
    return np.array([0.5, tick, 0.0])


def feed(the_book, tick, now_s, topics=TOPICS):
    """Each of `topics` stamped at `tick`; asserts every one is used."""
    for topic in topics:
        assert the_book.receive(topic, tick * the_book.period_ns, value(topic, tick),
                                now_s) == Receipt()


def assert_values(values, tick, lost=()):
    """`values` are tick's inputs, with the substitutes (hover-hold, zero wind) for `lost`."""
    (thrust, alpha, beta), (force, torque), velocity = values
    command = ((np.full(4, HOVER_N), np.zeros(4), np.zeros(4)) if ACTUATOR_CMD in lost
               else value(ACTUATOR_CMD, tick))
    wrench = (np.zeros(3), np.zeros(3)) if WIND_WRENCH in lost else value(WIND_WRENCH, tick)
    air = np.zeros(3) if WIND_VELOCITY in lost else value(WIND_VELOCITY, tick)
    for got, expected in zip((thrust, alpha, beta, force, torque, velocity),
                             (*command, *wrench, air), strict=True):
        np.testing.assert_array_equal(got, expected)


def stall(tick, missing, period_s=PERIOD_S):
    """The lost-input sentence under lost_input_policy continue."""
    names = ['hover-hold (m g / 4 per rotor, tilts 0)' if topic == ACTUATOR_CMD else 'zero'
             for topic in missing]
    return (f'lockstep stalled at tick {tick} (t = {tick * period_s:.3f} s): no '
            f'{", ".join(missing)} stamped t within lockstep_timeout_s = {TIMEOUT_S} s'
            f'; flying on with {", ".join(names)} in its place, paced at real time, '
            'until it returns (lost_input_policy continue)')


def run_to(the_book, ticks, now_s=0.0):
    """Lockstep through `ticks` ticks with every input answering at once."""
    for tick in range(the_book.tick, ticks):
        feed(the_book, tick, now_s)
        assert_values(the_book.take(now_s), tick)


def lose(the_book, missing, now_s):
    """The current tick gets every input but `missing`; the watchdog declares them lost."""
    tick = the_book.tick
    feed(the_book, tick, now_s, [topic for topic in TOPICS if topic not in missing])
    assert the_book.take(now_s) is None
    assert the_book.check(now_s + TIMEOUT_S - 0.001) == Verdict()
    verdict = the_book.check(now_s + TIMEOUT_S + 0.001)
    assert verdict == Verdict(reports=(Report(
        Level.ERROR, stall(tick, missing, period_s=the_book.period_ns * 1e-9)),))
    assert the_book.lost == set(missing) and the_book.pacing
    return now_s + TIMEOUT_S + 0.001


# --- lockstep, every input answering -------------------------------------------------------

def test_a_tick_steps_once_every_input_of_its_stamp_is_here_in_any_order():
    the_book = book()
    for tick, order in enumerate((TOPICS, TOPICS[::-1], (WIND_WRENCH, ACTUATOR_CMD,
                                                           WIND_VELOCITY))):
        assert the_book.stamp_ns == tick * PERIOD_NS
        for topic in order:
            assert the_book.take(0.1) is None
            feed(the_book, tick, 0.1, [topic])
        assert_values(the_book.take(0.1), tick)
        assert the_book.take(0.1) is None       # the next tick's inputs are not here
    assert the_book.tick == 3 and not the_book.pacing
    # Stepping restarts the watchdog's wait: nothing is missing for lockstep_timeout_s.
    assert the_book.check(0.1 + TIMEOUT_S - 0.001) == Verdict()


def test_stale_ahead_and_second_messages_are_refused_naming_the_stamp_and_the_tick():
    the_book = book()
    run_to(the_book, 2)
    assert the_book.receive(WIND_WRENCH, PERIOD_NS, value(WIND_WRENCH, 1), 0.0) == Receipt(
        refused='stamped t = 0.004 s, before the current tick 2 (t = 0.008 s)')
    assert the_book.receive(ACTUATOR_CMD, 3 * PERIOD_NS, value(ACTUATOR_CMD, 3), 0.0) == Receipt(
        refused='stamped t = 0.012 s, ahead of the current tick 2 (t = 0.008 s): no graph node '
                'answers a tick the plant has not published')
    feed(the_book, 2, 0.0)
    assert the_book.receive(ACTUATOR_CMD, 2 * PERIOD_NS, value(ACTUATOR_CMD, 7), 0.0) == Receipt(
        refused='a second message stamped t = 0.008 s for the current tick 2: the first one is '
                'kept')
    assert_values(the_book.take(0.0), 2)         # the first actuator_cmd of tick 2
    # The refused tick-3 command was not kept: tick 3 waits for its own.
    feed(the_book, 3, 0.0, (WIND_WRENCH, WIND_VELOCITY))
    assert the_book.take(0.0) is None
    feed(the_book, 3, 0.0, (ACTUATOR_CMD,))
    assert_values(the_book.take(0.0), 3)


# --- lost inputs ---------------------------------------------------------------------------

def test_abort_fails_with_one_sentence_naming_the_missing_inputs():
    the_book = book('abort')
    run_to(the_book, 5, now_s=1.0)
    feed(the_book, 5, 1.0, (ACTUATOR_CMD,))
    assert the_book.check(1.0 + TIMEOUT_S - 0.001) == Verdict()
    # The one sentence written out (the other tests build theirs with stall()).
    assert the_book.check(1.0 + TIMEOUT_S + 0.25) == Verdict(
        fail='lockstep stalled at tick 5 (t = 0.020 s): no wind/wrench, wind/velocity stamped '
             't within lockstep_timeout_s = 4.0 s')
    assert not the_book.lost and the_book.take(9.0) is None


def test_continue_substitutes_hover_hold_and_zero_wind_paced_one_tick_per_period():
    the_book = book()
    run_to(the_book, 3)
    lost_s = lose(the_book, [ACTUATOR_CMD, WIND_WRENCH, WIND_VELOCITY], 0.0)
    # The first paced tick goes at once, with every substitute, exactly.
    assert_values(the_book.take(lost_s), 3, lost=TOPICS)
    # A timer firing every control period, each firing a little late and the step taking
    # part of a period: one tick per firing, the due times on their fixed schedule.
    for firing in range(1, 251):
        now_s = lost_s + firing * PERIOD_S
        assert the_book.take(now_s - 1e-6) is None            # not due yet
        values = the_book.take(now_s + 0.3 * PERIOD_S)
        assert_values(values, 3 + firing, lost=TOPICS)
        assert the_book.take(now_s + 0.9 * PERIOD_S) is None  # one tick per period
    assert the_book.tick == 254  # 1 s of sim in 1 s of now_s


def test_pacing_keeps_its_schedule_through_late_ticks_and_restarts_after_a_stall():
    the_book = book()
    run_to(the_book, 1)
    lost_s = lose(the_book, [WIND_WRENCH, WIND_VELOCITY], 0.0)
    assert_values(the_book.take(lost_s), 1, lost=(WIND_WRENCH, WIND_VELOCITY))
    # The next command comes 1.5 periods late: it steps at once and the tick after is due on
    # the original schedule (2 periods after the first), not a period after the late one.
    feed(the_book, 2, lost_s, (ACTUATOR_CMD,))
    assert the_book.take(lost_s + 0.99 * PERIOD_S) is None
    assert_values(the_book.take(lost_s + 1.5 * PERIOD_S), 2, lost=(WIND_WRENCH, WIND_VELOCITY))
    feed(the_book, 3, lost_s + 1.5 * PERIOD_S, (ACTUATOR_CMD,))
    assert the_book.take(lost_s + 1.99 * PERIOD_S) is None
    assert the_book.take(lost_s + 2.01 * PERIOD_S) is not None
    # A 10-period stall, every input answering at once: the missed ticks are made up at once
    # (under PACE_MAKE_UP_S), then one per period again. now_s on a grid of 0.07 periods.
    # Ticks 4..13 were due at 3..12 periods after the loss.
    assert taken_on_grid(the_book, lost_s + 12.5 * PERIOD_S) == [0.0] * 10 + [0.56, 1.54, 2.52]


def taken_on_grid(the_book, from_s):
    """take() at from_s + 0.07 m periods, m < 40, actuator_cmd answering each tick at once;
    when each tick was taken, in periods after from_s."""
    period_s = the_book.period_ns * 1e-9
    fed, taken = set(), []
    for step in range(40):
        now_s = from_s + step * 0.07 * period_s
        while True:
            if the_book.tick not in fed:
                feed(the_book, the_book.tick, now_s, (ACTUATOR_CMD,))
                fed.add(the_book.tick)
            if the_book.take(now_s) is None:
                break
            taken.append(round(step * 0.07, 2))
    return taken


def test_a_paced_run_stalled_longer_than_pace_make_up_s_makes_up_only_that():
    # 3 ms ticks: PACE_MAKE_UP_S (0.1 s) is 33.3 of them, so no due time falls on the grid.
    assert PACE_MAKE_UP_S == 0.1
    the_book = book(period_ns=3_000_000)
    run_to(the_book, 1)
    lost_s = lose(the_book, [WIND_WRENCH, WIND_VELOCITY], 0.0)
    assert_values(the_book.take(lost_s), 1, lost=(WIND_WRENCH, WIND_VELOCITY))
    # A 1 s stall: the tick that was due, 33 + 1 made-up ticks at once, then one per period
    # on the schedule restarted 0.1 s back (the next due 0.667 periods on).
    assert taken_on_grid(the_book, lost_s + 1.0005) == [0.0] * 35 + [0.7, 1.68, 2.73]


def test_lost_inputs_rejoin_at_the_current_stamp_and_lockstep_resumes():
    the_book = book()
    run_to(the_book, 4)
    lost_s = lose(the_book, [WIND_WRENCH, WIND_VELOCITY], 0.0)
    for tick in range(4, 4 + 3):
        assert_values(the_book.take(lost_s + (tick - 4) * PERIOD_S + 1e-9), tick,
                      lost=(WIND_WRENCH, WIND_VELOCITY))
        feed(the_book, tick + 1, lost_s, (ACTUATOR_CMD,))
    back_s = lost_s + 2.5 * PERIOD_S       # between two paced ticks
    assert the_book.receive(WIND_WRENCH, 7 * PERIOD_NS, value(WIND_WRENCH, 7), back_s) == \
        Receipt(reports=(Report(Level.OK, 'wind/wrench is back at t = 0.028 s'),))
    assert the_book.lost == {WIND_VELOCITY} and the_book.pacing
    assert the_book.take(back_s) is None    # still paced: tick 7 is due at 3 periods
    assert the_book.receive(WIND_VELOCITY, 7 * PERIOD_NS, value(WIND_VELOCITY, 7), back_s) == \
        Receipt(reports=(Report(Level.OK, f'wind/velocity is back at t = 0.028 s{RESUMES}'),))
    assert not the_book.lost and not the_book.pacing
    # Lockstep again: each tick as soon as its inputs are here, no pacing.
    assert_values(the_book.take(back_s), 7)
    run_to(the_book, 20, now_s=back_s)
    assert the_book.tick == 20


def test_a_lost_input_back_behind_holds_the_tick_until_it_catches_up_or_is_lost_again():
    the_book = book()
    run_to(the_book, 10)
    lost_s = lose(the_book, [WIND_VELOCITY], 0.0)
    for tick in range(10, 20):
        assert_values(the_book.take(lost_s + (tick - 10) * PERIOD_S + 1e-9), tick,
                      lost=(WIND_VELOCITY,))
        feed(the_book, tick + 1, lost_s, (ACTUATOR_CMD, WIND_WRENCH))
    # Tick 20; the restarted producer answers tick 12 first: hold tick 20 for it.
    back_s = lost_s + 10 * PERIOD_S
    assert the_book.receive(WIND_VELOCITY, 12 * PERIOD_NS, value(WIND_VELOCITY, 12),
                            back_s) == Receipt(reports=(Report(Level.INFO, (
                                'wind/velocity resumed at t = 0.048 s, 8 ticks behind: holding '
                                'tick 20 until it catches up')),))
    assert not the_book.lost and not the_book.pacing
    assert the_book.take(back_s + 1.0) is None
    # Each newer stale message restarts the wait; an older or repeated one is refused.
    assert the_book.receive(WIND_VELOCITY, 13 * PERIOD_NS, None, back_s + 3.0) == Receipt()
    assert the_book.receive(WIND_VELOCITY, 13 * PERIOD_NS, None, back_s + 3.5) == Receipt(
        refused='stamped t = 0.052 s, before the current tick 20 (t = 0.080 s)')
    assert the_book.check(back_s + 3.0 + TIMEOUT_S - 0.001) == Verdict()
    # Nothing newer for lockstep_timeout_s: lost again, paced on.
    again_s = back_s + 3.0 + TIMEOUT_S + 0.001
    assert the_book.check(again_s) == Verdict(
        reports=(Report(Level.ERROR, stall(20, [WIND_VELOCITY])),))
    assert the_book.lost == {WIND_VELOCITY} and the_book.pacing
    assert_values(the_book.take(again_s), 20, lost=(WIND_VELOCITY,))
    # Back behind again, then caught up at the current stamp: every input is back.
    feed(the_book, 21, again_s, (ACTUATOR_CMD, WIND_WRENCH))
    report = the_book.receive(WIND_VELOCITY, 19 * PERIOD_NS, None, again_s).reports[0]
    assert report.sentence.startswith('wind/velocity resumed at t = 0.076 s, 2 ticks behind')
    assert the_book.receive(WIND_VELOCITY, 20 * PERIOD_NS, None, again_s) == Receipt()
    assert the_book.receive(WIND_VELOCITY, 21 * PERIOD_NS, value(WIND_VELOCITY, 21),
                            again_s) == Receipt(reports=(Report(
                                Level.OK, f'wind/velocity is back at t = 0.084 s{RESUMES}'),))
    assert_values(the_book.take(again_s), 21)


def test_an_input_never_heard_gets_start_timeout_s():
    the_book = book(start_timeout_s=10.0)
    feed(the_book, 0, 0.0, (ACTUATOR_CMD, WIND_WRENCH))   # wind/velocity has never spoken
    assert the_book.check(TIMEOUT_S + 1.0) == Verdict()
    assert the_book.check(9.999) == Verdict()
    assert the_book.check(10.001) == Verdict(
        reports=(Report(Level.ERROR, stall(0, [WIND_VELOCITY])),))
    # start_timeout_s 0: it may take forever.
    forever = book(start_timeout_s=0.0)
    feed(forever, 0, 0.0, (ACTUATOR_CMD, WIND_WRENCH))
    assert forever.check(1e6) == Verdict()
    # Heard once, it gets lockstep_timeout_s like the others.
    feed(forever, 0, 0.0, (WIND_VELOCITY,))
    forever.take(0.0)
    feed(forever, 1, 0.0, (ACTUATOR_CMD, WIND_WRENCH))
    assert forever.check(TIMEOUT_S + 0.001) == Verdict(
        reports=(Report(Level.ERROR, stall(1, [WIND_VELOCITY])),))


# --- realtime --------------------------------------------------------------------------------

def test_realtime_holds_the_newest_stamp_of_each_input():
    the_book = book(lockstep=False)
    zero = np.zeros(4)
    (thrust, alpha, beta), (force, torque), velocity = the_book.take_newest()
    for array in (thrust, alpha, beta):
        np.testing.assert_array_equal(array, zero)
    for array in (force, torque, velocity):
        np.testing.assert_array_equal(array, np.zeros(3))
    assert the_book.tick == 1
    # Any stamp is used (no refusals); the newest stamp wins, a tie goes to the later one.
    for tick in (5, 3):
        assert the_book.receive(ACTUATOR_CMD, tick * PERIOD_NS, value(ACTUATOR_CMD, tick),
                                0.0) == Receipt()
    for tick in (2, 6, 6.0):
        the_book.receive(WIND_WRENCH, int(tick) * PERIOD_NS, value(WIND_WRENCH, tick), 0.0)
    later = (np.array([6.0, 1.0, 2.0]), np.array([0.0, 0.0, -7.0]))
    the_book.receive(WIND_WRENCH, 6 * PERIOD_NS, later, 0.0)
    command, wrench, velocity = the_book.take_newest()
    for got, expected in zip((*command, *wrench, velocity),
                             (*value(ACTUATOR_CMD, 5), *later, np.zeros(3)), strict=True):
        np.testing.assert_array_equal(got, expected)
    # Nothing new: the held values again.
    held = the_book.take_newest()
    for got, expected in zip((*held[0], *held[1], held[2]),
                             (*value(ACTUATOR_CMD, 5), *later, np.zeros(3)), strict=True):
        np.testing.assert_array_equal(got, expected)
    assert the_book.tick == 3
    # No watchdog, no lockstep take.
    assert the_book.check(1e6) == Verdict()
    with pytest.raises(SimError, match='a realtime run takes take_newest'):
        the_book.take(0.0)


def test_unheard_names_the_inputs_that_have_sent_nothing_yet_in_input_order():
    """The realtime start waits on it: a refused message counts as heard (the producer is
    there), and a value taken does not make an input unheard again."""
    for lockstep in (False, True):
        the_book = book(lockstep=lockstep)
        assert the_book.unheard == TOPICS
        the_book.receive(WIND_VELOCITY, 0, value(WIND_VELOCITY, 0), 0.0)
        assert the_book.unheard == (ACTUATOR_CMD, WIND_WRENCH)
        # stamped ahead of tick 0: refused in lockstep, used in realtime; heard either way
        receipt = the_book.receive(ACTUATOR_CMD, PERIOD_NS, value(ACTUATOR_CMD, 1), 0.0)
        assert (receipt.refused is not None) == lockstep
        assert the_book.unheard == (WIND_WRENCH,)
        the_book.receive(WIND_WRENCH, 0, value(WIND_WRENCH, 0), 0.0)
        assert the_book.unheard == ()
        if not lockstep:
            the_book.take_newest()
            assert the_book.unheard == ()


def test_an_unknown_policy_is_refused_in_one_sentence():
    with pytest.raises(SimError) as error:
        book(policy='ignore')
    assert str(error.value) == "lost_input_policy must be one of continue, abort (got 'ignore')"


# --- the plant's decoders --------------------------------------------------------------------

def test_the_plants_decoders_hand_the_book_its_values_and_refuse_nan_and_inf():
    ones, force, torque = np.ones(4), np.array([1.0, 2.0, 3.0]), np.array([0.0, -1.0, 0.5])
    good = {ACTUATOR_CMD: cdr.encode_actuators(8, 2 * ones, 0.1 * ones, -0.1 * ones, ones),
            WIND_WRENCH: cdr.encode_wrench(8, force, torque, 'world'),
            WIND_VELOCITY: cdr.encode_vector3(8, force, 'world')}
    bad = {ACTUATOR_CMD: cdr.encode_actuators(8, np.array([1.0, np.nan, 1.0, 1.0]), ones,
                                              ones, ones),
           WIND_WRENCH: cdr.encode_wrench(8, force, np.array([0.0, np.inf, 0.0]), 'world'),
           WIND_VELOCITY: cdr.encode_vector3(8, np.array([-np.inf, 0.0, 0.0]), 'world')}
    expected = {ACTUATOR_CMD: (2 * ones, 0.1 * ones, -0.1 * ones), WIND_WRENCH: (force, torque),
                WIND_VELOCITY: force}
    assert set(DECODERS) == set(TOPICS)
    for topic, (_, decode) in DECODERS.items():
        stamp_ns, got = finite(decode, topic)(good[topic])
        assert stamp_ns == 8
        np.testing.assert_array_equal(np.asarray(got), np.asarray(expected[topic]))
        with pytest.raises(ValueError) as error:
            finite(decode, topic)(bad[topic])
        assert str(error.value) == f'{topic} carries NaN or inf'
