"""Process faults in the running graph: real node processes on real DDS, killed (SIGKILL),
stopped (SIGSTOP / SIGCONT) or restarted with the same command line while the others run.

Lockstep: a dead wind node is declared lost after lockstep_timeout_s (continue: the plant flies
on with zero wind, paced at real time, and the restarted node rejoins; abort: the plant exits
1 naming it). Realtime: a dead controller engages the allocator's wrench_cmd watchdog
(hover-hold actuator_cmd), a stopped plant the controller's odom watchdog (hover-hold
wrench_cmd); both report ERROR on /diagnostics and OK when the input returns. A recorder
stopped with SIGTERM mid-run leaves a bag holding a prefix of what was published.
"""
import re
import signal

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from graph_harness import Graph, Probe, absolute
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS

PERIOD_NS = 4_000_000               # 250 Hz, config/vr_uav.yaml
# Above the DDS heartbeat period (3 s): a tick's message sent to a reader that has not
# matched its writer yet (discovery is not symmetric; the plant's start gate settles 0.5 s)
# is repeated only at the next heartbeat, so tick 0 may take that long on a loaded machine.
LOCKSTEP_TIMEOUT_S = 4.0
ROLES = ('recorder', 'plant', 'wind', 'setpoint', 'controller', 'allocator')
LONG = {'duration_s': 120.0}        # the tests end the run; the plant must not
PLANT_START = {'start_timeout_s': 120.0}
ERROR, OK = DiagnosticStatus.ERROR, DiagnosticStatus.OK


@pytest.fixture
def harness(tmp_path):
    """make(domain_id, overrides, mode) -> (Graph, Probe); every process is killed at the end."""
    made = []

    def make(domain_id, overrides, mode='lockstep'):
        graph = Graph(tmp_path / 'run', domain_id, overrides, mode=mode)
        made.append(graph)
        probe = Probe(domain_id)
        made.append(probe)
        return graph, probe

    yield make
    # The probe first, while its peers live: a probe's destroy_node right after its peers
    # were SIGKILLed crashed the test process once (README Known limitations).
    for thing in reversed(made):
        thing.close()


def stamp(msg):
    return conv.stamp_from_msg(msg.header)


def statuses(diagnostics, name):
    """[(level, message)] of the /diagnostics statuses called `name`, in arrival order."""
    return [(status.level, status.message) for msg in diagnostics for status in msg.status
            if status.name == name]


def logged(graph, role, level, sentence):
    """True if `role` logged `sentence` as a whole line at `level` (e.g. 'ERROR')."""
    return any(line.startswith(f'[{level}]') and line.endswith(f']: {sentence}')
               for line in graph.log(role).splitlines())


def wait_logged(probe, graph, role, level, sentence):
    """Until `role`'s log (copied from its pipe: it may trail /diagnostics) has the line."""
    probe.spin_until(lambda: logged(graph, role, level, sentence),
                     f'{role} logs [{level}] {sentence}')


def start(graph, probe, mode='lockstep'):
    """Start the graph; once the plant's start gate has opened, subscribe the probe
    (transient local: from tick 0) so that it never stands in for a reader the gate awaits."""
    graph.start()
    probe.spin_for_log(graph, 'plant', f'graph complete: {mode} run of 30000 ticks',
                       running=ROLES)


WIND_TOPICS = (topics.WIND_WRENCH, topics.WIND_VELOCITY)
STALL = re.compile(r'lockstep stalled at tick (\d+) \(t = \d+\.\d{3} s\): no (.+?) stamped t ')


def parse_stall(message):
    """(tick, [topics]) of a stall sentence."""
    match = STALL.match(message)
    assert match, message
    return int(match.group(1)), match.group(2).split(', ')


def stall_sentence(tick, missing, policy):
    sentence = (f'lockstep stalled at tick {tick} (t = {tick * PERIOD_NS * 1e-9:.3f} s): no '
                f'{", ".join(missing)} stamped t within lockstep_timeout_s = '
                f'{LOCKSTEP_TIMEOUT_S} s')
    if policy == 'continue':
        sentence += (f'; flying on with {", ".join(["zero"] * len(missing))} in its place, '
                     'paced at real time, until it returns (lost_input_policy continue)')
    return sentence


