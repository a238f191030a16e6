"""Episode marks of a demonstration: start, stop, discard (pure core, no ROS).

The recorder owns the numbering (one EpisodeBook per bag) and writes each mark as a JSON
std_msgs/String on EPISODE_TOPIC; the dataset reads them back with `episodes_from_marks`.
Nothing is ever deleted from a bag: a discarded episode stays recorded and is skipped when
a dataset is built.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

EPISODE_TOPIC = "/lbd/episode"
EPISODE_QOS_DEPTH = 10
EVENTS = ("start", "stop", "discard")


@dataclass
class EpisodeBook:
    """State of the marks: the open episode (or None) and the last finished one."""

    open_episode: int | None = None
    last_finished: int | None = None
    next_number: int = 1
    discarded: set = field(default_factory=set)

    def apply(self, event: str, time_ns: int):
        """-> (accepted, text for the caller, mark dict to record)."""
        if event not in EVENTS:
            return False, f"unknown episode event {event!r} (one of {EVENTS})", None
        if event == "start":
            if self.open_episode is not None:
                return False, f"episode {self.open_episode} is already running (stop or discard it first)", None
            self.open_episode, self.next_number = self.next_number, self.next_number + 1
            return True, f"episode {self.open_episode} started", self._mark("start", self.open_episode, time_ns)
        if event == "stop":
            if self.open_episode is None:
                return False, "no episode is running", None
            n, self.open_episode, self.last_finished = self.open_episode, None, self.open_episode
            return True, f"episode {n} stopped", self._mark("stop", n, time_ns)
        # discard: the running episode, else the last finished one
        n = self.open_episode if self.open_episode is not None else self.last_finished
        if n is None or n in self.discarded:
            return False, "no episode to discard", None
        self.discarded.add(n)
        if self.open_episode == n:
            self.open_episode, self.last_finished = None, n
        return True, f"episode {n} discarded", self._mark("discard", n, time_ns)

    @staticmethod
    def _mark(event, n, time_ns):
        return {"event": event, "episode": n, "time_ns": int(time_ns)}


def episodes_from_marks(marks, bag_end_ns=None):
    """[(bag time ns, mark json text)] -> [(episode, start_ns, stop_ns)] of kept episodes,
    in order. An episode still running at the end of the bag ends at bag_end_ns (a bag cut
    short by a crash keeps its last episode)."""
    starts, stops, discarded = {}, {}, set()
    for t, text in marks:
        try:
            m = json.loads(text)
            event, n = m["event"], int(m["episode"])
        except (ValueError, KeyError, TypeError):
            raise ValueError(f"malformed episode mark {text!r}") from None
        if event == "start":
            starts[n] = t
        elif event == "stop":
            stops[n] = t
        elif event == "discard":
            discarded.add(n)
            stops.setdefault(n, t)
    out = []
    for n in sorted(starts):
        if n in discarded:
            continue
        end = stops.get(n, bag_end_ns if bag_end_ns is not None else 2**63 - 1)
        out.append((n, starts[n], end))
    return out
