"""khepera_common.links: every node answers ~/links with what its endpoints have matched,
and unmatched() says which link of a loop is not yet matched in both directions. A
subscription can be in the ROS graph without having matched the publisher (here: a QoS
the publisher cannot serve): the graph count says 1, the link is still down."""

import json

from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from khepera_common.links import Link, link_counts, parse_counts, serve_links, unmatched
from khepera_msgs.msg import Proximity
from ros_harness import SENSOR_QOS, NodeProcess, Probe

LOOP = [Link("/r/a", "sim", ("ctl", "rec")), Link("/r/b", "ctl", ("sim",))]


def counts(pubs, subs):
    return {"publishers": pubs, "subscriptions": subs}


def test_unmatched_names_each_side_of_each_link():
    up = {
        "sim": counts({"/r/a": 2}, {"/r/b": 1}),
        "ctl": counts({"/r/b": 1}, {"/r/a": 1}),
        "rec": counts({}, {"/r/a": 1}),
    }
    assert unmatched(up, LOOP) == []
    # the writer has matched only one of its two readers
    assert unmatched(dict(up, sim=counts({"/r/a": 1}, {"/r/b": 1})), LOOP) == [
        "sim's publisher on /r/a: 1 of 2 readers matched (ctl, rec)"
    ]
    # the writer has matched, the reader not yet (discovery is pairwise: either side can lag)
    assert unmatched(dict(up, ctl=counts({"/r/b": 1}, {"/r/a": 0})), LOOP) == [
        "ctl's subscription on /r/a has not matched sim's publisher"
    ]
    assert unmatched(dict(up, rec=None), LOOP) == ["rec: no links answer yet"]
    assert unmatched(dict(up, ctl=counts({}, {"/r/a": 1})), LOOP) == ["ctl has no publisher on /r/b"]


def test_parse_counts_refuses_what_is_not_an_answer():
    assert parse_counts(json.dumps(counts({"/x": 1}, {}))) == counts({"/x": 1}, {})
    for text in ("", "[1]", '{"publishers": {}}'):
        try:
            parse_counts(text)
        except ValueError as exc:
            assert "not a links answer" in str(exc)
        else:
            raise AssertionError(f"{text!r} accepted")


def test_a_node_counts_what_matched_not_what_is_in_the_graph():
    """The sim (a separate process) publishes proximity best-effort: a reliable reader of
    it shows in the graph but never matches; its own count, served on ~/links, says so,
    and so does the sim's answer for its publisher."""
    with NodeProcess("khepera_sim", "sim", params={"start_paused": True, "camera_enabled": False}) as sim:
        probe = Probe("links_probe")
        try:
            good = probe.subscribe(Proximity, "/khepera/proximity", qos=SENSOR_QOS)
            probe.subscribe(
                Proximity, "/khepera/proximity", qos=QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
            )
            serve_links(probe.node)
            probe.wait_for_publishers(good)
            probe.wait_until(lambda: probe.node.count_subscribers("/khepera/proximity") >= 2, what="both readers")
            mine = parse_counts(probe.call(Trigger, f"/{probe.node.get_name()}/links").message)
            assert mine == link_counts(probe.node)
            assert mine["subscriptions"]["/khepera/proximity"] == 0  # the smaller of 1 and 0
            up = {probe.node.get_name(): mine}
            loop = [Link("/khepera/proximity", "khepera_sim", (probe.node.get_name(),))]
            probe.wait_until(
                lambda: up.__setitem__("khepera_sim", parse_counts(probe.call(Trigger, "/khepera_sim/links").message))
                or up["khepera_sim"]["publishers"].get("/khepera/proximity", 0) >= 1,
                what="the sim's writer matched",
            )
            assert up["khepera_sim"]["publishers"]["/khepera/proximity"] == 1  # the good reader only
            assert unmatched(up, loop) == [
                f"{probe.node.get_name()}'s subscription on /khepera/proximity has not "
                "matched khepera_sim's publisher"
            ]
        finally:
            probe.close()
        assert sim.proc.poll() is None, sim.log
