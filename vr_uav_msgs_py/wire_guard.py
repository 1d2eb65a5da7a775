"""What a node does with a message that does not decode or fails validation: drop it, count
it, say it at most once per second per topic (log and /diagnostics), keep running.

Any node on the ROS domain may publish anything on any topic with the graph's QoS, so every
raw subscription of a RoleNode decodes through `WireGuard.guard` (RoleNode.subscribe_raw).
"""
import time

import numpy as np

from vr_uav_msgs_py.errors import MsgsError

SAY_EVERY_S = 1.0   # wall time between two sentences about one topic's drops, s


class WireGuard:
    """Counts and reports dropped messages per topic. `say(level, sentence)` is the node's
    log + /diagnostics reporter; `now_s` a monotonic wall clock (injectable for tests)."""

    def __init__(self, say, now_s=time.monotonic):
        self._say = say
        self._now_s = now_s
        self.dropped = {}           # topic -> messages dropped so far
        self._said_s = {}           # topic -> wall time of the last sentence
        self._unsaid = {}           # topic -> drops since that sentence

    def guard(self, topic, decode, on_message):
        """callback(data) that decodes CDR bytes with `decode` (a tuple, or MsgsError /
        ValueError for a malformed message) and calls on_message(*decoded)."""
        def callback(data):
            try:
                decoded = decode(data)
            except (MsgsError, ValueError) as error:
                self.drop(topic, str(error))
                return
            on_message(*decoded)
        return callback

    def drop(self, topic, reason):
        """Count one dropped message of `topic`; say it unless said within SAY_EVERY_S."""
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
    drops it): for inputs no graph node ever sends non-finite, such as the plant's."""
    def checked(data):
        decoded = decode(data)
        for value in decoded:
            if not isinstance(value, int) and not np.all(np.isfinite(value)):
                raise ValueError(f'{topic} carries NaN or inf')
        return decoded
    return checked
