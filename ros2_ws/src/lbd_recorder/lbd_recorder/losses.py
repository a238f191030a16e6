"""Counting the messages a recording lost (pure stdlib).

Two places lose messages when a recorder receives faster than it writes:
- the DDS side: a reader's history (KEEP_LAST, the subscription depth) or a publisher's
  overwrites samples the executor did not take in time. Nothing reports it, but every
  message carries its publisher's sequence number (rclpy's message_info
  `publication_sequence_number`, 1, 2, 3 ... per publisher), so a jump is a gap;
- the writer thread's queue (bag_thread.py), bounded in bytes: what does not fit is
  dropped and counted there.

rclpy's message_info has no publisher id, so with several publishers on a topic their
sequence numbers interleave; `SequenceGaps` keeps one stream per publisher (at most the
topic's publisher count) and continues, for each message, the stream whose last number is
the highest below it. A message that continues no stream exactly starts a new stream
while there are fewer streams than publishers (a publisher joining, or one restarted,
whose earlier messages were never ours to record), else counts the jump as a gap. It
never counts a message that arrived, so the count is a lower bound, exact with one
publisher.
"""

from __future__ import annotations


class SequenceGaps:
    def __init__(self):
        self._streams = {}  # topic -> [[last sequence number, tick of its last use], ...]
        self._tick = 0
        self.missing = {}  # topic -> messages never received

    def seen(self, topic: str, seq, publishers) -> int:
        """Account for a message with publication sequence number `seq` (None when the
        middleware gives none); `publishers()` the topic's publisher count, asked only
        when the message does not simply continue a stream. Returns the gap it shows."""
        if seq is None or seq <= 0:
            return 0
        self._tick += 1
        streams = self._streams.setdefault(topic, [])
        below = [s for s in streams if s[0] < seq]
        best = max(below, key=lambda s: s[0]) if below else None
        if best is not None and best[0] == seq - 1:
            best[0], best[1] = seq, self._tick
            return 0
        n_pub = max(1, int(publishers()))
        if best is None or len(streams) < n_pub:
            streams.append([seq, self._tick])
            streams.sort(key=lambda s: -s[1])
            del streams[n_pub:]  # publishers gone: forget their least recent streams
            return 0
        gap = seq - best[0] - 1
        best[0], best[1] = seq, self._tick
        self.missing[topic] = self.missing.get(topic, 0) + gap
        return gap


def loss_summary(queue_drops: dict, gaps: dict) -> str:
    """One phrase for a log line: 'nothing lost' or 'lost N messages (...)'."""
    total_q, total_g = sum(queue_drops.values()), sum(gaps.values())
    if not total_q and not total_g:
        return "nothing lost"
    parts = []
    if total_g:
        parts.append(
            f"{total_g} never received (gaps in the publishers' sequence numbers: "
            + ", ".join(f"{t} {n}" for t, n in sorted(gaps.items()) if n)
            + ")"
        )
    if total_q:
        parts.append(
            f"{total_q} dropped by the full writer queue ("
            + ", ".join(f"{t} {n}" for t, n in sorted(queue_drops.items()) if n)
            + ")"
        )
    return f"lost {total_q + total_g} messages: " + "; ".join(parts)