# --- lockstep: the wind node dies -------------------------------------------------------

def kill_wind_mid_run(graph, probe, diagnostics):
    """Kill the wind node once it has answered 0.4 s of ticks. Returns the list that holds
    the probe's wind/wrench messages (what the probe had not taken yet may be lost: a dead
    writer cannot repeat what a busy reader dropped) and the number of 'plant: inputs'
    statuses before the kill (see LOCKSTEP_TIMEOUT_S: tick 0 may have been slow)."""
    winds = probe.record(absolute(topics.WIND_WRENCH), WrenchStamped, LOCKSTEP_QOS)
    probe.spin_until(lambda: winds and stamp(winds[-1]) >= 100 * PERIOD_NS,
                     'wind/wrench reaches t = 0.4 s', graph, ROLES)
    before = len(statuses(diagnostics, 'plant: inputs'))
    graph.kill('wind')
    return winds, before


def since_the_kill(diagnostics, winds):
    """statuses() -> the 'plant: inputs' statuses from the stall the kill caused on. A stall
    at a tick before the newest one the dead node answered (half answered, if it died between
    its two publishes) came from a pause of a loaded machine before the kill, whenever it
    reached this probe (a run beside two busy loops and a campaign once had one at tick 101,
    heard after the kill at t = 1.2 s). The first stall found is kept: a restarted node's
    answers come later."""
    first = None

    def found():
        nonlocal first
        every = statuses(diagnostics, 'plant: inputs')
        if first is None:
            last_tick = max(stamp(msg) for msg in winds) // PERIOD_NS
            first = next((index for index, (level, message) in enumerate(every)
                          if level == ERROR and parse_stall(message)[0] >= last_tick), None)
        return [] if first is None else every[first:]
    return found


def check_stalls(errors, policy):
    """The stall tick of the first of the plant's stall sentences `errors`; checks them.

    Normally both wind topics at one tick; a kill between the node's two publishes of a tick
    loses wind/velocity first and wind/wrench one tick later (continue) or not at all (abort,
    the run has ended)."""
    stall_tick, missing = parse_stall(errors[0])
    assert stall_tick >= 100 and errors[0] == stall_sentence(stall_tick, missing, policy)
    if missing == [topics.WIND_VELOCITY] and policy == 'continue':
        assert errors[1] == stall_sentence(stall_tick + 1, [topics.WIND_WRENCH], policy)
    else:
        assert missing == list(WIND_TOPICS) or policy == 'abort' and missing == [
            topics.WIND_VELOCITY], errors
    return stall_tick


