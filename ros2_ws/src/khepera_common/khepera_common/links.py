"""What a node's endpoints have matched, asked for over a service, and the check of a
control loop's links against the answers.

A subscription that shows in the ROS graph has not necessarily matched the publisher
that will feed it: DDS discovery is pairwise, so an observer that sees both endpoints
says nothing about whether they see each other, and a message sent before the writer
and the reader have matched each other is lost (a best-effort one always, a reliable
volatile one when the reader was not yet known to the writer). Only the two processes
know their own side: rclpy's `Publisher.get_subscription_count()` and
`Subscription.get_publisher_count()` are the matched counts. Every node started through
`khepera_common.node_main.run_node` answers `~/links` (std_srvs/Trigger) with them, as
JSON: {"publishers": {topic: matched subscriptions}, "subscriptions": {topic: matched
publishers}} (fully qualified topic names; the smallest count when a node has several
endpoints on one topic). A tool that must not start a loop before every message can
flow (the main job un-pausing the sim) asks each node and calls `unmatched()`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

LINKS_SERVICE = "links"  # private: /<node name>/links


@dataclass(frozen=True)
class Link:
    """One topic of a loop: the node that publishes it and the nodes that read it."""

    topic: str
    writer: str
    readers: tuple


def link_counts(node) -> dict:
    """The matched counts of a node's publishers and subscriptions, by topic."""
    pubs: dict[str, int] = {}
    subs: dict[str, int] = {}
    for p in node.publishers:
        pubs[p.topic_name] = min(pubs.get(p.topic_name, 1 << 30), p.get_subscription_count())
    for s in node.subscriptions:
        subs[s.topic_name] = min(subs.get(s.topic_name, 1 << 30), s.get_publisher_count())
    return {"publishers": pubs, "subscriptions": subs}


def serve_links(node):
    """Add the `~/links` service to a node; returns the service."""
    from std_srvs.srv import Trigger

    def answer(_request, response):
        response.success, response.message = True, json.dumps(link_counts(node), sort_keys=True)
        return response

    return node.create_service(Trigger, f"~/{LINKS_SERVICE}", answer)


def parse_counts(text: str) -> dict:
    """A `~/links` answer back to its dict; ValueError for anything else."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not a links answer: {exc}") from None
    if not (
        isinstance(doc, dict) and isinstance(doc.get("publishers"), dict) and isinstance(doc.get("subscriptions"), dict)
    ):
        raise ValueError(f"not a links answer: {text[:80]!r}")
    return doc


def unmatched(counts: dict, links) -> list:
    """What keeps the loop from running, one line each: for every link, the writer's
    publisher must have matched at least one subscription per reader, and each reader's
    subscription a publisher. counts: node name -> its `~/links` answer (None: not
    answered yet). [] when every link is matched in both directions."""
    missing = []
    for link in links:
        writer = counts.get(link.writer)
        if writer is None:
            missing.append(f"{link.writer}: no links answer yet")
        else:
            have = writer["publishers"].get(link.topic)
            if have is None:
                missing.append(f"{link.writer} has no publisher on {link.topic}")
            elif have < len(link.readers):
                missing.append(
                    f"{link.writer}'s publisher on {link.topic}: {have} of {len(link.readers)} readers "
                    f"matched ({', '.join(link.readers)})"
                )
        for reader in link.readers:
            got = counts.get(reader)
            if got is None:
                missing.append(f"{reader}: no links answer yet")
                continue
            have = got["subscriptions"].get(link.topic)
            if have is None:
                missing.append(f"{reader} has no subscription on {link.topic}")
            elif have < 1:
                missing.append(f"{reader}'s subscription on {link.topic} has not matched {link.writer}'s publisher")
    return list(dict.fromkeys(missing))
