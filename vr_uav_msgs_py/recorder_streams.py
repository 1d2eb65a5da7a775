"""The recorder's account of each recorded topic: the messages written and, on a lockstep
topic, its writer streams, with the sentences about a second writer and about loss. No node:
it says through the `warn` and `error` callables it is given (the recorder's log and
/diagnostics 'recorder: messages') and asks the graph through `publisher_names`.

Loss is never silent: on a lockstep topic, a gap in the publication sequence numbers of one
writer's messages means that writer published messages this reader never got (its 1000-deep
writer history overran a recorder stopped or starved for that long). The first gap of a topic
is one ERROR sentence; the closing lines give the totals. rclpy gives no writer GID with a
message, only its publication sequence number (each writer counts from 1), so the numbers are
attributed to writer streams (wire_guard.WriterStreams): a second writer on a lockstep topic
(a foreign node, or a restarted one) is said (WARN, with the topic's publishers) instead of
counting the distance between two writers' numbers as lost messages, and losses are given per
stream. rmw learns a remote node's name a little after its endpoints, so while a publisher is
still unnamed the sentence waits, up to NAME_WAIT_S of wall time (the record loop looks every
poll_s; the bag is closed only after it is said); a writer still unnamed then is called an
unnamed writer.
"""
import math
import time

from vr_uav_msgs_py import topics
from vr_uav_msgs_py.wire_guard import UNNAMED, WriterStreams

# Wall time a second writer stream's sentence waits for rmw to name the topic's publishers, s.
NAME_WAIT_S = 5.0


class Channel:
    """One recorded topic: its absolute name, the messages written so far and, for a lockstep
    topic, its writer streams."""

    __slots__ = ('topic', 'count', 'warned', 'streams', 'lost')

    def __init__(self, topic, lockstep):
        self.topic = topic
        self.count = 0
        self.warned = False     # its odd CDR encapsulation has been said
        self.streams = WriterStreams() if lockstep else None
        self.lost = 0   # messages lost, all streams (also of streams forgotten since)


class StreamAccounts:
    """Writer streams and losses of the recorded lockstep topics, and what is said of them.

    warn(sentence), error(sentence): the recorder's reporters; publisher_names(topic): the
    names of a topic's publishers (wire_guard.writer_name), None once the graph cannot be
    asked; poll_s: how often a waiting sentence looks again, s; clock() (s) and sleep(s): the
    wall clock the wait is measured on (time.monotonic and time.sleep; a test gives its own).
    """

    def __init__(self, warn, error, publisher_names, poll_s, clock=time.monotonic,
                 sleep=time.sleep):
        self._warn = warn
        self._error = error
        self._publisher_names = publisher_names
        self._poll_s = poll_s
        self._clock = clock
        self._sleep = sleep
        self._unsaid = []  # (monotonic s, channel, sequence, newest, stream count)

    def take(self, channel, sequence):
        """Attribute one message of a lockstep `channel` by its publication `sequence`
        number; its WriterStream. A new stream and a first loss are said."""
        newest = channel.streams.newest() if channel.streams.streams else None
        stream, lost, started = channel.streams.take(sequence)
        if started and newest is not None:
            self.report_new_stream(channel, sequence, newest)
        if lost:
            self._report_loss(channel, stream, lost, sequence)
        return stream

    def report_new_stream(self, channel, sequence, newest):
        """A second (third, ...) writer stream: said once its publishers are named."""
        self._unsaid.append(
            (self._clock(), channel, sequence, newest, len(channel.streams.streams)))
        self.say_new_streams()

    def say_new_streams(self, wait_s=0.0):
        """Say each new writer stream whose topic's publishers can all be named, or that has
        waited NAME_WAIT_S: one WARN sentence naming them. wait_s: keep looking (every
        poll_s) for up to that long, or until every one is said."""
        deadline_s = self._clock() + wait_s
        while self._unsaid:
            unsaid = []
            for entry in self._unsaid:
                noticed_s, channel, sequence, newest, count = entry
                names = self._publisher_names(channel.topic)
                if names is None:   # the context is shut down: the graph cannot be asked
                    names, noticed_s = ['unknown (the node has shut down)'], -math.inf
                if UNNAMED in names and self._clock() - noticed_s < NAME_WAIT_S:
                    unsaid.append(entry)
                    continue
                writers = ', '.join(sorted(names)) or 'none left'
                self._warn(f'{channel.topic}: message #{sequence} is not above the newest '
                           f'#{newest} taken, so another writer publishes this lockstep '
                           f'topic (writer stream {count}; a second node or a restarted one; '
                           f'publishers now: {writers}); every message is recorded, and '
                           'losses are counted per stream')
            self._unsaid = unsaid
            if not unsaid or self._clock() >= deadline_s:
                return
            self._sleep(self._poll_s)

    def _report_loss(self, channel, stream, lost, sequence):
        """One ERROR sentence at a topic's first loss; the totals are in the closing lines."""
        channel.lost += lost
        if channel.lost > lost:
            return
        streams = channel.streams.streams
        which = (f' of writer stream {streams.index(stream) + 1} of {len(streams)}'
                 if len(streams) > 1 else '')
        self._error(f'{channel.topic}: {lost} messages published were never received (a '
                    f'gap in the publication sequence{which} before #{sequence}); the '
                    'recorder or the network fell behind the writer history (depth '
                    f'{topics.LOCKSTEP_QOS.depth}) and the bag misses them')


def shared_streams(channels):
    """'; more than one writer stream: <topic> <streams>; ...' of the closing line, or ''."""
    shared = [channel for channel in channels
              if channel.streams is not None and len(channel.streams.streams) > 1]
    if not shared:
        return ''
    return '; more than one writer stream: ' + '; '.join(
        f'{channel.topic} ' + ', '.join(stream.describe() for stream in channel.streams.streams)
        for channel in shared)


def loss_line(channels):
    """The closing ERROR line of the messages the bag misses, per topic (and per stream where
    a topic had more than one); None when nothing was lost."""
    lost = [channel for channel in channels if channel.lost]
    if not lost:
        return None
    return (f'the bag misses {sum(channel.lost for channel in lost)} published messages: '
            + ', '.join(f'{channel.topic} {channel.lost}{_per_stream(channel)}'
                        for channel in lost))


def _per_stream(channel):
    """' (stream 1 a, stream 2 b)' of a topic's losses when it had more than one stream."""
    streams = channel.streams.streams
    if len(streams) < 2:
        return ''
    return ' (' + ', '.join(f'stream {index} {stream.lost}'
                            for index, stream in enumerate(streams, 1)) + ')'
