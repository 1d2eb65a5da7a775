"""How the recorder files each topic: its message class, the QoS it subscribes with, and the
log time of each message. Pure functions and one class, no node.

Log time = sim time. A message that opens with a std_msgs/Header or is a rosgraph_msgs/Clock
is logged at the stamp read straight from its CDR bytes; a visualization_msgs/MarkerArray at
its first marker's stamp (STAMPED_SEQUENCES). A header-less message (Float64,
Float64MultiArray, String) is logged at the newest stamped message of its "clock" PUBLISHED
before it: for controller/eta_hat and controller/constraint_error that is wrench_cmd, which
the controller publishes just before them in the same tick (topics.HEADERLESS_COMPANIONS;
same thread, so no race; /clock instead while no wrench_cmd has come); for any other, /clock
(0 before the first). "Before" is judged by the publishers' source timestamps (the system
clock of the one host the graph runs on), so neither DDS retransmissions nor the order of
serving the topics can shift it by a tick: it waits until a later clock has been taken
(HeaderlessClock). The clock follows one writer stream: a foreign node's messages on the
clock's topic time nothing; a restarted node's new writer is followed once it has been alone
for TAKEOVER_NS.
"""
from collections import deque
import struct

from rclpy.qos import QoSProfile

from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import NS_PER_S
from vr_uav_msgs_py.errors import MsgsError

# Reader history per topic: 40 s of 250 Hz ticks; memory is taken only by an actual backlog.
RECORDER_DEPTH = 10_000
# First field types whose leading builtin_interfaces/Time is the message's sim time.
STAMPED_FIRST_FIELDS = ('std_msgs/Header', 'builtin_interfaces/Time')
# Publication time (ns) over which another writer of a clock's topic, and not the followed
# one, publishes before the header-less timing follows it (a restarted node). The graph's
# writer publishes every tick (4 ms at 250 Hz), so a foreign one interleaved never gets it.
TAKEOVER_NS = 100_000_000
# CDR encapsulation id (its second byte; the first is 0) -> layout of (sec int32, nanosec
# uint32): plain CDR and XCDR2 in either byte order. The stamp follows the 4-byte header.
STAMP_LAYOUTS = {0x00: struct.Struct('>iI'), 0x01: struct.Struct('<iI'),
                 0x06: struct.Struct('>iI'), 0x07: struct.Struct('<iI')}
STAMP_OFFSET = 4
STAMP_END = STAMP_OFFSET + 8
# A message whose first field is a sequence of these opens, after the sequence's uint32
# length, with its first element's stamp (visualization_msgs/MarkerArray: every marker of a
# frame carries the frame's sim time); it is logged at that stamp.
STAMPED_SEQUENCES = ('sequence<visualization_msgs/Marker>',)
SEQUENCE_STAMP_OFFSET = STAMP_OFFSET + 4


def header_stamp_ns(cdr, offset=STAMP_OFFSET):
    """Sim time (int ns) of the builtin_interfaces/Time that opens a CDR message (at
    `offset`: SEQUENCE_STAMP_OFFSET for a stamped sequence, stamp_offset).

    None for an encapsulation other than plain CDR or XCDR2, or a message too short to hold
    it (an empty sequence); a stamp before 0 gives 0 (a bag's log time is unsigned).
    """
    end = offset + 8
    layout = STAMP_LAYOUTS.get(cdr[1]) if cdr[0] == 0 and len(cdr) >= end else None
    if layout is None:
        return None
    sec, nanosec = layout.unpack_from(cdr, offset)
    return max(sec * NS_PER_S + nanosec, 0)


def _first_type(msg_class):
    return next(iter(msg_class.get_fields_and_field_types().values()), '')


def is_stamped(msg_class):
    """True if messages of msg_class open with a Header or a Time (e.g. rosgraph_msgs/Clock),
    or with a sequence of stamped messages (STAMPED_SEQUENCES)."""
    first_type = _first_type(msg_class)
    return first_type in STAMPED_FIRST_FIELDS or first_type in STAMPED_SEQUENCES


def stamp_offset(msg_class):
    """Byte offset of the stamp in the CDR of a stamped msg_class (header_stamp_ns)."""
    return SEQUENCE_STAMP_OFFSET if _first_type(msg_class) in STAMPED_SEQUENCES else STAMP_OFFSET