def test_lockstep_flies_on_with_zero_wind_and_the_restarted_wind_node_rejoins(harness):
    graph, probe = harness(40, {'*': LONG, 'plant': {
        **PLANT_START, 'lockstep_timeout_s': LOCKSTEP_TIMEOUT_S,
        'lost_input_policy': 'continue'}})
    diagnostics = probe.record(topics.DIAGNOSTICS, DiagnosticArray,
                               topics.qos_for(topics.DIAGNOSTICS))
    start(graph, probe)
    clocks = probe.record(topics.CLOCK, Clock, LOCKSTEP_QOS)
    # (Clock, info): its source timestamp is when the plant published it, whatever the lag of
    # this probe under load
    timed_clocks = probe.record(topics.CLOCK, Clock, topics.LOCKSTEP_QOS, with_info=True)
    odoms = probe.record(absolute(topics.ODOM), Odometry, LOCKSTEP_QOS)
    winds, _ = kill_wind_mid_run(graph, probe, diagnostics)
    others = [role for role in ROLES if role != 'wind']
    inputs = since_the_kill(diagnostics, winds)

    # Declared lost in one sentence, on the log and on /diagnostics (ERROR).
    def lost_topics():
        return {topic for level, message in inputs() if level == ERROR
                for topic in parse_stall(message)[1]}
    probe.spin_until(lambda: lost_topics() == set(WIND_TOPICS),
                     'plant: inputs ERROR naming wind/wrench and wind/velocity', graph, others)
    errors = [message for level, message in inputs() if level == ERROR]
    stall_tick = check_stalls(errors, 'continue')
    stall_ns = stall_tick * PERIOD_NS
    wait_logged(probe, graph, 'plant', 'ERROR', errors[0])

    # The ticks go on without wind (every tick, the vehicle moving: checked in the bag below).
    probe.spin_until(lambda: odoms and stamp(odoms[-1]) >= stall_ns + 250 * PERIOD_NS,
                     'odom advances 1 s past the stall', graph, others)
    assert max(stamp(msg) for msg in winds) <= stall_ns
    # Paced at real time, on an absolute schedule: from the /clock publication times (source
    # timestamps) of the first second of paced ticks, never faster than real time, and an
    # interval shorter than the period (a late tick is followed by an on-time one; a pacer
    # that waited a period after each step, which once ran at about half the rate, has none,
    # whatever the load). How far below real time the rate is, and how many intervals are
    # short, say only how loaded the host is (rate 0.69 twice beside two busy loops and a
    # suite; 53 % short at load 6, 17 % at rate 0.26 beside batches of 112 node processes),
    # so neither has a floor.
    # The paced ticks start after the last stall (a kill between the node's two publishes
    # stalls two ticks in a row, the second one for lockstep_timeout_s more).
    paced_from_ns = max(parse_stall(message)[0] for message in errors) * PERIOD_NS + PERIOD_NS
    paced_ns = paced_from_ns + 250 * PERIOD_NS
    probe.spin_until(lambda: timed_clocks and conv.clock_from_msg(timed_clocks[-1][0])
                     >= paced_ns, '/clock 1 s past the stall', graph, others)
    rate = clock_rate(timed_clocks, paced_from_ns, paced_ns)
    intervals_s = np.diff(sorted(info['source_timestamp'] * 1e-9 for msg, info in timed_clocks
                                 if paced_from_ns <= conv.clock_from_msg(msg) <= paced_ns))
    short = float(np.mean(intervals_s < PERIOD_NS * 1e-9))
    assert rate <= 1.3 and short > 0.0, (rate, short, np.percentile(intervals_s, [10, 50, 90]))

    # The same command line again: the wind node rejoins at the plant's current tick.
    graph.start('wind')
    resumes = '; every input is back, lockstep resumes'
    probe.spin_until(lambda: inputs()[-1] == (OK, inputs()[-1][1])
                     and inputs()[-1][1].endswith(resumes), f'plant: inputs OK ...{resumes}',
                     graph, ROLES)
    # On the way a node working through its backlog (logged, not a status) may be declared
    # lost again (ERROR): each status is one of the two sentences; every lost topic comes
    # back, and the last one back says so.
    lost = set(WIND_TOPICS)
    backs = []
    for level, message in inputs()[len(errors):]:
        if level == ERROR:
            tick, topics_lost = parse_stall(message)
            assert set(topics_lost) <= set(WIND_TOPICS) and tick > stall_tick + 250
            assert message == stall_sentence(tick, topics_lost, 'continue')
            lost |= set(topics_lost)
            continue
        match = re.fullmatch(rf'({"|".join(WIND_TOPICS)}) is back at t = (\d+\.\d{{3}}) s'
                             rf'({resumes})?', message)
        assert level == OK and match and match.group(1) in lost, message
        lost.discard(match.group(1))
        assert bool(match.group(3)) == (not lost), message
        backs.append(match)
        wait_logged(probe, graph, 'plant', 'INFO', message)
    back_s = [float(match.group(2)) for match in backs]
    assert not lost and back_s == sorted(back_s) and back_s[0] >= stall_ns * 1e-9 + 1.0

    # Lockstep again: the plant steps a tick only with both wind inputs stamped at it (none
    # is lost any more: no stall sentence after the resume) for 100 ticks and more; the
    # restarted node answers the newest ones.
    rejoin_ns = round(back_s[-1] * 1e9 / PERIOD_NS) * PERIOD_NS
    resumed = len(inputs())
    probe.spin_until(lambda: clocks and conv.clock_from_msg(clocks[-1]) >= rejoin_ns
                     + 100 * PERIOD_NS, '/clock 0.4 s past the rejoin', graph, ROLES)
    probe.spin_until(lambda: winds and stamp(winds[-1]) >= rejoin_ns + 100 * PERIOD_NS,
                     'the restarted wind node answers 0.4 s past the rejoin', graph, ROLES)
    assert inputs()[resumed - 1:] == [(OK, backs[-1].group(0))], inputs()[resumed - 1:]
    # Every tick exactly once, through the loss and the rejoin, odom at each, in the bag: the
    # recorder takes every message or says what it lost, while this probe, a Python reader of
    # four 250 Hz topics, once missed 25 wind/wrench of 100 ticks beside two busy loops.
    # (DDS itself may lose some of the restarted wind node's burst of answers to the clock
    # backlog on such a machine, which the recorder says: the plant's statuses are the
    # check of the wind above.)
    bag, recorder_log = stop_recorder_and_read(graph, probe, (topics.CLOCK,
                                                              absolute(topics.ODOM)))
    for topic in bag:
        assert f'{topic}: ' not in ''.join(line for line in recorder_log.splitlines(True)
                                           if 'never received' in line), recorder_log
    clock_ns = [conv.clock_from_msg(msg) for msg in bag[topics.CLOCK]]
    assert clock_ns[-1] >= rejoin_ns + 100 * PERIOD_NS
    assert clock_ns == list(range(0, clock_ns[-1] + 1, PERIOD_NS))
    odom_ns = [stamp(msg) for msg in bag[absolute(topics.ODOM)]]
    # (the recorder's drain ends each topic's take on its own: one may hold later ticks)
    common = min(len(odom_ns), len(clock_ns))
    assert odom_ns[:common] == clock_ns[:common]
    odom = {stamp(msg): conv.odom_from_msg(msg)[1] for msg in bag[absolute(topics.ODOM)]}
    # Flying on without wind: the vehicle moved over the paced second.
    assert np.linalg.norm(odom[stall_ns + 250 * PERIOD_NS] - odom[stall_ns]) > 0.01


