"""What a node does with what it cannot trust on the wire: a message that does not decode or
fails validation is dropped, counted and said at most once per second per topic (log and
/diagnostics), and the node keeps running (WireGuard); a writer on one of its lockstep topics
that is not the graph's node is named once (WriterWatch); and, for the recorder, which of a
topic's writers each publication sequence number belongs to (WriterStreams).

Any node on the ROS domain may publish anything on any topic with the graph's QoS, so every
raw subscription of a RoleNode decodes through `WireGuard.guard` (RoleNode.subscribe_raw).
rclpy (Jazzy) hands a node no per-message writer identity (no publisher GID in the message
info, and the EventsExecutor takes no message-info callbacks), so a node cannot tell a
foreign message from the graph's by its writer: WriterWatch says that a foreign writer exists,
and the nodes' stamp books drop what is stale, ahead of the tick or a stamp already taken.
"""
import time

import numpy as np

SAY_EVERY_S = 1.0   # wall time between two sentences about one topic's drops, s
# What rmw reports for an endpoint whose node it has not (yet) learnt the name of.
UNKNOWN_NAME = '_NODE_NAME_UNKNOWN_'
UNKNOWN_NAMESPACE = '_NODE_NAMESPACE_UNKNOWN_'
# Raised by decoders of untrusted bytes: ours (ValueError; MsgsError is one), and rclpy's
# deserializer (its RMWError is a RuntimeError) for an encapsulation ours hand to it.
MALFORMED = (ValueError, RuntimeError)
UNNAMED = 'an unnamed writer'
MAX_STREAMS = 8  # writer streams kept per topic; the least recently extended one goes first


class WireGuard:
    """Counts and reports dropped messages per topic. `say(sentence)` is the node's
    log + /diagnostics reporter (WARN); `now_s` a monotonic wall clock (injectable for tests).
    """

    def __init__(self, say, now_s=time.monotonic):
        self._say = say
        self._now_s = now_s
        self.dropped = {}           # topic -> messages dropped so far
        self._said_s = {}           # topic -> wall time of the last sentence
        self._unsaid = {}           # topic -> drops since that sentence

    def guard(self, topic, decode, on_message):
        """callback(data) that decodes CDR bytes with `decode` (a tuple, or one of MALFORMED
        raised for a malformed message) and calls on_message(*decoded). Only decoding is
        guarded: an error of on_message is the node's own and propagates."""
        def callback(data):
            try:
                decoded = decode(data)
            except MALFORMED as error:
                self.drop(topic, str(error) or type(error).__name__)
                return
            on_message(*decoded)
        return callback

    def drop(self, topic, reason):
        """Count one dropped message of `topic`; say it unless said within SAY_EVERY_S (the
        next sentence then gives the drops since, so every one is counted)."""
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        self._unsaid[topic] = self._unsaid.get(topic, 0) + 1
        now_s = self._now_s()
        if now_s - self._said_s.get(topic, -float('inf')) < SAY_EVERY_S:
            return
        count = self._unsaid.pop(topic)
        self._said_s[topic] = now_s
        more = f' ({count} dropped since the last report, {self.dropped[topic]} in all)' \
            if count > 1 else f' ({self.dropped[topic]} dropped in all)'
        self._say(f'dropped a message on {topic}: {reason}{more}')


def finite(decode, topic):
    """`decode` that also refuses a message carrying NaN or inf (ValueError, so the guard
    drops it): for inputs no graph node ever sends non-finite, such as the plant's.

    `decode(data)` returns (stamp_ns (int), values...): the stamp first, then floats or
    arrays (tuples of them too); every value after the stamp is checked.
    """
    def checked(data):
        decoded = decode(data)
        for value in decoded[1:]:
            if not np.all(np.isfinite(value)):
                raise ValueError(f'{topic} carries NaN or inf')
        return decoded
    return checked


def writer_name(namespace, name):
    """'/namespace/name' of a node, or 'an unnamed writer' when rmw does not know it."""
    if name == UNKNOWN_NAME or namespace == UNKNOWN_NAMESPACE:
        return UNNAMED
    return f'{namespace.rstrip("/")}/{name}'