def topic_class(topic):
    """Message class of absolute `topic`, matched on a vr_uav name in any namespace."""
    for name, msg_class in topics.TOPIC_CLASSES.items():
        if topics.is_topic(topic, name):
            return msg_class
    raise MsgsError(f"parameter 'topics' lists '{topic}', which is not a vr_uav topic "
                    f"(known: {', '.join(topics.TOPIC_CLASSES)})")


def companion_topic(topic):
    """Absolute name of the stamped topic whose node publishes it right before header-less
    `topic` in every tick (topics.HEADERLESS_COMPANIONS), or None."""
    for name, companion in topics.HEADERLESS_COMPANIONS.items():
        if topic.endswith('/' + name):
            return topic[:-len(name)] + companion
    return None


def is_lockstep(topic):
    """True for a lockstep topic (topics.LOCKSTEP_TOPICS), whose publication sequence numbers
    then count every message each of its writers published (WriterStreams)."""
    return any(topics.is_topic(topic, name) for name, _, _ in topics.LOCKSTEP_TOPICS)


def subscription_qos(topic):
    """The publishers' profile of `topic` with a RECORDER_DEPTH history: room for a latched
    `description` from every node, or for seconds of lockstep ticks, arriving at once."""
    offered = topics.qos_for(topic)
    return QoSProfile(history=offered.history, reliability=offered.reliability,
                      durability=offered.durability, depth=max(offered.depth, RECORDER_DEPTH))


class HeaderlessClock:
    """Log times of header-less messages: the stamp of the newest "clock" published before each.

    The clock is a stamped stream of one publisher: /clock, or the stamped companion a node
    publishes right before its header-less messages (topics.HEADERLESS_COMPANIONS). Times are
    publication times (source timestamps, ns). An item waits until a clock published after it
    has been taken: clocks come in order from one publisher, so by then every clock published
    before it has been seen, whatever order the topics were served in. Items leave in arrival
    order (per topic order kept); beyond `limit` waiting ones (no clock running), the oldest
    leaves at once.

    The clock follows one writer (`writer`: the recorder's WriterStream of the message): a
    message of another writer on the clock's topic (a foreign node's) times nothing, unless
    that writer's messages in a row, none of the followed one's in between, span TAKEOVER_NS
    of publication time (the followed node stopped: a restarted node's new writer); it is
    followed from then on, with those messages as clocks. So foreign messages between the
    graph's ticks, a burst of them too, never time an item, whatever their stamps. Limit: a
    foreign writer that publishes alone for that long while the whole graph stalls (a stopped
    plant) takes the clock until the followed writer has been back as long.
    """

    def __init__(self, limit=RECORDER_DEPTH):
        self._clocks = deque(maxlen=limit)  # (published ns, stamp ns), oldest first
        self._waiting = deque()  # (item, published ns), arrival order
        self._limit = limit
        self._writer = None     # the writer followed
        self._other = None      # another writer, and its clocks since the followed one's last
        self._others = []

    def add_clock(self, published_ns, stamp_ns, writer=None):
        """Take a clock of `writer`; return the (item, log time ns) it settles, in arrival
        order."""
        clocks = [(published_ns, stamp_ns)]
        if self._clocks and writer is not self._writer:
            if writer is not self._other:
                self._other, self._others = writer, []
            self._others.append(clocks[0])
            if published_ns - self._others[0][0] < TAKEOVER_NS:
                return []
            clocks = self._others
        self._writer, self._other, self._others = writer, None, []
        settled = []
        for clock in clocks:
            self._clocks.append(clock)
            while self._waiting and self._waiting[0][1] < clock[0]:
                settled.append(self._settle(*self._waiting.popleft()))
        return settled

    def add(self, item, published_ns):
        """Queue a header-less item; return what must leave now (only past the limit)."""
        self._waiting.append((item, published_ns))
        if len(self._waiting) > self._limit:
            return [self._settle(*self._waiting.popleft())]
        return ()

    @property
    def paced(self):
        """True once a clock has been taken."""
        return bool(self._clocks)

    def take_waiting(self):
        """The waiting (item, published ns), removed (to be timed by another clock)."""
        waiting = list(self._waiting)
        self._waiting.clear()
        return waiting

    def flush(self):
        """Every waiting item with the newest clock published before it (at shutdown)."""
        settled = [self._settle(*entry) for entry in self._waiting]
        self._waiting.clear()
        return settled

    def _settle(self, item, published_ns):
        for clock_published_ns, stamp_ns in reversed(self._clocks):
            if clock_published_ns <= published_ns:
                return item, stamp_ns
        return item, 0