def clock_rate(timed_clocks, from_ns, to_ns):
    """Sim s per wall s of the /clock ticks stamped in [from_ns, to_ns], from the first and
    last of them this probe received (their publication times: source timestamps)."""
    ticks = [(info['source_timestamp'] * 1e-9, conv.clock_from_msg(msg))
             for msg, info in timed_clocks if from_ns <= conv.clock_from_msg(msg) <= to_ns]
    assert len(ticks) >= 2, f'fewer than two /clock stamped in [{from_ns}, {to_ns}] ns here'
    (first_s, first_ns), (last_s, last_ns) = ticks[0], ticks[-1]
    assert last_ns - first_ns >= 0.8 * (to_ns - from_ns), (first_ns, last_ns)
    return (last_ns - first_ns) * 1e-9 / (last_s - first_s)


def stop_recorder_and_read(graph, probe, topic_names, signum=signal.SIGINT):
    """Stop the recorder with `signum`, wait for its clean exit (the others fly on); return
    ({topic: [message]} of `topic_names` in the bag, in log-time order; its log)."""
    graph.signal('recorder', signum)
    producers = [role for role in ROLES if role != 'recorder']
    probe.spin_until(lambda: graph.returncode('recorder') is not None, 'the recorder exits',
                     graph, producers)
    assert graph.returncode('recorder') == 0, graph.log('recorder')
    graph.nodes['recorder'].last_line()      # waits for the copy of its output to end
    with AnyReader([graph.bag]) as reader:
        connections = [c for c in reader.connections if c.topic in topic_names]
        found = {topic: [] for topic in topic_names}
        for connection, _, raw in reader.messages(connections):
            found[connection.topic].append(reader.deserialize(raw, connection.msgtype))
    return found, graph.log('recorder')