class WriterWatch:
    """Names the writers of watched lockstep topics that are not the graph's node.

    A lockstep topic has one writer, the node of its role in the graph's namespace
    (topics.LOCKSTEP_TOPICS). `check()` (a node calls it about once a second) counts each
    topic's publishers (cheap) and asks their names only when the count changed since the
    last check, or while a writer is still unnamed. Each foreign writer (by endpoint GID) is
    said once, `on_foreign(sentence)`, and once more when it is gone, `on_gone(sentence)`.
    rmw learns a remote node's name shortly after its endpoints, so a writer is called
    'an unnamed writer' only if it is still unnamed at the next check. Limit: a writer that
    leaves while another joins between two checks keeps the count, so the newcomer is named
    at the next change of the count.

    count_publishers(topic) -> int and publishers_info(topic) -> [(gid, namespace, name)]
    are the node's graph queries (absolute topic names).
    """

    def __init__(self, count_publishers, publishers_info, on_foreign, on_gone):
        self._count_publishers = count_publishers
        self._publishers_info = publishers_info
        self._on_foreign = on_foreign
        self._on_gone = on_gone
        self._expected = {}     # topic -> '/namespace/name' of the graph's writer
        self._counts = {}       # topic -> publishers at the last check
        self.foreign = {}       # topic -> {gid: name} of the foreign writers said
        self._unnamed = {}      # topic -> GIDs seen unnamed once (named at the next check)

    def watch(self, topic, expected_namespace, expected_name):
        """Watch absolute `topic`, whose one writer is node `expected_name` there."""
        self._expected[topic] = writer_name(expected_namespace, expected_name)
        self.foreign.setdefault(topic, {})

    def check(self):
        """Look at every watched topic; say new foreign writers and gone ones."""
        for topic, expected in self._expected.items():
            count = self._count_publishers(topic)
            if count == self._counts.get(topic) and not self._unnamed.get(topic):
                continue
            self._counts[topic] = count
            writers = {tuple(gid): writer_name(namespace, name)
                       for gid, namespace, name in self._publishers_info(topic)}
            self._update(topic, expected, writers)

    def _update(self, topic, expected, writers):
        said = self.foreign[topic]
        unnamed = self._unnamed.setdefault(topic, set())
        for gid, name in writers.items():
            if name == expected or gid in said:
                continue
            if name == UNNAMED and gid not in unnamed:
                unnamed.add(gid)        # rmw may not have its name yet: ask again next time
                continue
            unnamed.discard(gid)
            said[gid] = name
            self._on_foreign(f"{topic} has a foreign writer, {name} (the graph's writer is "
                             f"{expected}): a node cannot tell its messages from the graph's, "
                             'rclpy gives no writer per message')
        unnamed.intersection_update(gid for gid, name in writers.items() if name == UNNAMED)
        for gid in [gid for gid in said if gid not in writers]:
            self._on_gone(f'{topic}: the foreign writer ({said.pop(gid)}) is gone'
                          + (f' ({len(said)} still there)' if said else ''))


class WriterStream:
    """The messages of one topic attributed to one writer: its publication sequence numbers."""

    __slots__ = ('first', 'newest', 'taken', 'lost', 'used')

    def __init__(self, sequence, used):
        self.first = self.newest = sequence
        self.taken = 1
        self.lost = 0
        self.used = used    # WriterStreams' count of messages when it was last extended

    def describe(self):
        return f'#{self.first}-#{self.newest}: {self.taken} taken, {self.lost} lost'


class WriterStreams:
    """Publication sequence numbers of one topic attributed to the writers that sent them.

    Each DDS writer numbers its messages 1, 2, 3, ...; a reader gets one writer's messages in
    that order, interleaved with other writers'. rclpy hands the number but not the writer, so
    the rule is: a message continues the stream whose newest number is the largest one below
    its own (the gap between them is what that writer published and this reader never got);
    a number not above any stream's newest starts a new stream (a second writer, or a
    restarted one counting from 1 again). At most `limit` streams are kept; beyond, the least
    recently extended one is forgotten.

    Limits: two writers whose numbers are close can swap messages (a loss may be counted on
    the other stream, the total stays near the truth); a writer whose first message taken is
    numbered above another stream's newest (it had published more before this reader matched
    it) continues that stream, with a gap that was never lost.
    """

    def __init__(self, limit=MAX_STREAMS):
        self.streams = []
        self._limit = limit
        self._taken = 0

    def take(self, sequence):
        """Attribute one message: (its WriterStream, messages lost before it, True if it
        started the stream)."""
        self._taken += 1
        below = [stream for stream in self.streams if stream.newest < sequence]
        if not below:
            if len(self.streams) == self._limit:
                self.streams.remove(min(self.streams, key=lambda stream: stream.used))
            self.streams.append(WriterStream(sequence, self._taken))
            return self.streams[-1], 0, True
        stream = max(below, key=lambda candidate: candidate.newest)
        lost = sequence - stream.newest - 1
        stream.newest, stream.taken, stream.used = sequence, stream.taken + 1, self._taken
        stream.lost += lost
        return stream, lost, False

    def newest(self):
        """The largest publication sequence number taken so far."""
        return max(stream.newest for stream in self.streams)
