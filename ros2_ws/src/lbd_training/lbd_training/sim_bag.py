"""Bags written from a simulation loop as the recorder would have written them: the topics
declared up front, each message serialised as on the wire, bag time = simulated time, and
the recorder's episode marks (JSON std_msgs/String on /lbd/episode).

One writer for every simulated demonstration and correction (scripted_teacher's
demonstration_bag, ball_demonstration_bag and correction_bag, khepera_experiments
ch4_dagger's ball_correction_bag), so their bags have one layout.
"""

from __future__ import annotations

import json

from lbd_recorder.episodes import EPISODE_TOPIC

# Bag time of step 0: simulated time + 1 s, so that a mark written just before step 0
# (at T0_NS - 1) keeps a positive stamp.
T0_NS = 1_000_000_000
EPISODE_TYPE = "std_msgs/msg/String"


def step_ns(t_s: float) -> int:
    """The bag time (ns) of simulated time t_s."""
    return T0_NS + int(round(t_s * 1e9))


class SimBag:
    """`with SimBag(path, [(topic, type), ...]) as bag:` then `bag.write(topic, ns, msg)` and
    `bag.mark("start" | "stop", episode, ns)`. The episode topic is declared when asked for
    (`marks=True`) or when listed."""

    def __init__(self, path, topics, marks: bool = False):
        self.path = path
        self.topics = list(topics)
        if marks and EPISODE_TOPIC not in {t for t, _ in self.topics}:
            self.topics.append((EPISODE_TOPIC, EPISODE_TYPE))
        self._bag = None

    def __enter__(self) -> "SimBag":
        from lbd_recorder.bag_writer import BagWriter, BagWriterOptions, khepera_msg_dirs
        from rclpy.serialization import serialize_message

        self._serialize = serialize_message
        self._bag = BagWriter(BagWriterOptions(self.path, msg_dirs=tuple(khepera_msg_dirs()))).__enter__()
        for topic, typ in self.topics:
            self._bag.add_topic(topic, typ)
        return self

    def __exit__(self, *exc):
        return self._bag.__exit__(*exc)

    def write(self, topic: str, ns: int, msg) -> None:
        self._bag.write(topic, ns, self._serialize(msg))

    def mark(self, event: str, episode: int, ns: int) -> None:
        from std_msgs.msg import String

        self.write(EPISODE_TOPIC, ns, String(data=json.dumps({"event": event, "episode": episode, "time_ns": ns})))


class Overrides:
    """Episode marks around each run of overridden steps, as a person holding a key makes
    them: `step(press, ns)` each step (a start mark just before the first pressed step, a
    stop mark just before the first released one), `finish(end_ns)` after the last step."""

    def __init__(self, bag: SimBag):
        self.bag, self.on, self.episode = bag, False, 0

    def step(self, press: bool, ns: int) -> None:
        if press and not self.on:
            self.episode += 1
            self.bag.mark("start", self.episode, ns - 1)
        if not press and self.on:
            self.bag.mark("stop", self.episode, ns - 1)
        self.on = press

    def finish(self, end_ns: int) -> None:
        if self.on:
            self.bag.mark("stop", self.episode, end_ns)