def test_lockstep_abort_exits_1_naming_the_lost_wind_topics(harness):
    graph, probe = harness(41, {'*': LONG, 'plant': {
        **PLANT_START, 'lockstep_timeout_s': LOCKSTEP_TIMEOUT_S, 'lost_input_policy': 'abort'}})
    diagnostics = probe.record(topics.DIAGNOSTICS, DiagnosticArray,
                               topics.qos_for(topics.DIAGNOSTICS))
    start(graph, probe)
    winds, before = kill_wind_mid_run(graph, probe, diagnostics)
    producers = ('recorder', 'setpoint', 'controller', 'allocator')
    probe.spin_until(lambda: graph.returncode('plant') is not None, 'the plant exits', graph,
                     producers)
    assert graph.returncode('plant') == 1
    probe.spin_until(lambda: statuses(diagnostics, 'plant: inputs')[before:],
                     'the plant reports the stall on /diagnostics')
    (level, sentence), = statuses(diagnostics, 'plant: inputs')[before:]
    stall_tick = check_stalls([sentence], 'abort')
    assert level == ERROR and max(stamp(msg) for msg in winds) <= stall_tick * PERIOD_NS
    graph.nodes['plant'].last_line()      # waits for the copy of its output to end
    wait_logged(probe, graph, 'plant', 'ERROR', sentence)
    assert graph.log('plant').splitlines()[-1].endswith(sentence)
    assert 'finished:' not in graph.log('plant')


# --- realtime: the controller dies, the plant stalls ------------------------------------

HOVER_THRUST_N = 6.73 * 9.8 / 4     # Table 1 m g / 4, N per rotor
# wrench_timeout_s and odom_timeout_s (1.0 s and 0.5 s in config/vr_uav.yaml): a loaded
# machine's pauses must not count as a lost input.
WATCHDOG_S = 2.0
REALTIME = {'*': LONG, 'plant': PLANT_START, 'allocator': {'wrench_timeout_s': WATCHDOG_S},
            'controller': {'odom_timeout_s': WATCHDOG_S}}


def test_realtime_allocator_holds_hover_while_the_controller_is_dead(harness):
    graph, probe = harness(42, REALTIME, mode='realtime')
    diagnostics = probe.record(topics.DIAGNOSTICS, DiagnosticArray,
                               topics.qos_for(topics.DIAGNOSTICS))
    start(graph, probe, 'realtime')
    commands = probe.record(absolute(topics.ACTUATOR_CMD), JointState, LOCKSTEP_QOS)
    references = probe.record(absolute(topics.REFERENCE), MultiDOFJointTrajectory,
                              LOCKSTEP_QOS)
    # (the newest reference stamp here when it came, wrench_cmd); volatile, so that a new
    # writer's history does not arrive late, as if it were new
    wrenches = []
    probe.node.create_subscription(
        WrenchStamped, absolute(topics.WRENCH_CMD),
        lambda msg: wrenches.append((stamp(references[-1]) if references else 0, msg)),
        topics.LOCKSTEP_QOS)
    probe.spin_until(lambda: len(wrenches) >= 100, 'the controller flies', graph, ROLES)
    # Statuses from the kill on (a loaded machine may have paused the graph before).
    before = len(statuses(diagnostics, 'allocator: wrench_cmd stale'))
    graph.kill('controller')
    others = [role for role in ROLES if role != 'controller']
    stale = lambda: statuses(diagnostics, 'allocator: wrench_cmd stale')[before:]  # noqa: E731
    probe.spin_until(stale, 'allocator: wrench_cmd stale', graph, others)
    (level, sentence), = stale()
    match = re.fullmatch(rf'no wrench_cmd for (\d+\.\d\d) s \(limit wrench_timeout_s = '
                         rf'{WATCHDOG_S} s\): holding hover thrust {HOVER_THRUST_N:.3f} N per '
                         r'rotor with tilts 0', sentence)
    assert level == ERROR and match, sentence
    assert float(match.group(1)) >= WATCHDOG_S   # .2f of an age > the limit
    wait_logged(probe, graph, 'allocator', 'ERROR', sentence)

    # Hover-hold at the control rate, stamped with the plant's latest clock.
    held_from = len(commands)
    probe.spin_until(lambda: len(commands) >= held_from + 100
                     and stamp(commands[-1]) > stamp(commands[held_from]),
                     '100 hover-hold actuator_cmd, sim time going on', graph, others)
    held = [conv.actuators_from_msg(msg) for msg in commands[held_from:]]
    for _, thrust, alpha, beta, speed in held:
        np.testing.assert_array_equal(thrust, np.full(topics.ROTOR_COUNT, HOVER_THRUST_N))
        assert not np.any(alpha) and not np.any(beta) and np.all(speed > 0.0)
    assert all(msg.name[:topics.ROTOR_COUNT] == topics.SPIN_JOINTS
               for msg in commands[held_from:])
    held_ns = [held_stamp for held_stamp, *_ in held]
    assert held_ns == sorted(held_ns)

    # The same command line again: wrench_cmd returns and the allocator says so. The new
    # controller flies the current ticks, neither a transient-local backlog of odom and
    # reference (up to 1000 ticks, 4 s) nor what piled up before its output gate opened: its
    # commands lag the newest reference (the setpoint answers every /clock, so on a loaded
    # machine it may lag itself) by little.
    restarted_from = len(wrenches)
    graph.start('controller')
    probe.spin_until(lambda: len(stale()) == 2, 'allocator: wrench_cmd stale OK', graph, ROLES)
    assert stale()[1] == (OK, 'wrench_cmd is back')
    wait_logged(probe, graph, 'allocator', 'INFO', 'wrench_cmd is back')
    probe.spin_until(lambda: len(wrenches) >= restarted_from + 100,
                     '100 wrench_cmd of the restarted controller', graph, ROLES)
    lags_ns = [newest_ns - stamp(msg) for newest_ns, msg in wrenches[restarted_from:][:100]]
    assert sum(lag_ns > 250 * PERIOD_NS for lag_ns in lags_ns) <= 10, lags_ns


def test_realtime_controller_holds_hover_while_the_plant_is_stopped(harness):
    # The allocator's watchdog is given longer than the controller's (REALTIME sets both to
    # WATCHDOG_S): with equal limits it races the controller's hover-hold and reports a stale
    # wrench_cmd too.
    graph, probe = harness(43, {**REALTIME, 'allocator': {'wrench_timeout_s': 2 * WATCHDOG_S}},
                           mode='realtime')
    diagnostics = probe.record(topics.DIAGNOSTICS, DiagnosticArray,
                               topics.qos_for(topics.DIAGNOSTICS))
    start(graph, probe, 'realtime')
    clocks = probe.record(topics.CLOCK, Clock, LOCKSTEP_QOS)
    wrenches = probe.record(absolute(topics.WRENCH_CMD), WrenchStamped, LOCKSTEP_QOS)
    # The probe's /clock reader was created after the start: wait until it has matched and
    # received (under load discovery can take longer than the 100 wrenches below).
    probe.spin_until(lambda: len(wrenches) >= 100 and clocks, 'the controller flies and the '
                     "probe's /clock reader has matched", graph, ROLES)
    before = len(statuses(diagnostics, 'controller: odom'))
    allocator_before = len(statuses(diagnostics, 'allocator: wrench_cmd stale'))
    graph.signal('plant', signal.SIGSTOP)
    odom = lambda: statuses(diagnostics, 'controller: odom')[before:]  # noqa: E731
    probe.spin_until(odom, 'controller: odom ERROR', graph, ROLES)
    (level, sentence), = odom()
    match = re.fullmatch(rf'no odom for (\d+\.\d\d) s \(limit odom_timeout_s = {WATCHDOG_S} '
                         r's\): hover-hold commanded', sentence)
    assert level == ERROR and match, sentence
    assert float(match.group(1)) >= WATCHDOG_S   # .2f of an age > the limit
    wait_logged(probe, graph, 'controller', 'ERROR', sentence)

    # Hover-hold wrench_cmd at the control rate, stamped with the last clock (time stands).
    held_from = len(wrenches)
    probe.spin_until(lambda: len(wrenches) >= held_from + 100, '100 hover-hold wrench_cmd',
                     graph, ROLES)
    stopped_ns = stamp(wrenches[-1])
    assert clocks and stopped_ns >= conv.clock_from_msg(clocks[-1])   # what the probe has
    for msg in wrenches[held_from:]:
        held_ns, force, torque = conv.wrench_from_msg(msg)
        assert held_ns == stopped_ns and msg.header.frame_id == topics.BODY_FRAME
        np.testing.assert_array_equal(force, [0.0, 0.0, 6.73 * 9.8])
        np.testing.assert_array_equal(torque, np.zeros(3))

    # SIGCONT: odom returns, the controller says so and flies on from the new ticks.
    graph.signal('plant', signal.SIGCONT)
    probe.spin_until(lambda: len(odom()) == 2, 'controller: odom OK', graph, ROLES)
    assert odom()[1] == (OK, 'odom is back')
    wait_logged(probe, graph, 'controller', 'INFO', 'odom is back')
    probe.spin_until(lambda: stamp(wrenches[-1]) > stopped_ns + 100 * PERIOD_NS,
                     'wrench_cmd for the ticks after the stop', graph, ROLES)
    # The held stamp is a tick of the plant's (the probe's /clock may have missed the last
    # ones before the stop: a stopped writer cannot repeat what a busy reader dropped; a
    # resumed one does, so the probe has every /clock by now).
    clock_ns = [conv.clock_from_msg(msg) for msg in clocks]
    assert clock_ns == list(range(clock_ns[0], clock_ns[-1] + 1, PERIOD_NS))
    assert stopped_ns in clock_ns
    # wrench_cmd never stopped (hover-hold): the allocator had nothing to report
    assert len(statuses(diagnostics, 'allocator: wrench_cmd stale')) == allocator_before


# --- the recorder stopped mid-run -------------------------------------------------------

def odom_row(msg):
    """(stamp ns, position, orientation, twist) of an Odometry, rclpy's or rosbags'."""
    pose, twist = msg.pose.pose, msg.twist.twist
    return (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
            pose.position.x, pose.position.y, pose.position.z, pose.orientation.x,
            pose.orientation.y, pose.orientation.z, pose.orientation.w, twist.linear.x,
            twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y, twist.angular.z)


def test_sigterm_mid_run_leaves_a_bag_holding_a_prefix_of_the_published_odom(harness):
    graph, probe = harness(44, {'*': LONG, 'plant': PLANT_START})
    start(graph, probe)
    odoms = probe.record(absolute(topics.ODOM), Odometry, LOCKSTEP_QOS)
    probe.spin_until(lambda: odoms and stamp(odoms[-1]) >= 100 * PERIOD_NS,
                     'odom reaches t = 0.4 s', graph, ROLES)
    before_stop = len(odoms)
    bag, recorder_log = stop_recorder_and_read(graph, probe, (absolute(topics.ODOM),),
                                               signal.SIGTERM)
    producers = [role for role in ROLES if role != 'recorder']
    recorded = [odom_row(msg) for msg in bag[absolute(topics.ODOM)]]
    assert recorded, f'no {absolute(topics.ODOM)} in {graph.bag}'
    # The graph flies on without its recorder, past the end of the bag.
    probe.spin_until(lambda: stamp(odoms[-1]) > recorded[-1][0] + 100 * PERIOD_NS,
                     'odom goes on after the recorder stopped', graph, producers)
    published = [odom_row(msg) for msg in odoms]
    assert published[0][0] == 0 and before_stop <= len(recorded) < len(published)
    assert recorded == published[:len(recorded)]
    assert re.search(rf'recorded \d+ messages into {re.escape(str(graph.bag))}: .*'
                     rf'{absolute(topics.ODOM)} {len(recorded)}\b', recorder_log)
